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

J0 and ``losses`` are solved conditioned (:data:`CONDITIONED_COSTS`): from the reference tracked
through the model, so the dynamics hold at the start, with the states scaled to order one; the eco
trip's search warm-starts each pass from the nearest share solved. J1-J4 keep the start and the
formulation Table 4.6 was measured with (docs/method.md §9).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pandas as pd

from ecobench.control.prediction_model import PredictionModel, vehicle_numbers
from ecobench.data.cycles import capped_profile, load_cycle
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
#: the share of the reference's distance a ``losses`` pass covers in the cycle's time when none is given
DEFAULT_MIN_DISTANCE_FRACTION = 0.95
#: readings of the final time (docs/method.md §9): the cycle's duration, or free with the reference's distance
FINAL_TIMES = ("fixed", "free")
#: free final time: bounds of the step length, so of one pass's duration over the cycle's (0.5x to 2x)
FREE_STEP_BOUNDS_S = (0.5, 2.0)
#: the eco trip's search over the pace share: the bracket it may use, and when it stops
PACE_BOUNDS = (0.5, 1.6)
PACE_TOL = 0.01
MAX_PACE_PASSES = 8
#: after the budget's share: how far, and how many times, the search steps up while autonomy grows
UP_STEP = 0.1
UP_PROBES = 3
#: IPOPT's iteration limit for a search pass: conditioned and warm-started, the passes on the fifteen
#: bundled cycles took 5-335 iterations (docs/method.md §9); one that does not converge by then
#: counts as a share the profile cannot be driven at
SEARCH_MAX_ITER = 2000
#: a pass covering more than its pace share plus this is not held by the pace constraint
BINDING_MARGIN = 0.005
#: the costs solved "conditioned" (docs/method.md §9): started from the reference tracked through the
#: model (every state from its own RK4 step, so the dynamics hold and the energy is not left at zero)
#: with the states scaled to order one. Without it IPOPT ran 2000 iterations without reaching
#: feasibility on the ``losses`` passes near the rider's pace (WLTC class 1, share 1.0). J1-J4 reward
#: the efficiency value and are not convex: from that start IPOPT stops at other, higher-cost local
#: optima (WLTC class 1 J3: cost -92.27 against -93.89), so they keep the start Table 4.6 was
#: measured from (the reference, energy at zero, unscaled)
CONDITIONED_COSTS = ("J0", "losses")
#: the energy weight of the eco trip's search: large enough that the pace share, not the weight,
#: sets the trade-off (docs/method.md §9: on ece-15 Q1 = 0.5 stops at 0.94 of the reference's
#: distance whatever share is asked, Q1 = 2 follows the share down to 0.80)
ECO_Q1 = 2.0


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
    #: chemical energy the pack took back over the pass (braking), Ws
    regen_battery_ws: float = 0.0
    #: share of ``regen_battery_ws`` credited in the energy coefficient (1 full, 0 none)
    regen_credit: float = 1.0
    #: the optimiser's own solution, (states 3 x n+1: d, v, e; torques n): a warm start for a
    #: neighbouring pass (``optimize_trip(initial=...)``)
    plan: tuple | None = field(default=None, repr=False)
    #: the optimiser's cost at its solution (the mean stage cost of the cost function)
    objective: float = float("nan")

    @property
    def xi_ws_per_m(self) -> float:
        """Energy per metre, the regenerated energy credited at ``regen_credit`` (docs/method.md §9)."""
        return (self.energy_ws + (1.0 - self.regen_credit) * self.regen_battery_ws) / self.distance_m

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
            "solver": {"name": "ipopt", "status": self.status, "iterations": self.iterations, "solve_time_s": self.solve_time_s,
                       "objective": self.objective},
            "distance_km": self.distance_m / 1000, "energy_wh": total / 3600, "xi_ws_per_m": self.xi_ws_per_m,
            "autonomy_km": self.autonomy_km, "mean_speed_mps": self.mean_speed_mps,
            "travel_time_h": self.autonomy_km * 1000 / self.mean_speed_mps / 3600,
            "mean_motor_efficiency_pct": float(self.trace["efficiency_pct"][self.trace["torque_nm"] > 0].mean()),
            "rms_tracking_error_mps": float(np.sqrt(np.mean((self.trace["speed_mps"] - self.trace["speed_ref_mps"]) ** 2))),
            "losses_wh": {k: v / 3600 for k, v in self.losses_ws.items()},
            "losses_pct_of_energy": {k: 100 * v / total for k, v in self.losses_ws.items() if k != "traction"},
            "regen_battery_wh": self.regen_battery_ws / 3600, "regen_credit": self.regen_credit,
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
    min_distance_fraction: float = DEFAULT_MIN_DISTANCE_FRACTION,
    final_time: str = "fixed",
    regen_credit: float = 1.0,
    low_speed_knee_rpm: float = 0.0,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    conditioned: bool | None = None,
) -> TripOptimum:
    """Optimise one pass of ``cycle`` under cost ``cost`` and evaluate it on the full plant.

    Parameters
    ----------
    params
        Parameter set with the vehicle, efficiency and plant sections.
    cycle
        Bundled cycle name or CSV.
    cost
        One of :data:`COSTS`.
    weights
        Q1-Q3 (:class:`CostWeights`).
    initial_soc, grade_pct
        Battery state for the autonomy figure; constant road grade.
    max_iter
        IPOPT's iteration limit.
    min_distance_fraction
        ``losses`` only: the share of the reference's distance the pass covers in the cycle's time
        (the pace share; above 1 the pass drives faster than the reference).
    final_time
        ``"fixed"``: the pass lasts the cycle's duration, the distance is free. ``"free"``: the
        pass covers exactly the reference's distance, its duration is free within
        :data:`FREE_STEP_BOUNDS_S` x the cycle's, the reference followed step by step (its clock
        stretched) and the cost integrated over the pass's own time (docs/method.md §9).
    regen_credit
        Share of the energy the pack takes back when braking that the energy coefficient (and the
        ``losses`` cost's energy term) credits: 1 at full value, 0.5 at a discount, 0 not at all.
    low_speed_knee_rpm
        0: the paraboloid as fitted (flat in speed: 87-92 % at standstill). Above 0: the motor map
        falls to its floor at standstill, ``eta = floor + (eta_paraboloid - floor) n / sqrt(n^2 +
        n_k^2)``, in the optimiser's model and in the plant alike (docs/method.md §9).
    initial
        A warm start, (states 3 x n+1: distance m, speed m/s, energy Ws; torques n Nm), e.g. the
        ``plan`` of a neighbouring pass on the same cycle. None: the cost's own start (``conditioned``).
    conditioned
        Start from the reference tracked through the model and scale the states to order one (None:
        for the costs in :data:`CONDITIONED_COSTS`); False: start from the reference itself, the
        energy at zero, unscaled (how Table 4.6's J1-J4 are solved).

    Raises
    ------
    InputError
        Unknown cost, cycle or reading; parameter set without what the model and plant need.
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
    if final_time not in FINAL_TIMES:
        raise InputError(f"unknown final time '{final_time}'; expected one of: {', '.join(FINAL_TIMES)}")
    if final_time == "free" and cost == "losses":
        raise InputError("the losses cost keeps the cycle's time (its pace share is what it searches over)")
    if not (np.isfinite(regen_credit) and 0.0 <= regen_credit <= 1.0):
        raise InputError(f"regen_credit {regen_credit:g}: must be in [0, 1]")
    if not (np.isfinite(low_speed_knee_rpm) and low_speed_knee_rpm >= 0.0):
        raise InputError(f"low_speed_knee_rpm {low_speed_knee_rpm:g}: must be >= 0")
    if not (np.isfinite(min_distance_fraction) and min_distance_fraction > 0.0):
        raise InputError(f"min_distance_fraction {min_distance_fraction:g}: must be > 0")
    w = weights or CostWeights()
    conditioned = cost in CONDITIONED_COSTS if conditioned is None else bool(conditioned)
    cyc = load_cycle(cycle).resample(1.0)
    model = _LowSpeedModel(params, low_speed_knee_rpm) if low_speed_knee_rpm > 0 else PredictionModel(params, form="shipped")
    veh = model.veh
    n = len(cyc.time_s) - 1
    # a reference above the top speed cannot be tracked: the rider's request is the top speed there
    cyc, _ = capped_profile(cyc, veh.speed_max_mps)
    v_ref = cyc.speed_mps
    ref_distance_m = float(np.sum(0.5 * (v_ref[1:] + v_ref[:-1])))
    plant_probe = Plant(params, initial_soc=initial_soc, grade_pct=grade_pct)

    # --- initial guess: the reference tracked through the model, so the dynamics hold at it ----
    if initial is not None:
        guess = _checked_initial(initial, n)
    elif conditioned:
        guess = _tracking_guess(model, v_ref, grade_pct, params)
    else:
        guess = _reference_guess(v_ref, grade_pct, params)
    # --- variables, scaled to order one (distance ~1e4 m and energy ~1e6 Ws beside speeds of ~10 m/s)
    scale = _state_scale(guess[0], ref_distance_m) if conditioned else np.ones(3)
    opti = ca.Opti()
    xs = opti.variable(3, n + 1)  # d, v, e over their scales
    x = ca.diag(ca.DM(scale)) @ xs if conditioned else xs
    u = opti.variable(1, n)       # wheel torque
    free = final_time == "free"
    h = opti.variable() if free else 1.0   # step length (s)
    # --- dynamics (multiple shooting, one RK4 step per interval, mapped over the pass) ----------
    step = _step_function(model) if free else model.step_function(1.0)
    opti.subject_to(xs[:, 0] == ca.DM([0.0, float(v_ref[0]), 0.0]) / ca.DM(scale))
    if conditioned:
        # one mapped call builds in a fraction of a Python loop's time, the same constraints in the same order
        nxt = step.map(n)(x[:, :n], u, grade_pct, h) if free else step.map(n)(x[:, :n], u, grade_pct)
        opti.subject_to(xs[:, 1:] == ca.diag(ca.DM(1.0 / scale)) @ nxt)
    else:
        # the loop Table 4.6's J1-J4 were measured with: their non-convex optima follow the solver's
        # path, which the mapped form's different evaluation order moves (free-time J1 on ece-15: 1 %)
        for k in range(n):
            opti.subject_to(x[:, k + 1] == (step(x[:, k], u[k], grade_pct, h) if free else step(x[:, k], u[k], grade_pct)))
    # --- constraints -----------------------------------------------------------------------------
    opti.subject_to(opti.bounded(veh.speed_min_mps, x[1, :], veh.speed_max_mps))
    opti.subject_to(opti.bounded(veh.torque_min_nm, u, veh.torque_max_nm))
    limit = model.torque_limit_nm(x[1, :n])
    if limit is not None:
        opti.subject_to(u <= limit)
    opti.subject_to(x[2, n] <= plant_probe.usable_energy_ws)
    if free:
        opti.subject_to(opti.bounded(FREE_STEP_BOUNDS_S[0], h, FREE_STEP_BOUNDS_S[1]))
        # exactly the reference's distance: with ">=" J0 would be indifferent to any h >= 1
        opti.subject_to(x[0, n] == ref_distance_m)
    if cost == "losses":
        # the eco trip keeps a pace: at least this share of the reference's distance in the cycle's
        # time (without it a large Q1 buys range by crawling)
        opti.subject_to(x[0, n] >= min_distance_fraction * ref_distance_m)
    # --- objective -------------------------------------------------------------------------------
    eta = model.efficiency_pct(x[1, :n], u)
    dT = ca.horzcat(ca.DM.zeros(1, 1), u[1:] - u[:-1])
    # the torque applied over interval k moves the speed to v_{k+1}: track v_{k+1} against v_ref,{k+1}
    energy = None
    if cost == "losses":
        p_batt = model.battery_power_w(x[1, :n], u)
        loss_w = p_batt - model.mechanical_power_w(x[1, :n], u)
        # the energy drawn over each step, what the pack takes back credited at regen_credit
        de = x[2, 1:] - x[2, :n]
        if regen_credit < 1.0:
            de = de + (1.0 - regen_credit) * ca.fmax(-p_batt, 0.0) * 1.0
        energy = (loss_w * 1.0 + de) / _energy_scale_ws(model)
    stage = _stage_cost(cost, w, eta, x[1, 1:], ca.DM(v_ref[1:]).T, dT, energy)
    # fixed time: the mean over the pass; free time: the integral over the pass's own time, in
    # units of the cycle's duration (the same number when h = 1 s)
    opti.minimize(ca.sum2(stage) * h / n if free else ca.sum2(stage) / n)
    opti.set_initial(xs, guess[0] / scale[:, None])
    opti.set_initial(u, guess[1])
    if free:
        opti.set_initial(h, 1.0)
    # --- solve -----------------------------------------------------------------------------------
    opti.solver("ipopt", {"print_time": False, "error_on_fail": False},
                {"print_level": 0, "max_iter": max_iter, "tol": 1e-6, "sb": "yes", "mu_strategy": "adaptive"})
    start = time.perf_counter()
    try:
        sol = opti.solve()
    except RuntimeError as exc:   # CasADi raises on some failures even with error_on_fail off
        status = str(opti.stats().get("return_status", "")) or str(exc).splitlines()[-1]
        raise FitFailed(f"optimize-trip {cost} on {cycle}: IPOPT did not converge ({status})") from None
    elapsed = time.perf_counter() - start
    stats = opti.stats()
    status = str(stats.get("return_status", ""))
    if not stats.get("success", False) and status not in ("Solved_To_Acceptable_Level",):
        raise FitFailed(f"optimize-trip {cost} on {cycle}: IPOPT did not converge ({status})")
    x_opt = np.asarray(sol.value(x)).reshape(3, n + 1)
    v_opt = x_opt[1]
    t_opt = np.asarray(sol.value(u)).ravel()
    step_s = float(sol.value(h)) if free else 1.0
    # --- post-processing: drive the optimum through the full plant --------------------------------
    if low_speed_knee_rpm > 0:
        plant = _LowSpeedPlant(params, low_speed_knee_rpm, initial_soc=initial_soc, grade_pct=grade_pct)
    else:
        plant = Plant(params, initial_soc=initial_soc, grade_pct=grade_pct)
    if free:
        # the plant steps in whole substeps: the replay's step is h rounded to them
        step_s = max(1, round(step_s / plant.substep_s)) * plant.substep_s
    rows = []
    for k in range(n):
        s = plant.state
        cmd = t_opt[k] + TRACKING_GAIN_NM_PER_MPS * (v_opt[k] - s.speed_mps)
        s = plant.make_step(cmd, step_s)
        rows.append((s.time_s, s.distance_m, s.speed_mps, v_opt[k + 1], v_ref[k + 1], s.torque_nm, s.battery_power_w,
                     s.soc, float(model_eta(params, s.speed_mps, s.torque_nm, low_speed_knee_rpm))))
    trace = pd.DataFrame(rows, columns=["time_s", "distance_m", "speed_mps", "speed_plan_mps", "speed_ref_mps",
                                        "torque_nm", "battery_power_w", "soc", "efficiency_pct"])
    st = plant.state
    reading = {"final_time": final_time, "step_s": step_s, "regen_credit": regen_credit,
               "low_speed_knee_rpm": low_speed_knee_rpm}
    extra = {"reading": reading}
    if cost == "losses":
        extra["pace_share"] = min_distance_fraction
        # the share the plan covers: above the one asked, the pace constraint does not bind
        extra["covered_share"] = float(np.asarray(sol.value(x[0, n])).ravel()[0]) / ref_distance_m
    return TripOptimum(cost, cyc.name, w, trace, st.energy_drawn_ws, st.distance_m, dict(st.energy_by_component_ws),
                       plant.usable_energy_ws, elapsed, int(stats.get("iter_count", -1)), status, extra,
                       float(plant.regen_battery_ws), float(regen_credit), (x_opt, t_opt),
                       float(sol.value(opti.f)))


@dataclass
class EcoTrip:
    """Result of :func:`eco_trip`: the ``losses`` pass at the pace share found, J0's pass, every pass tried."""

    best: TripOptimum | None
    j0: TripOptimum
    max_time_ratio: float
    #: (pace share, autonomy km, travel time / J0's, IPOPT status) of every pass, in the order run
    passes: list
    #: the largest pace share the profile allowed (IPOPT found no pass above it), or None
    pace_limit: float | None = None

    @property
    def met(self) -> bool:
        return self.best is not None

    def ratios(self, opt: TripOptimum) -> tuple[float, float]:
        """(autonomy / J0's, travel time / J0's) of a pass (Table 4.6's travel time)."""
        a, t = opt.summary(), self.j0.summary()
        return a["autonomy_km"] / t["autonomy_km"], a["travel_time_h"] / t["travel_time_h"]

    def summary(self) -> dict:
        j0 = self.j0.summary()
        driven = [p for p in self.passes if p[2] is not None]
        lowest = min(driven, key=lambda p: p[2]) if driven else None
        eco = {"max_time_ratio": self.max_time_ratio, "met": self.met,
               "j0_autonomy_km": j0["autonomy_km"], "j0_travel_time_h": j0["travel_time_h"],
               "pace_limit": self.pace_limit,
               "passes": [{"pace_share": p, "autonomy_km": a, "time_ratio": r, "status": st} for p, a, r, st in self.passes],
               "lowest_time_ratio": None if lowest is None else lowest[2],
               "lowest_time_ratio_pace_share": None if lowest is None else lowest[0]}
        if self.best is None:
            return jsonable({"cost": "losses", "cycle": self.j0.cycle, "eco": eco})
        gain, ratio = self.ratios(self.best)
        eco.update({"pace_share": self.best.extra["pace_share"], "autonomy_vs_j0_pct": 100 * (gain - 1),
                    "time_ratio": ratio, "pace_vs_j0": self.best.mean_speed_mps / self.j0.mean_speed_mps})
        return jsonable({**self.best.summary(), "eco": eco})


