"""Table 4.6 on any profile: autonomy and travel time of each cost function against J0.

For every cycle, one pass is optimised under J0 (pure tracking) and under the costs asked for
(``ecobench optimize-trip`` does one), on the Forest-Litio preset from a full battery. Printed per
cost: autonomy gain over J0, the travel time of Table 4.6 (time to drive the whole autonomy) over
J0's, and the pace (mean speed) over J0's. The two times differ by the autonomy itself:
``time ratio = autonomy ratio / pace ratio``, so at J0's pace any gain above +30 % is a travel time
above 1.3x J0's.

``--pace`` lists the shares of the reference's distance the ``losses`` cost must cover in the cycle's
time (docs/method.md §9; the shipped default is 0.95).

Usage::

    python benchmarks/bench_cost_functions.py --cycles nycc,manhattan,ece-15 --costs losses --pace 0.95,1.0
"""

from __future__ import annotations

import argparse

from ecobench.params.presets import load_preset
from ecobench.sim.optimize import DEFAULT_MIN_DISTANCE_FRACTION, CostWeights, optimize_trip
from ecobench.steps.optimize_trip import DEFAULT_Q1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", default="nycc,manhattan,ece-15")
    parser.add_argument("--costs", default="J1,J2,J3,J4,losses")
    parser.add_argument("--pace", default=str(DEFAULT_MIN_DISTANCE_FRACTION), help="losses only: comma-separated shares")
    parser.add_argument("--preset", default="forest-litio")
    args = parser.parse_args()
    params = load_preset(args.preset)
    print("| cycle | cost | pace share | autonomy km | vs J0 | travel time / J0's | pace / J0's |")
    print("|---|---|---|---|---|---|---|")
    for cycle in args.cycles.split(","):
        j0 = optimize_trip(params, cycle, "J0").summary()
        j0_pace = j0["autonomy_km"] / j0["travel_time_h"]
        print(f"| {cycle} | J0 | | {j0['autonomy_km']:.2f} | | | |", flush=True)
        for cost in args.costs.split(","):
            shares = [float(s) for s in args.pace.split(",")] if cost == "losses" else [None]
            for share in shares:
                extra = {} if share is None else {"min_distance_fraction": share}
                weights = CostWeights(q1=DEFAULT_Q1.get(cost, 1.0))
                s = optimize_trip(params, cycle, cost, weights=weights, **extra).summary()
                pace = s["autonomy_km"] / s["travel_time_h"]
                print(f"| {cycle} | {cost} | {'' if share is None else f'{share:g}'} | {s['autonomy_km']:.2f} | "
                      f"{100 * (s['autonomy_km'] / j0['autonomy_km'] - 1):+.1f} % | "
                      f"{s['travel_time_h'] / j0['travel_time_h']:.3f} | {pace / j0_pace:.3f} |", flush=True)


if __name__ == "__main__":
    main()
