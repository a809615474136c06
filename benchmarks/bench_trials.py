"""Benchmark of the Monte Carlo trial engine.

Prints, for 1 and 2 local workers:

1. the engine's own throughput and speed-up on a CPU-bound stand-in trial (fixed work per trial,
   so the speed-up measures the engine and the machine, not the trip code);
2. real closed-loop trips (``ecobench.sim.trip.run_trip``, Forest-Litio preset, a 20 km trip on
   WLTC class 1 with the energy loop, initial SoC ``--soc``): measured trials/s, the per-trial
   wall and CPU time, the steady throughput once every worker has finished its first trial (the
   first one loads CasADi, the compiled NMPC and the xi(beta2) curves), the speed-up 1 -> 2
   workers and the extrapolated time of 1,000 trials (target < 2 min on 2 cores).

The machine is shared: each line gives the load average before it, and the trials' own CPU time
(``cpu_s``), which does not depend on the other jobs, is printed beside the wall times.

At ``--soc 0.11`` (the default) the 20 km trip has energy to spare: the energy loop stays at
beta2 = 0 and the trip stops once the distance is passed (outcome ``surplus``). ``--soc 0.085``
makes the 20 km close to the autonomy: the loop works at beta2 ~ 1-2, where the NMPC needs more
SQP iterations per step (3.6 on average against ~2 at beta2 = 0).

Usage::

    python benchmarks/bench_trials.py                 # both parts
    python benchmarks/bench_trials.py --engine-trials 0 --real-trials 24
    python benchmarks/bench_trials.py --engine-trials 0 --real-trials 12 --soc 0.085
    python benchmarks/bench_trials.py --full 1000 --soc 0.085     # really run 1,000 trips on 2 workers
    python benchmarks/bench_trials.py --engine-trials 0 --real-trials 0 --per-trip 8 --soc 0.085
    python benchmarks/bench_trials.py --engine-trials 0 --real-trials 0 --walk-ab 8 --soc 0.085
    python benchmarks/bench_trials.py --engine-trials 0 --real-trials 0 --trace-ab 8 --soc 0.085

``--per-trip N`` measures the steady cost of one trip in this process: N drawn trials (the
trial engine's draws from seed 1, the nominal model's xi tables), each run once to build its
tables, then all N again, ``--repeat`` times; it prints the CPU per trip of each repetition and
which ``ecobench`` it ran (``PYTHONPATH`` may point at another checkout, to compare two versions
in one session).

``--walk-ab N`` runs N drawn tight trials and three other trips with the road forecast's walk in C
(``ecobench/control/road_walk.c``) and in numpy, alternated twice, and says whether the results
are the same to the bit.

``--trace-ab N`` runs N drawn tight trials with the whole per-step trace and without it
(``run_trip(..., trace=False)``, what a trial runs), alternated twice: whether the summaries are
the same to the bit, and the CPU per trip of each.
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


def real(trials: int, workers: int, results: Path, soc: float = 0.11) -> dict:
    from ecobench.sim.trip import TripConfig

    config = TripConfig(cycle="wltc-class-1", distance_km=20.0, initial_soc=soc)
    finished: list[float] = []
    t0 = time.perf_counter()
    res = run_trip_trials(load_preset("forest-litio"), config, trials=trials, seed=2026, workers=workers,
                          results_path=results, progress=lambda _: finished.append(time.perf_counter() - t0))
    walls = res.table["wall_s"].to_numpy()
    cpus = res.table["cpu_s"].to_numpy()
    s = res.summary()
    # steady throughput: trials finished after every worker finished its first one, over that time
    steady = ((len(finished) - workers) / (finished[-1] - finished[workers - 1])
              if len(finished) > workers and finished[-1] > finished[workers - 1] else float("nan"))
    return {"trials_per_s": trials / res.wall_s, "steady_trials_per_s": steady, "first_done_s": finished[workers - 1],
            "cpu_s": float(cpus.sum()), "median_cpu_s": float(np.median(cpus)), "wall_s": res.wall_s,
            "median_trial_s": float(np.median(walls)),
            "max_trial_s": float(walls.max()), "completion": s["completion_probability"],
            "error_pct": s["distance_error_pct"], "failed": s["failed_trials"],
            "outcomes": res.table["outcome"].value_counts().to_dict(),
            "solve_median_ms": 1e3 * (s["solve_time_s"]["median"] or float("nan"))}


def drawn_trips(trials: int, soc: float) -> tuple:
    """The preset and ``trials`` tight trips drawn as the trial engine draws them from seed 1:
    ``(params, [(trial params, trial config), ...])``."""
    from ecobench.sim.trials import TrialSpec, draw_trial
    from ecobench.sim.trip import TripConfig

    params = load_preset("forest-litio")
    config = TripConfig(cycle="wltc-class-1", distance_km=20.0, initial_soc=soc)
    return params, [draw_trial(params, config, TrialSpec(), ss)[:2] for ss in np.random.SeedSequence(1).spawn(trials)]


def per_trip(trials: int, soc: float, repeat: int) -> list[float]:
    """CPU (s) per trip of ``repeat`` passes over ``trials`` drawn trials, after a warm-up pass."""
    import ecobench
    from ecobench.sim.trip import run_trip

    params, draws = drawn_trips(trials, soc)
    for p, c in draws:   # builds (or reads) each trial's xi tables
        run_trip(p, c, model_params=params)
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        for p, c in draws:
            run_trip(p, c, model_params=params)
        out.append((time.process_time() - t0) / trials)
    print(f"CPU per tight trip ({trials} drawn trials, SoC {soc:g}, {load()}; ecobench from "
          f"{Path(ecobench.__file__).parent.parent.name}): " + ", ".join(f"{x:.3f} s" for x in out))
    return out


def alternated(run, first, second) -> tuple[bool, tuple[float, float], tuple[float, float]]:
    """``run(x) -> (results, CPU per trip)`` once with ``second`` (it builds or reads every trip's
    tables), then first / second / first / second: whether all four results are equal, and the
    CPU of each variant's two runs."""
    run(second)
    (a, ta), (b, tb), (a2, ta2), (b2, tb2) = run(first), run(second), run(first), run(second)
    return a == b == a2 == b2, (ta, ta2), (tb, tb2)