def eco_trip(
    params: ParameterSet,
    cycle: str = "wltc-class-1",
    *,
    max_time_ratio: float = 1.3,
    weights: CostWeights | None = None,
    initial_soc: float = 1.0,
    grade_pct: float = 0.0,
    j0: TripOptimum | None = None,
    pace_bounds: tuple[float, float] = PACE_BOUNDS,
    tol: float = PACE_TOL,
    max_passes: int = MAX_PACE_PASSES,
    on_pass=None,
    warm_start: bool = True,
    **readings,
) -> EcoTrip:
    """The ``losses`` pass with the most autonomy whose travel time is at most ``max_time_ratio`` x J0's.

    The travel time of Table 4.6 is the time to drive the whole autonomy, so its ratio to J0's is
    the autonomy ratio over the pace ratio, and it falls as the pace share rises: the budget is met
    from one share up. The search over the pace share (the share of the reference's distance
    covered in the cycle's time, above 1 where the profile lets the pass drive faster than the
    reference) starts at the rider's pace (1.0), steps to ``p r / B`` (the share at which the ratio
    would be ``B`` if the autonomy did not move), then closes the bracket by a safeguarded secant
    to ``tol``. A lower share usually buys autonomy, but not always (on NYCC a faster pass sits
    nearer the motor's centre speed), so it then steps the share up by :data:`UP_STEP` while the
    autonomy grows (at most :data:`UP_PROBES` passes). Every point is one IPOPT pass
    (``on_pass(share, pass or None, time ratio)`` is called after each). A share IPOPT cannot
    drive (the profile's top speed and torque) caps
    the bracket. ``best`` is None when no pass within ``pace_bounds`` meets the budget.

    Raises
    ------
    InputError
        A budget that is not a positive finite number, bounds that do not hold 1.0.
    FitFailed
        J0's pass did not converge.

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> eco = eco_trip(load_preset("forest-litio"), "ece-15")                # doctest: +SKIP
    >>> eco.met, eco.summary()["eco"]["time_ratio"] <= 1.3                     # doctest: +SKIP
    (True, True)
    """
    if not (np.isfinite(max_time_ratio) and max_time_ratio > 0):
        raise InputError(f"max_time_ratio {max_time_ratio:g}: must be a positive number")
    lo_bound, hi_bound = pace_bounds
    if not 0 < lo_bound <= 1.0 <= hi_bound:
        raise InputError(f"pace bounds {pace_bounds}: must hold 1.0")
    w = weights or CostWeights(q1=ECO_Q1)
    common = {"initial_soc": initial_soc, "grade_pct": grade_pct, **readings}
    j0 = j0 or optimize_trip(params, cycle, "J0", **common)
    passes: list = []
    feasible: dict[float, tuple[TripOptimum, float]] = {}   # share -> (pass, time ratio)
    pace_limit = None
    binding: dict[float, bool] = {}

    def run(share: float):
        nonlocal pace_limit
        share = float(round(share, 6))
        if share in feasible:
            return feasible[share][1]
        if pace_limit is not None and share >= pace_limit:
            return None
        start = None
        if warm_start:
            # the nearest share's solution (J0's before any): the pass it starts from already
            # satisfies the dynamics and sits near the new optimum
            near = min(feasible, key=lambda s: abs(s - share), default=None)
            start = (feasible[near][0] if near is not None else j0).plan
        try:
            opt = optimize_trip(params, cycle, "losses", weights=w, min_distance_fraction=share,
                                max_iter=SEARCH_MAX_ITER, initial=start, **common)
        except FitFailed as exc:
            passes.append((share, None, None, str(exc).rsplit("(", 1)[-1].rstrip(")")))
            if on_pass is not None:
                on_pass(share, None, None)
            pace_limit = share if pace_limit is None else min(pace_limit, share)
            return None
        ratio = (opt.autonomy_km / j0.autonomy_km) * (j0.mean_speed_mps / opt.mean_speed_mps)
        passes.append((share, opt.autonomy_km, ratio, opt.status))
        if on_pass is not None:
            on_pass(share, opt, ratio)
        binding[share] = opt.extra["covered_share"] <= share + BINDING_MARGIN
        feasible[share] = (opt, ratio)
        return ratio

    budget = float(max_time_ratio)
    slow = fast = None     # (share, ratio): the fastest share over the budget, the slowest within it
    cap = hi_bound         # the shares IPOPT could not drive start here
    p, r = 1.0, run(1.0)
    for _ in range(3 * max_passes):   # a cached share adds no pass: bound the loop itself too
        if len(passes) >= max_passes:
            break
        if r is None:
            cap = min(cap, p)
        elif r <= budget:
            fast = (p, r) if fast is None or p < fast[0] else fast
        else:
            slow = (p, r) if slow is None or p > slow[0] else slow
        if fast is not None and slow is not None:
            width = fast[0] - slow[0]
            if width <= tol:
                break
            # secant on the ratio, kept a tenth of the bracket inside it so the bracket shrinks
            p = slow[0] + width * (slow[1] - budget) / (slow[1] - fast[1])
            p = min(max(p, slow[0] + 0.1 * width), fast[0] - 0.1 * width)
        elif fast is not None:
            if fast[0] <= lo_bound + 1e-9 or not binding[fast[0]]:
                break   # a slower share changes nothing once the pass covers more than it asks
            # the share at which the ratio would reach the budget if the autonomy stayed put; the
            # autonomy rises as the pace falls, so the ratio there is over the budget: a bracket
            p = max(min(fast[0] * fast[1] / budget, fast[0] - tol), lo_bound)
        elif slow is not None:
            if slow[0] >= cap - tol:
                break
            p = slow[0] * slow[1] / budget * (1 + tol)
            if p >= cap:
                p = 0.5 * (slow[0] + cap)
        else:                   # not even the rider's pace could be driven: try slower
            p = 0.5 * (p + lo_bound)
            if p <= lo_bound + tol:
                break
        r = run(p)
    def best_within():
        within = [(share, opt) for share, (opt, ratio) in feasible.items() if ratio <= budget]
        return max(within, key=lambda item: item[1].autonomy_km) if within else (None, None)

    # the autonomy need not fall as the pace rises (on NYCC a faster pass sits nearer the motor's
    # centre speed): every faster share is within the budget too, so climb while autonomy grows
    share, best = best_within()
    for _ in range(UP_PROBES):
        if best is None or share + UP_STEP >= cap - 1e-9:
            break
        r = run(share + UP_STEP)
        new_share, new_best = best_within()
        if r is None or new_best is best:
            break
        share, best = new_share, new_best
    return EcoTrip(best, j0, budget, passes, pace_limit)


