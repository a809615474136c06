"""Benchmark of fit-tyre: sweep speed, magic-formula recovery, sweep outcome per reference.

Run: ``python benchmarks/bench_fit_tyre.py [--repeats 3] [--seeds 10] [--skip-outcomes]``

Prints: wall and CPU time of the full Table 3.9 sweep (2,104 simulations of the 100 s shipped
variable-speed reference, 20 Hz samples, 25 ms steps); B*C*D error and force-curve RMS (% of D)
of the magic-formula fit over seeds; the sweep's yaw error before/after and the horizons on the five
shipped references.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from ecobench.fit.tyre_sensitivity import COEFFICIENTS, TABLE_3_9, sensitivity_sweep, simulate_errors

from ecobench.data.force_slip import ForceSlip

from ecobench.fit.magic_formula import fit_pacejka

from ecobench.ranges import grid_values

from ecobench.data.reference_run import load_reference
from ecobench.models.lateral import LateralVehicle, LinearTyres
from ecobench.models.tyre import magic_formula_fy
from ecobench.params.presets import load_preset
from ecobench.params.presets.lateral_study import A_PRIORI, TABLE_3_10
from ecobench.synth.tyre import FRONT_LOADS_N, REAR_LOADS_N, TRUE_FRONT, TRUE_REAR, force_slip_data

DATA = Path(__file__).resolve().parents[1] / "datasets" / "tyre"


def _timed(fn, repeats: int):
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return out, wall, cpu


def bench_sweep(repeats: int) -> None:
    veh = LateralVehicle.from_params(load_preset("lateral-study"))
    run = load_reference(DATA / "reference_variable.csv")
    cols = {c: [] for c in COEFFICIENTS}
    for name, spec in TABLE_3_9.items():
        vals = grid_values(*spec)
        for c in COEFFICIENTS:
            cols[c].append(vals if c == name else np.full(vals.size, A_PRIORI[c]))
    tyres = LinearTyres(*(np.concatenate(cols[c]) for c in COEFFICIENTS))
    _, wall, cpu = _timed(lambda: simulate_errors(veh, run, tyres), repeats)
    print(f"Table 3.9 grid: {tyres.size()} simulations x {run.time_s[-1] - run.time_s[0]:.0f} s ({run.time_s.size} samples, max step 25 ms)")
    print(f"  vectorised simulation + errors: wall median {statistics.median(wall):.2f} s (max {max(wall):.2f}), cpu median {statistics.median(cpu):.2f} s")
    res, wall, cpu = _timed(lambda: sensitivity_sweep(veh, run, A_PRIORI), repeats)
    print(f"  whole sensitivity_sweep (sweep + one 4-set evaluation run): wall median {statistics.median(wall):.2f} s, cpu median {statistics.median(cpu):.2f} s")


def bench_pacejka(seeds: int) -> None:
    for label, tyre, loads, fz0 in (("front", TRUE_FRONT, FRONT_LOADS_N, 1359.3), ("rear", TRUE_REAR, REAR_LOADS_N, 939.8)):
        bcd_err, curve_err, times = [], [], []
        alpha = np.linspace(-0.25, 0.25, 201)
        for seed in range(seeds):
            pts = force_slip_data(1000 + seed, tyre=tyre, loads_n=loads)
            d = ForceSlip(*(pts[c].to_numpy() for c in ("slip_angle_rad", "camber_rad", "fz_n", "fy_n")))
            t0 = time.perf_counter()
            v = fit_pacejka(d, fz0).values
            times.append(time.perf_counter() - t0)
            bcd_err.append(abs(v["cornering_stiffness_n_per_rad"] / (tyre.b * tyre.c * tyre.mu * fz0) - 1) * 100)
            worst = 0.0
            for fz in loads:
                for g in (0.0, 0.1, 0.2, 0.3):
                    diff = magic_formula_fy(alpha, fz, v["b"], v["c"], v["mu"], v["e"], v["camber_per_n"], g) - tyre.force_and_slopes(alpha, g, fz)[0]
                    worst = max(worst, float(np.sqrt(np.mean(diff**2))) / (tyre.mu * fz) * 100)
            curve_err.append(worst)
        print(f"magic formula {label} ({seeds} seeds, {d.alpha_rad.size} points, noise 2 % of D): |B*C*D error| max {max(bcd_err):.2f} % "
              f"(median {statistics.median(bcd_err):.2f} %), force-curve RMS max {max(curve_err):.3f} % of D, fit time median {statistics.median(times) * 1000:.0f} ms")


def bench_outcomes() -> None:
    veh = LateralVehicle.from_params(load_preset("lateral-study"))
    print("sweep outcome (Table 3.9 grid, weights 1/1/1, 1 pass):")
    print("  reference | yaw err a priori -> tuned [%] | reduction | horizon a priori -> tuned [s] | tuned cf1 cr1 cf2 cr2 | 4 minimisers together: yaw err | true linearisation (Table 3.10): yaw err")
    for name in ("reference_5mps", "reference_10mps", "reference_15mps", "reference_20mps", "reference_variable"):
        run = load_reference(DATA / f"{name}.csv")
        res = sensitivity_sweep(veh, run, A_PRIORI)
        a, t, o = res.extra["a_priori"], res.extra["tuned"], res.extra["one_at_a_time"]
        truth = simulate_errors(veh, run, LinearTyres(*(np.array([TABLE_3_10[c]]) for c in COEFFICIENTS)))[0]["yaw"][0]
        v = res.values
        print(f"  {name} | {a['yaw_error_pct']:.2f} -> {t['yaw_error_pct']:.2f} | {res.quality['yaw_error_reduction_pct']:.1f} % | "
              f"{a['yaw_horizon_s']:.1f} -> {t['yaw_horizon_s']:.1f} | {v['cf1']:g} {v['cr1']:g} {v['cf2']:g} {v['cr2']:g} | {o['yaw_error_pct']:.2f} | {truth:.2f}")
        print("    table:", ", ".join(f"{r['coefficient']} it {r['iteration']} = {r['value']:g}" for r in res.extra["table"]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--skip-outcomes", action="store_true")
    args = ap.parse_args()
    bench_sweep(args.repeats)
    bench_pacejka(args.seeds)
    if not args.skip_outcomes:
        bench_outcomes()


if __name__ == "__main__":
    main()
