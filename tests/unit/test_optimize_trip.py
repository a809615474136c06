"""Whole-trip open-loop optimisation (Table 4.6 cost functions) on a short real cycle."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.errors import InputError
from ecobench.params import load_preset

from ecobench.sim.optimize import (ECO_Q1, FREE_STEP_BOUNDS_S, PACE_TOL, CostWeights, EcoTrip, eco_trip,
                                   optimize_trip)
from ecobench.sim.plant import Plant
from ecobench.steps.optimize_trip import DEFAULT_Q1


@pytest.fixture(scope="module")
def results():
    params = load_preset("forest-litio")
    out = {cost: optimize_trip(params, "ece-15", cost) for cost in ("J0", "J1", "J3")}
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


@pytest.fixture(scope="module")
def eco(results):
    return eco_trip(load_preset("forest-litio"), "ece-15", j0=results["J0"])


def test_eco_trip_meets_the_budget_and_the_budget_binds(eco, results):
    """The eco trip (docs/method.md §9): the most autonomy within 1.3x J0's travel time. The travel
    time is recomputed here from the two plant replays (time to drive the whole autonomy: autonomy
    / mean speed), not read from the search; the budget binds: a pass slower than the slowest
    share found within it breaks it."""
    assert eco.met and eco.best.status == "Solve_Succeeded"
    j0, best = results["J0"], eco.best
    time_ratio = (best.autonomy_km / (best.distance_m / best.trace["time_s"].iloc[-1])) / \
        (j0.autonomy_km / (j0.distance_m / j0.trace["time_s"].iloc[-1]))
    assert time_ratio <= 1.3
    assert time_ratio == pytest.approx(eco.summary()["eco"]["time_ratio"], rel=1e-9)
    assert best.autonomy_km >= 1.10 * j0.autonomy_km
    share = eco.summary()["eco"]["pace_share"]
    # the plant's pace follows the share asked (the constraint binds), to the replay's 1 %
    assert best.distance_m / j0.distance_m == pytest.approx(share, abs=0.01)
    within = [p for p in eco.passes if p[2] is not None and p[2] <= 1.3]
    assert best.autonomy_km == max(p[1] for p in within)
    boundary = min(p[0] for p in within)
    slower = optimize_trip(load_preset("forest-litio"), "ece-15", "losses", weights=CostWeights(q1=ECO_Q1),
                           min_distance_fraction=boundary - 2 * PACE_TOL)
    assert eco.ratios(slower)[1] > 1.3
    assert eco.summary()["thesis"]["autonomy_km"] is None   # not a Table 4.6 cost


def test_eco_trip_reports_an_unmet_budget(results):
    """No pace share keeps ece-15 within 0.3x J0's travel time (that would take 3x the pace)."""
    eco = eco_trip(load_preset("forest-litio"), "ece-15", max_time_ratio=0.3, j0=results["J0"])
    assert not eco.met and eco.best is None
    summary = eco.summary()["eco"]
    assert summary["lowest_time_ratio"] > 0.3 and summary["met"] is False
    assert all(p["time_ratio"] is None or p["time_ratio"] > 0.3 for p in summary["passes"])
    # a share IPOPT could not drive is listed, caps the search and is left out of the lowest ratio
    failed = EcoTrip(None, results["J0"], 1.3, [(1.0, None, None, "Maximum_Iterations_Exceeded")], 1.0).summary()["eco"]
    assert failed["met"] is False and failed["lowest_time_ratio"] is None and failed["pace_limit"] == 1.0


def test_cli_exits_1_with_one_line_when_the_budget_cannot_be_met(tmp_path, cli):
    trace = tmp_path / "trace.csv"
    code, stdout, stderr = cli("optimize-trip", "--cost", "losses", "--cycle", "ece-15", "--max-time-ratio", "0.3",
                               "--trace-out", trace)
    assert code == 1, stdout + stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "time_ratio" in lines[0] and "--max-time-ratio" in lines[0], stderr
    assert not trace.exists()   # nothing written for a budget not met
    assert "Traceback" not in stdout + stderr