def _tracking_guess(model: PredictionModel, v_ref: np.ndarray, grade_pct: float, params: ParameterSet):
    """States (3 x n+1) and torques (n) of the model driven to follow ``v_ref``: the torque that gives
    each step's acceleration plus a speed feedback, clipped to the bounds, every state from the model's
    own RK4 step (so the guess satisfies the dynamics, and the energy is not left at zero)."""
    from ecobench.models.vehicle import wheel_torque_for_nm

    veh = model.veh
    n = len(v_ref) - 1
    step = model.step_function(1.0)
    feed = wheel_torque_for_nm(v_ref[:-1], np.diff(v_ref), grade_pct, params.vehicle)
    x = np.zeros((3, n + 1))
    x[:, 0] = (0.0, float(v_ref[0]), 0.0)
    u = np.zeros(n)
    for k in range(n):
        t = feed[k] + TRACKING_GAIN_NM_PER_MPS * (v_ref[k] - x[1, k])
        u[k] = min(max(t, veh.torque_min_nm), veh.torque_max_nm)
        x[:, k + 1] = np.asarray(step(x[:, k], u[k], grade_pct)).ravel()
        x[1, k + 1] = min(max(x[1, k + 1], veh.speed_min_mps), veh.speed_max_mps)
    return x, u


