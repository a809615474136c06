"""Eco-driving NMPC (thesis §4.4-4.5, eq. 4.24): torque plan over a 10 s horizon, one move applied.

Problem (multiple shooting: decision ``w = [T_0..T_{N-1}, v_1..v_N]``, the speeds tied to the
torques by equality constraints)::

    min_w  beta1 beta2 phi1(e_N)
           + sum_{k=0}^{N-1} [ beta2 * r(v_k, T_k) + (v_{k+1} - v_ref,k)^2
                               + w_T (T_k / T_max)^2 + w_dT ((T_k - T_{k-1}) / T_max)^2 ]
    s.t.   v_{k+1} = RK4(v_k, T_k)  (thesis §2.4: aero, rolling, grade; torque held over the sample)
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
beta2 it also drives faster than asked, towards the centre speed (the reference problem of
``benchmarks/bench_nmpc.py`` uses *more* energy as beta2 rises: ``benchmarks/RESULTS.md``). The shipped form charges the motor's
*losses* instead::

    r = (P_batt(v, T) - P_mech(v, T)) Ts / E_ref  =  P_mech (1/eta - 1) Ts / E_ref   (motoring)

that is the inefficiency ``1/eta - 1`` weighted by the mechanical power share. ``r >= 0``, ``r = 0``
when no power flows (rest, coasting), and it grows with any power, so no torque pattern can lower
the cost by spending energy; at a given power it still prefers the operating points near the
efficiency centre, which is what the thesis's term is for. Raising beta2 now only ever asks for
less of the energy this model counts, and the plant's energy coefficient falls with beta2 over most
of the range (tested). Not everywhere: the thesis's model leaves out the pack's resistive losses,
and from beta2 = 0 to 0.25 they grow more than the motor's fall on some cycles;
``[controller] nmpc_pack_losses`` charges them (off by default; docs/method.md §8 "Where xi rises
with beta2"). ``form="reference"`` keeps the plain ``-beta2 eta``; ``efficiency_term="plain"`` puts it in
the shipped form for comparison (``tests/unit/test_nmpc.py`` shows the difference at rest).

Energy term ``phi1``
--------------------
``phi1 = (e_N - e_0 - m (v_N^2 - v_0^2) / 2) / E_ref``: the energy drawn over the horizon net of
the kinetic energy the bike still carries at its end (without the kinetic term the plan brakes at
its last step to bank regenerated energy that is never charged for). ``E_ref`` is the battery
energy of one sample period of steady cruising at the motor's efficiency-centre speed on a flat
road, from the prediction model itself (305 Ws for the Forest-Litio bike), divided by
:data:`ECONOMY_WEIGHT` (10): with ``beta1 = beta2 = 1`` one such cruising second weighs as much as a
1 m/s tracking error held for ten seconds, so beta2 in 0-5 spans pure tracking to strong saving
(WLTC class 1 without noise: 46.2 Ws/m at beta2 = 0, 35.4 at 2, 27.0 at 5). The reference form
uses the reference problem's ``(e_N - e_0) / 3600`` (Wh).

Solver (measured choices, ``benchmarks/RESULTS.md``, "NMPC solve time")
-----------------------------------------------------------------------
CasADi builds the problem and its exact derivatives (SX, common subexpressions merged); the
solve is ecobench's own SQP (:mod:`ecobench.control.nmpc_sqp`): the QP condensed onto the ten
torques (the speeds follow from the linearised dynamics), DAQP for the QP, an l1-merit line
search, torque scaled by ``T_max``. The exact Hessian is used while the *reduced* Hessian is
positive definite; when it is not, the Lagrangian Hessian's diagonal blocks (T_k with v_k) get
their eigenvalues reflected, as CasADi's ``sqpmethod`` does at every iteration
(``convexify="blocks-when-needed"``). Against ``sqpmethod`` on the same NLP it needs 4.2-4.5
SQP iterations instead of 6.4-9.4 (beta2 1-2) and the closed loops stay within 0.5 % of its
energy and tracking; reflecting the reduced Hessian instead (``"reduced"``, 3.9-4.1 iterations)
lands in other local optima of the pulse-and-glide cost often enough to move the tracking by
0.6-0.7 % (``benchmarks/RESULTS.md``, "NMPC solve time"). The cost,
constraints, their derivatives, the prediction and the feed-forward plan are C code generated by
CasADi, compiled with the solver and the whole controller step (``nmpc_sqp.c``: bounds, warm
start, SQP, retry, choice, fallback, prediction) into one library per configuration
(``compiled=``); a step is one ``ctypes`` call on a record of numpy arrays bound once. Without a
C compiler the same step runs in numpy on the CasADi virtual machine: the same plans (a WLTC class 1
closed loop gives the same energy and tracking to four digits) at ~3 ms of CPU per step, ~80x the
compiled step.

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

import ctypes
import math
import os
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ecobench import interrupts
from ecobench.cache import built_once
from ecobench.control.nmpc_sqp import (C_SOURCE, CONVERGED, CONVEXIFY, FALLBACK, STATUS, SUBOPTIMAL, PythonFunctions,
                                       SqpOptions, StepBuffers, dense_blocks, load_library, predict, step_python)
from ecobench.control.prediction_model import PredictionModel
from ecobench.errors import InputError
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.params.schema import Controller, ParameterSet

EFFICIENCY_TERMS = ("losses", "plain")
#: SHA-256 of nmpc_sqp.py and nmpc_sqp.c (in that order): the solver decides the open-loop xi
#: curves, whose cache key hashes every .py of the package but not the C source
#: (ecobench.cache.source_fingerprint), so a change of the solver must change this file too (a test
#: checks the value)
SOLVER_SOURCES_SHA256 = "af26f70deb4eecb17750a16bf3933a3b6cf846f3505482b9d22c55ce190a836a"
SOLVER_CACHE_SIZE = 32
#: -fno-semantic-interposition lets the generated code's small helpers (casadi_sq, fmax, ...) be
#: called directly and inlined instead of through the PLT; -O1 on the generated derivatives: the
#: same steps as -O2 (benchmarks/RESULTS.md, "Monte Carlo trials") in half the compile (~4 s against
#: ~8 s for the 16.5k-instruction derivative function, most of it -O2's register allocation)
GENERATED_FLAGS = ("-O1", "-fPIC", "-fno-semantic-interposition")
SOLVER_FLAGS = ("-O2", "-fPIC", "-fno-semantic-interposition")
#: on a Linux machine the code is compiled for its own CPU (8 % faster steps), with no fused
#: multiply-adds (the same arithmetic as the portable build); the CPU's feature list is part of the
#: library's hash, so a cache shared by different machines never hands one another's library
NATIVE_FLAGS = ("-march=native", "-ffp-contract=off")
#: built solvers by configuration and thread: controllers with identical settings in one thread
#: share one (the warm starts live in the controller; a solver's ``stats()`` belong to its last
#: call, hence one per thread for the threaded trial executors)
_SOLVER_CACHE: dict[tuple, tuple] = {}
REFERENCE_EFFORT_WEIGHT = 1e-3
N_FIXED_PARAMS = 5  # v0, e0, T_prev, beta2, energy budget


#: How much one sample of cruising energy (``E_ref``, below) weighs against one (m/s)^2 of tracking
#: error at beta2 = 1. Chosen by measurement so that the beta2 scale reads as the thesis uses it:
#: 0-2 keeps the rider in control and buys the thesis's order of savings, 5 is the autonomous end
#: (WLTC class 1, Forest-Litio, no noise: xi 46.2 Ws/m at beta2 = 0, 40.6 at 1, 35.4 at 2,
#: 27.0 at 5, i.e. +30 % autonomy at beta2 = 2; `benchmarks/RESULTS.md`).
ECONOMY_WEIGHT = 10.0

class NmpcStep:
    """One controller decision: the first move, the plan and its predictions, timing, outcome.

    ``plan_torque_nm`` ``(N,)``, ``predicted_speed_mps`` ``(N+1,)`` (from the measured state) and
    ``predicted_energy_ws`` ``(N+1,)`` (energy drawn from the measured state on) are views of one
    array the step copied for this decision; the predictions are simulated on first access (the
    closed loop reads the first move only).
    """

    __slots__ = ("torque_nm", "_out", "_n", "_traj", "_predicted", "solve_time_s", "success", "fallback", "status",
                 "iterations")

    def __init__(self, torque_nm: float, out: np.ndarray, n: int, traj, predicted: bool, solve_time_s: float,
                 success: bool, fallback: bool, status: str, iterations: int = 0) -> None:
        self.torque_nm = torque_nm
        self._out, self._n, self._traj, self._predicted = out, n, traj, predicted
        self.solve_time_s, self.success, self.fallback = solve_time_s, success, fallback
        self.status, self.iterations = status, iterations

    @property
    def plan_torque_nm(self) -> np.ndarray:
        return self._out[:self._n]

    @property
    def predicted_speed_mps(self) -> np.ndarray:
        self._predict()
        return self._out[self._n:2 * self._n + 1]

    @property
    def predicted_energy_ws(self) -> np.ndarray:
        self._predict()
        return self._out[2 * self._n + 1:3 * self._n + 2]

    def _predict(self) -> None:
        if not self._predicted:
            predict(self._traj, self._out, self._n)
            self._predicted = True

    def __repr__(self) -> str:
        return (f"NmpcStep(torque_nm={self.torque_nm!r}, success={self.success}, fallback={self.fallback}, "
                f"status={self.status!r}, iterations={self.iterations}, solve_time_s={self.solve_time_s:.3g})")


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
        bound) or ``"reference"`` (the reference problem (benchmarks/bench_nmpc.py), for
        side-by-side timing).
    horizon_steps, sample_time_s, beta1, control_horizon_steps
        Override ``[controller]`` (defaults 10, 1 s, 1, 10). With a control horizon ``N_c < N``
        the torque is held constant after ``N_c`` moves (capped at ``N``).
    efficiency_term
        ``"losses"`` or ``"plain"``; default ``"losses"`` for the shipped form, ``"plain"`` for
        the reference form (see the module docstring).
    energy_budget_ws
        Upper bound on the energy state (``e_k <= budget``); default the pack energy
        ``V_nom * Ah * 3600`` when ``[battery]`` exists, else unbounded. Settable later.
    max_iter
        SQP iteration limit per solve.
    convexify
        The Hessian modification (:data:`ecobench.control.nmpc_sqp.CONVEXIFY`):
        ``"blocks-when-needed"`` (default, see "Solver" above), ``"blocks"`` (every iteration, as
        CasADi ``sqpmethod``) or ``"reduced"`` (the reduced Hessian's eigenvalues reflected).
    count_iterations
        ``False``: the lean statistics of the trip loop, which reads the wall time of each solve
        only: the thread CPU time of each step is not taken (two system calls, ~1 us per step;
        ``stats["solve_cpu_*"]`` are then 0). The iterations are counted either way (free in the
        own SQP) and reported in ``iterations`` and ``stats["iterations_mean"]``.
    compiled
        Run the controller step as C: the problem's functions generated by CasADi, compiled with
        ``nmpc_sqp.c`` by the system C compiler against the DAQP library shipped with CasADi
        (cached in ``nmpc/`` of :func:`ecobench.cache.cache_root`; the first use of a new configuration
        compiles for ~10 s). ``None`` (default): on when a C compiler is found and the
        environment variable ``ECOBENCH_NMPC_COMPILE`` is not ``0``. Without a compiler, or if
        compiling fails, the same step runs in numpy on the CasADi virtual machine.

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
        control_horizon_steps: int | None = None,
        efficiency_term: str | None = None,
        energy_budget_ws: float | None = None,
        torque_rate_weight: float | None = None,
        max_iter: int = 60,
        convexify: str = "blocks-when-needed",
        compiled: bool | None = None,
        count_iterations: bool = True,
    ) -> None:
        self.model = PredictionModel(params, form=form)
        self.form = form
        cfg = params.controller or Controller()
        self.horizon_steps = int(horizon_steps or cfg.horizon_steps)
        self.sample_time_s = float(sample_time_s or cfg.sample_time_s)
        if self.horizon_steps < 1 or self.sample_time_s <= 0:
            raise InputError("NMPC horizon_steps must be >= 1 and sample_time_s > 0")
        self.control_steps = min(int(control_horizon_steps or cfg.control_horizon_steps), self.horizon_steps)
        if self.control_steps < 1:
            raise InputError("NMPC control_horizon_steps must be >= 1")
        self.beta1 = float(cfg.beta1 if beta1 is None else beta1)
        self.efficiency_term = efficiency_term or ("plain" if form == "reference" else "losses")
        if self.efficiency_term not in EFFICIENCY_TERMS:
            raise InputError(
                f"unknown efficiency term '{self.efficiency_term}'; expected one of: {', '.join(EFFICIENCY_TERMS)}"
            )
        self.effort_weight = REFERENCE_EFFORT_WEIGHT if form == "reference" else cfg.torque_effort_weight
        self.rate_weight = float(cfg.torque_rate_weight if torque_rate_weight is None else torque_rate_weight)
        self._buf = None
        self.energy_budget_ws = _default_budget(params) if energy_budget_ws is None else float(energy_budget_ws)
        self.max_iter = int(max_iter)
        if convexify not in CONVEXIFY:
            raise InputError(f"NMPC convexify '{convexify}': expected one of {', '.join(CONVEXIFY)}")
        self.convexify = convexify
        self.count_iterations = bool(count_iterations)
        self.compiled = _compile_wanted() if compiled is None else bool(compiled)
        self._torque_limit_section = params.torque_limit if form == "shipped" else None
        self.energy_scale_ws = 3600.0 if form == "reference" else self._cruise_energy_ws() / ECONOMY_WEIGHT
        self._build()
        self.reset()

    @property
    def energy_budget_ws(self) -> float:
        """Upper bound on the energy drawn (Ws, from the start of the trip); settable between steps."""
        return self._energy_budget_ws

    @energy_budget_ws.setter
    def energy_budget_ws(self, value: float) -> None:
        self._energy_budget_ws = float(value)
        if self._buf is not None:
            self._buf.rec.energy_budget = self._energy_budget_ws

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
        # control horizon N_c < N: the torque is held after N_c moves
        held = [torque[k] - torque[self.control_steps - 1] for k in range(self.control_steps, n)]
        if held:
            g.append(ca.vertcat(*held) / t_scale)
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
        return (m.veh, tuple(sections), self.form, self.horizon_steps, self.control_steps, self.sample_time_s, self.beta1,
                self.efficiency_term, self.effort_weight, self.rate_weight, self.max_iter, self.energy_scale_ws,
                self.compiled, threading.get_ident())

    def _build(self) -> None:
        """Build (or reuse, for an identical configuration) the CasADi functions and the compiled step."""
        n = self.horizon_steps
        # the solver sees torque in units of T_max so that both halves of w have O(1) curvature
        self._scale = np.concatenate([np.full(n, self.model.veh.torque_max_nm), np.ones(n)])
        key = self._cache_key()
        if key not in _SOLVER_CACHE:
            if len(_SOLVER_CACHE) >= SOLVER_CACHE_SIZE:
                _SOLVER_CACHE.pop(next(iter(_SOLVER_CACHE)))
            _SOLVER_CACHE[key] = self._make_functions()
        self._g_chunks, self._functions, self._library, self.compiled = _SOLVER_CACHE[key]
        self._n_g = sum(self._g_chunks)
        self._step_buffers()

    def _step_buffers(self) -> None:
        """What every step reuses: constant bounds, shift indices, the step record and its arrays.

        Only the first torque's bound (the torque limit at the measured speed) and the energy rows'
        upper bound change from step to step; the warm start's shift is an index permutation.
        """
        n, veh = self.horizon_steps, self.model.veh
        _, n_e, n_lim, n_hold = self._g_chunks
        lbx0 = np.concatenate([np.full(n, veh.torque_min_nm), np.full(n, veh.speed_min_mps)])
        ubx0 = np.concatenate([np.full(n, veh.torque_max_nm), np.full(n, veh.speed_max_mps)])
        lbg0 = np.concatenate([np.zeros(n), np.full(n_e, -np.inf), np.full(n_lim, -np.inf), np.zeros(n_hold)])
        section = self._torque_limit_section
        self._limit_lines = ([(float(ln.slope_nm_per_mps), float(ln.intercept_nm)) for ln in section.lines]
                             if section is not None and section.lines else None)
        self._limit_max_nm = float(section.torque_max_nm) if section is not None else float("inf")
        opts = SqpOptions(max_iter=self.max_iter, convexify=self.convexify)
        derivs = self._functions.derivs
        self._buf = StepBuffers(n, self._n_g, N_FIXED_PARAMS + 2 * n, n_e, n_hold, self._scale, lbx0, ubx0, lbg0,
                                np.zeros(self._n_g), _shift_index((n, n)), _shift_index(self._g_chunks), opts,
                                derivs.sparsity_out(3), derivs.sparsity_out(4), (veh.speed_min_mps, veh.speed_max_mps),
                                self.energy_scale_ws, self._limit_lines, self._limit_max_nm)
        self._buf.rec.energy_budget = self._energy_budget_ws
        if self._library is not None:
            self._buf.size_work(self._library)
            self._c_step = self._library.ecb_step
            self._c_rec = ctypes.byref(self._buf.rec)
        # the previews, as views the step writes into (a scalar grade is written when it changes)
        self._p_vref = self._buf.p[N_FIXED_PARAMS:N_FIXED_PARAMS + n]
        self._p_grade = self._buf.p[N_FIXED_PARAMS + n:]
        self._grade_written = None

    def _make_functions(self) -> tuple:
        """The configuration's CasADi functions and, when compiled, the C step library."""
        n = self.horizon_steps
        w = ca.SX.sym("w", 2 * n)
        p = ca.SX.sym("p", N_FIXED_PARAMS + 2 * n)
        cost, g = self._problem(w, p)
        n_hold = n - self.control_steps
        n_lim = g.shape[0] - n - (n if self.form == "shipped" else 0) - n_hold
        chunks = (n, n if self.form == "shipped" else 0, n_lim, n_hold)
        ws = ca.SX.sym("w_scaled", 2 * n)
        cost, g = ca.substitute([cost, g], [w], [ws * self._scale])
        lam_g = ca.SX.sym("lam_g", g.shape[0])
        hess = ca.hessian(cost + ca.dot(lam_g, g), ws)[0]
        hess = ca.project(hess, dense_blocks(hess.sparsity()))   # its diagonal blocks may be modified in place
        torque = ca.SX.sym("T", n)
        # one function for the Jacobian and the Lagrangian's Hessian: they share the model's forward
        # pass; common subexpressions merged (the model repeats e.g. the grade's trigonometry in
        # every RK4 stage): 17k SX instructions against 9k + 15k apart
        jac = ca.jacobian(g, ws)
        _check_defect_structure(jac, n)
        derivs = ca.cse([cost, ca.gradient(cost, ws), g, jac, hess])
        functions = {
            "ecb_fg": ca.Function("ecb_fg", [ws, p], ca.cse([cost, g])),
            "ecb_derivs": ca.Function("ecb_derivs", [ws, p, lam_g], derivs),
            "ecb_traj": ca.Function("ecb_traj", [torque, p], ca.cse(list(self._simulate(torque, p)))),
            "ecb_ff": ca.Function("ecb_ff", [p], ca.cse([self._tracking_plan(p)])),
        }
        python = PythonFunctions(functions["ecb_fg"], functions["ecb_derivs"], functions["ecb_traj"], functions["ecb_ff"])
        library = _compile(functions) if self.compiled else None
        return chunks, python, library, library is not None

    # --- stepping ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan (cold start next time) and the statistics."""
        self._buf.rec.has_plan = 0
        self._buf.rec.last_torque = 0.0
        self._buf.lam_x[:] = 0.0
        self._buf.lam_g[:] = 0.0
        self._history = _History()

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
        buf = self._buf
        rec = buf.rec
        if type(state) is np.ndarray and state.shape == (3,):
            d, v, e = state.tolist()
            if not (math.isfinite(d) and math.isfinite(v) and math.isfinite(e)):
                _state_values(state)   # raises
        else:
            v, e = _state_values(state)
        rec.speed_meas, rec.energy_meas = v, e
        rec.beta2 = beta2 if type(beta2) is float and beta2 >= 0.0 else _beta2_value(beta2)
        try:
            self._p_vref[:] = speed_ref_mps
            grade = 0.0 if self.form == "reference" else grade_pct
            if type(grade) is not float or grade != self._grade_written:
                self._p_grade[:] = grade
                self._grade_written = grade if type(grade) is float else None
        except (ValueError, TypeError):
            self._grade_written = None
            raise InputError(f"NMPC speed reference and grade must have {self.horizon_steps} values (one per horizon "
                             "step)") from None
        hist = self._history
        if self.count_iterations:   # with the thread CPU time of the step (two system calls, ~1 us)
            start, start_cpu = time.perf_counter(), time.thread_time()
            code = self._c_step(self._c_rec) if self._library is not None else step_python(buf, self._functions)
            elapsed = time.perf_counter() - start
            hist.cpu_times_s.append(time.thread_time() - start_cpu)
        else:
            start = time.perf_counter()
            code = self._c_step(self._c_rec) if self._library is not None else step_python(buf, self._functions)
            elapsed = time.perf_counter() - start
        interrupts.check()   # a signal inside the step (the numpy twin calls CasADi): stop, never a result
        if code:
            raise InputError("NMPC speed reference, grade and beta2 must be finite (beta2 >= 0)")
        hist.solve_times_s.append(elapsed)
        hist.steps += 1
        iters, outcome = rec.iterations, rec.outcome
        hist.iterations.append(iters)
        status = STATUS[rec.status]
        if outcome != CONVERGED:
            hist.failures += 1
            if outcome == SUBOPTIMAL:
                hist.suboptimal += 1
                status = f"{status} (feasible iterate applied)"
            else:
                hist.fallbacks += 1
                status = f"{status} (shifted previous plan applied)"
        out = buf.out.copy()
        return NmpcStep(float(out[0]), out, self.horizon_steps, self._functions.traj, bool(rec.predicted), elapsed,
                        outcome == CONVERGED, outcome == FALLBACK, status, iters)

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
        out["iterations_mean"] = float(np.mean(hist.iterations)) if hist.iterations else float("nan")
        return out