def test_regeneration_credit_is_booked_against_the_energy(results):
    """J0's cost has no energy term, so the credit moves only the bookkeeping: with none, the pack's
    regenerated energy is added back to the energy drawn."""
    none = optimize_trip(load_preset("forest-litio"), "ece-15", "J0", regen_credit=0.0)
    full = results["J0"]
    assert none.regen_battery_ws == pytest.approx(full.regen_battery_ws, rel=1e-9) and full.regen_battery_ws > 0
    assert none.xi_ws_per_m == pytest.approx((full.energy_ws + full.regen_battery_ws) / full.distance_m, rel=1e-9)
    assert none.autonomy_km < full.autonomy_km
    with pytest.raises(InputError, match="regen_credit"):
        optimize_trip(load_preset("forest-litio"), "ece-15", "J0", regen_credit=1.5)


def test_low_speed_map_falls_to_the_floor_at_standstill():
    from ecobench.sim.optimize import _LowSpeedPlant

    params = load_preset("forest-litio")
    plant = _LowSpeedPlant(params, 30.0, initial_soc=1.0)
    floor = params.efficiency.floor_pct / 100
    assert plant._efficiency(0.0, 60.0) == pytest.approx(floor)
    base = Plant(params, initial_soc=1.0)._efficiency(30.0, 60.0)
    assert plant._efficiency(30.0, 60.0) == pytest.approx(floor + (base - floor) / np.sqrt(2))
    # the replay reads it (the plant steps through its methods): the same J0 costs more energy
    slow_map = optimize_trip(params, "ece-15", "J0", low_speed_knee_rpm=30.0)
    assert slow_map.extra["reading"]["low_speed_knee_rpm"] == 30.0
    assert slow_map.xi_ws_per_m > optimize_trip(params, "ece-15", "J0").xi_ws_per_m * 1.02


def test_free_final_time_covers_the_reference_distance(results):
    free = optimize_trip(load_preset("forest-litio"), "ece-15", "J1", final_time="free")
    step_s = free.extra["reading"]["step_s"]
    assert FREE_STEP_BOUNDS_S[0] <= step_s <= FREE_STEP_BOUNDS_S[1]
    assert free.distance_m >= 0.99 * results["J0"].distance_m
    assert free.trace["time_s"].iloc[-1] == pytest.approx(step_s * (len(free.trace)), rel=1e-6)
    with pytest.raises(InputError, match="losses cost keeps the cycle's time"):
        optimize_trip(load_preset("forest-litio"), "ece-15", "losses", final_time="free")


def test_optimize_step_defaults_the_losses_weight():
    from ecobench.steps.optimize_trip import OptimizeInputs, run

    with pytest.raises(InputError, match="`cost` J9"):
        run(OptimizeInputs(cost="J9"))
    with pytest.raises(InputError, match="`q1` -1"):
        run(OptimizeInputs(cost="losses", q1=-1.0))
    with pytest.raises(InputError, match="`max_time_ratio` -1"):
        run(OptimizeInputs(cost="losses", max_time_ratio=-1.0))
    assert DEFAULT_Q1["losses"] == ECO_Q1


# --- the conditioned set-up of the J0 and losses passes (docs/method.md §9) -----------------------

def test_tracking_guess_satisfies_the_model_dynamics():
    """Known truth: every state of the conditioned start is the model's own RK4 step from the one
    before under the guessed torque, so IPOPT starts dynamically feasible; the energy it draws is
    the integral of the model's battery power (not the zero the reference start left it at)."""
    from ecobench.control.prediction_model import PredictionModel
    from ecobench.data.cycles import load_cycle
    from ecobench.sim.optimize import _tracking_guess

    params = load_preset("forest-litio")
    model = PredictionModel(params, form="shipped")
    v_ref = load_cycle("ece-15").resample(1.0).speed_mps
    states, torques = _tracking_guess(model, v_ref, 0.0, params)
    step = model.step_function(1.0)
    for k in (0, 20, 60, 100, len(torques) - 1):
        assert np.asarray(step(states[:, k], torques[k], 0.0)).ravel() == pytest.approx(states[:, k + 1], abs=1e-9)
    assert np.sqrt(np.mean((states[1] - v_ref) ** 2)) < 0.1          # it follows the reference
    assert states[2, -1] > 1e4 and np.all(np.diff(states[0]) >= 0)    # energy drawn, distance monotone


