"""The estimator's expected autonomy against the noise-free closed loop, every bundled cycle.

For each cycle, initial SoC and beta2: the estimator's expected autonomy at that beta2
(``estimated_distance_km``, the distance the thesis's trial protocol requires, Tables 4.10 and
5.6) and the distance the noise-free closed loop obtains at that fixed beta2, driven until the
usable energy runs out (``run_trip(..., TripConfig(beta2=B, noise=False, run_to_empty=True))``).
The two should agree: the estimate is what the energy loop plans with. Prints one row per cell
with the error ``estimate / obtained - 1`` of the SoC table (the trip's estimate) and of one
xi(beta2) curve per road made at the middle of the trip's SoC range (``xi_table=False``, the
estimate before it), and per cycle the worst cell; ``--csv`` keeps the rows as they are done. Cycles above the vehicle's top speed are driven capped there (``TripConfig.strict_reference``
off). A cell whose closed loop refuses to go on (a temperature beyond a parameter table's range)
is a row with its reason, not the end of the run.

Usage::

    python benchmarks/bench_estimate.py                                  # every cycle, SoC 0.1/0.3/0.6/1.0, beta2 0/2/max
    python benchmarks/bench_estimate.py --cycles hwfet,nedc --soc 0.3 --beta2 0 --workers 1
    python benchmarks/bench_estimate.py --obtained-from old.csv --csv new.csv   # the closed loops of an earlier run
    python benchmarks/bench_estimate.py --cycles hwfet --soc 0.3 --ambient-c 28 --span 23:33   # a Monte Carlo run's corners
    python benchmarks/bench_estimate.py --along wltc-class-2:0.1:0 [--piece-s 25]

``--along CYCLE:SOC:BETA2`` drives that noise-free closed loop at the fixed beta2 until the energy
runs out and, every 100 s of it, asks the trip's road forecast for the distance the energy then
left covers (from the trip's SoC and temperatures at that time), against the distance the trip
then drove: the forecast the energy loop plans with at an update, along a whole trip.
``--piece-s`` cuts the tables' pieces shorter than the shipped ``xi_table.PIECE_S`` for that run.
"""

from __future__ import annotations

import argparse
import csv
import time
from concurrent.futures import ProcessPoolExecutor


def _cell(cell: tuple, params_path: str | None, obtained: dict, ambient_c: float | None = None,
          span: tuple | None = None) -> dict:
    from ecobench.errors import InputError
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.sim.trip import TripConfig, estimated_distance_km, run_trip

    cycle, soc, beta2 = cell
    pset = load_params(params_path) if params_path else load_preset("forest-litio")
    start = time.perf_counter()
    # the table at this beta2 only: the walk of each beta2 is its own, so the estimate is the one
    # the trip's full grid gives at a grid point (0, 2 and beta2_max are on it)
    config = TripConfig(cycle=cycle, initial_soc=soc, noise=False, beta2_grid=(float(beta2),), ambient_c=ambient_c)
    estimate = estimated_distance_km(pset, config, beta2)
    span_estimate = float("nan")
    if span is not None:   # the corners a Monte Carlo run over this ambient range shares (xi_table.corner_span)
        from ecobench.sim.xi_table import corner_span, start_span

        with corner_span(start_span(pset, span)):
            span_estimate = estimated_distance_km(pset, config, beta2)
    # the estimate of one xi(beta2) curve per road made at the middle of the trip's SoC range, with the
    # loop's energy account (xi_table=False: the estimate before the SoC table)
    curve = estimated_distance_km(pset, TripConfig(cycle=cycle, initial_soc=soc, noise=False, xi_table=False,
                                                   energy_account=True, ambient_c=ambient_c), beta2)
    row = {"cycle": cycle, "soc": soc, "beta2": beta2, "estimate_km": estimate, "curve_estimate_km": curve,
           "span_estimate_km": span_estimate}
    known = obtained.get((cycle, soc, beta2))
    if known is None:
        try:
            s = run_trip(pset, TripConfig(cycle=cycle, initial_soc=soc, noise=False, beta2=beta2, run_to_empty=True,
                                          distance_km=10 * estimate + 10, estimate_autonomy=False,
                                          ambient_c=ambient_c)).summary()
        except InputError as exc:   # the closed loop refused (a temperature beyond a table): a row that says so
            nan = float("nan")
            return row | dict.fromkeys(OBTAINED, nan) | {"error_pct": nan, "curve_error_pct": nan, "span_error_pct": nan,
                                                         "wall_s": time.perf_counter() - start, "failure": str(exc)}
        limited = next((n for n in s["notes"] if "power/current limit" in n), "")
        known = {"obtained_km": s["obtained_km"], "xi_ws_per_m": s["xi_ws_per_m"],
                 "battery_loss_pct": s["energy"]["battery_loss_pct"],
                 "limited_s": float(limited.split(" for ")[1].split(" s")[0]) if limited else 0.0,
                 "travel_s": s["travel_time_s"]}
    row |= {k: float(v) for k, v in known.items() if k in OBTAINED}
    row["error_pct"] = 100.0 * (estimate / row["obtained_km"] - 1.0)
    row["curve_error_pct"] = 100.0 * (curve / row["obtained_km"] - 1.0)
    row["span_error_pct"] = 100.0 * (span_estimate / row["obtained_km"] - 1.0)
    row["wall_s"] = time.perf_counter() - start
    row["failure"] = ""
    return row