def _checked_initial(initial, n: int):
    states, torques = (np.asarray(a, dtype=float) for a in initial)
    torques = torques.ravel()
    if states.shape != (3, n + 1) or torques.shape != (n,) or not (np.isfinite(states).all() and np.isfinite(torques).all()):
        raise InputError(f"initial guess: expected finite states of shape (3, {n + 1}) and {n} torques, "
                         f"got {states.shape} and {torques.shape}")
    return states, torques


def _reference_guess(v_ref, grade_pct, params):
    """The reference itself, with the torque that tracks it; the energy left at zero."""
    from ecobench.models.vehicle import wheel_torque_for_nm

    veh = vehicle_numbers(params)
    t = np.clip(wheel_torque_for_nm(v_ref[:-1], np.diff(v_ref), grade_pct, params.vehicle), veh.torque_min_nm, veh.torque_max_nm)
    x = np.vstack([np.concatenate([[0.0], np.cumsum(v_ref[:-1])]), v_ref, np.zeros(len(v_ref))])
    return x, t


def _state_scale(states: np.ndarray, ref_distance_m: float) -> np.ndarray:
    """Scales of d, v, e: the pass's distance, 10 m/s, the largest energy of the guess."""
    e = float(np.max(np.abs(states[2]))) if states.size else 0.0
    return np.array([max(ref_distance_m, 1.0), 10.0, max(e, 1.0)])


