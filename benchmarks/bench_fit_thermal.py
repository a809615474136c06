"""Benchmark of fit-thermal: speed on a 7,000-sample log and recovery figures.

Prints, for the simulated 3-stage inverter network (tau 3 / 90 / 3000 s, 0.1 K noise, power steps
for training, random levels for validation), over several seeds and regular/irregular sampling:
the fit time of the 7,000-sample log (3 stages and ``auto``), the total-R error and the validation
RMS. Run: ``python benchmarks/bench_fit_thermal.py [--seeds 10] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from ecobench.data.thermal_log import ThermalLog, load_thermal_log

from ecobench.fit.thermal import fit_foster, fit_thermal_log, network_of, validate_network
from ecobench.synth.thermal import BATTERY_TRUTH, INVERTER_TRUTH, training_log, validation_log


def _fit(frame, stages):
    return fit_foster(frame.time_s.to_numpy(), frame.power_w.to_numpy(), frame.temperature_c.to_numpy(),
                      frame.ambient_c.to_numpy(), stages=stages)


def _log(frame) -> ThermalLog:
    return ThermalLog(frame.time_s.to_numpy(), frame.power_w.to_numpy(), frame.ambient_c.to_numpy(),
                      {"junction": frame.temperature_c.to_numpy()})


def timing(repeats: int) -> None:
    frame = training_log(INVERTER_TRUTH, seed=1000)
    for stages in (3, "auto"):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            _fit(frame, stages)
            times.append(time.perf_counter() - t0)
        print(f"inverter {len(frame)}-sample log, stages={stages}: median {statistics.median(times):.3f} s, max {max(times):.3f} s (target < 2 s)")
    shipped = Path(__file__).resolve().parents[1] / "datasets" / "bench" / "inverter_temperature.csv"
    if shipped.is_file():
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fit_thermal_log(load_thermal_log(shipped), stages=3)
            times.append(time.perf_counter() - t0)
        print(f"read + check + fit {shipped.name} (3 stages): median {statistics.median(times):.3f} s, max {max(times):.3f} s")


def recovery(seeds: int) -> None:
    for name, truth in (("inverter", INVERTER_TRUTH), ("battery", BATTERY_TRUTH)):
        r_true = sum(truth["resistances_k_per_w"])
        for irregular in (False, True):
            err, rms, picked = [], [], []
            for s in range(seeds):
                train = training_log(truth, seed=1000 + s, irregular=irregular)
                val = validation_log(truth, seed=2000 + s, irregular=irregular)
                res = _fit(train, "auto")
                r, tau = network_of(res)
                err.append(abs(r.sum() / r_true - 1) * 100)
                rms.append(validate_network(r, tau, _log(val))["rms_error_k"])
                picked.append(res.quality["stages"])
            print(f"{name} {'irregular' if irregular else 'regular'}, {seeds} seeds, stages=auto: "
                  f"total R error max {max(err):.3f} % (target 2 %), validation RMS max {max(rms):.4f} K "
                  f"(target 0.2 K), order picked {sorted(set(picked))}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    np.seterr(all="ignore")
    timing(args.repeats)
    recovery(args.seeds)


if __name__ == "__main__":
    main()