def walk_ab(trials: int, soc: float) -> bool:
    """The road walk in C against the numpy walk on ``trials`` drawn tight trials and three other
    trips (the default trip, ambient 0 C, HWFET from 30 % SoC): whether every summary (but the
    NMPC's timings) and trace is the same to the bit, and the CPU per trip of each walk."""
    import json

    from ecobench.control import road_forecast
    from ecobench.sim.trip import TripConfig, run_trip

    params, draws = drawn_trips(trials, soc)
    draws += [(params, TripConfig()), (params, TripConfig(ambient_c=0.0)),
              (params, TripConfig(cycle="hwfet", initial_soc=0.3, distance_km=15.0))]
    native = road_forecast.RoadForecast._native_walk

    def run(c_walk: bool) -> tuple[list[str], float]:
        road_forecast.RoadForecast._native_walk = native if c_walk else (lambda self, *a, **k: None)
        out, t0 = [], time.process_time()
        try:
            for p, c in draws:
                r = run_trip(p, c, model_params=params)
                out += [json.dumps({k: v for k, v in r.info.items() if k != "nmpc"}, sort_keys=True, default=str),
                        r.trace.to_csv()]
        finally:
            road_forecast.RoadForecast._native_walk = native
        return out, (time.process_time() - t0) / len(draws)

    same, (ta, ta2), (tb, tb2) = alternated(run, False, True)
    print(f"road walk in C against numpy, {len(draws)} trips ({load()}): results identical: {same}; CPU per trip "
          f"numpy {ta:.3f} / {ta2:.3f} s, C {tb:.3f} / {tb2:.3f} s")
    return same