def _step_function(model: PredictionModel) -> ca.Function:
    """``F(x[3], T, grade_pct, dt_s) -> x_next[3]``: one RK4 step with the step length an input
    (a decision variable under a free final time)."""
    x = ca.SX.sym("x", 3)
    t = ca.SX.sym("T")
    g = ca.SX.sym("grade_pct")
    dt = ca.SX.sym("dt_s")
    nxt = model.step(x[0], x[1], x[2], t, g, dt)
    return ca.Function("step", [x, t, g, dt], [ca.vertcat(*nxt)])


def low_speed_factor(speed_rpm, knee_rpm: float):
    """Share of the paraboloid's margin above the floor kept at ``speed_rpm``: ``n / sqrt(n^2 + n_k^2)``
    (0 at standstill, 0.71 at the knee, 0.95 at three knees; NumPy or CasADi).

    >>> round(float(low_speed_factor(30.0, 30.0)), 3), float(low_speed_factor(0.0, 30.0))
    (0.707, 0.0)
    """
    sqrt = ca.sqrt if isinstance(speed_rpm, (ca.SX, ca.MX, ca.DM)) else np.sqrt
    n = speed_rpm if not isinstance(speed_rpm, (int, float)) else float(speed_rpm)
    return n / sqrt(n * n + knee_rpm * knee_rpm)


