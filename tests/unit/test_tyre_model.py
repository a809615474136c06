"""Tyre forces and the lateral motorcycle model: physical contracts and vectorisation."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.models.lateral import (
    DriveSeries, LateralVehicle, LinearTyres, MagicFormulaTyre, MagicFormulaTyres, State, simulate_response,
)
from ecobench.models.tyre import cornering_stiffness_n_per_rad, linear_fy, magic_formula_fy, peak_slip_rad
from ecobench.params.presets import load_preset


@pytest.fixture
def vehicle() -> LateralVehicle:
    return LateralVehicle.from_params(load_preset("lateral-study"))


def test_magic_formula_slope_at_zero_is_bcd():
    b, c, mu, e, fz = 12.0, 1.4, 1.05, 0.3, 1500.0
    h = 1e-7
    slope = (magic_formula_fy(h, fz, b, c, mu, e) - magic_formula_fy(-h, fz, b, c, mu, e)) / (2 * h)
    assert slope == pytest.approx(float(cornering_stiffness_n_per_rad(fz, b, c, mu)), rel=1e-6)


def test_magic_formula_is_odd_and_peaks_at_d():
    b, c, mu, e, fz = 10.0, 1.5, 1.1, -0.5, 1000.0
    a = np.linspace(-0.5, 0.5, 101)
    f = magic_formula_fy(a, fz, b, c, mu, e)
    np.testing.assert_allclose(f, -f[::-1], atol=1e-9)
    ap = peak_slip_rad(b, c, e)
    assert float(magic_formula_fy(ap, fz, b, c, mu, e)) == pytest.approx(mu * fz, rel=1e-9)
    assert np.max(np.abs(f)) <= mu * fz * (1 + 1e-12)


def test_camber_term_is_linear_in_load_and_camber():
    f0 = magic_formula_fy(0.0, 800.0, 10, 1.3, 1.0, 0.0, 0.5, 0.2)
    assert float(f0) == pytest.approx(0.5 * 800.0 * 0.2)
    assert float(linear_fy(0.02, 0.1, 14900.0, 927.0)) == pytest.approx(14900 * 0.02 + 92.7)


def _series(n: int, dt: float, vx: float, steer: float, roll: float = 0.0, torque=None) -> DriveSeries:
    t = np.arange(n) * dt
    z = np.zeros(n)
    return DriveSeries(t, z + steer, z + roll, z, z, None if torque is None else z + torque, z + vx)


def test_steady_yaw_rate_matches_bicycle_understeer_formula(vehicle):
    """Constant speed and steering, no camber: r = vx delta cos(eps) / (L + K vx^2)."""
    cf, cr, vx, delta = 30000.0, 40000.0, 10.0, 0.02
    res = simulate_response(vehicle, LinearTyres(np.array([cf]), cr, 0.0, 0.0), _series(201, 0.05, vx, delta), State.initial(1, vx))
    m, lf, lr, L = vehicle.mass_kg, vehicle.lf_m, vehicle.lr_m, vehicle.wheelbase_m
    k_us = m / L * (lr / cf - lf / cr)
    expected = vx * delta * np.cos(vehicle.caster_rad) / (L + k_us * vx**2)
    assert res.yaw_rate_radps[-1, 0] == pytest.approx(expected, rel=1e-6)
    # yaw angle is the trapezoidal integral of the yaw rate (one step per sample here)
    one = simulate_response(vehicle, LinearTyres(np.array([cf]), cr, 0.0, 0.0), _series(201, 0.05, vx, delta), State.initial(1, vx), max_step_s=0.05)
    assert one.yaw_rad[-1, 0] == pytest.approx(np.trapezoid(one.yaw_rate_radps[:, 0], one.time_s), rel=1e-9)


def test_vectorised_equals_one_at_a_time(vehicle):
    series = _series(101, 0.05, 8.0, 0.03, roll=0.2, torque=20.0)
    cf1 = np.array([10000.0, 30000.0, 60000.0])
    together = simulate_response(vehicle, LinearTyres(cf1, 27296.0, 927.0, 1527.0), series, State.initial(3, 8.0))
    for i, c in enumerate(cf1):
        alone = simulate_response(vehicle, LinearTyres(np.array([c]), 27296.0, 927.0, 1527.0), series, State.initial(1, 8.0))
        np.testing.assert_allclose(together.yaw_rad[:, i], alone.yaw_rad[:, 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(together.vx_mps[:, i], alone.vx_mps[:, 0], rtol=1e-12)


def test_fast_linear_path_equals_generic_step(vehicle):
    """The specialised linear integrator and the generic one (used for magic-formula tyres) agree."""
    series = _series(61, 0.05, 9.0, 0.01, roll=0.1, torque=15.0)
    lin = LinearTyres(np.array([20000.0]), 30000.0, 900.0, 1500.0)
    fast = simulate_response(vehicle, lin, series, State.initial(1, 9.0))

    class Wrapped:  # not a LinearTyres instance: takes the generic path with identical forces
        def forces(self, *args):
            return lin.forces(*args)

    slow = simulate_response(vehicle, Wrapped(), series, State.initial(1, 9.0))
    np.testing.assert_allclose(fast.vy_mps, slow.vy_mps, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.yaw_rad, slow.yaw_rad, rtol=1e-9, atol=1e-12)


def test_magic_formula_model_matches_linear_at_small_slip(vehicle):
    front = MagicFormulaTyre(b=15.0, c=1.3, mu=1.1, e=0.2, camber_per_n=0.5)
    rear = MagicFormulaTyre(b=30.0, c=1.4, mu=1.0, e=0.1, camber_per_n=1.2)
    fzf, fzr = vehicle.static_loads_n()
    lin = LinearTyres(np.array([front.b * front.c * front.mu * fzf]), rear.b * rear.c * rear.mu * fzr, front.camber_per_n * fzf, rear.camber_per_n * fzr)
    series = _series(81, 0.05, 10.0, 0.002, roll=0.0)
    a = simulate_response(vehicle, MagicFormulaTyres(front, rear), series, State.initial(1, 10.0), max_step_s=0.005)
    b = simulate_response(vehicle, lin, series, State.initial(1, 10.0), max_step_s=0.005)
    assert a.yaw_rate_radps[-1, 0] == pytest.approx(b.yaw_rate_radps[-1, 0], rel=2e-3)


def test_unstable_values_are_flagged_and_stay_finite(vehicle):
    """Oversteer above the critical speed diverges: flagged, never NaN or overflowing."""
    series = _series(401, 0.05, 20.0, 0.01)
    res = simulate_response(vehicle, LinearTyres(np.array([90000.0, 20000.0]), np.array([5000.0, 40000.0]), 0.0, 0.0), series, State.initial(2, 20.0))
    assert res.diverged.tolist() == [True, False]
    assert np.isfinite(res.yaw_rad).all() and np.isfinite(res.vy_mps).all()


def test_torque_balancing_resistance_holds_speed(vehicle):
    vx = 12.0
    resist = (vehicle.rolling_mu0 + vehicle.rolling_mu1_s2_per_m2 * vx**2) * vehicle.mass_kg * vehicle.gravity_mps2 \
        + 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2 * vx**2
    res = simulate_response(vehicle, LinearTyres(np.array([14900.0]), 27296.0, 927.0, 1527.0),
                            _series(101, 0.05, vx, 0.0, torque=resist * vehicle.wheel_radius_m), State.initial(1, vx))
    np.testing.assert_allclose(res.vx_mps[:, 0], vx, rtol=1e-9)
    np.testing.assert_allclose(res.yaw_rad[:, 0], 0.0, atol=1e-12)


def test_static_loads_sum_to_weight(vehicle):
    f, r = vehicle.static_loads_n()
    assert f + r == pytest.approx(234.36 * 9.81)
    assert f / r == pytest.approx(0.81 / 0.56)


def test_refine_keeps_samples_and_bounds_the_step():
    s = _series(11, 0.05, 5.0, 0.01)
    fine, idx = s.refine(0.02)
    np.testing.assert_allclose(fine.time_s[idx], s.time_s)
    assert np.max(np.diff(fine.time_s)) <= 0.02 + 1e-12
