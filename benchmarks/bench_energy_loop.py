"""How close the energy loop lands trips on the required distance, over many noise seeds.

The thesis's protocol (Tables 4.10 and 5.6): the required distance is the estimator's expected
autonomy at a beta2 (``estimated_distance_km``); the trip then runs with the energy loop, the
style estimator and the SPEC §8 disturbances of its seed. This prints, per SoC and beta2 region,
every trip's signed distance error and how many end within 1.5 %.

Usage::

    python benchmarks/bench_energy_loop.py                                 # SoC 20/15 %, beta2 0 and 2, seeds 20-27
    python benchmarks/bench_energy_loop.py --soc 0.3 --beta2 0,2,5 --seeds 0:4 --params bench.params.toml \
        --cycle datasets/bench/wltc-class-1-bench.csv
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial


def _cell(args: tuple, params_path: str | None, cycle: str) -> tuple:
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.sim.trip import TripConfig, estimated_distance_km, run_trip

    soc, beta2, seed = args
    pset = load_params(params_path) if params_path else load_preset("forest-litio")
    required = estimated_distance_km(pset, TripConfig(cycle=cycle, initial_soc=soc), beta2)
    s = run_trip(pset, TripConfig(cycle=cycle, initial_soc=soc, distance_km=required, seed=seed)).summary()
    return soc, beta2, seed, required, s["distance_error_pct"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", help="parameter set (default: the forest-litio preset)")
    ap.add_argument("--cycle", default="wltc-class-1")
    ap.add_argument("--soc", default="0.2,0.15", help="comma list of initial SoC")
    ap.add_argument("--beta2", default="0,2", help="comma list of beta2 regions")
    ap.add_argument("--seeds", default="20:28", help="START:STOP (stop excluded)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    socs = [float(x) for x in args.soc.split(",")]
    regions = [float(x) for x in args.beta2.split(",")]
    lo, hi = (int(x) for x in args.seeds.split(":"))
    cells = [(soc, b, seed) for soc in socs for b in regions for seed in range(lo, hi)]
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.sim.trip import TripConfig, estimated_distance_km

    # the curves once in this process (cached on disk), so the workers do not compute them twice
    pset = load_params(args.params) if args.params else load_preset("forest-litio")
    for soc in socs:
        estimated_distance_km(pset, TripConfig(cycle=args.cycle, initial_soc=soc), 0.0)
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(partial(_cell, params_path=args.params, cycle=args.cycle), cells))
    print(f"{len(cells)} trips in {time.perf_counter() - start:.0f} s ({args.workers} workers)")
    for soc in socs:
        for b in regions:
            errs = [r[4] for r in results if r[0] == soc and r[1] == b]
            within = sum(abs(e) <= 1.5 for e in errs)
            print(f"SoC {soc:.0%} beta2 {b:g} (required {next(r[3] for r in results if r[0] == soc and r[1] == b):.2f} km): "
                  + " ".join(f"{e:+.2f}" for e in errs)
                  + f" | mean {sum(errs) / len(errs):+.2f}, worst {max(errs, key=abs):+.2f}, {within}/{len(errs)} within 1.5 %")


if __name__ == "__main__":
    main()