class _LowSpeedModel(PredictionModel):
    """The prediction model with the motor map falling to its floor at standstill (``low_speed_knee_rpm``)."""

    def __init__(self, params: ParameterSet, knee_rpm: float) -> None:
        super().__init__(params, form="shipped")
        self.knee_rpm = float(knee_rpm)

    def efficiency_pct(self, speed_mps, torque_nm):
        from ecobench.models.efficiency import RAD_S_PER_RPM

        eta = super().efficiency_pct(speed_mps, torque_nm)
        speed_rpm = ca.fabs(speed_mps) / self.veh.wheel_radius_m / RAD_S_PER_RPM
        floor = self.eff.floor_pct
        return floor + (eta - floor) * low_speed_factor(speed_rpm, self.knee_rpm)


class _LowSpeedPlant(Plant):
    """The plant with the same low-speed map; it steps through its methods (not the compiled loop)."""

    def __init__(self, params: ParameterSet, knee_rpm: float, **kwargs) -> None:
        self.knee_rpm = float(knee_rpm)
        super().__init__(params, **kwargs)

    def _efficiency(self, speed_rpm: float, torque: float) -> float:
        eta = super()._efficiency(speed_rpm, torque)
        floor = 0.01 * self._eff[5]
        return floor + (eta - floor) * float(low_speed_factor(abs(speed_rpm), self.knee_rpm))

    def _chain(self, torque: float, v: float, grade: float, soc: float):
        # overriding the chain is what sends the plant through its methods, so _efficiency is read
        return super()._chain(torque, v, grade, soc)


