"""Table 4.6 on any profile: autonomy and travel time of each cost function against J0.

On the Forest-Litio preset from a full battery, one pass of each cycle (``ecobench optimize-trip``
does one). Three tables:

``--mode table``  per cost, the autonomy gain over J0, the travel time of Table 4.6 (time to drive
    the whole autonomy) over J0's, and the pace (mean speed) over J0's; ``--pace`` lists the shares
    of the reference's distance the ``losses`` cost must cover in the cycle's time. The two times
    differ by the autonomy itself: ``time ratio = autonomy ratio / pace ratio``.
``--mode eco``  the eco trip of ``optimize-trip --cost losses`` (:func:`ecobench.sim.optimize.eco_trip`):
    the pace share found for the budget ``--max-time-ratio``, its autonomy against J0's, the time
    ratio, the passes it took. ``--cycles all`` runs every bundled cycle.
``--mode readings``  J0-J4 autonomies under each reading of docs/method.md §9 that could flip
    Table 4.6's ordering: fixed / free final time, the regeneration credit (1, 0.5, 0), the motor
    map at low speed (``--knees``, rpm).

Usage::

    python benchmarks/bench_cost_functions.py --mode table --cycles nycc,manhattan --costs J3,J4,losses --pace 0.95,1.0
    python benchmarks/bench_cost_functions.py --mode eco --cycles all
    python benchmarks/bench_cost_functions.py --mode readings --cycles nycc --knees 30,60
"""

from __future__ import annotations

import argparse
import sys
import time

from ecobench.data.cycles import cycle_names
from ecobench.errors import FitFailed
from ecobench.params.presets import load_preset
from ecobench.sim.optimize import (DEFAULT_MIN_DISTANCE_FRACTION, THESIS_COSTS, CostWeights, eco_trip,
                                   optimize_trip)
from ecobench.steps.optimize_trip import DEFAULT_Q1


def table(params, cycles, costs, paces, q1: float | None = None) -> None:
    print("| cycle | cost | pace share | autonomy km | vs J0 | travel time / J0's | pace / J0's |")
    print("|---|---|---|---|---|---|---|")
    for cycle in cycles:
        j0 = optimize_trip(params, cycle, "J0").summary()
        j0_pace = j0["autonomy_km"] / j0["travel_time_h"]
        print(f"| {cycle} | J0 | | {j0['autonomy_km']:.2f} | | | |", flush=True)
        for cost in costs:
            shares = paces if cost == "losses" else [None]
            for share in shares:
                extra = {} if share is None else {"min_distance_fraction": share}
                weights = CostWeights(q1=q1 if q1 is not None and cost == "losses" else DEFAULT_Q1.get(cost, 1.0))
                s = optimize_trip(params, cycle, cost, weights=weights, **extra).summary()
                pace = s["autonomy_km"] / s["travel_time_h"]
                print(f"| {cycle} | {cost} | {'' if share is None else f'{share:g}'} | {s['autonomy_km']:.2f} | "
                      f"{100 * (s['autonomy_km'] / j0['autonomy_km'] - 1):+.1f} % | "
                      f"{s['travel_time_h'] / j0['travel_time_h']:.3f} | {pace / j0_pace:.3f} |", flush=True)


