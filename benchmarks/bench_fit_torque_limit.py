"""Benchmark of fit-torque-limit: speed of the fit and accuracy on seeded synthetic logs.

Run: ``python benchmarks/bench_fit_torque_limit.py [--seeds N]``

Prints, per noise configuration, the time of steady detection + envelope fit per log (median and
max over seeds) and the accuracy figures: fitted-minus-true envelope RMS over the
measured speed range (target <= 1.5 Nm) and zero-torque speed error (target <= 2 %); then the
time to load and fit the shipped log and to evaluate the envelope on a million speeds.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from ecobench.data.rotor_blocking import RotorBlockingLog, load_torque_limit_input

from ecobench.fit.torque_limit import fit_torque_limit_log
from ecobench.models.torque_limit import envelope_nm, torque_limit_nm, zero_torque_speed_mps
from ecobench.params.presets import load_preset
from ecobench.synth.torque_limit import TABLE_5_2, rotor_blocking_log

M, B = (np.array(c) for c in zip(*TABLE_5_2))
V_ZERO = zero_torque_speed_mps(M, B)
SHIPPED = Path(__file__).resolve().parents[1] / "datasets" / "bench" / "rotor_blocking.csv"
CONFIGS = {
    "default (0.03 m/s, 0.4 Nm, tau 1.2 s, 15 s steps)": {},
    "noisy (0.06 m/s, 1.0 Nm, tau 2 s, 12 s steps)": {"speed_noise_mps": 0.06, "torque_noise_nm": 1.0, "tau_s": 2.0,
                                                       "step_duration_s": 12.0, "n_steps": 18},
    "brake current, 20 Hz": {"brake_current": True, "torque_noise_nm": 0.8, "sample_rate_hz": 20.0},
    "coloured noise (sensor filter 0.5 s, 0.05 m/s, 0.8 Nm)": {"sensor_tau_s": 0.5, "speed_noise_mps": 0.05,
                                                              "torque_noise_nm": 0.8},
    "heavy (0.08 m/s, 1.5 Nm, tau 2.5 s, 10 s steps)": {"speed_noise_mps": 0.08, "torque_noise_nm": 1.5, "tau_s": 2.5,
                                                         "step_duration_s": 10.0},
}


def _as_log(frame) -> RotorBlockingLog:
    torque = 2.5 * frame.brake_current_a.to_numpy() + 0.8 if "brake_current_a" in frame else frame.torque_nm.to_numpy()
    return RotorBlockingLog(frame.time_s.to_numpy(), frame.speed_mps.to_numpy(), torque)


def _accuracy(result) -> tuple[float, float]:
    m = [row["slope_nm_per_mps"] for row in result.extra["lines"]]
    b = [row["intercept_nm"] for row in result.extra["lines"]]
    grid = np.linspace(result.quality["measured_speed_min_mps"], result.quality["measured_speed_max_mps"], 2000)
    rms = float(np.sqrt(np.mean((envelope_nm(grid, m, b, 98.0) - envelope_nm(grid, M, B, 98.0)) ** 2)))
    return rms, abs(result.values["zero_torque_speed_mps"] / V_ZERO - 1) * 100


def bench_config(name: str, kwargs: dict, seeds: int) -> None:
    times, rms, v0_err, lines = [], [], [], []
    for seed in range(seeds):
        log = _as_log(rotor_blocking_log(1000 + seed, **kwargs))
        t0 = time.perf_counter()
        result = fit_torque_limit_log(log, torque_max_nm=98.0)
        times.append(time.perf_counter() - t0)
        r, e = _accuracy(result)
        rms.append(r)
        v0_err.append(e)
        lines.append(result.quality["n_lines"])
    print(f"{name}: {seeds} seeds, {log.time_s.size} samples per log")
    print(f"  fit time per log: median {statistics.median(times) * 1e3:.1f} ms, max {max(times) * 1e3:.1f} ms")
    print(f"  envelope RMS error: median {statistics.median(rms):.3f} Nm, max {max(rms):.3f} Nm (target <= 1.5)")
    print(f"  zero-torque speed error: median {statistics.median(v0_err):.2f} %, max {max(v0_err):.2f} % (target <= 2)")
    print(f"  lines chosen (BIC): {dict(sorted((k, lines.count(k)) for k in set(lines)))}")


def bench_shipped() -> None:
    t0 = time.perf_counter()
    data = load_torque_limit_input(SHIPPED)
    result = fit_torque_limit_log(data, torque_max_nm=98.0)
    elapsed = time.perf_counter() - t0
    rms, err = _accuracy(result)
    print(f"shipped {SHIPPED.name}: load + fit {elapsed * 1e3:.1f} ms, {result.quality['n_points']} steady points, "
          f"{result.quality['n_lines']} lines, envelope RMS {rms:.3f} Nm, zero-torque speed error {err:.2f} %")


def bench_model() -> None:
    section = load_preset("test-bench").torque_limit
    v = np.linspace(0, 15, 1_000_000)
    t0 = time.perf_counter()
    torque_limit_nm(v, section)
    print(f"torque_limit_nm on 1e6 speeds (5 lines): {(time.perf_counter() - t0) * 1e3:.1f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    for name, kwargs in CONFIGS.items():
        bench_config(name, kwargs, args.seeds)
    bench_shipped()
    bench_model()


if __name__ == "__main__":
    main()
