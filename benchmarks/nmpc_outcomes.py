"""Closed-loop outcomes of the NMPC of a source tree, and their change between two trees.

The solver decides which local optimum of the pulse-and-glide cost each step lands in, and so the
closed loop's energy and tracking; a faster solver must keep them. This script runs the closed loops
of one ecobench source tree (the package folder found at ``TREE/ecobench``, imported instead of the
installed one, e.g. a ``git worktree`` or ``git archive`` of an earlier commit) and prints one JSON
line per run; ``compare`` gives the mean change per beta2 between two such outputs.

``loops``: ``benchmarks/bench_nmpc.py``'s ``run`` of that tree (WLTC class 1, seeded noise, seeds
0..SEEDS-1) on FORM. ``trips``: ``ecobench.sim.trip.run_trip`` of that tree, 12 km at SoC 0.5 with
a fixed beta2 (the Forest-Litio preset, WLTC class 1, seeds 0..SEEDS-1). ``OPTIONS`` (JSON) go to
the tree's ``NmpcController``.

Run::

    python benchmarks/nmpc_outcomes.py loops TREE FORM BETA2S SEEDS [OPTIONS] > out.jsonl
    python benchmarks/nmpc_outcomes.py trips TREE BETA2S SEEDS [OPTIONS] > out.jsonl
    python benchmarks/nmpc_outcomes.py compare BEFORE.jsonl AFTER.jsonl

e.g. ``loops ../before shipped 1,2 10`` with ``git worktree add ../before COMMIT``.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path


def _import_tree(tree: str):
    root = str(Path(tree).resolve())
    sys.path.insert(0, root)
    import ecobench

    if not str(Path(ecobench.__file__).resolve()).startswith(root):
        raise SystemExit(f"ecobench was imported from {ecobench.__file__}, not from {root}")
    return root


def loops(tree: str, form: str, beta2s: str, seeds: str, options: str = "{}") -> None:
    root = _import_tree(tree)
    spec = importlib.util.spec_from_file_location("tree_bench_nmpc", Path(root) / "benchmarks" / "bench_nmpc.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for beta2 in (float(b) for b in beta2s.split(",")):
        for seed in range(int(seeds)):
            r = bench.run(form, beta2, seed, True, **json.loads(options))
            print(json.dumps({"beta2": beta2, "seed": seed, "energy_wh": r["energy_wh"], "rms": r["rms_tracking_mps"],
                              "iterations": r["iterations_mean"], "median_ms": r["median_ms"],
                              "failures": r["failures"]}), flush=True)


def trips(tree: str, beta2s: str, seeds: str, options: str = "{}") -> None:
    _import_tree(tree)
    from ecobench.control.nmpc import NmpcController
    from ecobench.params.presets import load_preset
    from ecobench.sim.trip import TripConfig, run_trip

    opts = json.loads(options)
    factory = (lambda m: NmpcController(m, count_iterations=False, **opts)) if opts else None
    params = load_preset("forest-litio")
    for beta2 in (float(b) for b in beta2s.split(",")):
        for seed in range(int(seeds)):
            config = TripConfig(initial_soc=0.5, distance_km=12.0, beta2=beta2, seed=seed, estimate_autonomy=False)
            s = run_trip(params, config, controller_factory=factory).summary()
            print(json.dumps({"beta2": beta2, "seed": seed, "energy_wh": s["energy"]["drawn_wh"],
                              "rms": s["rms_tracking_mps"], "distance_km": s["distance_km"],
                              "median_ms": 1e3 * s["nmpc"].get("solve_time_median_s", 0.0),
                              "failures": s["nmpc"]["failures"]}), flush=True)


def compare(before: str, after: str) -> None:
    import numpy as np

    rows = [{(r["beta2"], r["seed"]): r for r in map(json.loads, Path(f).read_text().splitlines())}
            for f in (before, after)]
    a, b = rows
    for beta2 in sorted({k[0] for k in b}):
        keys = sorted(k for k in b if k[0] == beta2 and k in a)
        de = np.array([100 * (b[k]["energy_wh"] / a[k]["energy_wh"] - 1) for k in keys])
        dr = np.array([100 * (b[k]["rms"] / a[k]["rms"] - 1) for k in keys])
        line = (f"beta2 {beta2:g}, {len(keys)} runs: energy {de.mean():+.2f} % (sd {de.std():.2f}), "
                f"RMS tracking {dr.mean():+.2f} % (sd {dr.std():.2f})")
        if "iterations" in b[keys[0]] and "iterations" in a[keys[0]]:
            line += (f"; SQP iterations {np.mean([a[k]['iterations'] for k in keys]):.2f} -> "
                     f"{np.mean([b[k]['iterations'] for k in keys]):.2f}")
        print(line)


if __name__ == "__main__":
    commands = {"loops": loops, "trips": trips, "compare": compare}
    if len(sys.argv) < 2 or sys.argv[1] not in commands:
        raise SystemExit(__doc__)
    commands[sys.argv[1]](*sys.argv[2:])