#: what the closed loop measured (reusable with --obtained-from)
OBTAINED = ("obtained_km", "xi_ws_per_m", "battery_loss_pct", "limited_s", "travel_s")
HEADER = (f"{'cycle':16s} {'SoC':>4s} {'beta2':>5s} {'obtained':>9s} {'table':>9s} {'error':>7s} {'curve':>9s} "
          f"{'error':>7s} {'xi':>6s} {'batt%':>5s} {'limit s':>7s} {'span':>9s} {'error':>7s}")


def along(spec: str, params_path: str | None, piece_s: float | None) -> None:
    """The forecast of the rest along one noise-free fixed-beta2 trip (see the module docstring)."""
    import numpy as np

    from ecobench.control.nmpc import NmpcController
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.sim import trip, xi_table

    if piece_s is not None:
        xi_table.cycle_pieces.__defaults__ = (float(piece_s),)
    cycle, soc, beta2 = spec.split(":")
    soc, beta2 = float(soc), float(beta2)
    pset = load_params(params_path) if params_path else load_preset("forest-litio")
    driven = trip.run_trip(pset, trip.TripConfig(cycle=cycle, initial_soc=soc, distance_km=1e4, beta2=beta2,
                                                 noise=False, run_to_empty=True)).trace
    cfg = trip.TripConfig(cycle=cycle, initial_soc=soc, distance_km=10.0, noise=False)   # the energy loop's forecast
    loop = trip._TripLoop(pset, cfg, trip._prepare(pset, cfg), NmpcController(pset, count_iterations=False), None)
    forecast = loop.outer.forecast
    t = np.concatenate([[0.0], driven["time_s"]])
    e = np.concatenate([[0.0], driven["energy_drawn_ws"]])
    d = np.concatenate([[0.0], driven["distance_m"]])
    sc = np.concatenate([[soc], driven["soc"]])
    tb = np.concatenate([driven["temperature_battery_c"][:1], driven["temperature_battery_c"]])
    ti = np.concatenate([driven["temperature_inverter_c"][:1], driven["temperature_inverter_c"]])
    print(f"{cycle} from SoC {soc:g} at beta2 {beta2:g}, noise-free: {d[-1] / 1000:.3f} km; pieces of at most "
          f"{xi_table.cycle_pieces.__defaults__[0]:g} s")
    for k in range(0, len(t) - 1, 100):
        left_ws, left_m = e[-1] - e[k], d[-1] - d[k]
        m = float(np.interp(beta2, forecast.beta2, forecast.distance_on(t[k], left_ws, soc=sc[k], temps_c=(tb[k], ti[k]))))
        print(f"  t {t[k]:6.0f} s  SoC {sc[k]:.4f}  energy left {left_ws / 1e3:8.1f} kWs  forecast {m:8.1f} m  "
              f"driven {left_m:8.1f} m  error {100 * (m / left_m - 1):+6.2f} %")


def _line(r: dict) -> str:
    if r.get("failure"):
        return f"{r['cycle']:16s} {r['soc']:4.2f} {r['beta2']:5.2f} closed loop failed: {r['failure']}"
    return (f"{r['cycle']:16s} {r['soc']:4.2f} {r['beta2']:5.2f} {r['obtained_km']:9.2f} {r['estimate_km']:9.2f} "
            f"{r['error_pct']:+6.2f}% {r['curve_estimate_km']:9.2f} {r['curve_error_pct']:+6.2f}% "
            f"{r['xi_ws_per_m']:6.1f} {r['battery_loss_pct']:5.1f} {r['limited_s']:7.0f}"
            + (f" {r['span_estimate_km']:9.2f} {r['span_error_pct']:+6.2f}%" if r["span_estimate_km"] == r["span_estimate_km"] else ""))


