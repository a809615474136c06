"""The Table 4.10 / 5.6 protocol on every bundled cycle, and the tight-trip Monte Carlo.

Protocol (thesis §4.5.2, Tables 4.10 and 5.6): for each cycle, initial SoC and beta2 row (0, the
middle, beta2_max), the required distance is the estimator's expected autonomy at that beta2
(``estimated_distance_km``; the beta2_max row at ``--max-fraction`` of it, 0.9 as the thesis
does) and the trip runs with the energy loop, the style estimator and the docs/method.md §8 disturbances of
its seed. The seed of the cell (cycle c, SoC i, row j) in seed set k is ``1000 k + 100 c + 10 i + j``.
Cycles above the vehicle's top speed are driven capped there.

A trip counts within when ``|error| <= 1.5 %`` and short when ``error < -1.5 %``. On the beta2 = 0
row the loop cannot spend more than the estimate: a surplus there says the estimate was low, or
the noise helped. ``--clean-zero`` also runs each beta2 = 0 cell without noise, and the "counted"
column forgives a noisy surplus on that row where the noise-free trip lands within 1 % (the
estimate itself is right, so the energy left is the noise's, which no beta2 >= 0 can spend); where
the noise-free trip is off by more, the surplus stays a miss (the estimate's own error).

The Monte Carlo (``--mc N``) is ``run-trip --trials N --seed 1 --distance-km 20 --soc 0.085``:
the thesis's tight trip, each trial drawing its noise, driven cycle phase, ambient temperature and
parameters.

Usage::

    python benchmarks/bench_protocol.py --seed-sets 0:5                      # every cycle, SoC 0.1/0.3/0.6
    python benchmarks/bench_protocol.py --cycles hwfet,nedc --soc 0.1,0.3 --seed-sets 0:2 --clean-zero
    python benchmarks/bench_protocol.py --cycles none --mc 50                # the Monte Carlo only
"""

from __future__ import annotations

import argparse
import csv
import time
from concurrent.futures import ProcessPoolExecutor, as_completed


def _trip(cell: tuple, params_path: str | None, xi_table: bool) -> dict:
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.sim.trip import TripConfig, estimated_distance_km, run_trip

    cycle, soc, beta2, fraction, seed, noise = cell
    pset = load_params(params_path) if params_path else load_preset("forest-litio")
    old = {} if xi_table else {"xi_table": False, "energy_account": True}
    start = time.perf_counter()
    required = estimated_distance_km(pset, TripConfig(cycle=cycle, initial_soc=soc, **old), beta2, fraction)
    s = run_trip(pset, TripConfig(cycle=cycle, initial_soc=soc, distance_km=required, seed=seed, noise=noise,
                                  **old)).summary()
    return {"cycle": cycle, "soc": soc, "beta2": beta2, "seed": seed, "noise": noise, "required_km": required,
            "error_pct": s["distance_error_pct"], "updates": len(s["energy_loop_history"]),
            "travel_s": s["travel_time_s"], "wall_s": time.perf_counter() - start}


