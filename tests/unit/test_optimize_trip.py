"""Whole-trip open-loop optimisation (Table 4.6 cost functions) on a short real cycle."""

from __future__ import annotations

import pytest

from ecobench.errors import InputError
from ecobench.params import load_preset
from ecobench.sim.optimize import CostWeights, optimize_trip
from ecobench.steps.optimize_trip import DEFAULT_Q1


@pytest.fixture(scope="module")
def results():
    params = load_preset("forest-litio")
    out = {cost: optimize_trip(params, "ece-15", cost) for cost in ("J0", "J1", "J3")}
    out["losses"] = optimize_trip(params, "ece-15", "losses", weights=CostWeights(q1=DEFAULT_Q1["losses"]))
    return out


def test_tracking_cost_tracks_the_reference(results):
    s = results["J0"].summary()
    assert s["solver"]["status"] == "Solve_Succeeded"
    assert s["rms_tracking_error_mps"] < 0.1
    assert s["distance_km"] == pytest.approx(0.994, abs=0.01)


def test_efficiency_costs_raise_motor_efficiency(results):
    eta = {c: r.summary()["mean_motor_efficiency_pct"] for c, r in results.items()}
    assert eta["J1"] > eta["J0"] + 1.0
    assert eta["J3"] > eta["J0"]


def test_energy_balance_of_the_plant_replay(results):
    r = results["J0"]
    parts = sum(r.losses_ws[k] for k in ("traction", "motor", "inverter", "battery"))
    assert parts == pytest.approx(r.energy_ws, rel=1e-3)
    assert r.autonomy_km == pytest.approx(r.usable_energy_ws / r.xi_ws_per_m / 1000)


def test_unknown_cost_is_refused():
    with pytest.raises(InputError, match="unknown cost 'J9'"):
        optimize_trip(load_preset("forest-litio"), "ece-15", "J9")


def test_losses_cost_buys_autonomy_at_a_modest_travel_time(results):
    """The eco trip (docs/method.md §9): +10 % autonomy over pure tracking within 1.3x its travel time
    and at least 95 % of its pace (measured on ece-15: +11.1 % at 1.17x)."""
    j0, eco = results["J0"].summary(), results["losses"].summary()
    assert eco["solver"]["status"] == "Solve_Succeeded"
    assert eco["autonomy_km"] >= 1.10 * j0["autonomy_km"]
    assert eco["travel_time_h"] <= 1.3 * j0["travel_time_h"]
    assert eco["mean_speed_mps"] >= 0.95 * j0["mean_speed_mps"] * (1 - 5e-3)   # the plant replay, not the plan
    assert eco["thesis"]["autonomy_km"] is None   # not a Table 4.6 cost


def test_optimize_step_defaults_the_losses_weight():
    from ecobench.steps.optimize_trip import OptimizeInputs, run

    with pytest.raises(InputError, match="`cost` J9"):
        run(OptimizeInputs(cost="J9"))
    with pytest.raises(InputError, match="`q1` -1"):
        run(OptimizeInputs(cost="losses", q1=-1.0))
