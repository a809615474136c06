"""Whole-trip open-loop optimal control (thesis §4.3.4-4.3.5, Table 4.6; docs/method.md §9).

One pass of a drive cycle is optimised at once with IPOPT through CasADi, by direct multiple
shooting on the controller's prediction model (:class:`ecobench.control.prediction_model.PredictionModel`,
one RK4 step per 1 s interval). The cost functions of Table 4.6, summed over the steps:

* ``J0`` = (v_ref - v)^2                       pure tracking
* ``J1`` = -eta                                efficiency only (no tracking: the speed is free)
* ``J2`` = -Q1 eta + Q3 dT^2                   efficiency with a smooth-torque penalty
* ``J3`` = -Q1 eta + Q2 (v_ref - v)^2          efficiency against tracking
* ``J4`` = -Q1 eta + Q2 (v_ref - v)^2 + Q3 |dT|  the thesis writes "Q3 dT"; a signed linear term is
  unbounded below, so ecobench uses a smoothed |dT| and says so

* ``losses`` = (v_ref - v)^2 + Q1 (P_loss Ts + de) / E_ref   tracking against the energy, in the
  form the shipped NMPC uses (:mod:`ecobench.control.nmpc`, docs/method.md §8-§9): ``P_loss`` the
  motor's losses ``P_batt - P_mech``, ``de`` the energy drawn over the step, ``E_ref`` one second of
  cruising at the efficiency-centre speed / ``ECONOMY_WEIGHT``; Q1 plays beta2's part; the pass
  must cover ``min_distance_fraction`` (95 %) of the reference's distance, so the pace stays within
  5 % of the rider's (without it a large Q1 buys range by crawling). Not a
  thesis cost: it is the eco trip a user asking for autonomy gets (J1-J4 reward the efficiency
  *value*, which on a fast profile buys speed, not range: docs/method.md §9).

``eta`` is the paraboloid efficiency in percent, ``dT`` the torque change between steps (Nm).
The optimum is then driven through the full :class:`~ecobench.sim.plant.Plant` (loss chain of
docs/method.md §2), with a light speed feedback that keeps the plant on the optimised speed profile, to
report energy and losses by component. Autonomy = usable energy / energy coefficient of that
pass; travel time = autonomy / mean speed (how Table 4.6 compares cost functions).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pandas as pd

from ecobench.control.prediction_model import PredictionModel
from ecobench.data.cycles import load_cycle
from ecobench.errors import FitFailed, InputError
from ecobench.jsonable import jsonable
from ecobench.params.schema import ParameterSet
from ecobench.sim.plant import Plant

COSTS = ("J0", "J1", "J2", "J3", "J4", "losses")
#: the thesis's cost functions (Table 4.6); ``losses`` is ecobench's
THESIS_COSTS = COSTS[:5]
#: Table 4.6 (one mixed trip, simulated motorcycle): autonomy km and travel time h per cost
THESIS_TABLE_4_6 = {
    "J0": (93.02, 11.8), "J1": (94.74, 5.3), "J2": (106.25, 5.9), "J3": (129.69, 7.6), "J4": (122.95, 6.7),
}
ABS_EPS_NM = 1.0
TRACKING_GAIN_NM_PER_MPS = 40.0  # plant replay: feedback that keeps the plant on the optimised profile


@dataclass(frozen=True)
class CostWeights:
    q1: float = 1.0
    q2: float = 1.0
    q3: float = 1e-3


@dataclass
class TripOptimum:
    """Result of :func:`optimize_trip`."""

    cost: str
    cycle: str
    weights: CostWeights
    trace: pd.DataFrame
    energy_ws: float
    distance_m: float
    losses_ws: dict
    usable_energy_ws: float
    solve_time_s: float
    iterations: int
    status: str
    extra: dict = field(default_factory=dict)

    @property
    def xi_ws_per_m(self) -> float:
        return self.energy_ws / self.distance_m

    @property
    def autonomy_km(self) -> float:
        return self.usable_energy_ws / self.xi_ws_per_m / 1000.0

    @property
    def mean_speed_mps(self) -> float:
        return self.distance_m / float(self.trace["time_s"].iloc[-1])

    def summary(self) -> dict:
        thesis = THESIS_TABLE_4_6.get(self.cost, (None, None))
        total = self.energy_ws
        return jsonable({
            "cost": self.cost, "cycle": self.cycle, "weights": self.weights.__dict__,
            "solver": {"name": "ipopt", "status": self.status, "iterations": self.iterations, "solve_time_s": self.solve_time_s},
            "distance_km": self.distance_m / 1000, "energy_wh": total / 3600, "xi_ws_per_m": self.xi_ws_per_m,
            "autonomy_km": self.autonomy_km, "mean_speed_mps": self.mean_speed_mps,
            "travel_time_h": self.autonomy_km * 1000 / self.mean_speed_mps / 3600,
            "mean_motor_efficiency_pct": float(self.trace["efficiency_pct"][self.trace["torque_nm"] > 0].mean()),
            "rms_tracking_error_mps": float(np.sqrt(np.mean((self.trace["speed_mps"] - self.trace["speed_ref_mps"]) ** 2))),
            "losses_wh": {k: v / 3600 for k, v in self.losses_ws.items()},
            "losses_pct_of_energy": {k: 100 * v / total for k, v in self.losses_ws.items() if k != "traction"},
            "thesis": {"autonomy_km": thesis[0], "travel_time_h": thesis[1], "table": "4.6"},
            **self.extra,
        })


def _stage_cost(cost: str, w: CostWeights, eta, v, v_ref, dT, energy=None):
    track = (v - v_ref) ** 2
    if cost == "losses":
        return track + w.q1 * energy
    if cost == "J0":
        return track
    if cost == "J1":
        return -eta
    if cost == "J2":
        return -w.q1 * eta + w.q3 * dT**2
    if cost == "J3":
        return -w.q1 * eta + w.q2 * track
    return -w.q1 * eta + w.q2 * track + w.q3 * ca.sqrt(dT**2 + ABS_EPS_NM**2)


def optimize_trip(
    params: ParameterSet,
    cycle: str = "wltc-class-1",
    cost: str = "J3",
    *,
    weights: CostWeights | None = None,
    initial_soc: float = 1.0,
    grade_pct: float = 0.0,
    max_iter: int = 3000,
    min_distance_fraction: float = 0.95,
) -> TripOptimum:
    """Optimise one pass of ``cycle`` under cost ``cost`` and evaluate it on the full plant.

    Raises
    ------
    InputError
        Unknown cost or cycle, parameter set without what the model and plant need.
    FitFailed
        IPOPT did not find a feasible optimum (the message gives its status).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> opt = optimize_trip(load_preset("forest-litio"), "ece-15", "J0")   # doctest: +SKIP
    >>> round(opt.summary()["rms_tracking_error_mps"], 2)                     # doctest: +SKIP
    0.05
    """
    if cost not in COSTS:
        raise InputError(f"unknown cost '{cost}'; expected one of: {', '.join(COSTS)}")
    w = weights or CostWeights()
    cyc = load_cycle(cycle).resample(1.0)
    model = PredictionModel(params, form="shipped")
    veh = model.veh
    n = len(cyc.time_s) - 1
    v_ref = cyc.speed_mps
    plant_probe = Plant(params, initial_soc=initial_soc, grade_pct=grade_pct)

    # --- variables -----------------------------------------------------------------------------
    opti = ca.Opti()
    x = opti.variable(3, n + 1)   # d, v, e
    u = opti.variable(1, n)       # wheel torque
    # --- dynamics (multiple shooting, one RK4 step per interval) -------------------------------
    step = model.step_function(1.0)
    opti.subject_to(x[:, 0] == ca.DM([0.0, float(v_ref[0]), 0.0]))
    for k in range(n):
        opti.subject_to(x[:, k + 1] == step(x[:, k], u[k], grade_pct))
    # --- constraints -----------------------------------------------------------------------------
    opti.subject_to(opti.bounded(veh.speed_min_mps, x[1, :], veh.speed_max_mps))
    opti.subject_to(opti.bounded(veh.torque_min_nm, u, veh.torque_max_nm))
    limit = model.torque_limit_nm(x[1, :n])
    if limit is not None:
        opti.subject_to(u <= limit)
    opti.subject_to(x[2, n] <= plant_probe.usable_energy_ws)
    if cost == "losses":
        # the eco trip keeps the rider's pace: at least this share of the reference's distance in
        # the cycle's time (without it a large Q1 buys range by crawling)
        opti.subject_to(x[0, n] >= min_distance_fraction * float(np.sum(0.5 * (v_ref[1:] + v_ref[:-1]))))
    # --- objective -------------------------------------------------------------------------------
    eta = model.efficiency_pct(x[1, :n], u)
    dT = ca.horzcat(ca.DM.zeros(1, 1), u[1:] - u[:-1])
    # the torque applied over interval k moves the speed to v_{k+1}: track v_{k+1} against v_ref,{k+1}
    energy = None
    if cost == "losses":
        loss_w = model.battery_power_w(x[1, :n], u) - model.mechanical_power_w(x[1, :n], u)
        energy = (loss_w * 1.0 + (x[2, 1:] - x[2, :n])) / _energy_scale_ws(model)
    stage = _stage_cost(cost, w, eta, x[1, 1:], ca.DM(v_ref[1:]).T, dT, energy)
    opti.minimize(ca.sum2(stage) / n)
    # --- initial guess: the reference itself, with the torque that tracks it -------------------
    acc = np.diff(v_ref)
    from ecobench.models.vehicle import wheel_torque_for_nm

    t_guess = np.clip(wheel_torque_for_nm(v_ref[:-1], acc, grade_pct, params.vehicle), veh.torque_min_nm, veh.torque_max_nm)
    opti.set_initial(x[1, :], v_ref)
    opti.set_initial(x[0, :], np.concatenate([[0.0], np.cumsum(v_ref[:-1])]))
    opti.set_initial(u, t_guess)
    # --- solve -----------------------------------------------------------------------------------
    opti.solver("ipopt", {"print_time": False, "error_on_fail": False},
                {"print_level": 0, "max_iter": max_iter, "tol": 1e-6, "sb": "yes", "mu_strategy": "adaptive"})
    start = time.perf_counter()
    sol = opti.solve()
    elapsed = time.perf_counter() - start
    stats = opti.stats()
    status = str(stats.get("return_status", ""))
    if not stats.get("success", False) and status not in ("Solved_To_Acceptable_Level",):
        raise FitFailed(f"optimize-trip {cost} on {cycle}: IPOPT did not converge ({status})")
    v_opt = np.asarray(sol.value(x[1, :])).ravel()
    t_opt = np.asarray(sol.value(u)).ravel()
    # --- post-processing: drive the optimum through the full plant --------------------------------
    plant = Plant(params, initial_soc=initial_soc, grade_pct=grade_pct)
    rows = []
    for k in range(n):
        s = plant.state
        cmd = t_opt[k] + TRACKING_GAIN_NM_PER_MPS * (v_opt[k] - s.speed_mps)
        s = plant.make_step(cmd, 1.0)
        rows.append((s.time_s, s.distance_m, s.speed_mps, v_opt[k + 1], v_ref[k + 1], s.torque_nm, s.battery_power_w,
                     s.soc, float(model_eta(params, s.speed_mps, s.torque_nm))))
    trace = pd.DataFrame(rows, columns=["time_s", "distance_m", "speed_mps", "speed_plan_mps", "speed_ref_mps",
                                        "torque_nm", "battery_power_w", "soc", "efficiency_pct"])
    st = plant.state
    return TripOptimum(cost, cyc.name, w, trace, st.energy_drawn_ws, st.distance_m, dict(st.energy_by_component_ws),
                       plant.usable_energy_ws, elapsed, int(stats.get("iter_count", -1)), status)


def _energy_scale_ws(model: PredictionModel) -> float:
    """E_ref of the shipped NMPC: one second of cruising at the efficiency-centre speed / ECONOMY_WEIGHT."""
    from ecobench.control.nmpc import ECONOMY_WEIGHT
    from ecobench.models.efficiency import RAD_S_PER_RPM

    v = ca.DM(max(model.eff.speed_center_rpm * RAD_S_PER_RPM * model.veh.wheel_radius_m, 1.0))
    torque = -float(model.acceleration_mps2(v, 0.0, 0.0)) * model.veh.mass_kg * model.veh.wheel_radius_m
    return max(float(model.battery_power_w(v, torque)), 1.0) / ECONOMY_WEIGHT


def model_eta(params: ParameterSet, speed_mps: float, torque_nm: float) -> float:
    """Clipped paraboloid efficiency (percent) at a wheel operating point."""
    from ecobench.models.efficiency import efficiency_pct, wheel_speed_to_rpm

    return float(efficiency_pct(wheel_speed_to_rpm(speed_mps, params.vehicle.wheel_radius_m), torque_nm, params.efficiency))
