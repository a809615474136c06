"""Throttle calibration recovers the thesis's line (eq. 5.1) from noisy sweeps."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.fit.result import FailedEstimate
from ecobench.fit.throttle import fit_throttle
from ecobench.models.throttle import throttle_speed, throttle_voltage
from ecobench.synth.throttle import THESIS_LINE, throttle_sweep


@pytest.mark.parametrize("seed", range(10))
def test_recovers_slope_and_offset_within_one_percent(seed):
    # a 0.02 V staircase with 0.08 m/s steady-speed noise (1 sigma)
    pts = throttle_sweep(seed=seed, step_v=0.02, noise_mps=0.08)
    res = fit_throttle(pts.voltage_v.to_numpy(), pts.speed_mps.to_numpy())
    assert res.values["volts_per_mps"] == pytest.approx(THESIS_LINE["volts_per_mps"], rel=0.01)
    assert res.values["offset_v"] == pytest.approx(THESIS_LINE["offset_v"], rel=0.01)
    assert res.values["dead_band_v"] == pytest.approx(1.35, abs=0.05)
    assert res.values["saturation_v"] == pytest.approx(2.65, abs=0.05)
    assert res.quality["rms_error_mps"] < 0.15


def test_rms_reflects_noise_level():
    quiet = fit_throttle(*(throttle_sweep(seed=3, noise_mps=0.02)[c].to_numpy() for c in ("voltage_v", "speed_mps")))
    noisy = fit_throttle(*(throttle_sweep(seed=3, noise_mps=0.3)[c].to_numpy() for c in ("voltage_v", "speed_mps")))
    assert quiet.quality["rms_error_mps"] < 0.04 < 0.2 < noisy.quality["rms_error_mps"]


def test_outliers_do_not_tilt_the_line():
    pts = throttle_sweep(seed=4, noise_mps=0.05)
    speed = pts.speed_mps.to_numpy().copy()
    speed[30] += 3.0  # one bad steady-state reading
    res = fit_throttle(pts.voltage_v.to_numpy(), speed)
    assert res.values["volts_per_mps"] == pytest.approx(THESIS_LINE["volts_per_mps"], rel=0.01)
    assert res.quality["n_outliers"] == 1 and res.extra["region"][30] == "outlier"


def test_other_line_without_saturation_is_recovered_and_flagged():
    line = {"volts_per_mps": 0.2, "offset_v": 0.5, "dead_band_v": 0.6, "saturation_v": 9.0}
    pts = throttle_sweep(seed=5, v_start=0.0, v_stop=3.0, noise_mps=0.05, line=line)
    res = fit_throttle(pts.voltage_v.to_numpy(), pts.speed_mps.to_numpy())
    assert res.values["volts_per_mps"] == pytest.approx(0.2, rel=0.01)
    assert res.extra["saturation_observed"] is False
    assert any("no saturation" in w for w in res.warnings)


def test_all_in_dead_band_is_a_failed_estimate():
    res = fit_throttle(np.linspace(0.5, 1.2, 8), np.zeros(8))
    assert isinstance(res, FailedEstimate) and not res and res.cause == "data"
    assert "dead band" in res.reason


def test_inverse_map_clips_and_inverts():
    p = THESIS_LINE
    speeds = np.array([0.0, 3.0, 7.5, 30.0])
    volts = throttle_voltage(speeds, **p)
    assert volts[0] == 0.0 and volts[-1] == p["saturation_v"]
    assert throttle_speed(volts[1:3], **p) == pytest.approx(speeds[1:3])