def eco(params, cycles, budget: float, q1: float | None) -> None:
    print("| cycle | J0 km | losses km | vs J0 | time ratio | pace share | pace / J0's | passes | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for cycle in cycles:
        start = time.perf_counter()
        weights = None if q1 is None else CostWeights(q1=q1)
        def progress(share, opt, ratio, t0=start, cycle=cycle):
            done = "not driven" if opt is None else f"{opt.autonomy_km:.1f} km, ratio {ratio:.4f}, {opt.iterations} it"
            print(f"{cycle}: share {share:.4f}: {done} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

        res = eco_trip(params, cycle, max_time_ratio=budget, weights=weights, on_pass=progress)
        wall = time.perf_counter() - start
        e = res.summary()["eco"]
        if not res.met:
            print(f"| {cycle} | {e['j0_autonomy_km']:.2f} | budget not met | | lowest {e['lowest_time_ratio']} at "
                  f"{e['lowest_time_ratio_pace_share']} | | | {len(e['passes'])} | {wall:.0f} |", flush=True)
            continue
        print(f"| {cycle} | {e['j0_autonomy_km']:.2f} | {res.best.autonomy_km:.2f} | {e['autonomy_vs_j0_pct']:+.1f} % | "
              f"{e['time_ratio']:.3f} | {e['pace_share']:.3f} | {e['pace_vs_j0']:.3f} | {len(e['passes'])} | {wall:.0f} |",
              flush=True)


READINGS = [("fixed time, full regen credit (ecobench)", {}),
            ("free final time", {"final_time": "free"}),
            ("regen credit 0.5", {"regen_credit": 0.5}),
            ("regen credit 0", {"regen_credit": 0.0})]


def readings(params, cycles, knees, only: list[str] | None = None) -> None:
    rows = READINGS + [(f"low-speed map, knee {k:g} rpm", {"low_speed_knee_rpm": k}) for k in knees]
    if only:
        rows = [row for row in rows if any(word in row[0] for word in only)]
    print("| cycle | reading | J0 km | J1 | J2 | J3 | J4 | ordering (best first) |")
    print("|---|---|---|---|---|---|---|---|")
    for cycle in cycles:
        for label, kw in rows:
            km, hours, steps = {}, {}, {}
            for cost in THESIS_COSTS:
                try:
                    s = optimize_trip(params, cycle, cost, **kw).summary()
                    km[cost], hours[cost], steps[cost] = s["autonomy_km"], s["travel_time_h"], s["reading"]["step_s"]
                except FitFailed as exc:
                    km[cost] = hours[cost] = steps[cost] = float("nan")
                    print(f"<!-- {cycle} {label} {cost}: {exc} -->", flush=True)
            j0 = km["J0"]
            step = "" if kw.get("final_time") != "free" else ", h " + "/".join(f"{steps[c]:.1f}" for c in THESIS_COSTS) + " s"
            cells = " | ".join(f"{km[c]:.1f} ({100 * (km[c] / j0 - 1):+.1f} %, t {hours[c] / hours['J0']:.2f}x)"
                               for c in THESIS_COSTS[1:])
            order = " > ".join(sorted((c for c in km if km[c] == km[c]), key=lambda c: -km[c]))
            print(f"| {cycle} | {label}{step} | {j0:.1f} ({hours['J0']:.1f} h) | {cells} | {order} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mode", choices=("table", "eco", "readings"), default="table")
    parser.add_argument("--cycles", default="nycc,manhattan,ece-15", help="comma-separated, or 'all'")
    parser.add_argument("--costs", default="J1,J2,J3,J4,losses")
    parser.add_argument("--pace", default=str(DEFAULT_MIN_DISTANCE_FRACTION), help="table: comma-separated shares")
    parser.add_argument("--max-time-ratio", type=float, default=1.3, help="eco: the travel-time budget over J0's")
    parser.add_argument("--q1", type=float, default=None, help="losses: energy weight (default: the search's)")
    parser.add_argument("--knees", default="30,60", help="readings: low-speed map knees (rpm)")
    parser.add_argument("--only", default="", help="readings: run only the readings whose label holds one of these words")
    parser.add_argument("--preset", default="forest-litio")
    args = parser.parse_args()
    params = load_preset(args.preset)
    cycles = cycle_names() if args.cycles == "all" else args.cycles.split(",")
    if args.mode == "table":
        table(params, cycles, args.costs.split(","), [float(s) for s in args.pace.split(",")], args.q1)
    elif args.mode == "eco":
        eco(params, cycles, args.max_time_ratio, args.q1)
    else:
        readings(params, cycles, [float(k) for k in args.knees.split(",") if k], [w for w in args.only.split(",") if w])


if __name__ == "__main__":
    main()