def _energy_scale_ws(model: PredictionModel) -> float:
    """E_ref of the shipped NMPC: one second of cruising at the efficiency-centre speed / ECONOMY_WEIGHT."""
    from ecobench.control.nmpc import ECONOMY_WEIGHT
    from ecobench.models.efficiency import RAD_S_PER_RPM

    v = ca.DM(max(model.eff.speed_center_rpm * RAD_S_PER_RPM * model.veh.wheel_radius_m, 1.0))
    torque = -float(model.acceleration_mps2(v, 0.0, 0.0)) * model.veh.mass_kg * model.veh.wheel_radius_m
    return max(float(model.battery_power_w(v, torque)), 1.0) / ECONOMY_WEIGHT


def model_eta(params: ParameterSet, speed_mps: float, torque_nm: float, low_speed_knee_rpm: float = 0.0) -> float:
    """Clipped paraboloid efficiency (percent) at a wheel operating point (with the low-speed map
    of :func:`optimize_trip` when ``low_speed_knee_rpm`` > 0)."""
    from ecobench.models.efficiency import efficiency_pct, wheel_speed_to_rpm

    speed_rpm = wheel_speed_to_rpm(speed_mps, params.vehicle.wheel_radius_m)
    eta = float(efficiency_pct(speed_rpm, torque_nm, params.efficiency))
    if low_speed_knee_rpm > 0:
        floor = float(params.efficiency.floor_pct)
        eta = floor + (eta - floor) * float(low_speed_factor(abs(speed_rpm), low_speed_knee_rpm))
    return eta
