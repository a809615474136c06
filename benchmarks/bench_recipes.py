"""Benchmark the shipped recipes: wall time of a whole run and the closed-loop grid cell by cell.

Usage::

    python benchmarks/bench_recipes.py                       # recipes/bench.toml once
    python benchmarks/bench_recipes.py recipes/thesis-simulation.toml --repeat 2

    python benchmarks/bench_recipes.py --distances out/bench/bench.params.toml \
        --cycle datasets/bench/wltc-class-1-bench.csv --soc 0.25,0.125,0.05

Prints the wall time of each run, the time of every step, and for each ``trip-*`` step the
required and obtained distance, the signed distance error and whether the thesis's criterion
(Tables 4.10 and 5.6) applies (required distance <= 90 % of the estimator's autonomy at the
largest beta2, from :func:`ecobench.sim.trip.estimated_distance_km` on the run's parameter set
and the step's trip config, the same estimate ``run-trip --distance-of-estimate`` uses) and
holds (|error| <= 1.5 %).

``--distances PARAMS`` instead prints the estimator's autonomy per SoC at beta2 = 0, --middle-beta2
and beta2_max, and the grid distances the recipes ask ``run-trip --distance-of-estimate`` for (the
max-beta2 row at 90 % of the largest beta2's value, the middle row at --middle-beta2, the min row
at beta2 = 0).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ecobench.recipe import run_recipe

REPO = Path(__file__).resolve().parents[1]


def estimator_km(params, config: dict | None, beta2: float | None = None) -> float:
    """The estimator's expected autonomy (km) at ``beta2`` (default beta2_max) for a trip config
    (a step's ``config`` dict, or ``None`` for the defaults)."""
    from dataclasses import fields

    from ecobench.params.schema import controller_section
    from ecobench.sim.trip import TripConfig, estimated_distance_km

    known = {f.name for f in fields(TripConfig)}
    cfg = TripConfig(**{k: v for k, v in (config or {}).items() if k in known})
    b = controller_section(params).beta2_max if beta2 is None else beta2
    return estimated_distance_km(params, cfg, b)


def report_run(run) -> None:
    from ecobench.params.io import load_params

    for step in run.steps:
        print(f"  {step.name:<24} {step.seconds:7.2f} s  exit {step.exit_code}")
    print("  cell                     required  obtained   error   best(beta2 max)  criterion")
    params, best_by_soc = load_params(run.params_path), {}
    for step in run.steps:
        r = step.result or {}
        if not step.name.startswith("trip-") or "distance_error_pct" not in r:
            continue
        key = (r["config"]["initial_soc"], r["config"]["cycle"])
        if key not in best_by_soc:
            best_by_soc[key] = estimator_km(params, r["config"])
        best = best_by_soc[key]
        applies = r["required_km"] <= 0.9 * best * (1 + 1e-4)  # the max row is 0.9 x best up to rounding
        verdict = ("PASS" if abs(r["distance_error_pct"]) <= 1.5 else "FAIL") if applies else "n/a"
        print(f"  {step.name:<24} {r['required_km']:8.3f} {r['obtained_km']:9.3f} {r['distance_error_pct']:+7.2f} %"
              f" {best:10.3f}       {verdict} ({r['outcome']})")


def suggest_distances(params: str, cycle: str, socs: list[float], middle_beta2: float) -> None:
    """Print the estimator's autonomy and the grid's required distances (see the module docstring)."""
    from ecobench.params.io import load_params
    from ecobench.params.schema import controller_section

    pset = load_params(params)
    b_max = controller_section(pset).beta2_max
    for soc in socs:
        config = {"cycle": cycle, "initial_soc": soc}
        km = {b: estimator_km(pset, config, b) for b in (0.0, middle_beta2, b_max)}
        print(f"SoC {soc:g}: beta2 0 -> {km[0.0]:.3f} km, {middle_beta2:g} -> {km[middle_beta2]:.3f} km, "
              f"{b_max:g} -> {km[b_max]:.3f} km; distances max {0.9 * km[b_max]:.3f}, middle {km[middle_beta2]:.3f}, "
              f"min {km[0.0]:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recipe", nargs="?", default=str(REPO / "recipes" / "bench.toml"))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--distances", metavar="PARAMS", help="print the grid's distances for this parameter set")
    parser.add_argument("--cycle", default=str(REPO / "datasets" / "bench" / "wltc-class-1-bench.csv"))
    parser.add_argument("--soc", default="0.25,0.125,0.05", help="comma-separated SoC levels")
    parser.add_argument("--middle-beta2", type=float, default=1.0)
    args = parser.parse_args()
    if args.distances:
        suggest_distances(args.distances, args.cycle, [float(x) for x in args.soc.split(",")], args.middle_beta2)
        return
    for i in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            run = run_recipe(args.recipe, Path(tmp) / "out")
            wall = time.perf_counter() - start
            print(f"run {i + 1}: {args.recipe}: {wall:.1f} s wall, exit {run.exit_code}")
            report_run(run)


if __name__ == "__main__":
    main()