def main() -> None:
    from concurrent.futures import as_completed

    from ecobench.data.cycles import cycle_names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", help="parameter set (default: the forest-litio preset)")
    ap.add_argument("--cycles", help="comma list (default: every bundled cycle)")
    ap.add_argument("--soc", default="0.1,0.3,0.6,1.0", help="comma list of initial SoC")
    ap.add_argument("--beta2", default="0,2,max", help="comma list of beta2 ('max' = beta2_max)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--csv", help="write the rows to this CSV file, each as it is done")
    ap.add_argument("--ambient-c", type=float, help="ambient temperature of the trips (default: the parameter set's)")
    ap.add_argument("--span", help="LOW:HIGH ambient range (C): also the estimate with the corners a Monte Carlo run "
                                   "over it shares, column 'span'")
    ap.add_argument("--obtained-from", help="CSV of an earlier run: its closed-loop distances are reused")
    ap.add_argument("--along", help="CYCLE:SOC:BETA2: the forecast of the rest along that noise-free trip, every 100 s")
    ap.add_argument("--piece-s", type=float, help="with --along: the tables' longest piece (s)")
    args = ap.parse_args()
    if args.along:
        along(args.along, args.params, args.piece_s)
        return
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.params.schema import controller_section

    pset = load_params(args.params) if args.params else load_preset("forest-litio")
    top = controller_section(pset).beta2_max
    cycles = args.cycles.split(",") if args.cycles else cycle_names()
    socs = [float(x) for x in args.soc.split(",")]
    betas = [top if b.strip() == "max" else float(b) for b in args.beta2.split(",")]
    obtained = {}
    if args.obtained_from:
        with open(args.obtained_from, newline="", encoding="utf-8") as f:
            for r in csv.DictReader(f):
                if r.get("failure"):
                    continue
                obtained[(r["cycle"], float(r["soc"]), float(r["beta2"]))] = {k: float(r[k]) for k in OBTAINED}
    # the short trips first: a run stopped early still has whole SoC rows
    cells = sorted(((c, s, b) for c in cycles for s in socs for b in betas), key=lambda c: (c[1], c[2], c[0]))
    start = time.perf_counter()
    rows = []
    print(HEADER, flush=True)
    out = open(args.csv, "w", newline="", encoding="utf-8") if args.csv else None
    writer = None
    with ProcessPoolExecutor(args.workers) as pool:
        span = tuple(float(x) for x in args.span.split(":")) if args.span else None
        futures = [pool.submit(_cell, c, args.params, {k: v for k, v in obtained.items() if k == c}, args.ambient_c, span)
                   for c in cells]
        for fut in as_completed(futures):
            r = fut.result()
            rows.append(r)
            print(_line(r), flush=True)
            if out is not None:
                if writer is None:
                    writer = csv.DictWriter(out, fieldnames=list(r))
                    writer.writeheader()
                writer.writerow(r)
                out.flush()
    if out is not None:
        out.close()
    print(f"{len(rows)} cells in {time.perf_counter() - start:.0f} s ({args.workers} workers)")
    rows.sort(key=lambda r: (r["cycle"], r["soc"], r["beta2"]))
    print(HEADER)
    for r in rows:
        print(_line(r))
    done = [r for r in rows if not r.get("failure")]
    keys = [("error_pct", "SoC table"), ("curve_error_pct", "one curve per road")]
    if args.span:
        keys.append(("span_error_pct", f"SoC table, corners of the {args.span} C run"))
    for key, label in keys:
        within = sum(abs(r[key]) <= 1.0 for r in done)
        print(f"{label}: within 1 %: {within}/{len(done)}; worst per cycle: "
              + ", ".join(f"{c} {max((r[key] for r in done if r['cycle'] == c), key=abs):+.1f}%"
                          for c in cycles if any(r["cycle"] == c for r in done)))
    if len(done) < len(rows):
        print(f"closed loop failed in {len(rows) - len(done)} cells: "
              + ", ".join(f"{r['cycle']} SoC {r['soc']:g} beta2 {r['beta2']:g}" for r in rows if r.get("failure")))


if __name__ == "__main__":
    main()
