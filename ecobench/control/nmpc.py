"""Eco-driving NMPC (SPEC §8, thesis eq. 4.24): torque plan over a 10 s horizon, one move applied.

Problem (single shooting: the N torques are the only decision variables)::

    min_T  beta1 beta2 phi1(e_N)
           + sum_{k=0}^{N-1} [ beta2 * r(v_k, T_k) + (v_{k+1} - v_ref,k)^2
                               + w_T (T_k / T_max)^2 + w_dT ((T_k - T_{k-1}) / T_max)^2 ]
    s.t.   T_min <= T_k <= T_max,   T_k <= T_limit(v_k)  (smooth envelope of [torque_limit])
           v_min <= v_{k+1} <= v_max,   e_{k+1} - e_0 <= energy budget,   x_{k+1} = RK4(x_k, T_k)

``speed_ref_mps[k]`` is the intended speed at ``t + (k+1) Ts``, compared with the predicted
``v_{k+1}`` (the measured ``v_0`` cannot be changed, so every tracking term depends on a decision).
``T_{-1}`` is the torque applied at the previous step; the rate weight ``w_dT`` (J2/J4 of §4.3.4) is
0 by default and set through ``[controller] torque_rate_weight``.

Efficiency term ``r``
---------------------
The thesis rewards ``-eta`` at every step. That reward is paid whatever the motor does: at rest
with ``v_ref = 0`` a torque near the efficiency centre ``T_c`` earns ~7 points per step, so the
plain form pushes and brakes the bike on the spot, spending energy to collect "efficiency"
(``tests/unit/test_nmpc.py`` shows it). The shipped form penalises the *inefficiency* of motoring
instead::

    r = w(P_mech) * (100 - eta),      w(P) = P+ / (P+ + P_gate),  P+ = smooth max(P, 0)

``r >= 0`` and ``r = 0`` when the motor does not deliver power (rest, coasting, braking), so no
torque pattern can lower the cost below doing nothing; while motoring it still prefers operating
points near the efficiency centre exactly as ``-eta`` does (``w -> 1`` above a few hundred watts).
``P_gate`` is 10 % of the power at the efficiency centre, ``0.1 T_c omega_c`` (121 W for the
Forest-Litio motor). ``form="reference"`` keeps the plain ``-beta2 eta`` of the issue-8 reference
problem; ``efficiency_term="plain"`` puts it in the shipped form for comparison.

Energy term ``phi1``
--------------------
``phi1 = (e_N - e_0) / E_ref`` with ``E_ref`` the battery energy of one sample period of steady
cruising at the motor's efficiency-centre speed on a flat road (the prediction model's own numbers:
~300 Ws for the Forest-Litio bike). With ``beta1 = 1`` one such sample weighs as much as a
1 (m/s)^2 tracking error or one efficiency point, so the three terms of eq. 4.24 are on one scale.
The reference form uses the issue's ``(e_N - e_0) / 3600`` (Wh).

Solver
------
CasADi builds the single-shooting problem and its exact derivatives. The solve is CasADi's
``sqpmethod`` (exact Hessian, convexified by eigenvalue clipping, ``daqp`` for the 10-variable
QPs), warm-started from the shifted previous plan and its multipliers. The cost has several local
optima (pulse-and-glide versus steady torque); the warm start keeps the controller on the branch it
is already following, which is what keeps the applied torque smooth. When a solve fails (iteration
limit, infeasible QP, NaN) the step returns the shifted previous plan clipped to the current
bounds, flagged ``fallback=True`` and counted in :attr:`NmpcController.stats`; it never raises.
The solve is deterministic: same inputs and history, same output.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ecobench.control.prediction_model import PredictionModel
from ecobench.errors import InputError
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.models.torque_limit import torque_limit_nm
from ecobench.params.schema import Controller, ParameterSet

EFFICIENCY_TERMS = ("gated", "plain")
GATE_POWER_SHARE = 0.1  # P_gate = 0.1 * T_c * omega_c
REFERENCE_EFFORT_WEIGHT = 1e-3
N_FIXED_PARAMS = 5  # v0, e0, T_prev, beta2, energy budget


@dataclass
class NmpcStep:
    """One controller decision."""

    torque_nm: float
    plan_torque_nm: np.ndarray
    predicted_speed_mps: np.ndarray
    predicted_energy_ws: np.ndarray
    solve_time_s: float
    success: bool
    fallback: bool
    status: str
    iterations: int = 0


@dataclass
class _History:
    solve_times_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    failures: int = 0
    fallbacks: int = 0
    steps: int = 0


class NmpcController:
    """Closed-loop eco-driving NMPC on a parameter set (stepping object).

    Parameters
    ----------
    params
        Parameter set with ``[vehicle]`` and ``[efficiency]``; ``[torque_limit]`` and
        ``[controller]`` are used when present.
    form
        ``"shipped"`` (smoothed model, gated efficiency term, grade) or ``"reference"`` (the
        issue-8 reference problem, for side-by-side timing with other tools).
    horizon_steps, sample_time_s, beta1
        Override ``[controller]`` (defaults 10, 1 s, 1).
    efficiency_term
        ``"gated"`` or ``"plain"``; default ``"gated"`` for the shipped form, ``"plain"`` for the
        reference form (see the module docstring).
    energy_budget_ws
        Upper bound on the energy state (``e_k <= budget``); default the pack energy
        ``V_nom * Ah * 3600`` when ``[battery]`` exists, else unbounded. Settable later.
    max_iter
        SQP iteration limit per solve.

    Raises
    ------
    InputError
        Unknown form or efficiency term, or a parameter set without ``[vehicle]``/``[efficiency]``.

    Example
    -------
    >>> import numpy as np
    >>> from ecobench.params.presets import load_preset
    >>> nmpc = NmpcController(load_preset("forest-litio"))
    >>> step = nmpc.make_step(np.array([0.0, 5.0, 0.0]), np.full(10, 5.0), beta2=0.0)
    >>> step.success, abs(step.predicted_speed_mps[-1] - 5.0) < 0.1
    (True, True)
    """

    def __init__(
        self,
        params: ParameterSet,
        *,
        form: str = "shipped",
        horizon_steps: int | None = None,
        sample_time_s: float | None = None,
        beta1: float | None = None,
        efficiency_term: str | None = None,
        energy_budget_ws: float | None = None,
        torque_rate_weight: float | None = None,
        max_iter: int = 30,
    ) -> None:
        self.model = PredictionModel(params, form=form)
        self.form = form
        cfg = params.controller or Controller()
        self.horizon_steps = int(horizon_steps or cfg.horizon_steps)
        self.sample_time_s = float(sample_time_s or cfg.sample_time_s)
        if self.horizon_steps < 1 or self.sample_time_s <= 0:
            raise InputError("NMPC horizon_steps must be >= 1 and sample_time_s > 0")
        self.beta1 = float(cfg.beta1 if beta1 is None else beta1)
        self.efficiency_term = efficiency_term or ("plain" if form == "reference" else "gated")
        if self.efficiency_term not in EFFICIENCY_TERMS:
            raise InputError(
                f"unknown efficiency term '{self.efficiency_term}'; expected one of: {', '.join(EFFICIENCY_TERMS)}"
            )
        self.effort_weight = REFERENCE_EFFORT_WEIGHT if form == "reference" else cfg.torque_effort_weight
        self.rate_weight = float(cfg.torque_rate_weight if torque_rate_weight is None else torque_rate_weight)
        self.energy_budget_ws = _default_budget(params) if energy_budget_ws is None else float(energy_budget_ws)
        self.max_iter = int(max_iter)
        self._torque_limit_section = params.torque_limit if form == "shipped" else None
        self.energy_scale_ws = 3600.0 if form == "reference" else self._cruise_energy_ws()
        self._build()
        self.reset()

    # --- set-up --------------------------------------------------------------------------------
    def _cruise_energy_ws(self) -> float:
        """Battery energy of one sample of steady cruising at the efficiency-centre speed."""
        m = self.model
        v_c = m.eff.speed_center_rpm * RAD_S_PER_RPM * m.veh.wheel_radius_m
        v = ca.DM(max(v_c, 1.0))
        zero_torque_accel = float(m.acceleration_mps2(v, 0.0, 0.0))
        torque = -zero_torque_accel * m.veh.mass_kg * m.veh.wheel_radius_m
        return max(float(m.battery_power_w(v, torque)) * self.sample_time_s, 1.0)

    def _gate(self, p_mech):
        eff = self.model.eff
        p_gate = GATE_POWER_SHARE * max(eff.torque_center_nm, 1.0) * max(eff.speed_center_rpm, 1.0) * RAD_S_PER_RPM
        p_pos = 0.5 * (p_mech + ca.sqrt(p_mech * p_mech + (0.05 * p_gate) ** 2))
        return p_pos / (p_pos + p_gate)

    def _efficiency_cost(self, v, t):
        eta = self.model.efficiency_pct(v, t)
        if self.efficiency_term == "plain":
            return -eta
        return self._gate(self.model.mechanical_power_w(v, t)) * (100.0 - eta)

    def _horizon(self, torque, p):
        """Cost, constraints and trajectories of one torque plan (CasADi expressions)."""
        n, m = self.horizon_steps, self.model
        v0, e0, t_prev, beta2 = p[0], p[1], p[2], p[3]
        vref = p[N_FIXED_PARAMS:N_FIXED_PARAMS + n]
        grade = p[N_FIXED_PARAMS + n:N_FIXED_PARAMS + 2 * n]
        t_scale = m.veh.torque_max_nm
        d, v, e = 0.0, v0, e0
        speeds, energies, limits = [v0], [e0], []
        cost = 0
        for k in range(n):
            tk = torque[k]
            cost += beta2 * self._efficiency_cost(v, tk) + self.effort_weight * (tk / t_scale) ** 2
            if self.rate_weight > 0:
                cost += self.rate_weight * ((tk - (t_prev if k == 0 else torque[k - 1])) / t_scale) ** 2
            lim = m.torque_limit_nm(v)
            if lim is not None and k > 0:
                limits.append(tk - lim)
            d, v, e = m.step(d, v, e, tk, grade[k], self.sample_time_s)
            cost += (v - vref[k]) ** 2
            speeds.append(v)
            energies.append(e)
        cost += self.beta1 * beta2 * (e - e0) / self.energy_scale_ws
        g = [ca.vertcat(*speeds[1:])]
        if self.form == "shipped":
            g.append(ca.vertcat(*energies[1:]) - e0)
        if limits:
            g.append(ca.vertcat(*limits))
        return cost, ca.vertcat(*g), ca.vertcat(*speeds), ca.vertcat(*energies)

    def _build(self) -> None:
        n = self.horizon_steps
        torque = ca.SX.sym("T", n)
        p = ca.SX.sym("p", N_FIXED_PARAMS + 2 * n)
        cost, g, speeds, energies = self._horizon(torque, p)
        self._n_g = g.shape[0]
        self._n_lim = self._n_g - n - (n if self.form == "shipped" else 0)
        self._trajectory = ca.Function("trajectory", [torque, p], [speeds, energies])
        opts = {
            "qpsol": "daqp",
            "qpsol_options": {"error_on_fail": False},
            "hessian_approximation": "exact",
            "convexify_strategy": "eigen-clip",
            "max_iter": self.max_iter,
            "tol_du": 1e-6,
            "tol_pr": 1e-6,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
        }
        self._solver = ca.nlpsol("nmpc", "sqpmethod", {"x": torque, "p": p, "f": cost, "g": g}, opts)

    # --- stepping ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan (cold start next time) and the statistics."""
        self._plan: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._last_torque = 0.0
        self._history = _History()

    def _bounds(self, speed_mps: float, budget_ws: float):
        n, veh = self.horizon_steps, self.model.veh
        lbx = np.full(n, veh.torque_min_nm)
        ubx = np.full(n, veh.torque_max_nm)
        if self._torque_limit_section is not None and self._torque_limit_section.lines:
            ubx[0] = max(float(torque_limit_nm(max(speed_mps, 0.0), self._torque_limit_section)), 0.0)
        lbg = [np.full(n, veh.speed_min_mps)]
        ubg = [np.full(n, veh.speed_max_mps)]
        if self.form == "shipped":
            lbg.append(np.full(n, -np.inf))
            ubg.append(np.full(n, budget_ws))
        lbg.append(np.full(self._n_lim, -np.inf))
        ubg.append(np.zeros(self._n_lim))
        return lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)

    def _initial_guess(self, lbx: np.ndarray, ubx: np.ndarray):
        if self._plan is None:
            return np.clip(np.zeros(self.horizon_steps), lbx, ubx), None, None
        guess = np.clip(_shift(self._plan), lbx, ubx)
        lam_x = _shift(self._lam_x)
        lam_g = np.concatenate([_shift(chunk) for chunk in self._split_g(self._lam_g)])
        return guess, lam_x, lam_g

    def _split_g(self, values: np.ndarray) -> list[np.ndarray]:
        n = self.horizon_steps
        cuts = [n] + ([2 * n] if self.form == "shipped" else [])
        return [c for c in np.split(values, cuts) if c.size]

    def make_step(
        self,
        state: np.ndarray,
        speed_ref_mps: np.ndarray,
        beta2: float,
        grade_pct: np.ndarray | float = 0.0,
    ) -> NmpcStep:
        """Solve the horizon problem from ``state = [distance_m, speed_mps, energy_ws]``.

        Parameters
        ----------
        state
            Measured ``[distance_m, speed_mps, energy_ws]`` (energy drawn so far).
        speed_ref_mps
            ``(N,)`` reference: element k is the intended speed at ``t + (k+1) Ts``.
        beta2
            Efficiency weight (0 = pure tracking).
        grade_pct
            Road grade over the horizon, scalar or ``(N,)`` (ignored by the reference form).

        Returns
        -------
        NmpcStep
            First move, plan, predictions, timing and whether the fallback plan was used.
        """
        n = self.horizon_steps
        state = np.asarray(state, dtype=float).reshape(-1)
        vref = np.broadcast_to(np.asarray(speed_ref_mps, dtype=float).reshape(-1), (n,))
        grade = np.zeros(n) if self.form == "reference" else np.broadcast_to(np.asarray(grade_pct, dtype=float), (n,))
        v0, e0 = float(state[1]), float(state[2])
        budget = max(self.energy_budget_ws - e0, 0.0)
        p = np.concatenate([[v0, e0, self._last_torque, float(beta2), budget], vref, grade])
        lbx, ubx, lbg, ubg = self._bounds(v0, budget)
        x0, lam_x0, lam_g0 = self._initial_guess(lbx, ubx)
        args = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if lam_x0 is not None:
            args.update(lam_x0=lam_x0, lam_g0=lam_g0)
        start = time.perf_counter()
        sol = self._solver(**args)
        elapsed = time.perf_counter() - start
        stats = self._solver.stats()
        plan = np.asarray(sol["x"]).reshape(-1)
        success = stats.get("return_status") == "Solve_Succeeded" and _feasible(sol, args)
        return self._finish(plan, sol, p, lbx, ubx, success, stats, elapsed)

    def _finish(self, plan, sol, p, lbx, ubx, success, stats, elapsed) -> NmpcStep:
        hist = self._history
        hist.steps += 1
        hist.solve_times_s.append(elapsed)
        iters = int(stats.get("iter_count", 0))
        hist.iterations.append(iters)
        status = str(stats.get("return_status", "unknown"))
        fallback = not success
        if success:
            self._plan = plan
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
        else:
            hist.failures += 1
            hist.fallbacks += 1
            base = self._plan if self._plan is not None else np.zeros(self.horizon_steps)
            plan = np.clip(_shift(base) if self._plan is not None else base, lbx, ubx)
            self._plan = plan
            self._lam_x = np.zeros_like(plan)
            self._lam_g = np.zeros(self._n_g)
        speeds, energies = self._trajectory(plan, p)
        self._last_torque = float(plan[0])
        return NmpcStep(
            torque_nm=float(plan[0]),
            plan_torque_nm=plan.copy(),
            predicted_speed_mps=np.asarray(speeds).reshape(-1),
            predicted_energy_ws=np.asarray(energies).reshape(-1) - p[1],
            solve_time_s=elapsed,
            success=success,
            fallback=fallback,
            status=status,
            iterations=iters,
        )

    @property
    def stats(self) -> dict:
        """Solve-time statistics (s) and counts since the last :meth:`reset`."""
        hist = self._history
        times = np.asarray(hist.solve_times_s, dtype=float)
        out = {"steps": hist.steps, "failures": hist.failures, "fallbacks": hist.fallbacks}
        for name, q in (("median", 50), ("p90", 90), ("p99", 99)):
            out[f"solve_time_{name}_s"] = float(np.percentile(times, q)) if times.size else 0.0
        out["solve_time_max_s"] = float(times.max()) if times.size else 0.0
        out["solve_time_mean_s"] = float(times.mean()) if times.size else 0.0
        out["iterations_mean"] = float(np.mean(hist.iterations)) if hist.iterations else 0.0
        return out


def _feasible(sol: dict, args: dict, tol: float = 1e-5) -> bool:
    """The returned plan is finite and meets the bounds and constraints (within ``tol``)."""
    x = np.asarray(sol["x"]).reshape(-1)
    g = np.asarray(sol["g"]).reshape(-1)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(g))):
        return False
    ok_x = np.all(x >= args["lbx"] - tol) and np.all(x <= args["ubx"] + tol)
    ok_g = np.all(g >= args["lbg"] - tol) and np.all(g <= args["ubg"] + tol)
    return bool(ok_x and ok_g)


def _shift(values: np.ndarray) -> np.ndarray:
    """Drop the first element and repeat the last one (the shifted plan)."""
    return np.concatenate([values[1:], values[-1:]]) if values.size else values


def _default_budget(params: ParameterSet) -> float:
    bat = params.battery
    if bat is None:
        return float("inf")
    return bat.voltage_nominal_v * bat.capacity_ah * 3600.0
