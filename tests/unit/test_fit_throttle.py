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


# --- self-checks -----------------------------------------------------------------------------

def _checks(result):
    return {c.name: c for c in result.checks}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_bench_sweeps_pass_every_check(seed):
    pts = throttle_sweep(seed=seed)
    res = fit_throttle(pts.voltage_v.to_numpy(), pts.speed_mps.to_numpy())
    assert res.passed, res.failed_check


def test_binned_ride_data_with_a_negative_intercept_fails_dead_band():
    # mean ride speed per 0.2 V bin: the road, not the throttle, sets most of the speed, so the
    # line through the bins reaches zero speed far below 0 V (the old fit wrote that as the dead band)
    rng = np.random.default_rng(3)
    volts = np.round(np.arange(1.2, 4.21, 0.2), 2)
    speed = 5.5 + 0.5 * volts + rng.normal(0, 0.15, volts.size)
    res = fit_throttle(volts, speed)
    checks = _checks(res)
    assert res.values["dead_band_v"] < 0
    assert not checks["dead_band_v_nonnegative"].passed and not res.passed
    assert "dead band" in checks["dead_band_v_nonnegative"].message


def test_dead_band_far_below_the_data_fails():
    volts = np.round(np.arange(10, 12.01, 0.2), 2)
    res = fit_throttle(volts, 2 * (volts - 5))
    checks = _checks(res)
    assert checks["dead_band_v_nonnegative"].passed
    assert not checks["dead_band_within_data"].passed


def test_curved_response_fails_fit_quality_and_runs():
    # a motor whose speed grows with the square of the voltage is not the clipped line
    volts = np.round(np.arange(1.0, 4.01, 0.1), 2)
    res = fit_throttle(volts, np.where(volts < 1.3, 0, 2.0 * (volts - 1.3) ** 2))
    checks = _checks(res)
    assert not checks["rms_vs_noise"].passed
    assert not checks["residual_runs"].passed


def test_shape_checks_on_their_own():
    import lmfit

    from ecobench.fit.throttle import throttle_checks

    params = lmfit.Parameters()
    params.add("speed_sat_mps", value=20.0, min=0.05, max=20.0)
    volts = np.linspace(1, 4, 10)
    checks = {c.name: c for c in throttle_checks(volts, volts, np.ones(10, bool), -1.0, 0.5, 3.0, 2.0, np.zeros(10), params,
                                                 stationary_seen=True)}
    assert not checks["volts_per_mps_positive"].passed
    assert not checks["dead_band_below_saturation"].passed
    assert not checks["speed_sat_mps_off_bound"].passed
