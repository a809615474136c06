"""Longitudinal vehicle model (docs/method.md §1): signs, limits, inverse model, floats and arrays agree."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.models.vehicle import acceleration_mps2, grade_sin_cos, road_load_force_n, wheel_torque_for_nm
from ecobench.params.presets import load_preset


@pytest.fixture
def vehicle():
    return load_preset("forest-litio").vehicle


def test_at_rest_on_the_flat_only_rolling_resistance_acts(vehicle):
    expected = vehicle.rolling_mu0 * vehicle.mass_kg * vehicle.gravity_mps2
    assert road_load_force_n(0.0, 0.0, vehicle) == pytest.approx(expected, rel=1e-12)


def test_aero_force_grows_with_the_square_of_speed(vehicle):
    f0 = road_load_force_n(0.0, 0.0, vehicle)
    aero10 = road_load_force_n(10.0, 0.0, vehicle) - f0
    aero20 = road_load_force_n(20.0, 0.0, vehicle) - f0
    rolling_extra = vehicle.rolling_mu1_s2_per_m2 * vehicle.mass_kg * vehicle.gravity_mps2
    assert aero10 - 100 * rolling_extra == pytest.approx(0.5 * 0.96 * 0.40 * 0.94 * 100, rel=1e-9)
    assert (aero20 - 400 * rolling_extra) / (aero10 - 100 * rolling_extra) == pytest.approx(4.0, rel=1e-9)


def test_uphill_resists_and_downhill_pushes(vehicle):
    flat = road_load_force_n(5.0, 0.0, vehicle)
    assert road_load_force_n(5.0, 5.0, vehicle) > flat
    assert road_load_force_n(5.0, -10.0, vehicle) < 0.0
    s, c = grade_sin_cos(10.0)
    assert s * s + c * c == pytest.approx(1.0)
    assert s / c == pytest.approx(0.10)


def test_head_wind_adds_drag(vehicle):
    windy = vehicle.model_copy(update={"wind_speed_mps": 5.0, "wind_angle_rad": 0.0})
    assert road_load_force_n(10.0, 0.0, windy) > road_load_force_n(10.0, 0.0, vehicle)


def test_inverse_model_round_trips(vehicle):
    v = np.linspace(0.0, 25.0, 11)
    a = np.linspace(-1.5, 1.5, 11)
    g = np.linspace(-6.0, 6.0, 11)
    torque = wheel_torque_for_nm(v, a, g, vehicle)
    np.testing.assert_allclose(acceleration_mps2(v, torque, g, vehicle), a, atol=1e-12)


def test_floats_and_arrays_give_the_same_numbers(vehicle):
    v = np.array([0.0, 3.0, 17.0])
    g = np.array([0.0, 2.0, -4.0])
    arr = road_load_force_n(v, g, vehicle)
    for i in range(3):
        assert road_load_force_n(float(v[i]), float(g[i]), vehicle) == pytest.approx(arr[i], rel=1e-14)
