"""Paraboloid efficiency fit: recovery of known truth, the least-squares optimum on a physical
loss-model map, selection, failures, error analysis and the cycle operating points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import least_squares

from ecobench.data.cycles import Cycle, CyclePart
from ecobench.data.efficiency_map import map_from_samples
from ecobench.fit.efficiency import (
    PARAM_NAMES,
    FitOptions,
    efficiency_section,
    fit_efficiency,
    fit_efficiency_map,
    model_pct,
    operating_point_errors,
)
from ecobench.fit.result import FailedEstimate, FitResult
from ecobench.errors import InputError
from ecobench.models.operating_points import cycle_operating_points, resistance_force_n, wheel_torque_nm
from ecobench.params.presets import load_preset
from ecobench.params.schema import Efficiency
from ecobench.synth.efficiency_map import THESIS_PARABOLOID, loss_model_map, paraboloid_map

SPAN = {"speed_center_rpm": 800.0, "torque_center_nm": 185.0}


@pytest.mark.parametrize("offset", [0, 1, 2, 3])
def test_exact_paraboloid_with_noise_comes_back_within_2_percent(seed, offset):
    res = fit_efficiency(paraboloid_map(seed + offset, noise_pct=0.5))
    assert isinstance(res, FitResult)
    for name in ("b0_pct", "b1_per_rpm2", "b2_per_nm2"):
        assert res.values[name] == pytest.approx(THESIS_PARABOLOID[name], rel=0.02), name
    for name, span in SPAN.items():
        assert abs(res.values[name] - THESIS_PARABOLOID[name]) < 0.01 * span, name
    # the noise level is what is left
    assert res.quality["rms_error_pct"] == pytest.approx(0.5, rel=0.1)


def test_standard_errors_cover_the_truth(seed):
    res = fit_efficiency(paraboloid_map(seed, noise_pct=1.0))
    for name in PARAM_NAMES:
        err = res.stderr[name]
        assert err is not None and err > 0
        assert abs(res.values[name] - THESIS_PARABOLOID[name]) < 4 * err, name
    corr = np.asarray(res.correlation)
    assert corr.shape == (5, 5)
    assert np.allclose(np.diag(corr), 1.0) and np.allclose(corr, corr.T)
    # b1 and the speed centre are coupled (the centre is off the middle of the speed span)
    assert abs(corr[1, 3]) > 0.5


def _independent_optimum(frame: pd.DataFrame) -> float:
    """RMS of an unbounded Levenberg-Marquardt fit from a crude start (no shared code)."""
    ok = frame.dropna()
    n, t, e = (ok[c].to_numpy() for c in ("speed_rpm", "torque_nm", "efficiency_pct"))

    def resid(p):
        return p[0] - p[1] * 1e-4 * (n - p[3]) ** 2 - p[2] * 1e-3 * (t - p[4]) ** 2 - e

    out = least_squares(resid, [90.0, 1.0, 1.0, 300.0, 80.0], method="lm", xtol=1e-12, ftol=1e-12)
    return float(np.sqrt(np.mean(out.fun**2)))


@pytest.mark.parametrize("kwargs", [{}, {"noise_pct": 1.0}, {"speed_max_rpm": 1200.0}, {"zero_axes": True, "n_speed": 31}])
def test_loss_model_rms_equals_independent_least_squares_optimum(seed, kwargs):
    frame = loss_model_map(seed, **kwargs)
    res = fit_efficiency_map(map_from_samples(frame, source="loss model"))
    reference = _independent_optimum(frame)
    # the zero-axes map pulls the unbounded optimum to B0 > 100, where ours stops at the bound
    tol = 0.02
    assert res.quality["rms_error_pct"] == pytest.approx(reference, rel=tol)
    assert res.quality["rms_error_pct"] >= reference * (1 - 1e-9)
    assert res.quality["n_fitted"] == frame.efficiency_pct.notna().sum()


def test_loss_model_map_has_a_torque_limit_and_nan_outside():
    frame = loss_model_map(1)
    infeasible = frame[frame.efficiency_pct.isna()]
    assert len(infeasible) > 100
    assert (infeasible.speed_rpm > 150).all()  # the power limit only bites at speed


def test_centroid_method_finds_the_island_centre(seed):
    res = fit_efficiency(paraboloid_map(seed, noise_pct=0.3), options=FitOptions(method="centroid"))
    assert abs(res.values["speed_center_rpm"] - 157.65) < 0.02 * 800
    assert abs(res.values["torque_center_nm"] - 73.2) < 0.02 * 185
    assert res.values["b0_pct"] == pytest.approx(95.79, abs=0.3)
    assert res.values["b1_per_rpm2"] == pytest.approx(1.3149e-4, rel=0.05)
    assert res.values["b2_per_nm2"] == pytest.approx(0.0013, rel=0.05)
    assert res.stderr["speed_center_rpm"] is None and res.correlation is None
    assert res.extra["island"]["n_points"] >= 5


def test_nonlinear_beats_or_equals_centroid_on_the_loss_map(seed):
    emap = map_from_samples(loss_model_map(seed), source="x")
    full = fit_efficiency_map(emap)
    thesis = fit_efficiency_map(emap, FitOptions(method="centroid"))
    assert full.quality["rms_error_pct"] <= thesis.quality["rms_error_pct"] + 1e-9


def test_regions_motoring_generating_both(seed):
    frame = loss_model_map(seed, torque_min_nm=-185.0, n_torque=38)
    emap = map_from_samples(frame, source="x")
    mot = fit_efficiency(emap)
    gen = fit_efficiency(emap, options=FitOptions(region="generating"))
    both = fit_efficiency(emap, options=FitOptions(region="both"))
    feasible = frame.efficiency_pct.notna()
    assert mot.quality["n_fitted"] == int((feasible & (frame.torque_nm >= 0)).sum())
    assert gen.quality["n_fitted"] == int((feasible & (frame.torque_nm <= 0)).sum())
    assert both.quality["n_fitted"] == int(feasible.sum())
    # generating is fitted on |T|: its centre is a positive torque
    assert gen.values["torque_center_nm"] > 0
    # the generating fit describes the generating half better than the motoring fit does
    g = feasible.to_numpy() & (frame.torque_nm.to_numpy() <= 0)
    n, t, e = frame.speed_rpm.to_numpy()[g], frame.torque_nm.to_numpy()[g], frame.efficiency_pct.to_numpy()[g]
    from ecobench.models.efficiency import paraboloid_pct

    def rms(res):
        return np.sqrt(np.mean((paraboloid_pct(n, np.abs(t), **res.values) - e) ** 2))

    assert rms(gen) < rms(mot)
    assert rms(gen) == pytest.approx(gen.quality["rms_error_pct"])


def test_selection_windows_and_min_efficiency(seed):
    emap = map_from_samples(loss_model_map(seed), source="x")
    base = fit_efficiency(emap)
    high = fit_efficiency(emap, options=FitOptions(min_efficiency_pct=80.0))
    win = fit_efficiency(emap, options=FitOptions(speed_window_rpm=(100, 500), torque_window_nm=(10, 120)))
    assert high.quality["n_fitted"] < base.quality["n_fitted"]
    assert high.residuals.size == high.quality["n_fitted"]
    assert win.quality["n_fitted"] < base.quality["n_fitted"]
    # restricted to the high-efficiency region the surface follows it better there
    assert high.quality["rms_error_pct"] < base.quality["rms_error_pct"]


def test_efficiency_weighting_favours_the_high_efficiency_region(seed):
    emap = map_from_samples(loss_model_map(seed), source="x")
    top = emap.efficiency_pct >= 85.0
    plain = fit_efficiency(emap)
    weighted = fit_efficiency(emap, options=FitOptions(weight="efficiency"))

    def rms_top(res):
        return np.sqrt(np.mean((model_pct(res, emap.speed_rpm[top], emap.torque_nm[top]) - emap.efficiency_pct[top]) ** 2))

    assert rms_top(weighted) < rms_top(plain)


def test_map_error_mean_is_zero_for_the_unweighted_fit(seed):
    # the thesis's "mean error about 0 (3.03e-15)": least squares with a free B0
    res = fit_efficiency_map(map_from_samples(loss_model_map(seed), source="x"))
    assert abs(res.extra["error_analysis"]["map"]["mean_error_pct"]) < 1e-9
    assert res.quality["rms_error_pct"] == res.extra["error_analysis"]["map"]["rms_error_pct"]


def test_fewer_points_than_parameters_is_a_data_failure():
    res = fit_efficiency(np.array([100.0, 200, 300, 400]), np.array([10.0, 20, 30, 40]), np.array([80.0, 85, 86, 84]))
    assert isinstance(res, FailedEstimate) and not res and res.cause == "data"
    assert "need at least 5" in res.reason
    with pytest.raises(InputError):
        res.raise_for_failure("map.csv")


def test_two_distinct_speeds_cannot_support_a_paraboloid():
    n = np.repeat([100.0, 200.0], 5)
    t = np.tile([10.0, 20, 30, 40, 50], 2)
    res = fit_efficiency(n, t, 90 - 0.01 * (t - 30) ** 2)
    assert isinstance(res, FailedEstimate) and "distinct speed" in res.reason


def test_all_points_outside_the_region_fail():
    frame = paraboloid_map(1)
    frame["torque_nm"] = -frame["torque_nm"] - 1.0
    res = fit_efficiency(frame)  # motoring region: nothing left
    assert isinstance(res, FailedEstimate) and "motoring" in res.reason


def test_no_convergence_is_a_fit_failure():
    n, t = np.meshgrid(np.linspace(100, 800, 15), np.linspace(5, 100, 12))
    eta = 50 + 40 * (n / 800) ** 2 + 10 * np.sqrt(t / 100)  # convex in speed: the start is far off
    res = fit_efficiency(n.ravel(), t.ravel(), eta.ravel(), FitOptions(max_nfev=3))
    assert isinstance(res, FailedEstimate) and res.cause == "fit"
    assert "no convergence" in res.reason


def test_a_parameter_at_its_bound_is_warned_about():
    n, t = np.meshgrid(np.linspace(100, 800, 15), np.linspace(5, 100, 12))
    eta = 50 + 40 * (n / 800) ** 2 + 10 * np.sqrt(t / 100)
    res = fit_efficiency(n.ravel(), t.ravel(), eta.ravel())
    assert res and any("bound" in w for w in res.warnings)


def test_bad_options_are_refused():
    with pytest.raises(InputError, match="method"):
        FitOptions(method="magic")
    with pytest.raises(InputError, match="speed-window"):
        FitOptions(speed_window_rpm=(500, 100))
    with pytest.raises(InputError, match="floor"):
        FitOptions(floor_pct=120)


def test_frame_and_arrays_give_the_same_fit(seed):
    frame = paraboloid_map(seed)
    a = fit_efficiency(frame)
    b = fit_efficiency(frame.speed_rpm.to_numpy(), frame.torque_nm.to_numpy(), frame.efficiency_pct.to_numpy())
    assert a.summary() == b.summary()


def test_section_is_valid_and_has_every_stderr_key(seed):
    res = fit_efficiency_map(map_from_samples(paraboloid_map(seed), source="x"), FitOptions(floor_pct=10.0))
    section = efficiency_section(res)
    model = Efficiency.model_validate(section)
    for name in PARAM_NAMES:
        assert getattr(model, f"{name}_stderr") > 0
    assert len(model.correlation) == 5 and all(len(r) == 5 for r in model.correlation)
    assert model.floor_pct == 10.0 and model.rms_error_pct == pytest.approx(res.quality["rms_error_pct"])


def test_model_is_clipped_for_simulation(seed):
    res = fit_efficiency(paraboloid_map(seed), options=FitOptions(floor_pct=20.0))
    far = model_pct(res, np.array([5000.0, res.values["speed_center_rpm"]]), np.array([500.0, res.values["torque_center_nm"]]))
    assert far[0] == 20.0
    assert far[1] == pytest.approx(res.values["b0_pct"])


# --- operating points and error analysis (b), (c) ----------------------------------------


def test_operating_points_physics_contract():
    veh = load_preset("forest-litio").vehicle
    v = np.array([0.0, 5.0, 10.0, 20.0])
    force = resistance_force_n(v, veh)
    assert force[0] == 0.0 and np.all(np.diff(force) > 0)
    cruise = wheel_torque_nm(10.0, 0.0, veh)
    assert cruise == pytest.approx(veh.wheel_radius_m * force[2])
    assert wheel_torque_nm(10.0, -1.0, veh) < 0 < wheel_torque_nm(10.0, 1.0, veh)
    assert wheel_torque_nm(10.0, 0.0, veh, grade_pct=5.0) > cruise
    assert wheel_torque_nm(0.0, 0.0, veh, grade_pct=5.0) == 0.0  # standing: brakes hold it


def test_cycle_operating_points_speed_and_torque_limits():
    veh = load_preset("forest-litio").vehicle
    t = np.arange(0.0, 61.0)
    v = np.clip(t * 2.0, 0, 20.0)  # 2 m/s^2 launch needs ~180 Nm: inside the 280 Nm limit
    cycle = Cycle("ramp", t, v, (CyclePart("whole", "urban", 0.0, 60.0),))
    pts = cycle_operating_points(cycle, veh)
    assert pts.speed_rpm.iloc[-1] == pytest.approx(20.0 / 0.58 * 60 / (2 * np.pi))
    assert (pts.torque_nm <= veh.torque_max_nm).all() and (pts.torque_nm >= veh.torque_min_nm).all()
    steep = cycle_operating_points(Cycle("steep", t, np.clip(t * 5.0, 0, 25.0), cycle.parts), veh)
    assert steep.clipped.any() and (steep.torque_nm[steep.clipped] == veh.torque_max_nm).all()


def test_cycle_errors_vanish_on_an_exact_map(seed):
    # an exact paraboloid map: the fit is exact, so the error along a cycle is only the clip
    emap = map_from_samples(paraboloid_map(seed, noise_pct=0.0), source="x")
    res = fit_efficiency_map(emap)
    veh = load_preset("forest-litio").vehicle
    from ecobench.data.cycles import load_cycle

    pts = cycle_operating_points(load_cycle("wltc-class-1"), veh)
    stats = operating_point_errors(res, emap, pts)
    assert stats["n_points"] > 100
    assert stats["n_in_region"] == int((pts.torque_nm > 0).sum())
    assert stats["n_points"] + stats["n_outside_map"] == stats["n_in_region"]
    assert stats["rms_error_pct"] < 0.05


def test_trace_points_off_the_map_are_counted_not_used(seed):
    emap = map_from_samples(loss_model_map(seed), source="x")
    trace = pd.DataFrame({"speed_rpm": [200.0, 300.0, 790.0, 400.0], "torque_nm": [50.0, 60.0, 180.0, -20.0]})
    res = fit_efficiency_map(emap, trace_points=trace, trace_name="trace.csv")
    stats = res.extra["error_analysis"]["operating_points"]
    assert stats["n_total"] == 4 and stats["n_in_region"] == 3
    assert stats["n_outside_map"] == 1 and stats["n_points"] == 2
    assert stats["source"] == "trace.csv"


def test_deterministic(seed):
    a = fit_efficiency_map(map_from_samples(loss_model_map(seed, noise_pct=1.0), source="x"))
    b = fit_efficiency_map(map_from_samples(loss_model_map(seed, noise_pct=1.0), source="x"))
    assert a.summary() == b.summary()


def test_exactly_five_points_fit_without_standard_errors():
    n = np.array([100.0, 200, 300, 100, 300])
    t = np.array([10.0, 20, 30, 30, 10])
    res = fit_efficiency(n, t, np.array([80.0, 85, 84, 70, 82]))
    assert res and all(v is None for v in res.stderr.values())
    assert any("no degree of freedom" in w for w in res.warnings)


@pytest.mark.parametrize("scattered", [False, True])
def test_figure_has_three_labelled_panels(seed, scattered):
    import matplotlib.pyplot as plt

    from ecobench.report.efficiency import plot_efficiency

    frame = loss_model_map(seed).dropna()
    if scattered:
        frame = frame.assign(speed_rpm=frame.speed_rpm + np.random.default_rng(seed).uniform(-3, 3, len(frame)))
    emap = map_from_samples(frame, source="x")
    trace = pd.DataFrame({"speed_rpm": [200.0, 300.0], "torque_nm": [50.0, 60.0]})
    fig = plot_efficiency(emap, fit_efficiency_map(emap, trace_points=trace), trace_points=trace)
    panels = [ax for ax in fig.axes if ax.get_xlabel()]
    assert len(panels) == 3
    assert all(ax.get_xlabel() == "speed [rpm]" for ax in panels) and panels[0].get_ylabel() == "torque [Nm]"
    labels = {ax.get_ylabel() for ax in fig.axes}
    assert "efficiency [%]" in labels and "surface - map [percentage points]" in labels
    plt.close(fig)


def test_braking_points_are_reported_apart(seed):
    emap = map_from_samples(loss_model_map(seed, torque_min_nm=-185.0), source="x")
    trace = pd.DataFrame({"speed_rpm": [200.0, 300.0, 250.0, 350.0], "torque_nm": [50.0, 60.0, -40.0, -20.0]})
    stats = fit_efficiency_map(emap, trace_points=trace).extra["error_analysis"]["operating_points"]
    assert stats["n_points"] == 2 and stats["braking"]["n_points"] == 2
    res = fit_efficiency_map(emap)
    # braking compares the |T| model with the generating map
    gen_map = emap.interpolate(np.array([250.0]), np.array([-40.0]))[0]
    expected = model_pct(res, np.array([250.0, 350.0]), np.array([-40.0, -20.0]))
    data = np.array([gen_map, emap.interpolate(np.array([350.0]), np.array([-20.0]))[0]])
    assert stats["braking"]["rms_error_pct"] == pytest.approx(float(np.sqrt(np.mean((expected - data) ** 2))))


def test_gear_ratio_scales_motor_speed_and_torque():
    from ecobench.data.cycles import load_cycle

    veh = load_preset("forest-litio").vehicle
    hub = cycle_operating_points(load_cycle("ece-15"), veh)
    geared = cycle_operating_points(load_cycle("ece-15"), veh, gear_ratio=8.0)
    np.testing.assert_allclose(geared.speed_rpm, 8.0 * hub.speed_rpm)
    np.testing.assert_allclose(geared.torque_nm, hub.torque_nm / 8.0)
    np.testing.assert_allclose(geared.wheel_torque_nm, hub.torque_nm)
    # mechanical power is the same at the wheel and at the motor
    np.testing.assert_allclose(geared.torque_nm * geared.speed_rpm, hub.torque_nm * hub.speed_rpm)
    with pytest.raises(InputError, match="gear_ratio"):
        cycle_operating_points(load_cycle("ece-15"), veh, gear_ratio=0.0)


# --- self-checks of fits to tables ---------------------------------------------------------------

def _table_fit(tmp_path, eta_of, **options):
    """A hand-made tidy table on a 17 x 10 grid (not the project's map generator)."""
    from ecobench.data.efficiency_map import load_efficiency_map
    from ecobench.fit.efficiency import FitOptions, fit_efficiency_map

    n, t = np.meshgrid(np.linspace(50, 450, 17), np.linspace(5, 95, 10))
    path = tmp_path / "map.csv"
    pd.DataFrame({"speed_rpm": n.ravel(), "torque_nm": t.ravel(), "efficiency_pct": eta_of(n, t).ravel()}).to_csv(path, index=False)
    res = fit_efficiency_map(load_efficiency_map(path), FitOptions(**options))
    return {c.name for c in res.checks if not c.passed}


def test_shipped_tables_pass_every_check():
    from ecobench.data.efficiency_map import load_efficiency_map
    from ecobench.fit.efficiency import FitOptions, fit_efficiency_map

    root = Path(__file__).resolve().parents[2] / "datasets"
    for path in [*sorted((root / "motor_maps").glob("*.csv")), root / "bench" / "efficiency_map_grid.csv"]:
        for method in ("nonlinear", "centroid"):
            res = fit_efficiency_map(load_efficiency_map(path), FitOptions(method=method))
            assert res.passed, (path.name, method, res.failed_check)


@pytest.mark.parametrize("case, eta_of, failed", [
    ("plateau at 100 %", lambda n, t: np.minimum(100, 104 - 1e-4 * (n - 250) ** 2 - 2e-3 * (t - 50) ** 2), {"b0_pct_below_100"}),
    ("flat along speed", lambda n, t: 90 - 3e-3 * (t - 50) ** 2 + 0 * n, {"b1_per_rpm2_off_bound"}),
    ("peak speed far outside", lambda n, t: 95 - 3e-3 * (t - 50) ** 2 - 2e-6 * (n - 2000) ** 2, {"speed_center_rpm_off_bound"}),
    ("peak torque far outside", lambda n, t: 95 - 1e-4 * (t - 400) ** 2 - 1e-4 * (n - 250) ** 2, {"torque_center_nm_off_bound"}),
    ("a valley, not an island", lambda n, t: 70 + 1e-4 * (n - 250) ** 2 + 2e-3 * (t - 50) ** 2,
     {"b1_per_rpm2_off_bound", "b2_per_nm2_off_bound", "r_squared_positive"}),
])
def test_tables_the_paraboloid_cannot_vouch_for(tmp_path, case, eta_of, failed):
    assert _table_fit(tmp_path, eta_of) == failed


def test_flat_torque_fails_on_the_centroid_method_too(tmp_path):
    assert "b2_per_nm2_off_bound" in _table_fit(tmp_path, lambda n, t: 90 - 1e-4 * (n - 250) ** 2 + 0 * t, method="centroid")
