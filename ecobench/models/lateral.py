"""Lateral motorcycle model of docs/method.md §6 (thesis §2.3.2, eqs. 2.45-2.60, §3.4).

States: longitudinal speed ``vx``, lateral speed ``vy``, yaw rate ``r`` and yaw angle ``psi``.
Inputs: wheel torque (or a prescribed speed profile), and the parametric inputs steering angle
``delta``, roll angle ``phi`` (lean relative to the road normal, so that the rear camber is
``phi``), road grade ``theta`` and bank ``beta``.

    M (dvx/dt - vy r) = T / Rw - F_aero - F_roll - M g sin(theta)
    M (dvy/dt + vx r) = Fyf + Fyr + M g cos(theta) sin(beta)
    Izz dr/dt         = Lf Fyf - Lr Fyr,        dpsi/dt = r

    alpha_f = delta cos(eps) - (vy + Lf r) / vx      alpha_r = -(vy - Lr r) / vx
    gamma_f = sin(eps) cos(phi) sin(delta) + sin(phi) cos(delta),   gamma_r = phi

The slip angles are in the thesis's small-angle form (eqs. 2.54-2.55, no arctan); the rear
slip uses ``-(vy - Lr r)`` of eq. 2.49 (eq. 2.55 prints ``+ Lr``, a typo: a yaw rate must turn the
rear contact point the other way from the front one). ``beta > 0`` means the road surface falls
towards the vehicle's left (+y), the inside of a left curve. The tyre force is either linear (``C1 alpha + C2 gamma``, the model being tuned) or the
magic formula of :mod:`ecobench.models.tyre` with the axle loads (used to make references).

Integration: the lateral pair ``(vy, r)`` is stiff at low speed (yaw time constants of a few
milliseconds), so it is advanced with the trapezoidal rule, implicit in ``(vy, r)`` with the tyre
forces linearised at the start of the step (exact for linear tyres); ``vx`` is explicit. Every
array operation is vectorised over the last axis, so ``N`` parameter values are simulated at once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ecobench.models.tyre import magic_formula_fy

#: states are clipped here: a diverging (unstable) parameter value stays finite and is flagged
STATE_LIMIT = 1.0e3
#: simulated longitudinal speed is kept above this (the model divides by vx)
VX_FLOOR_MPS = 0.5
#: |vy| (m/s) or |r| (rad/s) above these marks a simulation as diverged
DIVERGED_VY_MPS = 50.0
DIVERGED_R_RADPS = 20.0


@dataclass(frozen=True)
class LateralVehicle:
    """Constants of the lateral model (Table 3.7 for the thesis's study motorcycle)."""

    mass_kg: float
    yaw_inertia_kg_m2: float
    lf_m: float
    lr_m: float
    caster_rad: float
    wheel_radius_m: float
    drag_coefficient: float
    frontal_area_m2: float
    air_density_kg_m3: float
    rolling_mu0: float
    rolling_mu1_s2_per_m2: float
    gravity_mps2: float = 9.81

    @property
    def wheelbase_m(self) -> float:
        return self.lf_m + self.lr_m

    def static_loads_n(self) -> tuple[float, float]:
        """Front and rear static axle loads (N) on level road."""
        w = self.mass_kg * self.gravity_mps2
        return w * self.lr_m / self.wheelbase_m, w * self.lf_m / self.wheelbase_m

    @classmethod
    def from_params(cls, pset) -> LateralVehicle:
        """Build from a :class:`~ecobench.params.schema.ParameterSet` with [vehicle] and [lateral]."""
        pset.require("vehicle", "lateral")
        v, lat = pset.vehicle, pset.lateral
        return cls(
            mass_kg=v.mass_kg, yaw_inertia_kg_m2=lat.yaw_inertia_kg_m2, lf_m=lat.lf_m, lr_m=lat.lr_m,
            caster_rad=lat.caster_rad, wheel_radius_m=v.wheel_radius_m, drag_coefficient=v.drag_coefficient,
            frontal_area_m2=v.frontal_area_m2, air_density_kg_m3=v.air_density_kg_m3, rolling_mu0=v.rolling_mu0,
            rolling_mu1_s2_per_m2=v.rolling_mu1_s2_per_m2, gravity_mps2=v.gravity_mps2,
        )


@dataclass(frozen=True)
class LinearTyres:
    """Linear coefficients (N/rad), each a scalar or an array of ``N`` values to simulate at once."""

    cf1: np.ndarray | float
    cr1: np.ndarray | float
    cf2: np.ndarray | float
    cr2: np.ndarray | float

    def size(self) -> int:
        return int(np.broadcast(*(np.asarray(x) for x in (self.cf1, self.cr1, self.cf2, self.cr2))).size)

    def forces(self, alpha_f, alpha_r, gamma_f, gamma_r, fz_f, fz_r):
        """(Ff, Kf, Kgf, Fr, Kr, Kgr): forces, slip and camber slopes."""
        ff = self.cf1 * alpha_f + self.cf2 * gamma_f
        fr = self.cr1 * alpha_r + self.cr2 * gamma_r
        return ff, self.cf1, self.cf2, fr, self.cr1, self.cr2


@dataclass(frozen=True)
class MagicFormulaTyre:
    """Magic-formula coefficients of one tyre (see :func:`ecobench.models.tyre.magic_formula_fy`)."""

    b: float
    c: float
    mu: float
    e: float
    camber_per_n: float = 0.0

    def force_and_slopes(self, alpha, gamma, fz):
        f = magic_formula_fy(alpha, fz, self.b, self.c, self.mu, self.e, self.camber_per_n, gamma)
        h = 1e-6
        k = (magic_formula_fy(alpha + h, fz, self.b, self.c, self.mu, self.e) - magic_formula_fy(alpha - h, fz, self.b, self.c, self.mu, self.e)) / (2 * h)
        return f, k, self.camber_per_n * fz


@dataclass(frozen=True)
class MagicFormulaTyres:
    front: MagicFormulaTyre
    rear: MagicFormulaTyre

    def size(self) -> int:
        return 1

    def forces(self, alpha_f, alpha_r, gamma_f, gamma_r, fz_f, fz_r):
        ff, kf, kgf = self.front.force_and_slopes(alpha_f, gamma_f, fz_f)
        fr, kr, kgr = self.rear.force_and_slopes(alpha_r, gamma_r, fz_r)
        return ff, kf, kgf, fr, kr, kgr


@dataclass
class Drive:
    """Inputs at one instant. ``torque_nm`` None means ``vx_mps`` is prescribed."""

    steer_rad: float
    roll_rad: float
    grade_rad: float = 0.0
    bank_rad: float = 0.0
    torque_nm: float | None = None
    vx_mps: float | None = None
    vertical_curvature_per_m: float = 0.0


@dataclass
class State:
    vx: np.ndarray
    vy: np.ndarray
    r: np.ndarray
    yaw: np.ndarray

    @classmethod
    def initial(cls, n: int, vx: float, vy: float = 0.0, r: float = 0.0, yaw: float = 0.0) -> State:
        return cls(*(np.full(n, float(x)) for x in (vx, vy, r, yaw)))


def _camber(veh: LateralVehicle, u: Drive) -> tuple[float, float]:
    eps = veh.caster_rad
    gf = np.sin(eps) * np.cos(u.roll_rad) * np.sin(u.steer_rad) + np.sin(u.roll_rad) * np.cos(u.steer_rad)
    return float(gf), float(u.roll_rad)


def _loads(veh: LateralVehicle, u: Drive, vx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axle loads with grade, bank and the vertical curvature of a crest (no pitch transfer)."""
    normal = veh.mass_kg * (veh.gravity_mps2 * np.cos(u.grade_rad) * np.cos(u.bank_rad) + vx**2 * u.vertical_curvature_per_m)
    normal = np.maximum(normal, 1e-3 * veh.mass_kg * veh.gravity_mps2)
    return normal * veh.lr_m / veh.wheelbase_m, normal * veh.lf_m / veh.wheelbase_m


def _longitudinal_accel(veh: LateralVehicle, u: Drive, s: State) -> np.ndarray:
    m, g = veh.mass_kg, veh.gravity_mps2
    aero = 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * s.vx * np.abs(s.vx)
    roll = (veh.rolling_mu0 + veh.rolling_mu1_s2_per_m2 * s.vx**2) * m * g * np.cos(u.grade_rad)
    return (u.torque_nm / veh.wheel_radius_m - aero - roll - m * g * np.sin(u.grade_rad)) / m + s.vy * s.r


def _lateral_matrix(veh: LateralVehicle, kf, kr, vx):
    m, izz, lf, lr = veh.mass_kg, veh.yaw_inertia_kg_m2, veh.lf_m, veh.lr_m
    a11 = -(kf + kr) / (m * vx)
    a12 = -(kf * lf - kr * lr) / (m * vx) - vx
    a21 = -(lf * kf - lr * kr) / (izz * vx)
    a22 = -(lf**2 * kf + lr**2 * kr) / (izz * vx)
    return a11, a12, a21, a22


def step(veh: LateralVehicle, tyres, s: State, u0: Drive, u1: Drive, h: float) -> State:
    """Advance the state by ``h`` seconds from inputs ``u0`` to ``u1`` (see module docstring)."""
    m, izz, lf, lr, ce = veh.mass_kg, veh.yaw_inertia_kg_m2, veh.lf_m, veh.lr_m, np.cos(veh.caster_rad)
    if u0.torque_nm is None:
        vx1 = np.full_like(s.vx, float(u1.vx_mps))
    else:
        vx1 = np.clip(s.vx + h * _longitudinal_accel(veh, u0, s), VX_FLOOR_MPS, STATE_LIMIT)
    vx0 = s.vx
    gf0, gr0 = _camber(veh, u0)
    gf1, gr1 = _camber(veh, u1)
    wf0, wr0 = (s.vy + lf * s.r) / vx0, (s.vy - lr * s.r) / vx0
    sf0, sf1 = u0.steer_rad * ce, u1.steer_rad * ce
    fzf, fzr = _loads(veh, u0, vx0)
    ff, kf, kgf, fr, kr, kgr = tyres.forces(sf0 - wf0, -wr0, gf0, gr0, fzf, fzr)
    # force = -K w + G, with G exogenous over the step (exact for linear tyres)
    gf_0, gr_0 = ff + kf * wf0, fr + kr * wr0
    gf_1 = gf_0 + kf * (sf1 - sf0) + kgf * (gf1 - gf0)
    gr_1 = gr_0 + kgr * (gr1 - gr0)
    bank0 = m * veh.gravity_mps2 * np.cos(u0.grade_rad) * np.sin(u0.bank_rad)
    bank1 = m * veh.gravity_mps2 * np.cos(u1.grade_rad) * np.sin(u1.bank_rad)
    a11, a12, a21, a22 = _lateral_matrix(veh, kf, kr, vx0)
    rhs_vy = s.vy + 0.5 * h * (a11 * s.vy + a12 * s.r + (gf_0 + gr_0 + bank0 + gf_1 + gr_1 + bank1) / m)
    rhs_r = s.r + 0.5 * h * (a21 * s.vy + a22 * s.r + (lf * (gf_0 + gf_1) - lr * (gr_0 + gr_1)) / izz)
    b11, b12, b21, b22 = _lateral_matrix(veh, kf, kr, vx1)
    m11, m12, m21, m22 = 1 - 0.5 * h * b11, -0.5 * h * b12, -0.5 * h * b21, 1 - 0.5 * h * b22
    det = m11 * m22 - m12 * m21
    vy1 = np.clip((m22 * rhs_vy - m12 * rhs_r) / det, -STATE_LIMIT, STATE_LIMIT)
    r1 = np.clip((m11 * rhs_r - m21 * rhs_vy) / det, -STATE_LIMIT, STATE_LIMIT)
    yaw1 = np.clip(s.yaw + 0.5 * h * (s.r + r1), -1e6, 1e6)
    return State(vx1, vy1, r1, yaw1)


@dataclass
class LateralResponse:
    """Time series of one or ``N`` simulations: arrays of shape ``(n_time, N)``."""

    time_s: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    yaw_rad: np.ndarray
    diverged: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def to_pandas(self, index: int = 0) -> pd.DataFrame:
        """One simulation as a table with unit-named columns."""
        return pd.DataFrame({
            "time_s": self.time_s, "vx_mps": self.vx_mps[:, index], "vy_mps": self.vy_mps[:, index],
            "yaw_rate_radps": self.yaw_rate_radps[:, index], "yaw_rad": self.yaw_rad[:, index],
        })


def _is_diverged(s: State) -> np.ndarray:
    return (np.abs(s.vy) > DIVERGED_VY_MPS) | (np.abs(s.r) > DIVERGED_R_RADPS)


@dataclass
class DriveSeries:
    """Inputs sampled at ``time_s`` (linear in between). ``torque_nm`` None: ``vx_mps`` is prescribed."""

    time_s: np.ndarray
    steer_rad: np.ndarray
    roll_rad: np.ndarray
    grade_rad: np.ndarray
    bank_rad: np.ndarray
    torque_nm: np.ndarray | None = None
    vx_mps: np.ndarray | None = None
    vertical_curvature_per_m: np.ndarray | None = None

    def refine(self, max_step_s: float) -> tuple[DriveSeries, np.ndarray]:
        """The series on a grid with steps <= ``max_step_s``, and the indices of the original samples."""
        dt = np.diff(self.time_s)
        n_sub = np.maximum(1, np.ceil(dt / max_step_s - 1e-9).astype(int))
        frac = [k + np.arange(n) / n for k, n in enumerate(n_sub)]
        pos = np.concatenate([*frac, [self.time_s.size - 1.0]])
        sample_idx = np.concatenate([[0], np.cumsum(n_sub)])
        idx = np.arange(self.time_s.size, dtype=float)
        f = lambda a: None if a is None else np.interp(pos, idx, a)  # noqa: E731
        fine = DriveSeries(f(self.time_s), f(self.steer_rad), f(self.roll_rad), f(self.grade_rad), f(self.bank_rad),
                           f(self.torque_nm), f(self.vx_mps), f(self.vertical_curvature_per_m))
        return fine, sample_idx

    def at(self, i: int) -> Drive:
        pick = lambda a: None if a is None else float(a[i])  # noqa: E731
        return Drive(steer_rad=float(self.steer_rad[i]), roll_rad=float(self.roll_rad[i]), grade_rad=float(self.grade_rad[i]),
                     bank_rad=float(self.bank_rad[i]), torque_nm=pick(self.torque_nm), vx_mps=pick(self.vx_mps),
                     vertical_curvature_per_m=pick(self.vertical_curvature_per_m) or 0.0)


def simulate(
    veh: LateralVehicle,
    tyres,
    series: DriveSeries,
    initial: State,
    *,
    max_step_s: float = 0.025,
    observe: Callable[[int, State], None] | None = None,
) -> np.ndarray:
    """Integrate along the samples of ``series`` with steps of at most ``max_step_s``.

    ``observe(k, state)`` is called at every original sample ``k`` (from 0), so that callers can
    accumulate errors without storing ``N`` trajectories. Returns the per-simulation
    ``diverged`` flags. Linear tyres take a fast path (the same scheme, inputs precomputed).
    """
    fine, sample_idx = series.refine(max_step_s)
    if isinstance(tyres, LinearTyres):
        return _simulate_linear(veh, tyres, fine, sample_idx, initial, observe)
    s = initial
    diverged = _is_diverged(s)
    is_sample = np.full(fine.time_s.size, -1)
    is_sample[sample_idx] = np.arange(sample_idx.size)
    if observe is not None:
        observe(0, s)
    u_prev = fine.at(0)
    for i in range(1, fine.time_s.size):
        u_next = fine.at(i)
        s = step(veh, tyres, s, u_prev, u_next, float(fine.time_s[i] - fine.time_s[i - 1]))
        if is_sample[i] >= 0:
            diverged |= _is_diverged(s)
            if observe is not None:
                observe(int(is_sample[i]), s)
        u_prev = u_next
    return diverged


def _simulate_linear(veh, tyres: LinearTyres, fine: DriveSeries, sample_idx, initial: State, observe) -> np.ndarray:
    """:func:`step` specialised to linear tyres, vectorised over the coefficient arrays."""
    m, izz, lf, lr, g = veh.mass_kg, veh.yaw_inertia_kg_m2, veh.lf_m, veh.lr_m, veh.gravity_mps2
    n = initial.vx.size
    cf1, cr1, cf2, cr2 = (np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (tyres.cf1, tyres.cr1, tyres.cf2, tyres.cr2))
    p11, p12 = -(cf1 + cr1) / m, -(cf1 * lf - cr1 * lr) / m
    p21, p22 = -(lf * cf1 - lr * cr1) / izz, -(lf**2 * cf1 + lr**2 * cr1) / izz
    q_vy = np.stack([cf1 / m, cf2 / m, cr2 / m])  # (3, n)
    q_r = np.stack([lf * cf1 / izz, lf * cf2 / izz, -lr * cr2 / izz])
    # exogenous input sequences, one value per fine step
    eps = veh.caster_rad
    steer, roll = fine.steer_rad, fine.roll_rad
    sf = steer * np.cos(eps)
    gf = np.sin(eps) * np.cos(roll) * np.sin(steer) + np.sin(roll) * np.cos(steer)
    exo = np.stack([sf, gf, roll], axis=1)  # (n_fine, 3)
    exo_pair = exo[1:] + exo[:-1]  # trapezoid sums over each step
    bank = g * np.cos(fine.grade_rad) * np.sin(fine.bank_rad)
    bank_pair = bank[1:] + bank[:-1]
    hh_all = 0.5 * np.diff(fine.time_s)
    k_aero = 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 / m
    push = None if fine.torque_nm is None else fine.torque_nm / (veh.wheel_radius_m * m) - g * np.sin(fine.grade_rad)
    roll_c = g * np.cos(fine.grade_rad)
    mu0, mu1 = veh.rolling_mu0, veh.rolling_mu1_s2_per_m2
    vx, vy, r, yaw = (x.copy() for x in (initial.vx, initial.vy, initial.r, initial.yaw))
    diverged = _is_diverged(initial)
    is_sample = np.full(fine.time_s.size, -1)
    is_sample[sample_idx] = np.arange(sample_idx.size)
    if observe is not None:
        observe(0, State(vx, vy, r, yaw))
    block = max(1, int(2_000_000 // max(n, 1)))  # forcing computed by BLAS, ~16 MB at a time
    for b0 in range(0, exo_pair.shape[0], block):
        f_vy_blk = exo_pair[b0:b0 + block] @ q_vy + bank_pair[b0:b0 + block, None]
        f_r_blk = exo_pair[b0:b0 + block] @ q_r
        for jj in range(f_vy_blk.shape[0]):
            j = b0 + jj
            i = j + 1
            hh = hh_all[j]
            if push is None:
                vx1 = fine.vx_mps[i]
            else:
                acc = push[j] - k_aero * vx * np.abs(vx) - (mu0 + mu1 * vx * vx) * roll_c[j] + vy * r
                vx1 = np.maximum(vx + 2.0 * hh * acc, VX_FLOOR_MPS)
            a0, a1 = hh / vx, hh / vx1
            rhs_vy = vy + (p11 * a0) * vy + (p12 * a0 - hh * vx) * r + hh * f_vy_blk[jj]
            rhs_r = r + (p21 * a0) * vy + (p22 * a0) * r + hh * f_r_blk[jj]
            m11, m12 = 1.0 - p11 * a1, hh * vx1 - p12 * a1
            m21, m22 = -p21 * a1, 1.0 - p22 * a1
            inv_det = 1.0 / (m11 * m22 - m12 * m21)
            vy1 = (m22 * rhs_vy - m12 * rhs_r) * inv_det
            r1 = (m11 * rhs_r - m21 * rhs_vy) * inv_det
            yaw = yaw + hh * (r + r1)
            vx, vy, r = vx1, vy1, r1
            k = is_sample[i]
            if k >= 0:
                # clipping at the samples keeps an unstable (diverging) value finite
                vx = np.broadcast_to(np.clip(vx, VX_FLOOR_MPS, STATE_LIMIT), (n,)).copy()
                vy, r = np.clip(vy, -STATE_LIMIT, STATE_LIMIT), np.clip(r, -STATE_LIMIT, STATE_LIMIT)
                yaw = np.clip(yaw, -1e6, 1e6)
                diverged |= (np.abs(vy) > DIVERGED_VY_MPS) | (np.abs(r) > DIVERGED_R_RADPS)
                if observe is not None:
                    observe(int(k), State(vx, vy, r, yaw))
    return diverged


def simulate_response(
    veh: LateralVehicle, tyres, series: DriveSeries, initial: State, *, max_step_s: float = 0.025,
) -> LateralResponse:
    """Like :func:`simulate` but storing every trajectory (use for small ``N``)."""
    n_t, n = series.time_s.size, initial.vx.size
    out = {k: np.empty((n_t, n)) for k in ("vx", "vy", "r", "yaw")}

    def keep(k: int, s: State) -> None:
        for name in out:
            out[name][k] = getattr(s, name)

    diverged = simulate(veh, tyres, series, initial, max_step_s=max_step_s, observe=keep)
    return LateralResponse(series.time_s, out["vx"], out["vy"], out["r"], out["yaw"], diverged)
