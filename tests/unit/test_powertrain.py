"""Loss chain (docs/method.md §2): motor power direction, inverter losses, Thevenin battery, OCV energy."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.models import powertrain as pt
from ecobench.models.efficiency import efficiency_pct
from ecobench.models.lookup import rds_on_ohm
from ecobench.params.presets import load_preset


@pytest.fixture
def pset():
    return load_preset("forest-litio")


def test_motor_efficiency_matches_the_vectorised_model(pset):
    speeds = np.linspace(0.0, 500.0, 9)
    torques = np.linspace(-220.0, 280.0, 9)
    ref = efficiency_pct(speeds, torques, pset.efficiency) / 100
    got = [pt.motor_efficiency(n, t, pset.efficiency) for n, t in zip(speeds, torques)]
    np.testing.assert_allclose(got, ref, rtol=1e-12)


@pytest.mark.parametrize("eta", [0.05, 0.5, 0.9579])
def test_generating_multiplies_and_motoring_divides(eta):
    """Never eq. 4.10's division in both cases: regeneration returns less than the wheel gives."""
    assert pt.motor_electrical_power_w(1000.0, eta) == pytest.approx(1000.0 / eta)
    regen = pt.motor_electrical_power_w(-1000.0, eta)
    assert regen == pytest.approx(-1000.0 * eta)
    assert -1000.0 < regen < 0.0


def test_inverter_losses_rise_with_current_and_temperature(pset):
    inv = pset.inverter
    assert pt.inverter_loss_w(0.0, 0.01, inv) == 0.0
    low, high = pt.inverter_loss_w(10.0, 0.01, inv), pt.inverter_loss_w(40.0, 0.01, inv)
    assert 0.0 < low < high
    hot = pt.inverter_loss_w(40.0, rds_on_ohm(inv, 80.0), inv)
    assert hot > high
    # conduction part is 2 R I^2 (two devices conduct), the rest is switching
    switching = inv.devices * (inv.switching_energy_on_j + inv.switching_energy_off_j) * inv.switching_frequency_hz / 3
    assert high - switching == pytest.approx(2 * 0.01 * 40.0 ** 2)
    # regeneration: diode drop and resistance
    regen = pt.inverter_loss_w(-40.0, 0.01, inv)
    diode = 2 * (inv.diode_voltage_v * 40 + inv.diode_resistance_ohm * 1600)
    assert regen == pytest.approx(diode + inv.devices * inv.switching_energy_on_j * inv.switching_frequency_hz / 3)


@pytest.mark.parametrize("power_w", [-3000.0, -50.0, 0.0, 10.0, 2500.0])
def test_battery_current_delivers_the_terminal_power(power_w):
    open_v, r0 = 74.0, 0.35
    i, limited = pt.battery_current_a(power_w, open_v, r0)
    assert not limited
    assert (open_v - r0 * i) * i == pytest.approx(power_w, abs=1e-9)
    assert np.sign(i) == np.sign(power_w)


def test_battery_power_above_the_maximum_is_clipped():
    open_v, r0 = 74.0, 0.35
    p_max = open_v ** 2 / (4 * r0)
    i, limited = pt.battery_current_a(1.5 * p_max, open_v, r0)
    assert limited
    assert (open_v - r0 * i) * i == pytest.approx(p_max)


def test_rc_pair_settles_to_r1_times_current():
    u = 0.0
    decay = np.exp(-0.1 / (0.02 * 960.0))
    for _ in range(20000):
        u = pt.rc_update_v(u, 40.0, 0.02, decay)
    assert u == pytest.approx(0.8, rel=1e-9)


def test_ocv_energy_is_the_exact_integral(pset):
    b = pset.battery
    grid = np.linspace(0.13, 0.87, 200001)
    ocv = np.interp(grid, b.ocv_table.soc, b.ocv_table.volts)
    numeric = np.trapezoid(ocv, grid) * 45.0 * 3600
    assert pt.ocv_energy_ws(0.87, 0.13, b, 45.0) == pytest.approx(numeric, rel=1e-8)
    assert pt.ocv_energy_ws(0.2, 0.5, b, 45.0) == 0.0


def test_interp_scalar_holds_the_ends():
    assert pt.interp_scalar(-1.0, [0.0, 1.0], [2.0, 3.0]) == 2.0
    assert pt.interp_scalar(5.0, [0.0, 1.0], [2.0, 3.0]) == 3.0
    assert pt.interp_scalar(0.25, [0.0, 1.0], [2.0, 3.0]) == 2.25
