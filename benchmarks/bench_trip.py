"""Benchmark of the closed-loop trip: plant substeps and a whole 100 km trip.

Prints
* the plant alone: microseconds per 1 s control step (ten 0.1 s substeps, full loss chain), with
  the compiled substep loop (the default where a C compiler is found) and with the Python loop,
* a 100 km closed-loop trip (Forest-Litio, WLTC class 1 repeated, seeded noise, energy loop on):
  wall time with the xi(beta2) curves computed (cold, no cache) and read from the cache (warm),
  simulated time, real-time factor, NMPC solve-time median / p99 / max, failures.

Run: ``python benchmarks/bench_trip.py [--soc 0.45 --distance-km 100]``
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def bench_plant(steps: int = 5000, compiled: bool | None = None) -> float:
    """Microseconds of CPU per ``Plant.make_step`` over WLTC class 1 (the torques to follow it are
    computed beforehand; one step before the clock starts binds the compiled loop)."""
    from ecobench.data.cycles import load_cycle
    from ecobench.models.vehicle import wheel_torque_for_nm
    from ecobench.params.presets import load_preset
    from ecobench.sim.plant import Plant

    pset = load_preset("forest-litio")
    ref = load_cycle("wltc-class-1").speed_at(np.arange(1.0, steps + 1.0))
    follower, torques = Plant(pset, initial_soc=0.9, compiled=False), []
    for target in ref:
        v = follower.state.speed_mps
        torques.append(float(wheel_torque_for_nm(v, target - v, 0.0, pset.vehicle)))
        follower.make_step(torques[-1], 1.0)
    plant = Plant(pset, initial_soc=0.9, compiled=compiled)
    plant.make_step(torques[0], 1.0)
    t0 = time.process_time()
    for torque in torques[1:]:
        plant.make_step(torque, 1.0)
    return (time.process_time() - t0) / (steps - 1) * 1e6


def bench_trip(soc: float, distance_km: float) -> dict:
    from ecobench.params.presets import load_preset
    from ecobench.sim import xi_curves
    from ecobench.sim.trip import TripConfig, run_trip

    pset = load_preset("forest-litio")
    cfg = TripConfig(cycle="wltc-class-1", initial_soc=soc, distance_km=distance_km, seed=1)
    out = {}
    for label in ("cold", "warm"):
        if label == "cold":
            xi_curves.clear_cache()
        t0 = time.perf_counter()
        result = run_trip(pset, cfg)
        out[label] = time.perf_counter() - t0
    s = result.summary()
    out.update(sim_s=s["travel_time_s"], km=s["obtained_km"], error=s["distance_error_pct"], outcome=s["outcome"],
               nmpc=s["nmpc"], curves=len(s["xi_curves"]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--soc", type=float, default=0.45)
    parser.add_argument("--distance-km", type=float, default=100.0)
    args = parser.parse_args()
    os.environ["ECOBENCH_CACHE_DIR"] = tempfile.mkdtemp(prefix="ecobench-bench-")  # cold start on disk too
    print(f"plant: {bench_plant():.1f} us per 1 s control step (10 substeps, full loss chain; compiled loop), "
          f"{bench_plant(compiled=False):.1f} us with the Python loop")
    r = bench_trip(args.soc, args.distance_km)
    n = r["nmpc"]
    print(f"trip: {r['km']:.2f} km obtained for {args.distance_km:g} km required ({r['error']:+.2f} %, {r['outcome']}), "
          f"{r['sim_s'] / 3600:.2f} h simulated, {n['steps']} control steps, {r['curves']} xi curves")
    for label in ("cold", "warm"):
        print(f"  {label:4s} (xi curves {'computed' if label == 'cold' else 'cached'}): {r[label]:.1f} s wall, "
              f"{r['sim_s'] / r[label]:.0f}x real time")
    print(f"  NMPC solve median {1e3 * n['solve_time_median_s']:.2f} ms, p99 {1e3 * n['solve_time_p99_s']:.2f} ms, "
          f"max {1e3 * n['solve_time_max_s']:.2f} ms, failures {n['failures']}, fallbacks {n['fallbacks']}")


if __name__ == "__main__":
    main()
