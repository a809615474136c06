"""Eco-driving NMPC (SPEC §8, thesis eq. 4.24): torque plan over a 10 s horizon, one move applied.

Problem (multiple shooting: decision ``w = [T_0..T_{N-1}, v_1..v_N]``, the speeds tied to the
torques by equality constraints)::

    min_w  beta1 beta2 phi1(e_N)
           + sum_{k=0}^{N-1} [ beta2 * r(v_k, T_k) + (v_{k+1} - v_ref,k)^2
                               + w_T (T_k / T_max)^2 + w_dT ((T_k - T_{k-1}) / T_max)^2 ]
    s.t.   v_{k+1} = RK4(v_k, T_k)  (SPEC §1 aero, rolling, grade; torque held over the sample)
           T_min <= T_k <= T_max,   T_k <= T_limit(v_k)  (smooth envelope of [torque_limit])
           v_min <= v_{k+1} <= v_max,   e_{k+1} - e_0 <= energy left in the battery

``speed_ref_mps[k]`` is the intended speed at ``t + (k+1) Ts``, compared with the predicted
``v_{k+1}`` (the measured ``v_0`` cannot be changed, so every tracking term depends on a decision).
``T_{-1}`` is the torque applied at the previous step; the rate weight ``w_dT`` (J2/J4 of §4.3.4) is
0 by default (``[controller] torque_rate_weight`` or ``torque_rate_weight=``); ``w_T`` is
``[controller] torque_effort_weight`` (1e-3). A measured speed outside ``[v_min, v_max]`` (sensor
noise) is clipped to it before the solve.

Efficiency term ``r`` (the shipped choice)
------------------------------------------
The thesis rewards ``-eta`` at every step. That reward is paid whatever the motor does: at rest with
``v_ref = 0`` a torque near the efficiency centre ``T_c`` earns ~7 points per step, so the plain
form pushes the bike off and brakes it again, spending energy to collect "efficiency"; with more
beta2 it also drives faster than asked, towards the centre speed (the issue-8 reference problem uses
*more* energy as beta2 rises: ``benchmarks/RESULTS.md``). The shipped form charges the motor's
*losses* instead::

    r = (P_batt(v, T) - P_mech(v, T)) Ts / E_ref  =  P_mech (1/eta - 1) Ts / E_ref   (motoring)

that is the inefficiency ``1/eta - 1`` weighted by the mechanical power share. ``r >= 0``, ``r = 0``
when no power flows (rest, coasting), and it grows with any power, so no torque pattern can lower
the cost by spending energy; at a given power it still prefers the operating points near the
efficiency centre, which is what the thesis's term is for. Raising beta2 now only ever asks for
less energy, so the energy coefficient falls monotonically with beta2 (tested), as the energy loop
needs. ``form="reference"`` keeps the plain ``-beta2 eta``; ``efficiency_term="plain"`` puts it in
the shipped form for comparison (``tests/unit/test_nmpc.py`` shows the difference at rest).

Energy term ``phi1``
--------------------
``phi1 = (e_N - e_0 - m (v_N^2 - v_0^2) / 2) / E_ref``: the energy drawn over the horizon net of the
kinetic energy the bike still carries at its end (without the kinetic term the plan brakes at its
last step to bank regenerated energy that is never charged for). ``E_ref`` is the battery energy of one sample period of steady
cruising at the motor's efficiency-centre speed on a flat road, from the prediction model itself
(305 Ws for the Forest-Litio bike). With ``beta1 = 1`` one such cruising second weighs as much as a
1 m/s tracking error held for one second, so the terms of eq. 4.24 sit on one scale and beta2 in
0–5 spans pure tracking to strong saving (WLTC class 1 without noise: 41.9 Ws/m at beta2 = 0,
39.3 at 2, 37.2 at 5). The reference form uses the issue's ``(e_N - e_0) / 3600`` (Wh).

Solver (measured choices, ``benchmarks/RESULTS.md``)
-----------------------------------------------------
CasADi builds the problem and its exact derivatives (SX). The solve is CasADi's ``sqpmethod``: exact
Hessian convexified by eigenvalue reflection, ``daqp`` for the 20-variable QPs, torque scaled by
``T_max`` inside the solver, print-outs off, ``error_on_fail`` off. Multiple shooting keeps the
Lagrangian Hessian block-diagonal (10.5k SX instructions against 29k for single shooting), which
roughly halved the time per iteration; ``daqp`` beat ``qrqp`` and ``qpOASES`` on these QPs.
The solve is warm-started from the shifted previous solution and its multipliers: the cost has
several local optima (pulse-and-glide against steady torque) and the start decides which one you
get, so the warm start keeps the controller on the branch it already follows. Outcomes:

- converged (``success=True``);
- not converged from the warm start: one retry from the tracking feed-forward plan (the warm start
  can sit on a plateau, e.g. braking at rest does nothing);
- still not converged but an attempt ended on a feasible plan (iteration limit reached while
  creeping along a flat valley): that plan is applied, ``success=False``, counted as ``suboptimal``;
- no feasible plan: the shifted previous plan clipped to the current bounds is applied,
  ``fallback=True``, counted in ``fallbacks``. The controller never raises on a failed solve.

Every non-converged step is counted in ``stats["failures"]``. The solve is deterministic: the
same inputs and history give the same output.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ecobench.control.prediction_model import PredictionModel
from ecobench.errors import InputError
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.models.torque_limit import torque_limit_nm
from ecobench.params.schema import Controller, ParameterSet

EFFICIENCY_TERMS = ("losses", "plain")
SOLVER_CACHE_SIZE = 32
COMPILE_FLAGS = ("-O1", "-shared", "-fPIC")
#: built solvers by configuration and thread: controllers with identical settings in one thread
#: share one (the warm starts live in the controller; a solver's ``stats()`` belong to its last
#: call, hence one per thread for the threaded trial executors)
_SOLVER_CACHE: dict[tuple, tuple] = {}
REFERENCE_EFFORT_WEIGHT = 1e-3
N_FIXED_PARAMS = 5  # v0, e0, T_prev, beta2, energy budget
#: sqpmethod statuses taken as converged (a vanishing step at a feasible point is stationary: the
#: reference form has kinks at T = 0 where the dual tolerance cannot be met)
CONVERGED = ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small")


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
    cpu_times_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    failures: int = 0
    suboptimal: int = 0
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
        ``"shipped"`` (smoothed model, loss-based efficiency term, grade, torque limit, energy
        bound) or ``"reference"`` (the issue-8 reference problem, for side-by-side timing).
    horizon_steps, sample_time_s, beta1
        Override ``[controller]`` (defaults 10, 1 s, 1).
    efficiency_term
        ``"losses"`` or ``"plain"``; default ``"losses"`` for the shipped form, ``"plain"`` for
        the reference form (see the module docstring).
    energy_budget_ws
        Upper bound on the energy state (``e_k <= budget``); default the pack energy
        ``V_nom * Ah * 3600`` when ``[battery]`` exists, else unbounded. Settable later.
    max_iter
        SQP iteration limit per solve.
    compiled
        Evaluate the Jacobian and Hessian from C code generated by CasADi and compiled with the
        system C compiler (cached under ``$XDG_CACHE_HOME/ecobench/nmpc``; the first use of a new
        configuration compiles for a few seconds). ``None`` (default): on when a C compiler is
        found and the environment variable ``ECOBENCH_NMPC_COMPILE`` is not ``0``. Without a
        compiler, or if compiling fails, the CasADi virtual machine is used: same results, ~2x
        slower solves.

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
    >>> step.success, bool(abs(step.predicted_speed_mps[-1] - 5.0) < 0.1)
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
        max_iter: int = 60,
        compiled: bool | None = None,
    ) -> None:
        self.model = PredictionModel(params, form=form)
        self.form = form
        cfg = params.controller or Controller()
        self.horizon_steps = int(horizon_steps or cfg.horizon_steps)
        self.sample_time_s = float(sample_time_s or cfg.sample_time_s)
        if self.horizon_steps < 1 or self.sample_time_s <= 0:
            raise InputError("NMPC horizon_steps must be >= 1 and sample_time_s > 0")
        self.beta1 = float(cfg.beta1 if beta1 is None else beta1)
        self.efficiency_term = efficiency_term or ("plain" if form == "reference" else "losses")
        if self.efficiency_term not in EFFICIENCY_TERMS:
            raise InputError(
                f"unknown efficiency term '{self.efficiency_term}'; expected one of: {', '.join(EFFICIENCY_TERMS)}"
            )
        self.effort_weight = REFERENCE_EFFORT_WEIGHT if form == "reference" else cfg.torque_effort_weight
        self.rate_weight = float(cfg.torque_rate_weight if torque_rate_weight is None else torque_rate_weight)
        self.energy_budget_ws = _default_budget(params) if energy_budget_ws is None else float(energy_budget_ws)
        self.max_iter = int(max_iter)
        self.compiled = _compile_wanted() if compiled is None else bool(compiled)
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

    def _efficiency_cost(self, v, t):
        """Stage efficiency term: ``-eta`` (plain) or the motor's loss energy (shipped, module doc)."""
        if self.efficiency_term == "plain":
            return -self.model.efficiency_pct(v, t)
        loss_w = self.model.battery_power_w(v, t) - self.model.mechanical_power_w(v, t)
        return loss_w * self.sample_time_s / self.energy_scale_ws

    def _stage_energy(self, v, t, grade):
        """Battery energy of one sample from speed ``v`` with torque ``t`` (the RK4 energy increment)."""
        _, _, e = self.model.step(0.0, v, 0.0, t, grade, self.sample_time_s)
        return e

    def _problem(self, w, p):
        """Multiple-shooting cost and constraints for ``w = [T_0..T_{N-1}, v_1..v_N]``."""
        n, m = self.horizon_steps, self.model
        torque, speed = w[:n], w[n:]
        v0, t_prev, beta2 = p[0], p[2], p[3]
        vref = p[N_FIXED_PARAMS:N_FIXED_PARAMS + n]
        grade = p[N_FIXED_PARAMS + n:N_FIXED_PARAMS + 2 * n]
        t_scale = m.veh.torque_max_nm
        cost, energy = 0, 0
        defects, energies, limits = [], [], []
        v = v0
        for k in range(n):
            tk = torque[k]
            cost += beta2 * self._efficiency_cost(v, tk) + self.effort_weight * (tk / t_scale) ** 2
            if self.rate_weight > 0:
                cost += self.rate_weight * ((tk - (t_prev if k == 0 else torque[k - 1])) / t_scale) ** 2
            lim = m.torque_limit_nm(v)
            if lim is not None and k > 0:
                limits.append(tk - lim)
            _, v_next, e_k = m.step(0.0, v, 0.0, tk, grade[k], self.sample_time_s)
            defects.append(speed[k] - v_next)
            energy = energy + e_k
            energies.append(energy)
            cost += (speed[k] - vref[k]) ** 2
            v = speed[k]
        phi1 = energy
        if self.form == "shipped":
            # kinetic energy still carried at the horizon end is not spent: without this term the
            # plan brakes at its last step to bank regenerated energy it will never be charged for
            phi1 = phi1 - 0.5 * m.veh.mass_kg * (speed[n - 1] ** 2 - v0**2)
        cost += self.beta1 * beta2 * phi1 / self.energy_scale_ws
        g = [ca.vertcat(*defects)]
        if self.form == "shipped":
            g.append(ca.vertcat(*energies) / self.energy_scale_ws)
        if limits:
            g.append(ca.vertcat(*limits))
        return cost, ca.vertcat(*g)

    def _simulate(self, torque, p):
        """Speeds and energies (N+1 each, from the measured state) of a torque plan."""
        n, m = self.horizon_steps, self.model
        grade = p[N_FIXED_PARAMS + n:N_FIXED_PARAMS + 2 * n]
        d, v, e = 0.0, p[0], p[1]
        speeds, energies = [v], [e]
        for k in range(n):
            d, v, e = m.step(d, v, e, torque[k], grade[k], self.sample_time_s)
            speeds.append(v)
            energies.append(e)
        return ca.vertcat(*speeds), ca.vertcat(*energies)

    def _tracking_plan(self, p):
        """``w`` of the plan that reaches each reference speed in one sample (clipped torque)."""
        n, m = self.horizon_steps, self.model
        veh = m.veh
        vref = p[N_FIXED_PARAMS:N_FIXED_PARAMS + n]
        grade = p[N_FIXED_PARAMS + n:N_FIXED_PARAMS + 2 * n]
        v, torques, speeds = p[0], [], []
        for k in range(n):
            resist = -m.acceleration_mps2(v, 0.0, grade[k]) * veh.mass_kg * veh.wheel_radius_m
            tk = resist + veh.mass_kg * veh.wheel_radius_m * (vref[k] - v) / self.sample_time_s
            tk = ca.fmin(ca.fmax(tk, veh.torque_min_nm), veh.torque_max_nm)
            _, v, _ = m.step(0.0, v, 0.0, tk, grade[k], self.sample_time_s)
            v = ca.fmax(v, veh.speed_min_mps)
            torques.append(tk)
            speeds.append(v)
        return ca.vertcat(*torques, *speeds)

    def _cache_key(self) -> tuple:
        m = self.model
        sections = [m.eff.model_dump_json(exclude={"provenance", "sources"})]
        if self._torque_limit_section is not None:
            sections.append(self._torque_limit_section.model_dump_json(exclude={"provenance", "sources"}))
        return (m.veh, tuple(sections), self.form, self.horizon_steps, self.sample_time_s, self.beta1,
                self.efficiency_term, self.effort_weight, self.rate_weight, self.max_iter, self.energy_scale_ws,
                self.compiled, threading.get_ident())

    def _build(self) -> None:
        """Build (or reuse, for an identical configuration) the CasADi functions and solver."""
        n = self.horizon_steps
        # the solver sees torque in units of T_max so that both halves of w have O(1) curvature
        self._scale = np.concatenate([np.full(n, self.model.veh.torque_max_nm), np.ones(n)])
        key = self._cache_key()
        if key not in _SOLVER_CACHE:
            if len(_SOLVER_CACHE) >= SOLVER_CACHE_SIZE:
                _SOLVER_CACHE.pop(next(iter(_SOLVER_CACHE)))
            _SOLVER_CACHE[key] = self._make_functions()
        self._n_g, self._n_lim, self._trajectory, self._feedforward, self._solver, self.compiled = _SOLVER_CACHE[key]

    def _make_functions(self) -> tuple:
        n = self.horizon_steps
        w = ca.SX.sym("w", 2 * n)
        p = ca.SX.sym("p", N_FIXED_PARAMS + 2 * n)
        cost, g = self._problem(w, p)
        n_g = g.shape[0]
        n_lim = n_g - n - (n if self.form == "shipped" else 0)
        torque = ca.SX.sym("T", n)
        trajectory = ca.Function("trajectory", [torque, p], list(self._simulate(torque, p)))
        feedforward = ca.Function("feedforward", [p], [self._tracking_plan(p)])
        opts = {
            "qpsol": "daqp",
            "qpsol_options": {"error_on_fail": False},
            "hessian_approximation": "exact",
            "convexify_strategy": "eigen-reflect",
            # the torque-rate term joins all stages into one 20x20 block whose eigen-decomposition
            # needs more than the default 50 sweeps (else the solve stops without a status)
            "max_iter_eig": 1000,
            "max_iter": self.max_iter,
            "tol_du": 1e-3,
            "tol_pr": 1e-6,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,  # the parameter sensitivities are not used; computing them costs more than the solve
        }
        ws = ca.SX.sym("w_scaled", 2 * n)
        cost, g = ca.substitute([cost, g], [w], [ws * self._scale])
        nlp = {"x": ws, "p": p, "f": cost, "g": g}
        solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
        if not self.compiled:
            return n_g, n_lim, trajectory, feedforward, _packed(solver), False
        external = _compile({"jac_fg": solver.get_function("nlp_jac_fg"), "hess_lag": solver.get_function("nlp_hess_l"),
                             "trajectory": trajectory, "feedforward": feedforward})
        if external is None:
            return n_g, n_lim, trajectory, feedforward, _packed(solver), False
        solver = ca.nlpsol("nmpc", "sqpmethod", nlp, dict(opts, jac_fg=external["jac_fg"], hess_lag=external["hess_lag"]))
        return n_g, n_lim, external["trajectory"], external["feedforward"], _packed(solver), True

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
        lbx = np.concatenate([np.full(n, veh.torque_min_nm), np.full(n, veh.speed_min_mps)])
        ubx = np.concatenate([np.full(n, veh.torque_max_nm), np.full(n, veh.speed_max_mps)])
        if self._torque_limit_section is not None and self._torque_limit_section.lines:
            ubx[0] = max(float(torque_limit_nm(max(speed_mps, 0.0), self._torque_limit_section)), 0.0)
        lbg, ubg = [np.zeros(n)], [np.zeros(n)]
        if self.form == "shipped":
            lbg.append(np.full(n, -np.inf))
            ubg.append(np.full(n, budget_ws / self.energy_scale_ws))
        lbg.append(np.full(self._n_lim, -np.inf))
        ubg.append(np.zeros(self._n_lim))
        return lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)

    def _initial_guess(self, lbx: np.ndarray, ubx: np.ndarray, p: np.ndarray):
        """Shifted previous solution and multipliers; a coasting plan when there is none."""
        n = self.horizon_steps
        if self._plan is None:
            torque = np.clip(np.zeros(n), lbx[:n], ubx[:n])
            speeds = np.asarray(self._trajectory(torque, p)[0]).reshape(-1)[1:]
            return np.clip(np.concatenate([torque, speeds]), lbx, ubx), None, None
        guess = np.clip(np.concatenate([_shift(self._plan[:n]), _shift(self._plan[n:])]), lbx, ubx)
        lam_x = np.concatenate([_shift(self._lam_x[:n]), _shift(self._lam_x[n:])])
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
        veh = self.model.veh
        # a noisy sensor may read below 0 or above v_max; the bike itself cannot be there
        v0, e0 = float(np.clip(state[1], veh.speed_min_mps, veh.speed_max_mps)), float(state[2])
        budget = max(self.energy_budget_ws - e0, 0.0)
        p = np.concatenate([[v0, e0, self._last_torque, float(beta2), budget], vref, grade])
        lbx, ubx, lbg, ubg = self._bounds(v0, budget)
        x0, lam_x0, lam_g0 = self._initial_guess(lbx, ubx, p)
        args = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if lam_x0 is not None:
            args.update(lam_x0=lam_x0, lam_g0=lam_g0)
        start, start_cpu = time.perf_counter(), time.thread_time()
        attempts = [self._solve(args)]
        if not attempts[0][2]:
            # the warm start can sit on a plateau (e.g. braking at rest does nothing): retry once
            # from the tracking feed-forward plan before giving up
            retry = dict(args, x0=np.clip(np.asarray(self._feedforward(p)).reshape(-1), lbx, ubx))
            retry.pop("lam_x0", None)
            retry.pop("lam_g0", None)
            attempts.append(self._solve(retry))
        elapsed, elapsed_cpu = time.perf_counter() - start, time.thread_time() - start_cpu
        self._history.cpu_times_s.append(elapsed_cpu)
        sol, stats, outcome = _pick(attempts)
        return self._finish(sol, p, lbx, ubx, outcome, stats, elapsed)

    def _solve(self, args: dict):
        """One sqpmethod call -> ``(sol, stats, converged, feasible)`` in physical units."""
        scale = self._scale
        scaled = dict(args, x0=args["x0"] / scale, lbx=args["lbx"] / scale, ubx=args["ubx"] / scale)
        if "lam_x0" in args:
            scaled["lam_x0"] = args["lam_x0"] * scale
        n_w, n_g = scale.size, self._n_g
        lam_x0 = scaled.get("lam_x0", np.zeros(n_w))
        lam_g0 = scaled.get("lam_g0", np.zeros(n_g))
        packed = np.concatenate([scaled["x0"], scaled["p"], scaled["lbx"], scaled["ubx"], scaled["lbg"],
                                 scaled["ubg"], lam_x0, lam_g0])
        try:
            raw = self._solver(packed).full().ravel()
            stats = self._solver.stats()
        except RuntimeError as err:  # a solver-internal error is a failed attempt, never a crash
            raw = np.full(2 * n_w + 2 * n_g + 1, np.nan)
            stats = {"return_status": f"solver error: {str(err).splitlines()[-1][:120]}", "iter_count": 0}
        x, f, g, lam_x, lam_g = np.split(raw, np.cumsum([n_w, 1, n_g, n_w]))
        sol = {"x": x * scale, "g": g, "lam_x": lam_x / scale, "lam_g": lam_g, "f": float(f[0])}
        feasible = _feasible(sol, args)
        return sol, stats, stats.get("return_status") in CONVERGED and feasible, feasible

    def _finish(self, sol, p, lbx, ubx, outcome: str, stats: dict, elapsed: float) -> NmpcStep:
        n, hist = self.horizon_steps, self._history
        hist.steps += 1
        hist.solve_times_s.append(elapsed)
        iters = int(stats.get("iter_count", 0))
        hist.iterations.append(iters)
        status = str(stats.get("return_status", "unknown"))
        usable = outcome in ("converged", "suboptimal")
        if usable:
            w = sol["x"]
            torque = w[:n]
            self._lam_x, self._lam_g = sol["lam_x"], sol["lam_g"]
        else:
            previous = _shift(self._plan[:n]) if self._plan is not None else np.zeros(n)
            torque = np.clip(previous, lbx[:n], ubx[:n])
            self._lam_x, self._lam_g = np.zeros(2 * n), np.zeros(self._n_g)
        hist.failures += int(outcome != "converged")
        hist.suboptimal += int(outcome == "suboptimal")
        hist.fallbacks += int(not usable)
        if outcome == "suboptimal":
            status = f"{status} (feasible iterate applied)"
        elif not usable:
            status = f"{status} (shifted previous plan applied)"
        speeds, energies = (np.asarray(a).reshape(-1) for a in self._trajectory(torque, p))
        self._plan = w if usable else np.concatenate([torque, speeds[1:]])
        self._last_torque = float(torque[0])
        return NmpcStep(
            torque_nm=float(torque[0]),
            plan_torque_nm=np.array(torque, dtype=float),
            predicted_speed_mps=speeds,
            predicted_energy_ws=energies - p[1],
            solve_time_s=elapsed,
            success=outcome == "converged",
            fallback=not usable,
            status=status,
            iterations=iters,
        )

    @property
    def stats(self) -> dict:
        """Solve-time statistics (s) and counts since the last :meth:`reset`."""
        hist = self._history
        times = np.asarray(hist.solve_times_s, dtype=float)
        out = {"steps": hist.steps, "failures": hist.failures, "suboptimal": hist.suboptimal,
               "fallbacks": hist.fallbacks}
        for name, q in (("median", 50), ("p90", 90), ("p99", 99)):
            out[f"solve_time_{name}_s"] = float(np.percentile(times, q)) if times.size else 0.0
        out["solve_time_max_s"] = float(times.max()) if times.size else 0.0
        cpu = np.asarray(hist.cpu_times_s, dtype=float)
        for name, q in (("median", 50), ("p90", 90), ("p99", 99), ("max", 100)):
            out[f"solve_cpu_{name}_s"] = float(np.percentile(cpu, q)) if cpu.size else 0.0
        out["solve_time_mean_s"] = float(times.mean()) if times.size else 0.0
        out["iterations_mean"] = float(np.mean(hist.iterations)) if hist.iterations else 0.0
        return out


