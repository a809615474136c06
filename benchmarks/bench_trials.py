"""Benchmark of the Monte Carlo trial engine (issue 10).

Prints, for 1 and 2 local workers:

1. the engine's own throughput and speed-up on a CPU-bound stand-in trial (fixed work per trial,
   so the speed-up measures the engine and the machine, not the trip code);
2. real closed-loop trips (``ecobench.sim.trip.run_trip``, Forest-Litio preset, a 20 km trip on
   WLTC class 1 with the energy loop): measured trials/s, the per-trial wall time and the
   first-trial warm-up of each process (the xi(beta2) curves are computed once per process), and
   the extrapolated time of 1,000 trials (target < 10 min on 2 cores).

Usage::

    /work/venv/bin/python benchmarks/bench_trials.py                 # both parts
    /work/venv/bin/python benchmarks/bench_trials.py --real-trials 0 # engine only
    /work/venv/bin/python benchmarks/bench_trials.py --full 1000     # really run 1,000 trips on 2 workers
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ecobench.params.presets import load_preset
from ecobench.sim.trials import run_trip_trials


@dataclasses.dataclass
class BusyConfig:
    """A picklable config with the fields the trial engine draws into."""

    work: int = 400_000
    seed: int = 0
    driven_cycle: str | None = None
    cycle: str = "stand-in"
    ambient_c: float | None = None


def busy_trip(params, config) -> dict:
    """Fixed CPU work (a scalar Python loop, like the plant's hot path), then a fake summary."""
    acc = 0.0
    for i in range(config.work):
        acc += math.sin(i * 1e-3)
    error = float(acc % 1.0)
    return {"required_km": 20.0, "obtained_km": 20.0 * (1 + error / 100), "distance_error_pct": error,
            "completed": True, "nmpc": {"failures": 0}}


def engine(trials: int, workers: int, work: int = 2_000_000) -> tuple[float, float]:
    """Wall time of the run and the trials' own CPU time (summed over workers)."""
    res = run_trip_trials(load_preset("forest-litio"), BusyConfig(work=work), trials=trials, seed=1, workers=workers,
                          trip_fn=busy_trip)
    return res.wall_s, float(res.table["cpu_s"].sum())


def load() -> str:
    return "load average %.1f" % os.getloadavg()[0]


def real(trials: int, workers: int, results: Path) -> dict:
    from ecobench.sim.trip import TripConfig

    config = TripConfig(cycle="wltc-class-1", distance_km=20.0, initial_soc=0.11)
    res = run_trip_trials(load_preset("forest-litio"), config, trials=trials, seed=2026, workers=workers,
                          results_path=results)
    walls = res.table["wall_s"].to_numpy()
    s = res.summary()
    return {"trials_per_s": trials / res.wall_s, "cpu_s": float(res.table["cpu_s"].sum()), "wall_s": res.wall_s, "median_trial_s": float(np.median(walls)),
            "max_trial_s": float(walls.max()), "completion": s["completion_probability"],
            "error_pct": s["distance_error_pct"], "failed": s["failed_trials"],
            "solve_median_ms": 1e3 * (s["solve_time_s"]["median"] or float("nan"))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engine-trials", type=int, default=16)
    ap.add_argument("--engine-work", type=int, default=5_000_000, help="loop iterations of one stand-in trial")
    ap.add_argument("--real-trials", type=int, default=4)
    ap.add_argument("--full", type=int, default=0, help="run this many real trips on 2 workers and time them")
    args = ap.parse_args()

    if args.engine_trials:
        startup = engine(2, 2, work=0)[0]
        for w in (1, 2):
            before = load()
            wall, cpu = engine(args.engine_trials, w, args.engine_work)
            print(f"engine, stand-in trial of fixed CPU work, {w} worker(s), {args.engine_trials} trials ({before}): "
                  f"{args.engine_trials / wall:.3f} trials/s, wall {wall:.1f} s, trials' CPU {cpu:.1f} s, "
                  f"CPU share of worker time {cpu / (w * wall):.0%}")
        print(f"process-pool start-up (spawn, 2 workers, empty trials): {startup:.1f} s")
        wall0, _ = engine(200, 1, work=0)
        print(f"engine overhead per trial (draws, row, bookkeeping; 200 empty trials, 1 worker): {1e3 * wall0 / 200:.1f} ms")
    with tempfile.TemporaryDirectory() as tmp:
        if args.real_trials:
            # warm the xi-curve cache (memory + disk, ecobench.sim.studies) once, so that both worker
            # counts measure steady-state trips; the warm-up is reported on its own
            warm = real(1, 1, Path(tmp) / "warm.csv")
            print(f"warm-up: one real trip incl. its xi(beta2) curves (unless already on disk): {warm['wall_s']:.1f} s")
            out = {}
            for w in (1, 2):
                before = load()
                out[w] = {**real(args.real_trials, w, Path(tmp) / f"real{w}.csv"), "load": before}
            for w, r in out.items():
                print(f"real 20 km trips, {w} worker(s), {args.real_trials} trials ({r['load']}): {r['trials_per_s']:.4f} trials/s "
                      f"(wall {r['wall_s']:.1f} s; per trial median {r['median_trial_s']:.1f} s, first/max "
                      f"{r['max_trial_s']:.1f} s incl. xi curves; NMPC median {r['solve_median_ms']:.2f} ms; "
                      f"completed {r['completion']:.2f}; distance error mean {r['error_pct']['mean']:+.2f} %, "
                      f"worst {r['error_pct']['worst']:+.2f} %; failed {r['failed']}; trials' CPU {r['cpu_s']:.1f} s = "
                      f"{r['cpu_s'] / (w * r['wall_s']):.0%} of worker time)")
            r2 = out[2]
            steady = r2["median_trial_s"] / 2.0     # two processes in parallel
            extrapolated = warm["wall_s"] + 1000 * steady
            cpu_per_trial = out[1]["cpu_s"] / args.real_trials
            print(f"CPU per trip {cpu_per_trial:.1f} s: on 2 free cores 1,000 trials would take "
                  f"{(warm['wall_s'] + 1000 * cpu_per_trial / 2) / 60:.1f} min")
            print(f"speed-up real 1 -> 2 workers: {out[2]['trials_per_s'] / out[1]['trials_per_s']:.2f}x")
            print(f"extrapolated 1,000 trials on 2 workers: {extrapolated / 60:.1f} min "
                  f"(warm-up {warm['wall_s']:.0f} s + 1000 x {r2['median_trial_s']:.1f} s / 2); target < 10 min")
        if args.full:
            t0 = time.perf_counter()
            r = real(args.full, 2, Path(tmp) / "full.csv")
            print(f"measured {args.full} real trials on 2 workers: {(time.perf_counter() - t0) / 60:.1f} min")


if __name__ == "__main__":
    main()