def _state_values(state) -> tuple[float, float]:
    """``(speed_mps, energy_ws)`` of a measured ``[distance_m, speed_mps, energy_ws]``; InputError
    unless 3 finite numbers."""
    if type(state) is np.ndarray and state.shape == (3,):
        d, v, e = state.tolist()
    else:
        values = np.asarray(state, dtype=float).reshape(-1)
        d, v, e = values.tolist() if values.size == 3 else (math.nan,) * 3
    if not (math.isfinite(d) and math.isfinite(v) and math.isfinite(e)):
        raise InputError(f"NMPC state must be 3 finite numbers [distance_m, speed_mps, energy_ws], got {state}")
    return float(v), float(e)


def _beta2_value(beta2) -> float:
    """beta2 as a float; InputError unless finite and >= 0."""
    try:
        value = float(beta2)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise InputError("NMPC speed reference, grade and beta2 must be finite (beta2 >= 0)")
    return value


def _compile_wanted() -> bool:
    from ecobench.cache import c_compiler

    return c_compiler() is not None


def _compiler() -> str:
    return os.environ.get("CC", "gcc")


def _cache_dir() -> Path:
    from ecobench.cache import cache_root

    return cache_root() / "nmpc"


def _compile(functions: dict[str, ca.Function]):
    """The C step (``nmpc_sqp.c``, linked with the generated C of ``functions``) as a ``ctypes``
    library, or None when there is no compiler, no DAQP in the CasADi installation, or compiling
    fails.

    The generated part is compiled at ``-O1`` (:data:`GENERATED_FLAGS`), the solver at ``-O2``
    (:data:`SOLVER_FLAGS`), both at the same time and for the machine's CPU where its features can
    be read (:data:`NATIVE_FLAGS`). The sources are hashed with the
    compiler and flags; the shared library is built once per hash (written to a temporary name,
    then renamed: concurrent builders never see half a file).
    """
    cc = shutil.which(_compiler())
    casadi_dir = Path(ca.__file__).parent
    daqp = casadi_dir / "libdaqpstat.a"
    include = casadi_dir / "include"
    if cc is None or not daqp.is_file() or not (include / "daqp" / "api.h").is_file():
        return None
    gen = ca.CodeGenerator("ecobench_nmpc.c", {"with_header": False})
    for fn in functions.values():
        gen.add(fn)
    generated, solver = gen.dump(), C_SOURCE.read_text()
    cpu = _cpu_features()
    native = NATIVE_FLAGS if cpu else ()
    gen_flags, solver_flags = (*GENERATED_FLAGS, *native), (*SOLVER_FLAGS, *native)
    key = "\n".join([generated, solver, cc, *gen_flags, *solver_flags, cpu, ca.__version__])

    def build(tmp: Path) -> Path:
        (tmp / "gen.c").write_text(generated)
        (tmp / "sqp.c").write_text(solver)
        run = {"check": True, "capture_output": True, "timeout": 600}
        _compile_together([[cc, *gen_flags, "-c", str(tmp / "gen.c"), "-o", str(tmp / "gen.o")],
                           [cc, *solver_flags, f"-I{include}", "-c", str(tmp / "sqp.c"), "-o", str(tmp / "sqp.o")]],
                          timeout_s=run["timeout"])
        subprocess.run([cc, "-shared", str(tmp / "gen.o"), str(tmp / "sqp.o"), str(daqp), "-lm",
                        "-o", str(tmp / "nmpc.so")], **run)
        return tmp / "nmpc.so"

    try:
        return load_library(built_once(_cache_dir(), "nmpc", key, build))
    except (OSError, subprocess.SubprocessError):
        return None