def test_a_pass_started_from_its_own_plan_stays_there(results):
    """A warm start at an optimum (the ``plan`` a pass returns) is one: IPOPT ends on the same cost
    in fewer iterations than from the cycle's own start."""
    params = load_preset("forest-litio")
    cold = optimize_trip(params, "ece-15", "losses", weights=CostWeights(q1=ECO_Q1), min_distance_fraction=0.95)
    warm = optimize_trip(params, "ece-15", "losses", weights=CostWeights(q1=ECO_Q1), min_distance_fraction=0.95,
                         initial=cold.plan)
    assert warm.status == "Solve_Succeeded" and warm.iterations < cold.iterations
    assert warm.objective == pytest.approx(cold.objective, rel=1e-5)
    assert warm.autonomy_km == pytest.approx(cold.autonomy_km, rel=1e-3)
    states, torques = cold.plan
    with pytest.raises(InputError, match="initial guess"):
        optimize_trip(params, "ece-15", "J0", initial=(states[:, :-1], torques))
    with pytest.raises(InputError, match="initial guess"):
        optimize_trip(params, "ece-15", "J0", initial=(states, np.full_like(torques, np.nan)))


def test_j0_is_the_same_optimum_from_either_start(results):
    """J0 (tracking, a near-convex problem) does not depend on the start: conditioned or not, the
    same autonomy, the conditioned one in fewer iterations."""
    plain = optimize_trip(load_preset("forest-litio"), "ece-15", "J0", conditioned=False)
    assert results["J0"].autonomy_km == pytest.approx(plain.autonomy_km, rel=1e-4)
    assert results["J0"].iterations < plain.iterations


def test_efficiency_costs_keep_the_reference_start():
    """J1-J4 reward the efficiency value and are not convex: from the conditioned start IPOPT stops
    at a local optimum of higher cost (ece-15 J3), so Table 4.6's costs keep the reference start."""
    params = load_preset("forest-litio")
    default = optimize_trip(params, "ece-15", "J3")
    conditioned = optimize_trip(params, "ece-15", "J3", conditioned=True)
    assert default.status == conditioned.status == "Solve_Succeeded"
    assert default.objective < conditioned.objective - 0.1


@pytest.fixture(scope="module")
def wltc1():
    params = load_preset("forest-litio")
    j0 = optimize_trip(params, "wltc-class-1", "J0")
    return params, j0, eco_trip(params, "wltc-class-1", j0=j0)


def test_eco_trip_on_wltc_class_1_meets_the_budget(wltc1):
    """WLTC class 1: from the reference start the passes at shares 1.0-0.93 did not converge in 2000
    iterations and the search ended over the budget (1.36x); conditioned and warm-started, every pass
    converges, the search closes its bracket to PACE_TOL around the budget, and the eco trip gives
    more than +10 % autonomy within 1.3x J0's travel time (recomputed from the plant replays)."""
    _, j0, eco = wltc1
    assert eco.met and all(p[1] is not None for p in eco.passes) and eco.pace_limit is None
    best = eco.best
    time_ratio = (best.autonomy_km / best.mean_speed_mps) / (j0.autonomy_km / j0.mean_speed_mps)
    assert time_ratio <= 1.3 and best.autonomy_km >= 1.10 * j0.autonomy_km
    within = [p[0] for p in eco.passes if p[2] <= 1.3]
    over = [p[0] for p in eco.passes if p[2] > 1.3]
    assert over and min(within) - max(over) <= PACE_TOL   # the bracket [over, within] closed
    # the rider's pace is searched first, and no pass ends on anything but IPOPT's success
    assert eco.passes[0][0] == 1.0 and all(p[3] == "Solve_Succeeded" for p in eco.passes)


@pytest.mark.slow
def test_wltc_class_1_at_the_riders_pace_needs_the_conditioned_start(wltc1):
    """The cause measured (docs/method.md §9): the same losses pass (share 1.0) from the reference
    start, the energy guessed at zero and the states unscaled, does not reach feasibility in three
    times the iterations the conditioned pass needs (nor in the search's 2000: docs/method.md §9);
    conditioned it converges."""
    from ecobench.errors import FitFailed

    params, _, eco = wltc1
    limit = 600
    with pytest.raises(FitFailed, match="Maximum_Iterations_Exceeded"):
        optimize_trip(params, "wltc-class-1", "losses", weights=CostWeights(q1=ECO_Q1), min_distance_fraction=1.0,
                      max_iter=limit, conditioned=False)
    cold = optimize_trip(params, "wltc-class-1", "losses", weights=CostWeights(q1=ECO_Q1), min_distance_fraction=1.0,
                         max_iter=limit)
    assert cold.status == "Solve_Succeeded" and cold.iterations < limit / 3
