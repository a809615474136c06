"""How close the energy loop lands trips on the required distance, over many noise seeds.

The thesis's protocol (Tables 4.10 and 5.6): the required distance is the estimator's expected
autonomy at a beta2 (``estimated_distance_km``; the largest beta2's row at ``--max-fraction`` of
it, 0.9 as the thesis does); the trip then runs with the energy loop, the style estimator and the
docs/method.md §8 disturbances of its seed. The seed of the cell (SoC i, region j) in seed set k is
``1000 k + 10 i + j``: seed set 0 is tests/unit/test_trip.py::test_table_4_10_grid. This prints,
per SoC and beta2 region, every trip's signed distance error and how many end within 1.5 %.

Usage::

    python benchmarks/bench_energy_loop.py                       # the Table 4.10 grid, seed sets 0-5
    python benchmarks/bench_energy_loop.py --soc 0.2 --beta2 2,0 --seed-sets 0:12 --one-curve
    python benchmarks/bench_energy_loop.py --soc 0.3 --beta2 0,2,5 --params bench.params.toml \
        --cycle datasets/bench/wltc-class-1-bench.csv
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial


def _cell(args: tuple, params_path: str | None, cycle: str, one_curve: bool) -> tuple:
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.sim.trip import TripConfig, estimated_distance_km, run_trip

    soc, beta2, fraction, seed = args
    pset = load_params(params_path) if params_path else load_preset("forest-litio")
    # --one-curve: one xi(beta2) curve per road with the energy account (the estimate before the SoC table)
    old = {"xi_table": False, "energy_account": True} if one_curve else {}
    required = estimated_distance_km(pset, TripConfig(cycle=cycle, initial_soc=soc, **old), beta2, fraction)
    s = run_trip(pset, TripConfig(cycle=cycle, initial_soc=soc, distance_km=required, seed=seed, **old)).summary()
    return soc, beta2, seed, required, s["distance_error_pct"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", help="parameter set (default: the forest-litio preset)")
    ap.add_argument("--cycle", default="wltc-class-1")
    ap.add_argument("--soc", default="1.0,0.5,0.2", help="comma list of initial SoC")
    ap.add_argument("--beta2", default="5,2,0", help="comma list of beta2 regions")
    ap.add_argument("--max-fraction", type=float, default=0.9,
                    help="share of the estimate the beta2_max region asks for (the thesis's 0.9)")
    ap.add_argument("--seed-sets", default="0:6", help="START:STOP (stop excluded): seed 1000 k + 10 i + j")
    ap.add_argument("--seeds", help="START:STOP: instead, the same plain seeds in every cell (sessions 2-3)")
    ap.add_argument("--one-curve", action="store_true",
                    help="one xi(beta2) curve per road with the energy account instead of the SoC table (A/B)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    socs = [float(x) for x in args.soc.split(",")]
    regions = [float(x) for x in args.beta2.split(",")]
    from ecobench.params import load_params
    from ecobench.params.presets import load_preset
    from ecobench.params.schema import controller_section
    from ecobench.sim.trip import TripConfig, estimated_distance_km

    pset = load_params(args.params) if args.params else load_preset("forest-litio")
    top = controller_section(pset).beta2_max
    if args.seeds:
        lo, hi = (int(x) for x in args.seeds.split(":"))
        seeded = [(i, j, seed) for seed in range(lo, hi) for i in range(len(socs)) for j in range(len(regions))]
    else:
        lo, hi = (int(x) for x in args.seed_sets.split(":"))
        seeded = [(i, j, 1000 * k + 10 * i + j) for k in range(lo, hi) for i in range(len(socs)) for j in range(len(regions))]
    cells = [(socs[i], regions[j], args.max_fraction if regions[j] == top else 1.0, seed) for i, j, seed in seeded]
    # the curves once in this process (cached on disk), so the workers do not compute them twice
    for soc in socs:
        estimated_distance_km(pset, TripConfig(cycle=args.cycle, initial_soc=soc,
                                               **({"xi_table": False, "energy_account": True} if args.one_curve else {})), 0.0)
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(partial(_cell, params_path=args.params, cycle=args.cycle,
                                        one_curve=args.one_curve), cells))
    print(f"{len(cells)} trips in {time.perf_counter() - start:.0f} s ({args.workers} workers)")
    total_within = total = 0
    for soc in socs:
        for b in regions:
            errs = [r[4] for r in results if r[0] == soc and r[1] == b]
            within = sum(abs(e) <= 1.5 for e in errs)
            total_within += within
            total += len(errs)
            print(f"SoC {soc:.0%} beta2 {b:g} (required {next(r[3] for r in results if r[0] == soc and r[1] == b):.2f} km): "
                  + " ".join(f"{e:+.2f}" for e in errs)
                  + f" | mean {sum(errs) / len(errs):+.2f}, worst {max(errs, key=abs):+.2f}, {within}/{len(errs)} within 1.5 %")
    print(f"all cells: {total_within}/{total} within 1.5 %")


if __name__ == "__main__":
    main()
