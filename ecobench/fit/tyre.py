"""Tyre identifications (SPEC §6): the magic-formula fit and the linear-coefficient sensitivity sweep.

``fit_pacejka``
    B, C, mu (D = mu Fz), E and the camber-thrust coefficient fitted with lmfit to force-slip
    points across all the loads present (residuals divided by Fz, so every load counts alike);
    a per-load refit (C held at the global value) gives the cornering stiffness B*C*D per load;
    the linear coefficients follow at the nominal load: ``C1 = B C mu Fz_nom``,
    ``C2 = camber_per_n Fz_nom``.

``sensitivity_sweep``
    The one-at-a-time test of thesis §3.4 (Table 3.9): each linear coefficient in turn is swept
    over its grid with the other three at their a-priori values; every value is simulated along a
    reference run with the linear lateral model, all values of all four grids in ONE vectorised
    simulation. Errors per signal (longitudinal speed, lateral speed, yaw angle) are mean
    percentage errors::

        e = mean_k 100 |model_k - ref_k| / max(|ref_k|, 0.1 max_k |ref_k|)

    (the floor keeps a signal that crosses zero, as the lateral speed and the yaw of a figure of
    eight do, from dividing by zero). The combined error minimised is the weighted mean
    ``(w_vx e_vx + w_vy e_vy + w_yaw e_yaw) / (w_vx + w_vy + w_yaw)``, weights 1, 1, 1 unless
    stated. The prediction horizon is the time from the start over which the running mean of the
    yaw percentage error stays under 10 % (the thesis's 8 s before and 66 s after tuning).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import lmfit
import numpy as np

from ecobench.data.tables import numeric_column, pick_column, read_table, require_increasing
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate, FitResult, correlation_from_covariance
from ecobench.models.lateral import DriveSeries, LateralVehicle, LinearTyres, State, simulate
from ecobench.models.tyre import cornering_stiffness_n_per_rad, magic_formula_fy

#: a slip or camber angle above this in a ``_rad`` column is taken for degrees
MAX_PLAUSIBLE_RAD = 1.0
MIN_POINTS_PER_LOAD = 8
COEFFICIENTS = ("cf1", "cr1", "cf2", "cr2")
#: Table 3.9: (minimum, maximum, step) in N/rad
TABLE_3_9 = {"cf1": (5000.0, 90000.0, 100.0), "cr1": (5000.0, 90000.0, 100.0), "cf2": (0.0, 10000.0, 50.0), "cr2": (0.0, 10000.0, 50.0)}
SIGNALS = ("vx", "vy", "yaw")
HORIZON_ERROR_PCT = 10.0
FLOOR_FRACTION = 0.1


# --------------------------------------------------------------------------- force-slip data
@dataclass
class ForceSlip:
    """Force-slip points in SI: slip (rad), camber (rad), load (N), lateral force (N)."""

    alpha_rad: np.ndarray
    gamma_rad: np.ndarray
    fz_n: np.ndarray
    fy_n: np.ndarray
    where: str = "data"


def _angle_column(frame, base: str, *, what: str, required: bool = True) -> np.ndarray | None:
    names = [f"{base}_rad", f"{base}_deg"]
    if not required and not any(n in frame.columns for n in names):
        return None
    col = pick_column(frame, names, what=what)
    values = numeric_column(frame, col)
    if col.endswith("_deg"):
        return np.radians(values)
    big = np.abs(values) > MAX_PLAUSIBLE_RAD
    if big.any():
        row = int(np.flatnonzero(big)[0])
        raise InputError(
            f"{frame.attrs.get('path', 'table')}: column '{col}' row {row + 2}: {values[row]:g} rad looks like degrees "
            f"(|angle| > {MAX_PLAUSIBLE_RAD:g} rad); rename the column to '{base}_deg' or convert to radians"
        )
    return values


def load_force_slip(path: str | os.PathLike) -> ForceSlip:
    """Read ``slip_angle_rad`` (or ``_deg``), ``fy_n``, ``fz_n`` and optional ``camber_rad`` (or ``_deg``).

    Raises
    ------
    InputError
        Missing columns, text or NaN cells, an angle in a ``_rad`` column that looks like degrees,
        a load <= 0.
    """
    frame = read_table(path, min_rows=5)
    alpha = _angle_column(frame, "slip_angle", what="slip angle")
    gamma = _angle_column(frame, "camber", what="camber angle", required=False)
    fy = numeric_column(frame, pick_column(frame, ["fy_n"], what="lateral force"))
    fz = numeric_column(frame, pick_column(frame, ["fz_n"], what="vertical load"))
    bad = fz <= 0
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"{path}: column 'fz_n' row {row + 2}: load {fz[row]:g} N; expected > 0")
    return ForceSlip(alpha, np.zeros_like(alpha) if gamma is None else gamma, fz, fy, str(path))


def load_groups(fz_n: np.ndarray, rel_tol: float = 0.02) -> np.ndarray:
    """Group index per point: loads within ``rel_tol`` of each other share a group (sorted)."""
    order = np.argsort(fz_n)
    groups = np.empty(fz_n.size, dtype=int)
    g, ref = 0, fz_n[order[0]]
    for i in order:
        if fz_n[i] > ref * (1 + rel_tol):
            g, ref = g + 1, fz_n[i]
        groups[i] = g
    return groups


# --------------------------------------------------------------------------- magic-formula fit
def _start_values(d: ForceSlip) -> dict[str, float]:
    fn = d.fy_n / d.fz_n
    mu0 = max(float(np.max(np.abs(fn))), 0.05)
    small = np.abs(d.alpha_rad) <= max(0.02, np.quantile(np.abs(d.alpha_rad), 0.15))
    design = np.column_stack([d.alpha_rad[small], d.gamma_rad[small], np.ones(small.sum())])
    coef = np.linalg.lstsq(design, fn[small], rcond=None)[0] if small.sum() >= 3 else np.array([10.0 * mu0, 0.0, 0.0])
    slope = float(coef[0]) if coef[0] > 0 else 10.0 * mu0
    c0 = 1.3
    return {"b": slope / (c0 * mu0), "c": c0, "mu": mu0, "e": 0.0, "camber_per_n": float(coef[1])}


def _mf_params(start: dict[str, float], camber_free: bool) -> lmfit.Parameters:
    p = lmfit.Parameters()
    p.add("b", value=min(max(start["b"], 0.05), 190.0), min=0.01, max=200.0)
    p.add("c", value=start["c"], min=0.3, max=3.0)
    p.add("mu", value=start["mu"], min=0.01, max=5.0)
    p.add("e", value=start["e"], min=-10.0, max=1.0)
    p.add("camber_per_n", value=start["camber_per_n"] if camber_free else 0.0, min=-10.0, max=10.0, vary=camber_free)
    return p


def _mf_residual(p: lmfit.Parameters, d: ForceSlip, fz_scale: np.ndarray) -> np.ndarray:
    v = p.valuesdict()
    model = magic_formula_fy(d.alpha_rad, d.fz_n, v["b"], v["c"], v["mu"], v["e"], v["camber_per_n"], d.gamma_rad)
    return (model - d.fy_n) / fz_scale


#: (C, E) starting points: the magic formula has separate basins (e.g. C ~ 2, E ~ 1 mimics a
#: stiff C ~ 1.4 curve), so the fit starts from each and keeps the lowest chi-square
STARTS = ((1.3, 0.0), (1.6, 0.5), (1.1, -1.0), (1.9, 0.9))


def _best_of_starts(d: ForceSlip, camber_free: bool):
    start = _start_values(d)
    best = None
    for c0, e0 in STARTS:
        s = start | {"c": c0, "e": e0, "b": start["b"] * start["c"] / c0}
        out = lmfit.minimize(_mf_residual, _mf_params(s, camber_free), args=(d, d.fz_n), method="least_squares")
        if out.success and (best is None or out.chisqr < best.chisqr):
            best = out
    return best


def _per_load(d: ForceSlip, groups: np.ndarray, c: float, camber: float) -> list[dict]:
    """B, D, E refitted per load (C and camber held), with B*C*D per load."""
    rows = []
    for g in np.unique(groups):
        m = groups == g
        sub = ForceSlip(d.alpha_rad[m], d.gamma_rad[m], d.fz_n[m], d.fy_n[m])
        fz = float(np.mean(sub.fz_n))
        row = {"fz_n": fz, "n_points": int(m.sum()), "cornering_stiffness_n_per_rad": None, "b": None, "mu": None, "e": None}
        if m.sum() >= MIN_POINTS_PER_LOAD and np.ptp(sub.alpha_rad) > 0:
            p = _mf_params(_start_values(sub), camber_free=False)
            p["c"].set(value=c, vary=False)
            p["camber_per_n"].set(value=camber, vary=False)
            out = lmfit.minimize(_mf_residual, p, args=(sub, sub.fz_n), method="least_squares")
            if out.success:
                b, mu, e = (out.params[n].value for n in ("b", "mu", "e"))
                row.update(b=float(b), mu=float(mu), e=float(e), cornering_stiffness_n_per_rad=float(b * c * mu * fz))
        rows.append(row)
    return rows


def fit_pacejka(d: ForceSlip, nominal_load_n: float | None = None) -> FitResult | FailedEstimate:
    """Fit the magic formula with camber term across loads (see module docstring).

    Parameters
    ----------
    d
        Force-slip points (:func:`load_force_slip`).
    nominal_load_n
        Load at which the linear coefficients are given; defaults to the median load (a warning says so).

    Returns
    -------
    FitResult
        ``values``: ``b, c, mu, e, camber_per_n, cornering_stiffness_n_per_rad`` (C1 at the nominal
        load), ``camber_stiffness_n_per_rad`` (C2), ``nominal_load_n``; ``quality``:
        ``rms_error_n``, ``rms_error_fraction_of_d``, ``r_squared``, ``aic``, ``bic``;
        ``extra["per_load"]``: one row per load with B*C*D from the global model and a per-load refit.

    Example
    -------
    >>> from ecobench.synth.tyre import force_slip_data, TRUE_FRONT
    >>> pts = force_slip_data(seed=1)
    >>> res = fit_pacejka(ForceSlip(*(pts[c].to_numpy() for c in ("slip_angle_rad", "camber_rad", "fz_n", "fy_n"))), 1359.3)
    >>> round(res.values["cornering_stiffness_n_per_rad"] / 37700, 2)
    1.0
    """
    if np.ptp(d.alpha_rad) <= 0:
        return FailedEstimate("tyre_pacejka", "all points have the same slip angle; need a slip sweep", cause="data")
    if d.alpha_rad.size < 5:
        return FailedEstimate("tyre_pacejka", f"only {d.alpha_rad.size} points; need at least 5", cause="data")
    warnings: list[str] = []
    camber_free = bool(np.ptp(d.gamma_rad) > 1e-6 or np.any(np.abs(d.gamma_rad) > 1e-6))
    if not camber_free:
        warnings.append("no camber in the data: camber_per_n fixed at 0 (the camber coefficient C2 is not identified)")
    if np.max(np.abs(d.alpha_rad)) < 0.05:
        warnings.append(f"slip only up to {np.max(np.abs(d.alpha_rad)):.3g} rad: the peak (mu) and E are poorly identified")
    out = _best_of_starts(d, camber_free)
    if out is None:
        return FailedEstimate("tyre_pacejka", "no convergence from any starting point")
    v = {k: float(out.params[k].value) for k in ("b", "c", "mu", "e", "camber_per_n")}
    groups = load_groups(d.fz_n)
    if nominal_load_n is None:
        nominal_load_n = float(np.median(d.fz_n))
        warnings.append(f"no nominal load given: the linear coefficients are at the median load {nominal_load_n:.6g} N")
    c1 = float(cornering_stiffness_n_per_rad(nominal_load_n, v["b"], v["c"], v["mu"]))
    c2 = v["camber_per_n"] * nominal_load_n
    free = [k for k in ("b", "c", "mu", "e", "camber_per_n") if out.params[k].vary]
    cov = out.covar if getattr(out, "covar", None) is not None else None
    stderr = {k: (float(out.params[k].stderr) if out.params[k].stderr is not None else None) for k in v}
    stderr["cornering_stiffness_n_per_rad"] = _c1_stderr(v, free, cov, nominal_load_n)
    stderr["camber_stiffness_n_per_rad"] = None if stderr["camber_per_n"] is None else stderr["camber_per_n"] * nominal_load_n
    model = magic_formula_fy(d.alpha_rad, d.fz_n, v["b"], v["c"], v["mu"], v["e"], v["camber_per_n"], d.gamma_rad)
    resid = d.fy_n - model
    ss_tot = float(np.sum((d.fy_n - d.fy_n.mean()) ** 2))
    per_load = _per_load(d, groups, v["c"], v["camber_per_n"])
    for row in per_load:
        row["cornering_stiffness_global_n_per_rad"] = float(cornering_stiffness_n_per_rad(row["fz_n"], v["b"], v["c"], v["mu"]))
    warnings += _proportionality_warning(per_load, nominal_load_n)
    return FitResult(
        kind="tyre_pacejka",
        values=v | {"cornering_stiffness_n_per_rad": c1, "camber_stiffness_n_per_rad": float(c2), "nominal_load_n": float(nominal_load_n)},
        stderr=stderr,
        correlation=correlation_from_covariance(cov),
        residuals=resid,
        quality={
            "rms_error_n": float(np.sqrt(np.mean(resid**2))),
            "rms_error_fraction_of_d": float(np.sqrt(np.mean((resid / (v["mu"] * d.fz_n)) ** 2))),
            "r_squared": 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 0.0,
            "aic": float(out.aic), "bic": float(out.bic), "n_points": int(d.alpha_rad.size),
            "n_loads": int(groups.max() + 1), "camber_identified": camber_free,
        },
        extra={"per_load": per_load, "correlation_order": free},
        warnings=warnings,
    )


def _proportionality_warning(per_load: list[dict], nominal_load_n: float) -> list[str]:
    """Warn when B*C*D is not proportional to the load (the global model assumes it is)."""
    rows = [r for r in per_load if r["cornering_stiffness_n_per_rad"] is not None]
    if len(rows) < 2:
        return []
    dev = max(abs(r["cornering_stiffness_n_per_rad"] / r["cornering_stiffness_global_n_per_rad"] - 1) for r in rows)
    if dev <= 0.05:
        return []
    fz = np.array([r["fz_n"] for r in rows])
    k = np.array([r["cornering_stiffness_n_per_rad"] for r in rows])
    msg = f"cornering stiffness is not proportional to the load (per-load fits differ from the global model by up to {100 * dev:.0f} %)"
    if fz.min() <= nominal_load_n <= fz.max():
        msg += f"; interpolated per-load fits give {float(np.interp(nominal_load_n, fz, k)):.5g} N/rad at the nominal load"
    return [msg]


def _c1_stderr(v: dict, free: list[str], cov: np.ndarray | None, fz: float) -> float | None:
    """Delta-method standard error of B*C*mu*Fz."""
    if cov is None:
        return None
    grad = {"b": v["c"] * v["mu"] * fz, "c": v["b"] * v["mu"] * fz, "mu": v["b"] * v["c"] * fz}
    g = np.array([grad.get(k, 0.0) for k in free])
    return float(np.sqrt(max(g @ cov @ g, 0.0)))


def pacejka_table(result: FitResult, axle: str) -> dict:
    """The ``[tyre.pacejka_<axle>]`` (and ``[tyre.pacejka]``) table of a fit."""
    v = result.values
    return {
        "b": v["b"], "c": v["c"], "d_per_n": v["mu"], "e": v["e"], "camber_per_n": v["camber_per_n"],
        "nominal_load_n": v["nominal_load_n"], "axle": axle, "cornering_stiffness_n_per_rad": v["cornering_stiffness_n_per_rad"],
        "rms_error_fraction_of_d": result.quality["rms_error_fraction_of_d"],
    }


def tyre_section(result: FitResult, axle: str, existing: dict | None, fallback: dict[str, float]) -> dict:
    """``[tyre]`` with this axle's linear coefficients replaced and the other axle kept.

    ``existing`` is the current ``[tyre]`` table (or None); ``fallback`` gives the other axle's
    coefficients when there is none (the a-priori Table 3.8 values), noted in ``sources``.
    """
    if axle not in ("front", "rear"):
        raise InputError(f"--axle {axle}: expected 'front' or 'rear'")
    sec = dict(existing or {})
    sec.pop("provenance", None)
    sources = dict(sec.get("sources", {}))
    other = "rear" if axle == "front" else "front"
    for kind, key in (("cornering", "1"), ("camber", "2")):
        name = f"{other}_{kind}_n_per_rad"
        if name not in sec:
            sec[name] = fallback[("cf" if other == "front" else "cr") + key]
            sources[name] = "a priori, Table 3.8 (not fitted)"
    v = result.values
    sec[f"{axle}_cornering_n_per_rad"] = v["cornering_stiffness_n_per_rad"]
    sources[f"{axle}_cornering_n_per_rad"] = f"fit-tyre pacejka: B*C*D at {v['nominal_load_n']:.6g} N"
    if result.quality["camber_identified"] or f"{axle}_camber_n_per_rad" not in sec:
        sec[f"{axle}_camber_n_per_rad"] = max(v["camber_stiffness_n_per_rad"], 0.0)
        sources[f"{axle}_camber_n_per_rad"] = f"fit-tyre pacejka: camber_per_n * {v['nominal_load_n']:.6g} N"
        if v["camber_stiffness_n_per_rad"] < 0:
            sources[f"{axle}_camber_n_per_rad"] += f" (fitted {v['camber_stiffness_n_per_rad']:.4g} < 0, clipped to 0: the lateral model needs >= 0)"
    table = pacejka_table(result, axle)
    sec[f"pacejka_{axle}"] = table
    sec["pacejka"] = table
    sec["sources"] = sources
    return sec


# --------------------------------------------------------------------------- reference runs
@dataclass
class ReferenceRun:
    """A reference run in SI. ``torque_nm`` None: the speed profile ``vx_mps`` is an input."""

    time_s: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    yaw_rad: np.ndarray
    steer_rad: np.ndarray
    roll_rad: np.ndarray
    grade_rad: np.ndarray
    bank_rad: np.ndarray
    torque_nm: np.ndarray | None = None
    yaw_rate_radps: np.ndarray | None = None
    where: str = "reference"

    def series(self) -> DriveSeries:
        """The inputs of the run for :func:`ecobench.models.lateral.simulate`."""
        return DriveSeries(self.time_s, self.steer_rad, self.roll_rad, self.grade_rad, self.bank_rad, self.torque_nm, self.vx_mps)

    def initial(self, n: int) -> State:
        r0 = float(self.yaw_rate_radps[0]) if self.yaw_rate_radps is not None else float(np.gradient(self.yaw_rad, self.time_s)[0])
        return State.initial(n, self.vx_mps[0], self.vy_mps[0], r0, self.yaw_rad[0])


def _opt_angle(frame, base: str, size: int) -> np.ndarray:
    got = _angle_column(frame, base, what=base, required=False)
    return np.zeros(size) if got is None else got


def load_reference(path: str | os.PathLike) -> ReferenceRun:
    """Read a reference run.

    Columns: ``time_s``, ``vx_mps`` (or ``vx_kmh``), ``vy_mps``, ``yaw_rad`` (or ``yaw_deg``),
    ``steer_rad``, ``roll_rad`` (or ``_deg``), optional ``torque_nm`` (wheel torque; without it the
    longitudinal speed follows ``vx`` and its error is zero), ``grade_rad``, ``bank_rad``,
    ``yaw_rate_radps``.

    Raises
    ------
    InputError
        Missing columns, time not strictly increasing, a speed <= 0 (the model divides by vx),
        steering/roll/grade/bank in a ``_rad`` column that look like degrees.
    """
    frame = read_table(path, min_rows=3)
    where = str(path)
    time_s = numeric_column(frame, pick_column(frame, ["time_s"], what="time"))
    require_increasing(time_s, where=where, column="time_s")
    vcol = pick_column(frame, ["vx_mps", "vx_kmh"], what="longitudinal speed")
    vx = numeric_column(frame, vcol) * (1 / 3.6 if vcol == "vx_kmh" else 1.0)
    bad = vx <= 0
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"{where}: column '{vcol}' row {row + 2}: speed {vx[row]:g}; the lateral model divides by the speed, expected > 0 "
                         "(cut the standstill parts out of the run)")
    vy = numeric_column(frame, pick_column(frame, ["vy_mps"], what="lateral speed"))
    ycol = pick_column(frame, ["yaw_rad", "yaw_deg"], what="yaw angle")
    yaw = numeric_column(frame, ycol) * (np.pi / 180 if ycol == "yaw_deg" else 1.0)
    steer = _angle_column(frame, "steer", what="steering angle")
    roll = _angle_column(frame, "roll", what="roll angle")
    torque = numeric_column(frame, "torque_nm") if "torque_nm" in frame.columns else None
    rate = numeric_column(frame, "yaw_rate_radps") if "yaw_rate_radps" in frame.columns else None
    n = time_s.size
    return ReferenceRun(time_s, vx, vy, yaw, steer, roll, _opt_angle(frame, "grade", n), _opt_angle(frame, "bank", n), torque, rate, where)


# --------------------------------------------------------------------------- sensitivity sweep
def parse_range(text: str) -> tuple[str, tuple[float, float, float]]:
    """``"cf1=5000:90000:100"`` -> ``("cf1", (5000, 90000, 100))``.

    Raises
    ------
    InputError
        Unknown coefficient, malformed numbers, ``min >= max``, ``step <= 0``, negative values.
    """
    name, sep, spec = text.partition("=")
    name = name.strip().lower()
    if not sep or name not in COEFFICIENTS:
        raise InputError(f"--range '{text}': expected NAME=MIN:MAX:STEP with NAME one of {', '.join(COEFFICIENTS)}")
    parts = spec.split(":")
    try:
        lo, hi, stp = (float(x) for x in parts)
    except ValueError:
        raise InputError(f"--range '{text}': expected three numbers MIN:MAX:STEP") from None
    if not np.isfinite([lo, hi, stp]).all():
        raise InputError(f"--range '{text}': values must be finite")
    if lo >= hi:
        raise InputError(f"--range '{text}': min {lo:g} >= max {hi:g}; expected min < max")
    if stp <= 0:
        raise InputError(f"--range '{text}': step {stp:g}; expected > 0")
    if lo < 0:
        raise InputError(f"--range '{text}': min {lo:g}; tyre coefficients must be >= 0")
    if (hi - lo) / stp > 1e5:
        raise InputError(f"--range '{text}': {int((hi - lo) / stp)} values; at most 100000 per coefficient")
    return name, (lo, hi, stp)


def grid_values(lo: float, hi: float, step: float) -> np.ndarray:
    """``lo, lo + step, ..., <= hi`` (Table 3.9 style, both ends included when on the grid)."""
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return lo + step * np.arange(n)


class _ErrorAccumulator:
    """Per-sample percentage errors summed over time for every simulation (no trajectories kept)."""

    def __init__(self, run: ReferenceRun, n: int, track_horizon: bool = False) -> None:
        self.run = run
        self.ref = {"vx": run.vx_mps, "vy": run.vy_mps, "yaw": run.yaw_rad}
        self.scale = {k: np.maximum(np.abs(v), FLOOR_FRACTION * max(float(np.max(np.abs(v))), 1e-9)) for k, v in self.ref.items()}
        self.sums = {k: np.zeros(n) for k in SIGNALS}
        self.count = 0
        self.track_horizon = track_horizon
        self.horizon_s = np.full(n, np.nan)
        self.running_yaw: list[np.ndarray] = []

    def __call__(self, k: int, s: State) -> None:
        if k == 0:
            return
        for name, model in (("vx", s.vx), ("vy", s.vy), ("yaw", s.yaw)):
            self.sums[name] += 100.0 * np.abs(model - self.ref[name][k]) / self.scale[name][k]
        self.count += 1
        if self.track_horizon:
            running = self.sums["yaw"] / self.count
            self.running_yaw.append(running.copy())
            crossed = np.isnan(self.horizon_s) & (running > HORIZON_ERROR_PCT)
            self.horizon_s[crossed] = self.run.time_s[k] - self.run.time_s[0]

    def errors(self) -> dict[str, np.ndarray]:
        return {k: v / max(self.count, 1) for k, v in self.sums.items()}

    def horizons(self) -> np.ndarray:
        duration = self.run.time_s[-1] - self.run.time_s[0]
        return np.where(np.isnan(self.horizon_s), duration, self.horizon_s)


def simulate_errors(
    vehicle: LateralVehicle, run: ReferenceRun, tyres: LinearTyres, *, max_step_s: float = 0.025, horizon: bool = False,
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray | None, list[np.ndarray]]:
    """Mean percentage errors per signal of ``N`` linear-tyre simulations along ``run``.

    Returns ``(errors, diverged, horizon_s or None, running yaw error per sample)``.
    """
    n = tyres.size()
    acc = _ErrorAccumulator(run, n, track_horizon=horizon)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        diverged = simulate(vehicle, tyres, run.series(), run.initial(n), max_step_s=max_step_s, observe=acc)
    return acc.errors(), diverged, (acc.horizons() if horizon else None), acc.running_yaw


def combined_error(errors: dict[str, np.ndarray], weights: dict[str, float]) -> np.ndarray:
    """Weighted mean of the per-signal mean percentage errors."""
    total = sum(weights.values())
    return sum(weights[k] * errors[k] for k in SIGNALS) / total


@dataclass
class SensitivityResult(FitResult):
    """A :class:`FitResult` that also carries the error curves (kept out of the JSON summary)."""

    curves: dict = field(default_factory=dict)


def _mean_errors(vehicle, runs, tyres, max_step_s, horizon=False):
    """Per-signal errors averaged over the reference runs; diverged if in any run; per-run details."""
    per_run = [simulate_errors(vehicle, r, tyres, max_step_s=max_step_s, horizon=horizon) for r in runs]
    errors = {k: np.mean([pr[0][k] for pr in per_run], axis=0) for k in SIGNALS}
    diverged = np.logical_or.reduce([pr[1] for pr in per_run])
    return errors, diverged, per_run


def _one_pass(vehicle, runs, centre, values, weights, max_step_s):
    """One one-at-a-time sweep around ``centre``: all values of all coefficients in one simulation per run."""
    columns = {c: [] for c in COEFFICIENTS}
    for name, vals in values.items():
        for c in COEFFICIENTS:
            columns[c].append(vals if c == name else np.full(vals.size, centre[c]))
    tyres = LinearTyres(*(np.concatenate(columns[c]) for c in COEFFICIENTS))
    errors, diverged, _ = _mean_errors(vehicle, runs, tyres, max_step_s)
    combined = np.where(diverged, np.inf, combined_error(errors, weights))
    table, curves, candidates, start = [], {}, [], 0
    for name, vals in values.items():
        sl = slice(start, start + vals.size)
        start += vals.size
        j = int(np.argmin(combined[sl]))
        curves[name] = {"values": vals, "diverged": diverged[sl], "combined": combined[sl], **{k: errors[k][sl] for k in SIGNALS}}
        table.append({
            "coefficient": name, "iteration": j + 1, "value": float(vals[j]), "held_at": float(centre[name]),
            "combined_error_pct": float(combined[sl][j]), **{f"{k}_error_pct": float(errors[k][sl][j]) for k in SIGNALS},
            "n_values": int(vals.size), "n_diverged": int(diverged[sl].sum()),
        })
        candidates.append((float(combined[sl][j]), centre | {name: float(vals[j])}))
    return table, curves, candidates, int(tyres.size()), diverged


def _set_rows(sets, err, div, hor, weights) -> list[dict]:
    comb = combined_error(err, weights)
    return [{
        "coefficients": {c: float(s[c]) for c in COEFFICIENTS}, **{f"{k}_error_pct": float(err[k][i]) for k in SIGNALS},
        "combined_error_pct": float(comb[i]) if not div[i] else float("inf"), "yaw_horizon_s": float(hor[i]), "diverged": bool(div[i]),
    } for i, s in enumerate(sets)]


def _evaluate_sets(vehicle, runs, sets: list[dict], weights, max_step_s):
    """Errors (averaged over runs), combined error, yaw horizon (shortest over runs) of a few sets.

    Also returns the rows of every run and the running yaw error of the first run.
    """
    tyres = LinearTyres(*(np.array([s[c] for s in sets]) for c in COEFFICIENTS))
    err, div, per_run = _mean_errors(vehicle, runs, tyres, max_step_s, horizon=True)
    hor = np.min([pr[2] for pr in per_run], axis=0)
    rows = _set_rows(sets, err, div, hor, weights)
    each = [_set_rows(sets, pr[0], pr[1], pr[2], weights) for pr in per_run]
    return rows, np.array(per_run[0][3]), each


def sensitivity_sweep(
    vehicle: LateralVehicle,
    run: ReferenceRun | Sequence[ReferenceRun],
    a_priori: dict[str, float],
    grid: dict[str, tuple[float, float, float]] | None = None,
    *,
    weights: dict[str, float] | None = None,
    passes: int = 1,
    max_step_s: float = 0.025,
) -> SensitivityResult | FailedEstimate:
    """The one-at-a-time sweep of thesis §3.4 (see module docstring).

    Parameters
    ----------
    run
        One reference run, or several (e.g. the constant-speed and variable-speed runs): the
        errors of every value are then averaged over the runs, and the yaw horizon is the
        shortest of the runs' (each run's own figures are in ``extra["per_reference"]``).
    a_priori
        ``cf1, cr1, cf2, cr2`` (N/rad), the values held while another coefficient is swept.
    grid
        Coefficient -> (min, max, step); coefficients left out are not swept. Default Table 3.9.
    weights
        Weights of ``vx, vy, yaw`` in the combined error (default 1, 1, 1).
    passes
        1 is the thesis's test. With more, each further pass sweeps again around the best set
        found so far (coordinate descent), one vectorised simulation per pass.

    Returns
    -------
    SensitivityResult
        ``extra["table"]``: the Table-3.10-like rows of the last pass (coefficient, 1-based
        iteration in its grid, minimising value, errors there, the value the others were held at).
        ``extra["one_at_a_time"]``: the set made of the four minimisers of the first pass together
        (the thesis's reading of Table 3.10). ``values``: the tuned set, the lowest combined error
        among the a-priori set, that combination and the best single-coefficient change (a
        one-at-a-time minimiser found with the others at their a-priori values may not combine
        well, which a warning reports). ``extra["a_priori"]`` / ``extra["tuned"]``: errors and
        yaw prediction horizon; ``quality``: error reductions (%) of tuned against a priori.
        ``curves`` (not in the JSON summary): every swept value's errors, and the running yaw
        error over time, for :func:`ecobench.report.tyre.plot_sensitivity`.

    Example
    -------
    >>> from ecobench.models.lateral import LateralVehicle
    >>> from ecobench.params.presets import load_preset
    >>> from ecobench.params.presets.lateral_study import A_PRIORI
    >>> from ecobench.data.cycles import dataset_path
    >>> run = load_reference(dataset_path("tyre/reference_10mps.csv"))
    >>> res = sensitivity_sweep(LateralVehicle.from_params(load_preset("lateral-study")), run, A_PRIORI,
    ...                         {"cr1": (5000.0, 90000.0, 5000.0)})
    >>> res.extra["tuned"]["yaw_error_pct"] < res.extra["a_priori"]["yaw_error_pct"]
    True
    """
    grid = dict(TABLE_3_9 if grid is None else grid)
    weights = {"vx": 1.0, "vy": 1.0, "yaw": 1.0} | (weights or {})
    if any(w < 0 for w in weights.values()) or sum(weights.values()) <= 0:
        return FailedEstimate("tyre_sensitivity", f"weights {weights}: must be >= 0 and not all zero", cause="data")
    if passes < 1:
        return FailedEstimate("tyre_sensitivity", f"passes {passes}: must be >= 1", cause="data")
    values = {name: grid_values(*grid[name]) for name in COEFFICIENTS if name in grid}
    if not values:
        return FailedEstimate("tyre_sensitivity", "no coefficient to sweep", cause="data")
    runs = [run] if isinstance(run, ReferenceRun) else list(run)
    if not runs:
        return FailedEstimate("tyre_sensitivity", "no reference run", cause="data")
    a_priori = {c: float(a_priori[c]) for c in COEFFICIENTS}
    best, n_sims, n_div, history, first = dict(a_priori), 0, 0, [], None
    for _ in range(passes):
        table, curves, candidates, n, diverged = _one_pass(vehicle, runs, best, values, weights, max_step_s)
        n_sims, n_div = n_sims + n, n_div + int(diverged.sum())
        combo = best | {row["coefficient"]: row["value"] for row in table}
        single = min(candidates, key=lambda c: c[0])[1]
        # one small vectorised run scores a priori, the combination, the best single change, the best so far
        sets = [a_priori, combo, single, best]
        evals, running, each = _evaluate_sets(vehicle, runs, sets, weights, max_step_s)
        i_best = int(np.argmin([e["combined_error_pct"] for e in evals]))
        best = dict(sets[i_best])
        first = first or (evals, running, each)
        history.append({"combination": combo, "combination_combined_error_pct": evals[1]["combined_error_pct"],
                        "best": dict(best), "best_combined_error_pct": evals[i_best]["combined_error_pct"]})
        tun, run_tuned, each_tuned = evals[i_best], running[:, i_best], [rows[i_best] for rows in each]
    if not np.isfinite(tun["combined_error_pct"]):
        return FailedEstimate("tyre_sensitivity", "every simulated value diverged; check the reference run and the vehicle")
    (apr, oat, *_), run_first, each_first = first
    per_reference = [{"reference": r.where, "duration_s": float(r.time_s[-1] - r.time_s[0]), "a_priori": rows[0], "tuned": tuned}
                     for r, rows, tuned in zip(runs, each_first, each_tuned)]
    for row in table:
        row["a_priori"] = a_priori[row["coefficient"]]
    reduction = {f"{k}_error_reduction_pct": _reduction(apr[f"{k}_error_pct"], tun[f"{k}_error_pct"]) for k in SIGNALS}
    reduction["combined_error_reduction_pct"] = _reduction(apr["combined_error_pct"], tun["combined_error_pct"])
    warnings = _sweep_warnings(runs, table, n_sims, n_div, apr, oat)
    return SensitivityResult(
        kind="tyre_sensitivity",
        values=dict(best),
        stderr={c: None for c in COEFFICIENTS},
        residuals=np.empty(0),
        quality={**reduction, "yaw_horizon_a_priori_s": apr["yaw_horizon_s"], "yaw_horizon_tuned_s": tun["yaw_horizon_s"],
                 "n_simulations": n_sims, "n_diverged": n_div, "passes": passes,
                 "n_references": len(runs), "duration_s": float(sum(r.time_s[-1] - r.time_s[0] for r in runs)),
                 "n_samples": int(sum(r.time_s.size for r in runs))},
        extra={"table": table, "a_priori": apr, "one_at_a_time": oat, "tuned": tun, "per_reference": per_reference,
               "passes_history": history, "weights": weights,
               "error_definition": "mean over samples of 100|model-ref|/max(|ref|, 0.1 max|ref|); combined = weighted mean of vx, vy, yaw",
               "horizon_definition": f"time from the start until the running mean yaw error first exceeds {HORIZON_ERROR_PCT:g} %"},
        warnings=warnings,
        curves=curves | {"running_yaw_error_pct": {"time_s": runs[0].time_s[1:] - runs[0].time_s[0], "a_priori": run_first[:, 0], "one_at_a_time": run_first[:, 1], "tuned": run_tuned}},
    )


def _sweep_warnings(runs: list[ReferenceRun], table: list[dict], n_sims: int, n_div: int, apr: dict, oat: dict) -> list[str]:
    warnings = []
    for r in runs:
        if r.torque_nm is None:
            warnings.append(f"{r.where}: no torque_nm column: the longitudinal speed follows the reference, its error is zero by construction")
    if n_div:
        warnings.append(f"{n_div} of {n_sims} simulated values diverged (unstable linear model); they are never chosen")
    for row in table:
        if row["iteration"] in (1, row["n_values"]) and row["n_values"] > 1:
            warnings.append(f"{row['coefficient']}: the minimum is at the end of its range ({row['value']:g}); widen the range")
    if oat["combined_error_pct"] > apr["combined_error_pct"]:
        warnings.append("the four one-at-a-time minimisers together do worse than the a-priori set; the tuned set is the best set simulated instead")
    return warnings


def _reduction(before: float, after: float) -> float:
    return float(100.0 * (before - after) / before) if before > 0 else 0.0


def tuned_tyre_section(result: FitResult, existing: dict | None) -> dict:
    """``[tyre]`` with the tuned linear coefficients (Pacejka sub-tables kept)."""
    sec = dict(existing or {})
    sec.pop("provenance", None)
    sources = dict(sec.get("sources", {}))
    names = {"cf1": "front_cornering_n_per_rad", "cr1": "rear_cornering_n_per_rad", "cf2": "front_camber_n_per_rad", "cr2": "rear_camber_n_per_rad"}
    for c, key in names.items():
        sec[key] = result.values[c]
        sources[key] = "fit-tyre sensitivity (one-at-a-time sweep, thesis §3.4)"
    sec["sources"] = sources
    return sec