def _packed(solver: ca.Function) -> ca.Function:
    """``solver`` behind one packed input and output vector.

    The Python binding spends ~100 us converting eight inputs and six outputs of an nlpsol call,
    twice the solve itself; one vector each way costs ~10 us. The wrapper's ``stats()`` are those of
    the inner solve. Input: ``[x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0]``; output:
    ``[x, f, g, lam_x, lam_g]``.
    """
    names = ["x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0"]
    sizes = [solver.sparsity_in(name).numel() for name in names]
    z = ca.MX.sym("z", sum(sizes))
    parts = ca.vertsplit(z, [int(i) for i in np.cumsum([0, *sizes])])
    out = solver(**dict(zip(names, parts)))
    return ca.Function("nmpc_packed", [z], [ca.vertcat(out["x"], out["f"], out["g"], out["lam_x"], out["lam_g"])])


def _compile_wanted() -> bool:
    return os.environ.get("ECOBENCH_NMPC_COMPILE", "1") != "0" and shutil.which(_compiler()) is not None


def _compiler() -> str:
    return os.environ.get("CC", "gcc")


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ecobench" / "nmpc"


def _compile(functions: dict[str, ca.Function]) -> dict[str, ca.Function] | None:
    """Compiled versions of ``functions`` (by key), or None when there is no compiler or it fails.

    The generated C source is hashed with the compiler and flags; the shared library is built once
    per hash (written to a temporary name, then renamed: concurrent builders never see half a file).
    """
    gen = ca.CodeGenerator("ecobench_nmpc.c", {"with_header": False})
    for fn in functions.values():
        gen.add(fn)
    source = gen.dump()
    cc = shutil.which(_compiler())
    if cc is None:
        return None
    digest = hashlib.sha256("\n".join([source, cc, *COMPILE_FLAGS]).encode()).hexdigest()[:24]
    folder = _cache_dir()
    library = folder / f"nmpc_{digest}.so"
    try:
        if not library.exists():
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src, out = Path(tmp) / "nmpc.c", Path(tmp) / "nmpc.so"
                src.write_text(source)
                subprocess.run([cc, *COMPILE_FLAGS, str(src), "-o", str(out), "-lm"], check=True,
                               capture_output=True, timeout=300)
                os.replace(out, library)
        return {key: ca.external(fn.name(), str(library)) for key, fn in functions.items()}
    except (OSError, subprocess.SubprocessError, RuntimeError):
        return None


