"""Temperatures, loss breakdown and the constant-efficiency plant in a closed-loop trip
(thesis §3.3.5, Tables 3.5-3.6; docs/method.md §2, §5).

Driven by the test-only speed follower of ``tests/unit/test_trip.py`` (no NMPC): the plant, not the
controller, is under test.
"""

from __future__ import annotations

import pytest

from ecobench.errors import InputError
from ecobench.params.presets import load_preset
from ecobench.sim.trip import TRACE_COLUMNS, TripConfig, run_trip
from tests.unit.test_trip import SpeedController


@pytest.fixture(scope="module")
def pset():
    return load_preset("forest-litio")


def trip(pset, **kw):
    cfg = TripConfig(**({"initial_soc": 0.05, "distance_km": 30.0, "beta2": 0.0, "noise": False,
                         "run_to_empty": True} | kw))
    return run_trip(pset, cfg, controller_factory=SpeedController)


@pytest.fixture(scope="module")
def trips(pset):
    return {name: trip(pset, **kw) for name, kw in {
        "cold": {"ambient_c": 0.0}, "warm": {"ambient_c": 25.0},
        "constant": {"ambient_c": 25.0, "plant_model": "constant-efficiency"}}.items()}


def test_trace_carries_cumulative_losses_that_end_at_the_summary(trips):
    r = trips["warm"]
    assert list(r.trace.columns) == TRACE_COLUMNS
    e = r.summary()["energy"]
    for name in ("inverter", "battery", "motor"):
        column = r.trace[f"{name}_loss_wh"]
        # the RC pair gives back what its capacitor held, so only the battery's column may dip
        assert column.is_monotonic_increasing or name == "battery"
        assert column.iloc[-1] == pytest.approx(e[f"{name}_loss_wh"], rel=1e-12)
        assert e[f"{name}_loss_pct"] == pytest.approx(100 * e[f"{name}_loss_wh"] / e["drawn_wh"], rel=1e-12)


def test_temperatures_leave_the_ambient_and_their_maxima_are_reported(trips):
    for name, ambient in (("cold", 0.0), ("warm", 25.0)):
        s = trips[name].summary()
        assert s["temperatures_c"]["battery_max"] > ambient + 0.05
        assert s["temperatures_c"]["inverter_max"] > s["temperatures_c"]["battery_max"]
        assert s["temperatures_c"]["battery_max"] == pytest.approx(trips[name].trace["temperature_battery_c"].max())


def test_a_cold_pack_loses_more_and_goes_less_far(trips):
    cold, warm = trips["cold"].summary(), trips["warm"].summary()
    assert cold["energy"]["battery_loss_pct"] > 1.5 * warm["energy"]["battery_loss_pct"]
    # MOSFETs conduct better cold (Table 3.4): a smaller inverter share
    assert cold["energy"]["inverter_loss_pct"] < warm["energy"]["inverter_loss_pct"]
    assert cold["obtained_km"] < 0.85 * warm["obtained_km"]


def test_constant_efficiency_trip_has_the_fixed_shares(trips):
    s = trips["constant"].summary()
    e = s["energy"]
    assert s["config"]["plant_model"] == "constant-efficiency"
    # the pack passes 0.90 both ways: 10 % of the chemical energy out, 1/9 of what came back in
    out_wh = e["drawn_wh"] + e["regen_battery_wh"]
    assert e["battery_loss_wh"] == pytest.approx(0.1 * out_wh + e["regen_battery_wh"] / 9.0, rel=1e-9)
    assert 9.0 < e["inverter_loss_pct"] < 11.0 and 15.0 < e["motor_loss_pct"] < 25.0
    assert s["temperatures_c"] == {"battery_max": 25.0, "inverter_max": 25.0}
    assert abs(e["balance_error_pct"]) < 1e-6


def test_unknown_plant_model_is_refused(pset):
    with pytest.raises(InputError, match="plant model 'ideal'"):
        trip(pset, plant_model="ideal")


def test_run_trip_step_takes_the_plant_model():
    from ecobench.steps.run_trip import TripInputs, run

    with pytest.raises(InputError, match="`plant_model` 'ideal'"):
        run(TripInputs(plant_model="ideal"))
