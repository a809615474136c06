"""Benchmark the shipped recipes: wall time of a whole run and the closed-loop grid cell by cell.

Usage::

    python benchmarks/bench_recipes.py                       # recipes/bench.toml once
    python benchmarks/bench_recipes.py recipes/thesis-simulation.toml --repeat 2

    python benchmarks/bench_recipes.py --distances out/bench/bench.params.toml \
        --cycle datasets/bench/wltc-class-1-bench.csv --soc 0.25,0.125,0.05

Prints the wall time of each run, the time of every step, and for each ``trip-*`` step the
required and obtained distance, the signed distance error and whether the issue's criterion
applies (required distance <= 90 % of the estimator's autonomy at the largest beta2, read from the
step's own xi curve) and holds (|error| <= 1.5 %).

``--distances PARAMS`` instead prints the required distances of a Table 5.6 / 4.10 grid the way the
recipes choose them: a short ``ecobench run-trip ... --json`` per SoC, the estimator's autonomy
``usable_energy_wh x 3.6 / xi(beta2)`` from the trip's xi curve, the max-beta2 row at 90 % of the
largest beta2's value, the middle row at --middle-beta2, the min row at beta2 = 0. Rerun it
whenever the controller or the plant changes: the recipes' distances are constants.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ecobench.recipe import run_recipe

REPO = Path(__file__).resolve().parents[1]


def best_autonomy_km(result: dict) -> float:
    """The estimator's autonomy at the largest beta2 of the trip's own cycle curve (km)."""
    curve = result["xi_curves"][result["cycle"]]
    return result["usable_energy_wh"] * 3.6 / curve["xi_ws_per_m"][curve["beta2"].index(max(curve["beta2"]))]


def report_run(run) -> None:
    for step in run.steps:
        print(f"  {step.name:<24} {step.seconds:7.2f} s  exit {step.exit_code}")
    print("  cell                     required  obtained   error   best(beta2 max)  criterion")
    for step in run.steps:
        r = step.result or {}
        if not step.name.startswith("trip-") or "distance_error_pct" not in r:
            continue
        best = best_autonomy_km(r)
        applies = r["required_km"] <= 0.9 * best + 1e-6
        verdict = ("PASS" if abs(r["distance_error_pct"]) <= 1.5 else "FAIL") if applies else "n/a"
        print(f"  {step.name:<24} {r['required_km']:8.3f} {r['obtained_km']:9.3f} {r['distance_error_pct']:+7.2f} %"
              f" {best:10.3f}       {verdict} ({r['outcome']})")


def suggest_distances(params: str, cycle: str, socs: list[float], middle_beta2: float) -> None:
    """Print the grid's required distances from the estimator (see the module docstring)."""
    import numpy as np

    exe = str(Path(sys.executable).with_name("ecobench"))
    for soc in socs:
        out = subprocess.run([exe, "run-trip", "--params", params, "--cycle", cycle, "--soc", str(soc),
                              "--distance-km", "0.3", "--json"], capture_output=True, text=True, check=True).stdout
        r = json.loads(out)
        curve = r["xi_curves"][r["cycle"]]
        km = {b: r["usable_energy_wh"] * 3.6 / float(np.interp(b, curve["beta2"], curve["xi_ws_per_m"]))
              for b in (0.0, middle_beta2, max(curve["beta2"]))}
        b_max = max(curve["beta2"])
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