def _pick(attempts: list) -> tuple[dict, dict, str]:
    """The first converged attempt, else the feasible one with the lowest cost, else the last."""
    for sol, stats, converged, _ in attempts:
        if converged:
            return sol, stats, "converged"
    feasible = [a for a in attempts if a[3]]
    if feasible:
        sol, stats, _, _ = min(feasible, key=lambda a: a[0]["f"])
        return sol, stats, "suboptimal"
    sol, stats, _, _ = attempts[-1]
    return sol, stats, "failed"


def _feasible(sol: dict, args: dict, tol: float = 1e-5) -> bool:
    """The returned plan is finite and meets the bounds and constraints (within ``tol``)."""
    x, g = sol["x"], sol["g"]
    worst = max(np.max(args["lbx"] - x), np.max(x - args["ubx"]), np.max(args["lbg"] - g), np.max(g - args["ubg"]))
    return bool(worst <= tol)  # NaN compares False


def _shift(values: np.ndarray) -> np.ndarray:
    """Drop the first element and repeat the last one (the shifted plan)."""
    return np.concatenate([values[1:], values[-1:]]) if values.size else values


def _default_budget(params: ParameterSet) -> float:
    bat = params.battery
    if bat is None:
        return float("inf")
    return bat.voltage_nominal_v * bat.capacity_ah * 3600.0