def _compile_together(commands: list[list[str]], timeout_s: float) -> None:
    """Run the compiler ``commands`` at the same time (the derivatives' file and the solver's take
    seconds each); CalledProcessError for the first that fails, TimeoutExpired past ``timeout_s``."""
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for cmd in commands]
    try:
        for cmd, proc in zip(commands, procs):
            out, err = proc.communicate(timeout=timeout_s)
            if proc.returncode:
                raise subprocess.CalledProcessError(proc.returncode, cmd, out, err)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _cpu_features() -> str:
    """The CPU's feature flags (Linux ``/proc/cpuinfo``), or "" where they cannot be read."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def _check_defect_structure(jac, n: int) -> None:
    """The solver's condensing assumes defect row k depends on T_k, v_{k+1} and (k > 0) v_k only."""
    pattern = np.array(ca.DM(jac.sparsity(), 1).full()[:n], dtype=bool)
    allowed = np.zeros_like(pattern)
    for k in range(n):
        allowed[k, [k, n + k] + ([n + k - 1] if k else [])] = True
    if np.any(pattern & ~allowed) or not all(pattern[k, n + k] for k in range(n)):
        raise RuntimeError("NMPC defect rows do not have the multiple-shooting structure the solver condenses")


def _shift_index(chunks) -> np.ndarray:
    """Indices that shift each consecutive chunk of a vector (drop the first element, repeat the
    last; empty chunks skipped): the warm start's shift of the previous plan and multipliers."""
    parts, start = [], 0
    for size in chunks:
        if size:
            parts.append(start + np.minimum(np.arange(1, size + 1), size - 1))
        start += size
    return np.concatenate(parts) if parts else np.zeros(0, dtype=int)


def _default_budget(params: ParameterSet) -> float:
    bat = params.battery
    if bat is None:
        return float("inf")
    return bat.voltage_nominal_v * bat.capacity_ah * 3600.0