def main() -> None:
    from ecobench.data.cycles import cycle_names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", help="parameter set (default: the forest-litio preset)")
    ap.add_argument("--cycles", help="comma list (default: every bundled cycle; 'none' for the Monte Carlo only)")
    ap.add_argument("--soc", default="0.1,0.3,0.6", help="comma list of initial SoC")
    ap.add_argument("--beta2", default="0,2,max", help="comma list of beta2 rows ('max' = beta2_max)")
    ap.add_argument("--max-fraction", type=float, default=0.9)
    ap.add_argument("--seed-sets", default="0:5", help="START:STOP (stop excluded)")
    ap.add_argument("--clean-zero", action="store_true", help="also run the beta2 = 0 cells without noise")
    ap.add_argument("--mc", type=int, default=0, help="tight-trip Monte Carlo trials (0: none)")
    ap.add_argument("--mc-out", help="stream the Monte Carlo's trials (draws and outcome) to this CSV/Parquet file")
    ap.add_argument("--curve", action="store_true", help="the estimate before the SoC table (xi_table=False), A/B")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--csv", help="write the trips to this CSV file as they finish")
    args = ap.parse_args()
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.params.schema import controller_section

    pset = load_params(args.params) if args.params else load_preset("forest-litio")
    top = controller_section(pset).beta2_max
    cycles = [] if args.cycles == "none" else (args.cycles.split(",") if args.cycles else cycle_names())
    socs = [float(x) for x in args.soc.split(",")]
    rows_b = [top if b.strip() == "max" else float(b) for b in args.beta2.split(",")]
    lo, hi = (int(x) for x in args.seed_sets.split(":"))
    cells = [(c, socs[i], rows_b[j], args.max_fraction if rows_b[j] == top else 1.0,
              1000 * k + 100 * ci + 10 * i + j, True)
             for k in range(lo, hi) for ci, c in enumerate(cycles) for i in range(len(socs)) for j in range(len(rows_b))]
    if args.clean_zero and 0.0 in rows_b:
        cells += [(c, s, 0.0, 1.0, 0, False) for c in cycles for s in socs]
    cells.sort(key=lambda c: c[1])   # the short trips first
    start = time.perf_counter()
    trips = []
    out = open(args.csv, "w", newline="", encoding="utf-8") if args.csv else None
    writer = None
    if cells:
        with ProcessPoolExecutor(args.workers) as pool:
            futures = [pool.submit(_trip, c, args.params, not args.curve) for c in cells]
            for fut in as_completed(futures):
                r = fut.result()
                trips.append(r)
                print(f"{r['cycle']:16s} SoC {r['soc']:.2f} beta2 {r['beta2']:4.1f} seed {r['seed']:5d} "
                      f"{'noisy' if r['noise'] else 'clean'} {r['required_km']:8.2f} km {r['error_pct']:+7.2f} % "
                      f"({r['updates']} updates, {r['wall_s']:.0f} s)", flush=True)
                if out is not None:
                    writer = writer or csv.DictWriter(out, fieldnames=list(r))
                    if out.tell() == 0:
                        writer.writeheader()
                    writer.writerow(r)
                    out.flush()
        print(f"{len(cells)} trips in {time.perf_counter() - start:.0f} s ({args.workers} workers)")
    if out is not None:
        out.close()
    _report(trips, cycles, socs, rows_b)
    if args.mc:
        _monte_carlo(pset, args)


def _report(trips: list[dict], cycles: list[str], socs: list[float], rows_b: list[float]) -> None:
    noisy = [t for t in trips if t["noise"]]
    clean = {(t["cycle"], t["soc"]): t["error_pct"] for t in trips if not t["noise"]}
    if not noisy:
        return

    def counted_miss(t) -> bool:
        if abs(t["error_pct"]) <= 1.5:
            return False
        if t["error_pct"] > 0 and t["beta2"] == 0.0 and (t["cycle"], t["soc"]) in clean:
            return abs(clean[(t["cycle"], t["soc"])]) > 1.0   # forgiven where the estimate itself is right
        return True

    print(f"{'cycle':16s} {'trips':>5s} {'within':>7s} {'short':>6s} {'counted':>8s}   mean error by SoC x row")
    for c in cycles + ["all"]:
        ts = [t for t in noisy if c == "all" or t["cycle"] == c]
        if not ts:
            continue
        n = len(ts)
        within = sum(abs(t["error_pct"]) <= 1.5 for t in ts) / n
        short = sum(t["error_pct"] < -1.5 for t in ts) / n
        counted = 1 - sum(counted_miss(t) for t in ts) / n if clean else float("nan")
        cells = []
        for s in socs:
            for b in rows_b:
                e = [t["error_pct"] for t in ts if t["soc"] == s and t["beta2"] == b]
                if e and c != "all":
                    cells.append(f"{s:.1f}/{b:g}:{sum(e) / len(e):+.1f}")
        print(f"{c:16s} {n:5d} {within:7.1%} {short:6.1%} {counted:8.1%}   " + " ".join(cells))
    for (c, s), e in sorted(clean.items()):
        print(f"  noise-free beta2 = 0: {c} SoC {s:.1f}: {e:+.2f} %")


def _monte_carlo(pset, args) -> None:
    from ecobench.sim.trials import run_trip_trials
    from ecobench.sim.trip import TripConfig

    old = {"xi_table": False, "energy_account": True} if args.curve else {}
    start = time.perf_counter()
    result = run_trip_trials(pset, TripConfig(initial_soc=0.085, distance_km=20.0, **old), trials=args.mc, seed=1,
                             workers=args.workers, results_path=args.mc_out)
    t = result.table
    err = t["distance_error_pct"].astype(float)
    print(f"Monte Carlo ({args.mc} trials, seed 1, 20 km at SoC 0.085, {time.perf_counter() - start:.0f} s): "
          f"within 1.5 % {(err.abs() <= 1.5).mean():.1%}, short {(err < -1.5).mean():.1%}, "
          f"surplus {(err > 1.5).mean():.1%}; error mean {err.mean():+.2f} %, sd {err.std():.2f} %")


if __name__ == "__main__":
    main()