def trace_ab(trials: int, soc: float) -> bool:
    """``trials`` drawn tight trials with and without their trace: whether every summary (but the
    NMPC's timings) is the same to the bit, and the CPU per trip of each."""
    import json

    from ecobench.sim.trip import run_trip, without_timing

    params, draws = drawn_trips(trials, soc)

    def run(trace: bool) -> tuple[list[str], float]:
        out, t0 = [], time.process_time()
        for p, c in draws:
            s = without_timing(run_trip(p, c, model_params=params, trace=trace).summary())
            out.append(json.dumps(s, sort_keys=True, default=str))
        return out, (time.process_time() - t0) / len(draws)

    same, (ta, ta2), (tb, tb2) = alternated(run, True, False)
    print(f"trips with and without their trace, {len(draws)} trips ({load()}): summaries identical: {same}; CPU per "
          f"trip with {ta:.3f} / {ta2:.3f} s, without {tb:.3f} / {tb2:.3f} s")
    return same


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engine-trials", type=int, default=16)
    ap.add_argument("--engine-work", type=int, default=5_000_000, help="loop iterations of one stand-in trial")
    ap.add_argument("--real-trials", type=int, default=16)
    ap.add_argument("--soc", type=float, default=0.11, help="initial SoC of the 20 km trip (0.085: tight, energy loop at beta2 ~ 2)")
    ap.add_argument("--full", type=int, default=0, help="run this many real trips on 2 workers and time them")
    ap.add_argument("--per-trip", type=int, default=0, help="CPU per trip over this many drawn trials, in this process")
    ap.add_argument("--repeat", type=int, default=2, help="passes of --per-trip")
    ap.add_argument("--walk-ab", type=int, default=0, help="the road walk in C against numpy on this many drawn trials")
    ap.add_argument("--trace-ab", type=int, default=0, help="trips with and without their trace on this many drawn trials")
    args = ap.parse_args()

    if args.walk_ab:
        walk_ab(args.walk_ab, args.soc)

    if args.trace_ab:
        trace_ab(args.trace_ab, args.soc)

    if args.per_trip:
        per_trip(args.per_trip, args.soc, args.repeat)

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
            # warm the xi-curve cache (memory + disk, ecobench.sim.xi_curves) once, so that both worker
            # counts measure steady-state trips; the warm-up is reported on its own
            warm = real(1, 1, Path(tmp) / "warm.csv", args.soc)
            print(f"warm-up: one real trip incl. its xi(beta2) curves (unless already on disk): {warm['wall_s']:.1f} s")
            out = {}
            for w in (1, 2):
                before = load()
                out[w] = {**real(args.real_trials, w, Path(tmp) / f"real{w}.csv", args.soc), "load": before, "after": load()}
            for w, r in out.items():
                print(f"real 20 km trips (SoC {args.soc:g}), {w} worker(s), {args.real_trials} trials ({r['load']} before, "
                      f"{r['after']} after): {r['trials_per_s']:.3f} trials/s overall, {r['steady_trials_per_s']:.3f} steady "
                      f"(wall {r['wall_s']:.1f} s, first trial done after {r['first_done_s']:.1f} s; per trial median wall "
                      f"{r['median_trial_s']:.2f} s, CPU {r['median_cpu_s']:.2f} s, max wall {r['max_trial_s']:.1f} s; NMPC median "
                      f"{r['solve_median_ms']:.2f} ms; outcomes {r['outcomes']}; distance error mean {r['error_pct']['mean']:+.2f} %, "
                      f"worst {r['error_pct']['worst']:+.2f} %; failed {r['failed']}; trials' CPU {r['cpu_s']:.1f} s = "
                      f"{r['cpu_s'] / (w * r['wall_s']):.0%} of worker time)")
            r1, r2 = out[1], out[2]
            cpu_per_trial = r1["cpu_s"] / args.real_trials
            print(f"CPU per trip {cpu_per_trial:.2f} s (1 worker): on 2 free cores 1,000 trials would take "
                  f"{1000 * cpu_per_trial / 2 / 60:.1f} min + start-up")
            print(f"speed-up real 1 -> 2 workers: {r2['trials_per_s'] / r1['trials_per_s']:.2f}x overall, "
                  f"{r2['steady_trials_per_s'] / r1['steady_trials_per_s']:.2f}x steady (start-up excluded)")
            extrapolated = r2["first_done_s"] + 1000 / r2["steady_trials_per_s"]
            print(f"extrapolated 1,000 trials on 2 workers: {extrapolated / 60:.1f} min "
                  f"(start-up {r2['first_done_s']:.0f} s + 1000 / {r2['steady_trials_per_s']:.3f} trials/s); target < 2 min")
        if args.full:
            before = load()
            t0 = time.perf_counter()
            r = real(args.full, 2, Path(tmp) / "full.csv", args.soc)
            print(f"measured {args.full} real trials (SoC {args.soc:g}) on 2 workers ({before} before, {load()} after): "
                  f"{(time.perf_counter() - t0) / 60:.1f} min, trials' CPU {r['cpu_s'] / 60:.1f} min "
                  f"({r['cpu_s'] / args.full:.2f} s per trial), outcomes {r['outcomes']}")


if __name__ == "__main__":
    main()
