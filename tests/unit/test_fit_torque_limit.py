"""Torque-limit identification: steady segments, envelope recovery, selection, safety, eq. 4.6."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from ecobench.data.rotor_blocking import RotorBlockingLog, SteadyPoints, load_torque_limit_input
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate
from ecobench.fit.torque_limit import (
    check_steady_points,
    compare_power_limit,
    find_steady_segments,
    fit_torque_limit,
    fit_torque_limit_log,
    robust_noise,
    torque_limit_section,
)
from ecobench.models.torque_limit import envelope_nm
from ecobench.params.io import update_section, load_params
from ecobench.synth.torque_limit import TABLE_5_2, rotor_blocking_log, settling_speed_mps, steady_points

M, B = (np.array(c) for c in zip(*TABLE_5_2))
V_ZERO = 40.86 / 2.92


def as_log(frame: pd.DataFrame, torque_per_amp: float = 2.5, friction_nm: float = 0.8) -> RotorBlockingLog:
    if "brake_current_a" in frame:
        torque = torque_per_amp * frame.brake_current_a.to_numpy() + friction_nm
    else:
        torque = frame.torque_nm.to_numpy()
    return RotorBlockingLog(frame.time_s.to_numpy(), frame.speed_mps.to_numpy(), torque)


def as_points(frame: pd.DataFrame) -> SteadyPoints:
    n = len(frame)
    return SteadyPoints(frame.speed_mps.to_numpy(), frame.torque_nm.to_numpy(), frame.speed_sd_mps.to_numpy(),
                        frame.torque_sd_nm.to_numpy(), np.ones(n), np.full(n, np.nan), np.full(n, np.nan))


def envelope_rms_error(result) -> float:
    """RMS of fitted minus true envelope over the measured speed range."""
    m = [row["slope_nm_per_mps"] for row in result.extra["lines"]]
    b = [row["intercept_nm"] for row in result.extra["lines"]]
    grid = np.linspace(result.quality["measured_speed_min_mps"], result.quality["measured_speed_max_mps"], 2000)
    return float(np.sqrt(np.mean((envelope_nm(grid, m, b, 98.0) - envelope_nm(grid, M, B, 98.0)) ** 2)))


REALISTIC = [
    {},  # default: 0.03 m/s, 0.4 Nm noise, tau 1.2 s, 15 s steps
    {"speed_noise_mps": 0.06, "torque_noise_nm": 1.0, "tau_s": 2.0, "step_duration_s": 12.0, "n_steps": 18},
    {"brake_current": True, "torque_noise_nm": 0.8, "sample_rate_hz": 20.0},
    # filtered sensors: coloured noise, window means wander more than white noise predicts
    {"sensor_tau_s": 0.5, "speed_noise_mps": 0.05, "torque_noise_nm": 0.8},
    # heavy noise, slow transients and short steps (load steps of ~2 sigma of the torque noise)
    {"speed_noise_mps": 0.08, "torque_noise_nm": 1.5, "tau_s": 2.5, "step_duration_s": 10.0},
]


@pytest.mark.parametrize("config", range(len(REALISTIC)))
@pytest.mark.parametrize("seed", [11, 12, 13, 14])
@pytest.mark.parametrize("n_lines", ["auto", 4])
def test_recovers_the_envelope_from_realistic_logs(seed, config, n_lines):
    log = as_log(rotor_blocking_log(seed, **REALISTIC[config]))
    result = fit_torque_limit_log(log, torque_max_nm=98.0, n_lines=n_lines)
    assert result, result
    assert envelope_rms_error(result) <= 1.5
    assert result.values["zero_torque_speed_mps"] == pytest.approx(V_ZERO, rel=0.02)
    assert not any("30%" in w for w in result.warnings)


def test_steady_segments_match_the_staircase(seed):
    frame = rotor_blocking_log(seed, n_steps=12)
    det = find_steady_segments(as_log(frame))
    assert 11 <= det.points.size <= 13
    assert det.stats["n_transient_samples"] > 0
    # each point sits on the true envelope (torque given its speed) within its noise
    truth = envelope_nm(det.points.speed_mps, M, B, 98.0)
    assert np.max(np.abs(det.points.torque_nm - truth)) < 0.6
    assert (det.points.torque_sd_nm > 0.2).all() and (det.points.torque_sd_nm < 0.7).all()
    assert robust_noise(frame.speed_mps.to_numpy()) == pytest.approx(0.03, rel=0.3)
    # no steady sample during the spin-up from rest
    spin_up = frame.time_s.to_numpy() < 5.0
    assert not det.steady_mask[spin_up].any()


def test_synthetic_log_is_deterministic():
    pd.testing.assert_frame_equal(rotor_blocking_log(5), rotor_blocking_log(5))
    assert not rotor_blocking_log(5).equals(rotor_blocking_log(6))


def test_fit_from_already_reduced_points(seed):
    result = fit_torque_limit(as_points(steady_points(seed, n_points=24)), torque_max_nm=98.0, n_lines=4)
    assert result.values["zero_torque_speed_mps"] == pytest.approx(V_ZERO, rel=0.01)
    assert [round(row["slope_nm_per_mps"]) for row in result.extra["lines"]] == pytest.approx([-38, -11, -6, -3], abs=2)
    # lines ordered by speed, each active over an interval, breakpoints between them
    lines = result.extra["lines"]
    assert all(a["end_mps"] == pytest.approx(c["start_mps"]) for a, c in zip(lines, lines[1:]))
    assert result.extra["breakpoints_mps"] == pytest.approx([4.61, 5.87, 7.96], abs=0.1)
    assert result.stderr["zero_torque_speed_mps"] > 0
    assert len(result.residuals) == 24
    json.dumps(result.summary())


def test_auto_selection_prefers_the_true_number_of_lines(seed):
    two = ((-8.0, 80.0), (-2.0, 30.0))  # breakpoint 8.33 m/s, zero at 15 m/s
    frame = steady_points(seed, lines=two, n_points=20, speed_from_fraction=0.3)
    for criterion in ("bic", "aic"):
        result = fit_torque_limit(as_points(frame), torque_max_nm=98.0, criterion=criterion)
        assert result.quality["n_lines"] == 2, result.extra["selection"]
        assert result.values["breakpoint_1_mps"] == pytest.approx(50 / 6, abs=0.1)


def test_too_few_points_for_k_lines_is_a_data_failure(seed):
    points = as_points(steady_points(seed, n_points=8))
    result = fit_torque_limit(points, torque_max_nm=98.0, n_lines=4)
    assert isinstance(result, FailedEstimate) and result.cause == "data"
    assert "too few for 4 lines" in result.reason
    with pytest.raises(InputError):
        result.raise_for_failure("x.csv")
    assert fit_torque_limit(points, torque_max_nm=98.0, n_lines=3)


def test_rising_speed_and_no_segment_are_refused(seed):
    frame = steady_points(seed)
    rising = as_points(frame.assign(speed_mps=20.0 - frame.speed_mps))
    with pytest.raises(InputError, match="speed rises with load"):
        check_steady_points(rising)
    raw = rotor_blocking_log(seed)
    n = len(raw)
    as_raw_points = SteadyPoints(raw.speed_mps.to_numpy(), raw.torque_nm.to_numpy(), np.zeros(n), np.zeros(n), np.ones(n),
                                 np.full(n, np.nan), np.full(n, np.nan))
    with pytest.raises(InputError, match="without a time_s column"):
        check_steady_points(as_raw_points)
    t = np.arange(0, 60, 0.1)
    ramp = RotorBlockingLog(t, settling_speed_mps(t, M, B, 98.0), t.copy())  # load never held
    with pytest.raises(InputError, match="no steady segment"):
        fit_torque_limit_log(ramp, torque_max_nm=98.0)


def test_safety_rule_warns_below_30_percent_of_top_speed(seed):
    low = fit_torque_limit_log(as_log(rotor_blocking_log(seed, min_speed_fraction=0.26)), torque_max_nm=98.0)
    assert any("below 30% of the maximum speed" in w for w in low.warnings)
    ok = fit_torque_limit_log(as_log(rotor_blocking_log(seed)), torque_max_nm=98.0)
    assert not any("30%" in w for w in ok.warnings)


def test_power_limit_optimistic_ranges_against_an_analytic_case():
    # one line T = 40 - 3 v; eq. 4.6 curve C / v with C = P R (etas 1): crossings where
    # 3 v^2 - 40 v + C = 0; C = 112 puts them at 4 and 9.33 m/s
    radius = 0.28
    cmp = compare_power_limit([-3.0], [40.0], 98.0, power_max_w=112 / radius, eta_bat=1.0, eta_inv=1.0, eta_mot=1.0,
                              wheel_radius_m=radius)
    (a0, a1), (c0, c1) = cmp["optimistic_ranges_mps"]
    assert a0 == pytest.approx(0.0, abs=1e-9) and a1 == pytest.approx(4.0, abs=0.01)
    assert c0 == pytest.approx(28 / 3, abs=0.01) and c1 == pytest.approx(40 / 3, abs=0.01)
    assert cmp["max_excess_nm"] > 50


def test_table_5_2_envelope_below_a_bench_power_curve_only_at_low_speed():
    cmp = compare_power_limit(M, B, 98.0, power_max_w=1200.0, eta_bat=0.95, eta_inv=0.98, eta_mot=0.85, wheel_radius_m=0.29)
    # the constant-power curve is optimistic from some mid speed up to the zero-torque speed
    start, end = cmp["optimistic_ranges_mps"][-1]
    assert 3.5 < start < 5.0 and end == pytest.approx(V_ZERO, abs=0.01)


def test_section_round_trip(tmp_path, seed):
    result = fit_torque_limit_log(as_log(rotor_blocking_log(seed)), torque_max_nm=98.0)
    path = tmp_path / "p.toml"
    update_section(path, "torque_limit", torque_limit_section(result))
    section = load_params(path).torque_limit
    assert len(section.lines) == result.quality["n_lines"]
    assert section.zero_torque_speed_mps == pytest.approx(result.values["zero_torque_speed_mps"])
    assert section.breakpoints_mps == pytest.approx(result.extra["breakpoints_mps"])
    assert len(section.line_stderr) == len(section.lines)


def test_loader_reads_points_or_log_and_refuses_bad_cells(tmp_path, seed):
    log_file = tmp_path / "log.csv"
    rotor_blocking_log(seed, n_steps=6).to_csv(log_file, index=False)
    assert isinstance(load_torque_limit_input(log_file), RotorBlockingLog)
    pts_file = tmp_path / "pts.csv"
    steady_points(seed).to_csv(pts_file, index=False)
    assert isinstance(load_torque_limit_input(pts_file), SteadyPoints)
    frame = rotor_blocking_log(seed, n_steps=6)
    frame.loc[40, "speed_mps"] = np.nan
    frame.to_csv(log_file, index=False)
    with pytest.raises(InputError, match="row 42"):
        load_torque_limit_input(log_file)


def test_rotor_at_rest_after_the_test_is_not_a_limit_point(seed):
    frame = rotor_blocking_log(seed, n_steps=12)
    t_end = frame.time_s.iloc[-1]
    rest = pd.DataFrame({"time_s": t_end + 0.1 * np.arange(1, 201), "speed_mps": 0.0, "torque_nm": 0.0})
    log = as_log(pd.concat([frame, rest], ignore_index=True))
    det = find_steady_segments(log)
    assert det.stats["n_segments_standstill"] == 1
    assert det.points.speed_mps.min() > 4.0
    result = fit_torque_limit_log(log, torque_max_nm=98.0)
    assert result.values["zero_torque_speed_mps"] == pytest.approx(V_ZERO, rel=0.02)
    assert not any("30%" in w for w in result.warnings)  # the stop after the test is not a breach


def test_zero_torque_speed_standard_error_is_honest():
    pulls = []
    for seed in range(300, 312):
        result = fit_torque_limit_log(as_log(rotor_blocking_log(seed)), torque_max_nm=98.0, n_lines=4)
        pulls.append((result.values["zero_torque_speed_mps"] - V_ZERO) / result.stderr["zero_torque_speed_mps"])
    assert np.max(np.abs(pulls)) < 4.0
    assert 0.4 < np.std(pulls) < 2.0


def test_swapped_speed_and_load_columns_are_flagged(seed):
    frame = rotor_blocking_log(seed)
    swapped = RotorBlockingLog(frame.time_s.to_numpy(), frame.torque_nm.to_numpy(), frame.speed_mps.to_numpy())
    result = fit_torque_limit_log(swapped, torque_max_nm=98.0)
    assert any("swapped" in w for w in result.warnings)


# --- self-checks -------------------------------------------------------------------------------

def _pts(speed, torque, sd=0.0):
    n = len(speed)
    return SteadyPoints(np.asarray(speed, float), np.asarray(torque, float), np.zeros(n), np.full(n, sd), np.ones(n),
                        np.full(n, np.nan), np.full(n, np.nan))


def _named(res):
    return {c.name: c for c in res.checks}


def test_synthetic_points_pass_every_check():
    for seed in (1, 2, 3, 4):
        f = steady_points(seed=seed)
        pts = SteadyPoints(*(f[c].to_numpy() for c in ("speed_mps", "torque_nm", "speed_sd_mps", "torque_sd_nm")),
                           np.ones(len(f)), np.full(len(f), np.nan), np.full(len(f), np.nan))
        res = fit_torque_limit(pts, torque_max_nm=98.0)
        assert res.passed, (seed, res.failed_check)


def test_rising_line_and_negative_intercept_fail():
    v = np.linspace(2, 12, 10)
    checks = _named(fit_torque_limit(_pts(v, 20 + 3 * v), torque_max_nm=98.0, n_lines=1))
    assert not checks["slope_1_negative"].passed and checks["intercept_1_positive"].passed
    checks = _named(fit_torque_limit(_pts(v, -5 + 0.0 * v - 0.5 * v), torque_max_nm=98.0, n_lines=1))
    assert checks["slope_1_negative"].passed and not checks["intercept_1_positive"].passed


def test_one_line_through_a_curve_fails_quality_and_runs():
    # a smooth, strongly bent limit fitted with one line, with and without segment spreads
    v = np.linspace(1, 13, 24)
    T = 80 - 0.45 * v**2
    plain = _named(fit_torque_limit(_pts(v, T), torque_max_nm=98.0, n_lines=1))
    assert not plain["rms_vs_noise"].passed and not plain["residual_runs"].passed
    spread = _named(fit_torque_limit(_pts(v, T, sd=0.3), torque_max_nm=98.0, n_lines=1))
    assert not spread["reduced_chi_square"].passed


def test_line_through_too_few_points_fails_covariance():
    v = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    T = np.array([60, 59, 58, 57, 56, 40, 30, 20, 10.0])
    res = fit_torque_limit(_pts(v, T), torque_max_nm=98.0, n_lines=4)
    assert not _named(res)["covariance_nonsingular"].passed
