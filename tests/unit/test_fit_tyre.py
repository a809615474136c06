"""Magic-formula fit and the linear-coefficient sensitivity sweep: recover known truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate
from ecobench.data.force_slip import ForceSlip, load_force_slip
from ecobench.data.reference_run import load_reference
from ecobench.fit.magic_formula import fit_pacejka, tyre_section
from ecobench.fit.tyre_sensitivity import (TABLE_3_9, parse_coefficient_range, sensitivity_sweep, simulate_errors,
                                           tuned_tyre_section)
from ecobench.ranges import grid_values
from ecobench.models.lateral import LateralVehicle, LinearTyres
from ecobench.models.tyre import magic_formula_fy
from ecobench.params.presets import load_preset
from ecobench.params.presets.lateral_study import A_PRIORI
from ecobench.synth.tyre import TRUE_FRONT, TRUE_REAR, force_slip_data

DATASETS = Path(__file__).resolve().parents[2] / "datasets" / "tyre"
FRONT_LOADS = (700.0, 1000.0, 1360.0, 1700.0)
REAR_LOADS = (500.0, 700.0, 940.0, 1200.0)


def _points(frame: pd.DataFrame) -> ForceSlip:
    return ForceSlip(*(frame[c].to_numpy() for c in ("slip_angle_rad", "camber_rad", "fz_n", "fy_n")))


@pytest.fixture(scope="module")
def vehicle() -> LateralVehicle:
    return LateralVehicle.from_params(load_preset("lateral-study"))


@pytest.mark.parametrize("offset", [0, 1, 2])
@pytest.mark.parametrize("tyre,loads", [(TRUE_FRONT, FRONT_LOADS), (TRUE_REAR, REAR_LOADS)])
def test_pacejka_recovers_bcd_and_curve(seed, offset, tyre, loads):
    """Issue figure: B*C*D within 2 %, the force curve within 1 % of D (RMS), noise 2 % of D."""
    fz0 = float(np.mean(loads))
    res = fit_pacejka(_points(force_slip_data(seed + offset, tyre=tyre, loads_n=loads)), fz0)
    v = res.values
    assert v["cornering_stiffness_n_per_rad"] == pytest.approx(tyre.b * tyre.c * tyre.mu * fz0, rel=0.02)
    alpha = np.linspace(-0.25, 0.25, 201)
    for fz in loads:
        for gamma in (0.0, 0.15, 0.3):
            fit = magic_formula_fy(alpha, fz, v["b"], v["c"], v["mu"], v["e"], v["camber_per_n"], gamma)
            true = tyre.force_and_slopes(alpha, gamma, fz)[0]
            assert np.sqrt(np.mean((fit - true) ** 2)) < 0.01 * tyre.mu * fz
    assert v["camber_stiffness_n_per_rad"] == pytest.approx(tyre.camber_per_n * fz0, rel=0.05)
    assert v["mu"] == pytest.approx(tyre.mu, rel=0.02)


def test_pacejka_per_load_table_and_linear_coefficients(seed):
    res = fit_pacejka(_points(force_slip_data(seed, loads_n=FRONT_LOADS)), 1359.3)
    rows = res.extra["per_load"]
    assert [round(r["fz_n"]) for r in rows] == [700, 1000, 1360, 1700]
    for r in rows:
        true = TRUE_FRONT.b * TRUE_FRONT.c * TRUE_FRONT.mu * r["fz_n"]
        assert r["cornering_stiffness_global_n_per_rad"] == pytest.approx(true, rel=0.02)
        assert r["cornering_stiffness_n_per_rad"] == pytest.approx(true, rel=0.05)
    # the truth linearises to Table 3.10 at the front static load
    assert res.values["cornering_stiffness_n_per_rad"] == pytest.approx(37700, rel=0.02)
    assert res.values["camber_stiffness_n_per_rad"] == pytest.approx(600, rel=0.05)
    json.dumps(res.summary(), allow_nan=False)
    assert res.correlation.shape == (5, 5)


def test_no_camber_fixes_camber_and_warns(seed):
    pts = force_slip_data(seed, cambers_rad=(0.0,))
    res = fit_pacejka(_points(pts), 1000.0)
    assert res.values["camber_per_n"] == 0.0
    assert res.quality["camber_identified"] is False
    assert any("camber" in w for w in res.warnings)


def test_default_nominal_load_is_median_with_warning(seed):
    res = fit_pacejka(_points(force_slip_data(seed)))
    assert res.values["nominal_load_n"] == pytest.approx(1200.0)
    assert any("median" in w for w in res.warnings)


def test_constant_slip_is_a_failed_estimate():
    d = ForceSlip(np.zeros(10), np.zeros(10), np.full(10, 1000.0), np.ones(10))
    res = fit_pacejka(d, 1000.0)
    assert isinstance(res, FailedEstimate) and not res
    with pytest.raises(InputError):
        res.raise_for_failure("x.csv")


def test_load_force_slip_degrees_and_bad_loads(tmp_path, seed):
    pts = force_slip_data(seed)
    good = tmp_path / "good.csv"
    pts.to_csv(good, index=False)
    d = load_force_slip(good)
    assert d.alpha_rad.size == len(pts)
    deg = pts.assign(slip_angle_rad=np.degrees(pts.slip_angle_rad))
    deg.to_csv(tmp_path / "deg.csv", index=False)
    with pytest.raises(InputError, match="looks like degrees"):
        load_force_slip(tmp_path / "deg.csv")
    # a _deg column is converted
    pts.assign(slip_angle_deg=np.degrees(pts.slip_angle_rad)).drop(columns="slip_angle_rad").to_csv(tmp_path / "d2.csv", index=False)
    np.testing.assert_allclose(load_force_slip(tmp_path / "d2.csv").alpha_rad, d.alpha_rad)
    for bad in (0.0, -50.0):
        frame = pts.copy()
        frame.loc[3, "fz_n"] = bad
        frame.to_csv(tmp_path / "fz.csv", index=False)
        with pytest.raises(InputError, match=r"fz_n' row 5.*expected > 0"):
            load_force_slip(tmp_path / "fz.csv")


def test_tyre_section_keeps_other_axle(seed):
    res = fit_pacejka(_points(force_slip_data(seed)), 1359.3)
    sec = tyre_section(res, "front", None, A_PRIORI)
    assert sec["rear_cornering_n_per_rad"] == A_PRIORI["cr1"] and sec["rear_camber_n_per_rad"] == A_PRIORI["cr2"]
    assert "a priori" in sec["sources"]["rear_cornering_n_per_rad"]
    assert sec["pacejka_front"]["axle"] == "front" and sec["pacejka"] == sec["pacejka_front"]
    existing = {"front_cornering_n_per_rad": 1.0, "rear_cornering_n_per_rad": 2.0, "front_camber_n_per_rad": 3.0, "rear_camber_n_per_rad": 4.0}
    sec2 = tyre_section(res, "rear", existing, A_PRIORI)
    assert sec2["front_cornering_n_per_rad"] == 1.0 and sec2["front_camber_n_per_rad"] == 3.0
    assert sec2["rear_cornering_n_per_rad"] == res.values["cornering_stiffness_n_per_rad"]


# ----------------------------------------------------------------------------- sensitivity
def _short_reference(tmp_path: Path, name: str = "reference_variable", seconds: float = 40.0) -> Path:
    frame = pd.read_csv(DATASETS / f"{name}.csv")
    out = tmp_path / f"{name}_{int(seconds)}s.csv"
    frame[frame.time_s <= seconds].to_csv(out, index=False)
    return out


COARSE = {"cf1": (5000.0, 90000.0, 1000.0), "cr1": (5000.0, 90000.0, 1000.0), "cf2": (0.0, 10000.0, 100.0), "cr2": (0.0, 10000.0, 100.0)}


@pytest.mark.parametrize("name", ["reference_5mps", "reference_20mps", "reference_variable"])
def test_sweep_lowers_yaw_error_against_a_priori(vehicle, name, tmp_path):
    """Issue figure: on a reference made with known magic-formula tyres the sweep lowers the yaw error."""
    run = load_reference(_short_reference(tmp_path, name, seconds=60.0))
    res = sensitivity_sweep(vehicle, run, A_PRIORI, COARSE)
    apr, tun = res.extra["a_priori"], res.extra["tuned"]
    assert tun["yaw_error_pct"] < 0.7 * apr["yaw_error_pct"]
    assert tun["combined_error_pct"] <= apr["combined_error_pct"]
    assert res.quality["yaw_error_reduction_pct"] > 30.0
    assert res.quality["yaw_horizon_tuned_s"] >= res.quality["yaw_horizon_a_priori_s"]
    assert res.quality["n_simulations"] == 86 + 86 + 101 + 101


def test_sweep_table_is_consistent_with_curves_and_single_simulations(vehicle, tmp_path):
    run = load_reference(_short_reference(tmp_path))
    res = sensitivity_sweep(vehicle, run, A_PRIORI, COARSE)
    for row in res.extra["table"]:
        curve = res.curves[row["coefficient"]]
        vals = grid_values(*COARSE[row["coefficient"]])
        assert row["value"] == vals[row["iteration"] - 1]  # 1-based, like Table 3.10
        assert row["combined_error_pct"] == pytest.approx(float(np.min(curve["combined"])))
        # the vectorised sweep equals a one-off simulation of that set
        one = dict(A_PRIORI) | {row["coefficient"]: row["value"]}
        err, *_ = simulate_errors(vehicle, run, LinearTyres(*(np.array([one[c]]) for c in ("cf1", "cr1", "cf2", "cr2"))))
        assert err["yaw"][0] == pytest.approx(row["yaw_error_pct"], rel=1e-9)
    summary = res.summary()
    json.dumps(summary, allow_nan=False)
    assert "curves" not in summary
    assert set(res.values) == {"cf1", "cr1", "cf2", "cr2"}


def test_more_passes_never_worse(vehicle, tmp_path):
    run = load_reference(_short_reference(tmp_path, seconds=20.0))
    grid = {"cf1": (5000.0, 90000.0, 5000.0), "cr1": (5000.0, 90000.0, 5000.0), "cf2": (0.0, 5000.0, 250.0), "cr2": (0.0, 5000.0, 250.0)}
    one = sensitivity_sweep(vehicle, run, A_PRIORI, grid)
    three = sensitivity_sweep(vehicle, run, A_PRIORI, grid, passes=3)
    assert three.extra["tuned"]["combined_error_pct"] <= one.extra["tuned"]["combined_error_pct"] + 1e-12


def test_sweep_is_deterministic(vehicle, tmp_path):
    run = load_reference(_short_reference(tmp_path, seconds=10.0))
    grid = {"cf1": (10000.0, 50000.0, 5000.0)}
    assert sensitivity_sweep(vehicle, run, A_PRIORI, grid).summary() == sensitivity_sweep(vehicle, run, A_PRIORI, grid).summary()


def test_weights_change_the_objective(vehicle, tmp_path):
    run = load_reference(_short_reference(tmp_path, seconds=20.0))
    grid = {"cf1": (5000.0, 90000.0, 2000.0)}
    yaw_only = sensitivity_sweep(vehicle, run, A_PRIORI, grid, weights={"vx": 0.0, "vy": 0.0, "yaw": 1.0})
    row = yaw_only.extra["table"][0]
    assert row["combined_error_pct"] == pytest.approx(row["yaw_error_pct"])
    assert isinstance(sensitivity_sweep(vehicle, run, A_PRIORI, grid, weights={"vx": 0.0, "vy": 0.0, "yaw": 0.0}), FailedEstimate)


def test_table_3_9_grid_size():
    sizes = {k: grid_values(*v).size for k, v in TABLE_3_9.items()}
    assert sizes == {"cf1": 851, "cr1": 851, "cf2": 201, "cr2": 201}
    # Table 3.10 iterations of the thesis are 1-based indices into these grids
    assert grid_values(*TABLE_3_9["cf1"])[328 - 1] == 37700 and grid_values(*TABLE_3_9["cr2"])[27 - 1] == 1300


@pytest.mark.parametrize("text,msg", [
    ("cf1=9000:5000:100", "STOP 5000 is below START 9000"), ("cf1=5000:5000:100", "min 5000 >= max 5000"),
    ("cf1=5000:9000:0", "STEP 0 must be > 0"), ("cx1=1:2:1", "NAME one of"), ("cf1=a:b:c", "START:STOP:STEP"),
    ("cf2=-5:10:1", "must be >= 0"), ("cf1=0:1e9:1e-3", "at most 100000"),
])
def test_parse_range_refuses_bad_ranges(text, msg):
    with pytest.raises(InputError, match=msg):
        parse_coefficient_range(text)
    assert parse_coefficient_range("CR2 = 0:100:50".replace(" ", "")) == ("cr2", (0.0, 100.0, 50.0))


def test_load_reference_refuses_bad_runs(tmp_path):
    frame = pd.read_csv(DATASETS / "reference_10mps.csv").head(50)
    bad_time = frame.copy()
    bad_time.loc[10, "time_s"] = bad_time.loc[8, "time_s"]
    bad_time.to_csv(tmp_path / "t.csv", index=False)
    with pytest.raises(InputError, match="time_s' row 12: decreasing"):
        load_reference(tmp_path / "t.csv")
    zero = frame.copy()
    zero.loc[20, "vx_mps"] = 0.0
    zero.to_csv(tmp_path / "v.csv", index=False)
    with pytest.raises(InputError, match=r"vx_mps' row 22: speed 0; the lateral model divides by the speed"):
        load_reference(tmp_path / "v.csv")
    deg = frame.assign(roll_rad=np.degrees(frame.roll_rad) + 30)
    deg.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(InputError, match="roll_rad.*looks like degrees"):
        load_reference(tmp_path / "r.csv")


def test_reference_without_torque_prescribes_speed(vehicle, tmp_path):
    frame = pd.read_csv(DATASETS / "reference_variable.csv").head(200).drop(columns="torque_nm")
    frame.to_csv(tmp_path / "nt.csv", index=False)
    run = load_reference(tmp_path / "nt.csv")
    res = sensitivity_sweep(vehicle, run, A_PRIORI, {"cf1": (10000.0, 50000.0, 10000.0)})
    assert res.extra["a_priori"]["vx_error_pct"] == pytest.approx(0.0, abs=1e-9)
    assert any("torque_nm" in w for w in res.warnings)


def test_tuned_section_writes_all_four(vehicle, tmp_path):
    run = load_reference(_short_reference(tmp_path, seconds=10.0))
    res = sensitivity_sweep(vehicle, run, A_PRIORI, {"cf1": (10000.0, 50000.0, 10000.0)})
    sec = tuned_tyre_section(res, {"front_cornering_n_per_rad": 1.0, "pacejka": {"b": 1, "c": 1, "d_per_n": 1, "e": 0}})
    assert sec["front_cornering_n_per_rad"] == res.values["cf1"] and sec["rear_camber_n_per_rad"] == res.values["cr2"]
    assert sec["pacejka"]["b"] == 1


def test_lateral_study_preset_is_cited():
    p = load_preset("lateral-study")
    assert p.vehicle.mass_kg == 234.36 and p.vehicle.wheel_radius_m == 0.29 and p.vehicle.drag_coefficient == 0.52
    assert p.vehicle.air_density_kg_m3 == 1.167 and p.vehicle.frontal_area_m2 == 0.6
    assert (p.vehicle.rolling_mu0, p.vehicle.rolling_mu1_s2_per_m2) == (0.008, 7e-6)
    assert (p.lateral.lf_m, p.lateral.lr_m, p.lateral.yaw_inertia_kg_m2) == (0.56, 0.81, 14.0)
    assert np.degrees(p.lateral.caster_rad) == pytest.approx(27.72)
    t = p.tyre
    assert (t.front_cornering_n_per_rad, t.rear_cornering_n_per_rad, t.front_camber_n_per_rad, t.rear_camber_n_per_rad) == (14900, 27296, 927, 1527)
    for section in (p.vehicle, p.lateral, p.tyre):
        for key in section.model_fields_set - {"sources", "name", "provenance", "torque_min_nm", "speed_min_mps"}:
            assert key in section.sources, key


def test_reference_unit_variants_are_converted(tmp_path):
    frame = pd.read_csv(DATASETS / "reference_10mps.csv").head(40)
    si = load_reference_from(frame, tmp_path / "si.csv")
    other = frame.assign(vx_kmh=frame.vx_mps * 3.6, yaw_deg=np.degrees(frame.yaw_rad), steer_deg=np.degrees(frame.steer_rad),
                         roll_deg=np.degrees(frame.roll_rad), bank_deg=np.degrees(frame.bank_rad))
    other = other.drop(columns=["vx_mps", "yaw_rad", "steer_rad", "roll_rad", "bank_rad"])
    conv = load_reference_from(other, tmp_path / "units.csv")
    for name in ("vx_mps", "yaw_rad", "steer_rad", "roll_rad", "bank_rad", "grade_rad"):
        np.testing.assert_allclose(getattr(conv, name), getattr(si, name), rtol=1e-12, atol=1e-12)


def load_reference_from(frame: pd.DataFrame, path: Path):
    frame.to_csv(path, index=False)
    return load_reference(path)


def test_several_references_average_the_errors(vehicle, tmp_path):
    a = load_reference(_short_reference(tmp_path, "reference_5mps", seconds=10.0))
    b = load_reference(_short_reference(tmp_path, "reference_20mps", seconds=10.0))
    grid = {"cf1": (10000.0, 50000.0, 10000.0), "cr2": (500.0, 2000.0, 500.0)}
    both = sensitivity_sweep(vehicle, [a, b], A_PRIORI, grid)
    ra, rb = sensitivity_sweep(vehicle, a, A_PRIORI, grid), sensitivity_sweep(vehicle, b, A_PRIORI, grid)
    for name in grid:
        np.testing.assert_allclose(both.curves[name]["yaw"], 0.5 * (ra.curves[name]["yaw"] + rb.curves[name]["yaw"]), rtol=1e-12)
    assert both.extra["a_priori"]["yaw_error_pct"] == pytest.approx(0.5 * (ra.extra["a_priori"]["yaw_error_pct"] + rb.extra["a_priori"]["yaw_error_pct"]))
    assert both.extra["a_priori"]["yaw_horizon_s"] == min(ra.extra["a_priori"]["yaw_horizon_s"], rb.extra["a_priori"]["yaw_horizon_s"])
    assert [r["reference"] for r in both.extra["per_reference"]] == [a.where, b.where]
    assert both.quality["n_references"] == 2


# --- sign convention and self-checks of the magic-formula fit ----------------------------------

DATASETS = Path(__file__).resolve().parents[2] / "datasets" / "tyre"
REAL_TYRES = Path(__file__).resolve().parents[1] / "data" / "tyres"


def _named(result):
    return {c.name: c for c in result.checks}


@pytest.mark.parametrize("axle", ["front", "rear"])
@pytest.mark.parametrize("flip", ["force", "angles"])
def test_iso_sign_data_gives_the_same_stiffness(axle, flip):
    d = load_force_slip(DATASETS / f"force_slip_{axle}.csv")
    sae = fit_pacejka(d, 1359.3)
    iso_data = (ForceSlip(d.alpha_rad, d.gamma_rad, d.fz_n, -d.fy_n) if flip == "force"
                else ForceSlip(-d.alpha_rad, -d.gamma_rad, d.fz_n, d.fy_n))
    iso = fit_pacejka(iso_data, 1359.3)
    assert sae.extra["convention"] == "sae" and iso.extra["convention"] == "iso"
    assert iso.passed and sae.passed, (iso.failed_check, sae.failed_check)
    k_sae, k_iso = sae.values["cornering_stiffness_n_per_rad"], iso.values["cornering_stiffness_n_per_rad"]
    assert abs(k_iso / k_sae - 1) < 0.005
    assert fit_pacejka(iso_data, 1359.3, convention="iso").values["cornering_stiffness_n_per_rad"] == pytest.approx(k_iso, rel=1e-9)


@pytest.mark.parametrize("name", ["335_65R22_5_G275MSA_40psi.tir", "Generic_Pac02Tire.tir", "Polaris_Pac02Tire.tir"])
def test_iso_sign_samples_of_real_tyres(name):
    from ecobench.data.tir import force_slip_from_tir, read_tir_lateral

    lat = read_tir_lateral(REAL_TYRES / name)
    fz0 = lat.nominal_load_n
    t = force_slip_from_tir(lat, [f * fz0 for f in (0.5, 1.0, 1.5)], (0.0, 0.05))
    d = ForceSlip(*(t[c].to_numpy() for c in ("slip_angle_rad", "camber_rad", "fz_n", "fy_n")))
    # the file's own ISO-W axes: slip and inclination negated, the same force
    iso = ForceSlip(-d.alpha_rad, -d.gamma_rad, d.fz_n, d.fy_n)
    a, b = fit_pacejka(d, fz0), fit_pacejka(iso, fz0)
    assert a.passed and b.passed, (a.failed_check, b.failed_check)
    assert b.extra["convention"] == "iso"
    assert abs(b.values["cornering_stiffness_n_per_rad"] / a.values["cornering_stiffness_n_per_rad"] - 1) < 0.005


def test_iso_data_declared_sae_fails_the_sign_check_and_bounds():
    d = load_force_slip(DATASETS / "force_slip_front.csv")
    iso = ForceSlip(d.alpha_rad, d.gamma_rad, d.fz_n, -d.fy_n)
    res = fit_pacejka(iso, 1359.3, convention="sae")
    checks = _named(res)
    assert not res.passed
    assert not checks["sign_convention"].passed and "pass `convention` iso" in checks["sign_convention"].message
    for name in ("b_off_bound", "c_off_bound", "mu_off_bound", "r_squared"):
        assert not checks[name].passed, name


def test_unknown_convention_is_refused():
    d = load_force_slip(DATASETS / "force_slip_front.csv")
    with pytest.raises(InputError, match="`convention` left"):
        fit_pacejka(d, 1359.3, convention="left")


def test_force_the_magic_formula_cannot_follow_fails_quality_and_runs():
    # one load, a curve with a wobble of 30 % of the peak, three half-waves over the sweep (not a tyre)
    alpha = np.linspace(-0.25, 0.25, 81)
    fz = np.full(alpha.size, 1500.0)
    fy = magic_formula_fy(alpha, fz, 12.0, 1.4, 1.1, 0.2) + 0.3 * 1.1 * 1500 * np.sin(alpha / 0.25 * 3 * np.pi)
    res = fit_pacejka(ForceSlip(alpha, np.zeros_like(alpha), fz, fy), 1500.0)
    checks = _named(res)
    assert not checks["rms_vs_noise"].passed
    assert not checks["residual_runs"].passed


def test_camber_bound_is_checked():
    # camber thrust beyond the camber coefficient's search range (10 per radian)
    alpha = np.tile(np.linspace(-0.2, 0.2, 41), 2)
    gamma = np.repeat([0.0, 0.05], 41)
    fz = np.full(alpha.size, 1500.0)
    fy = magic_formula_fy(alpha, fz, 12.0, 1.4, 1.1, 0.2) + 40.0 * fz * gamma
    checks = _named(fit_pacejka(ForceSlip(alpha, gamma, fz, fy), 1500.0))
    assert not checks["camber_per_n_off_bound"].passed


def test_sensitivity_sign_checks():
    from ecobench.fit.tyre_sensitivity import sensitivity_checks

    apr = {"cf1": 14900.0, "cr1": 27296.0, "cf2": 927.0, "cr2": 800.0}
    assert all(c.passed for c in sensitivity_checks(apr))
    for name, bad in (("cf1", 0.0), ("cr1", -1.0), ("cf2", -5.0), ("cr2", -0.1)):
        failed = [c.name for c in sensitivity_checks(apr | {name: bad}) if not c.passed]
        assert failed == [f"{name}_positive" if name.endswith("1") else f"{name}_nonnegative"]


def test_shipped_reference_sweep_passes_its_checks(vehicle, tmp_path):
    run = load_reference(_short_reference(tmp_path, "reference_variable", seconds=40.0))
    res = sensitivity_sweep(vehicle, run, A_PRIORI, COARSE)
    assert res.passed, res.failed_check
