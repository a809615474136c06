"""Fit the paraboloid efficiency model to a map, with the thesis's error analysis (thesis §4.2, §4.2.1).

Two methods:

* ``"nonlinear"`` (default): least squares of all five parameters with lmfit, unweighted over
  every selected feasible point like the thesis. The paraboloid is a quadratic in speed and
  torque without cross term, so an ordinary linear least-squares fit of
  ``[1, n, n^2, T, T^2]`` is its exact unconstrained optimum; that is the starting point, and
  lmfit then solves the bounded problem (``B1, B2 >= 0``, ``0 < B0 <= 100``, centres within two
  axis spans of the data) with an analytic Jacobian and reports standard errors and
  correlations. Speed and torque are scaled to their spans inside the fit.
* ``"centroid"``: the thesis's procedure: the centre of the highest-efficiency island first
  (points within ``island_drop_pct`` of the top of the map, the connected piece of the grid
  that holds the most of them, efficiency-weighted centroid), then linear least squares of
  ``eta`` on ``[1, -(n - n_c)^2, -(T - T_c)^2]`` for B0, B1, B2.

Censored points (a picture's colour-bar ends, see :mod:`ecobench.data.map_image`) say only that
the efficiency is at or below (``censored`` -1) or at or above (+1) their value. With
``censored="bound"`` (default) they are one-sided constraints: a censored-low point adds
``max(surface - value, 0)`` to the residuals, a censored-high one ``min(surface - value, 0)``, so
the surface is penalised only on the wrong side of the bound; ``"drop"`` leaves them out. Either
way the error figures are over the exact points, and the censored ones are counted with how far
the surface crosses their bounds.

Torque enters as ``|T|`` for the generating region (and for ``"both"``), which is how
:func:`ecobench.models.efficiency.efficiency_pct` evaluates the fitted section when braking.

Error analysis (``error = fitted surface - map``, percentage points): (a) every feasible map
point of the region, with the surface as fitted; (b) the operating points of a drive cycle and
(c) the operating points of any trace, with the model as the simulator uses it (clipped to
``[floor_pct, B0]``), against the map interpolated at those points.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from types import SimpleNamespace

import lmfit
import numpy as np
import pandas as pd

from ecobench.data.efficiency_map import EfficiencyMap
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate, FitResult, correlation_from_covariance
from ecobench.models.efficiency import efficiency_pct, paraboloid_pct

METHODS = ("nonlinear", "centroid")
REGIONS = ("motoring", "generating", "both")
WEIGHTS = ("none", "efficiency")
CENSORED_MODES = ("bound", "drop")
PARAM_NAMES = ("b0_pct", "b1_per_rpm2", "b2_per_nm2", "speed_center_rpm", "torque_center_nm")
N_PARAMETERS = 5
#: a cycle whose points fall off the map more often than this gets a warning
OUTSIDE_WARN_FRACTION = 0.2


@dataclass(frozen=True)
class FitOptions:
    """How to fit (validated when made).

    Attributes
    ----------
    method
        ``"nonlinear"`` or ``"centroid"``.
    region
        ``"motoring"`` (T >= 0), ``"generating"`` (T <= 0, fitted on |T|) or ``"both"``.
    min_efficiency_pct
        Fit only points at or above this efficiency.
    speed_window_rpm, torque_window_nm
        Fit only points inside these ``(min, max)`` windows (torque as fitted, i.e. |T| for
        the generating region).
    weight
        ``"none"`` (the thesis) or ``"efficiency"`` (weight proportional to the efficiency,
        which favours the high-efficiency region the vehicle drives in).
    floor_pct
        Lower clip of the model in simulation (recorded in the section).
    island_drop_pct
        Centroid method: the island is the points within this many percentage points of the
        99th percentile of the map.
    max_nfev
        Most residual evaluations of the nonlinear fit (``None``: lmfit's default).
    censored
        ``"bound"`` (censored points as one-sided constraints) or ``"drop"`` (left out).
    """

    method: str = "nonlinear"
    region: str = "motoring"
    min_efficiency_pct: float | None = None
    speed_window_rpm: tuple[float, float] | None = None
    torque_window_nm: tuple[float, float] | None = None
    weight: str = "none"
    floor_pct: float = 5.0
    island_drop_pct: float = 2.0
    max_nfev: int | None = None
    censored: str = "bound"

    def __post_init__(self) -> None:
        for name, value, allowed in (("method", self.method, METHODS), ("region", self.region, REGIONS),
                                     ("weight", self.weight, WEIGHTS), ("censored", self.censored, CENSORED_MODES)):
            if value not in allowed:
                raise InputError(f"--{name} {value}: expected one of {', '.join(allowed)}")
        for name, window in (("speed-window", self.speed_window_rpm), ("torque-window", self.torque_window_nm)):
            if window is not None and not window[0] < window[1]:
                raise InputError(f"--{name} {window[0]:g} {window[1]:g}: the minimum must be below the maximum")
        if not 0.0 <= self.floor_pct < 100.0:
            raise InputError(f"`floor_pct` {self.floor_pct:g}: expected 0 <= floor < 100")
        if self.min_efficiency_pct is not None and not 0.0 <= self.min_efficiency_pct < 100.0:
            raise InputError(f"`min_efficiency` {self.min_efficiency_pct:g}: expected a percentage in [0, 100)")
        if self.island_drop_pct <= 0:
            raise InputError(f"`island_drop` {self.island_drop_pct:g}: must be > 0 percentage points")
        if self.max_nfev is not None and self.max_nfev < 1:
            raise InputError(f"`max_evaluations` {self.max_nfev}: must be >= 1")


# ---------------------------------------------------------------------------------------------
# point selection


def region_torque(torque_nm: np.ndarray, region: str) -> tuple[np.ndarray, np.ndarray]:
    """Mask of points in ``region`` and the torque as fitted (|T| outside pure motoring)."""
    t = np.asarray(torque_nm, dtype=float)
    if region == "motoring":
        return t >= 0, t
    if region == "generating":
        return t <= 0, np.abs(t)
    return np.ones(t.shape, dtype=bool), np.abs(t)


def select_points(speed_rpm: np.ndarray, torque_nm: np.ndarray, efficiency: np.ndarray,
                  options: FitOptions, censored: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Which points the fit uses: feasible, in the region, inside the windows (and, with
    ``options.censored == "drop"``, not censored).

    Returns
    -------
    mask, torque_fit, counts
        Boolean mask, the torque as fitted, and how many points each rule removed.
    """
    feasible = np.isfinite(efficiency)
    in_region, torque_fit = region_torque(torque_nm, options.region)
    mask = feasible & in_region
    counts = {"n_points": int(efficiency.size), "n_feasible": int(feasible.sum()),
              "n_in_region": int(mask.sum())}
    if options.min_efficiency_pct is not None:
        mask &= ~(efficiency < options.min_efficiency_pct)
    if options.speed_window_rpm is not None:
        lo, hi = options.speed_window_rpm
        mask &= (speed_rpm >= lo) & (speed_rpm <= hi)
    if options.torque_window_nm is not None:
        lo, hi = options.torque_window_nm
        mask &= (torque_fit >= lo) & (torque_fit <= hi)
    if censored is not None:
        cens = np.asarray(censored)
        counts["n_censored_low"] = int((mask & (cens < 0)).sum())
        counts["n_censored_high"] = int((mask & (cens > 0)).sum())
        if options.censored == "drop":
            mask &= cens == 0
    counts["n_fitted"] = int(mask.sum())
    return mask, torque_fit, counts


def _check_support(speed: np.ndarray, torque: np.ndarray, region: str) -> FailedEstimate | None:
    if speed.size < N_PARAMETERS:
        return FailedEstimate("efficiency", f"{speed.size} feasible points in the {region} region after selection; "
                              f"need at least {N_PARAMETERS} (one per parameter)", cause="data")
    for name, values in (("speed", speed), ("torque", torque)):
        distinct = np.unique(np.round(values, 9)).size
        if distinct < 3:
            return FailedEstimate("efficiency", f"only {distinct} distinct {name} value(s) among the selected points; "
                                  f"a paraboloid needs at least 3 along each axis", cause="data")
    return None


# ---------------------------------------------------------------------------------------------
# the fits


def _scales(speed: np.ndarray, torque: np.ndarray) -> tuple[float, float, float, float]:
    """Offsets (mid-range) and spans that make both axes O(1) inside the fit."""
    n0, t0 = 0.5 * (speed.min() + speed.max()), 0.5 * (torque.min() + torque.max())
    return float(n0), float(max(np.ptp(speed), 1e-9)), float(t0), float(max(np.ptp(torque), 1e-9))


def _linear_start(s: np.ndarray, t: np.ndarray, eta: np.ndarray, w: np.ndarray) -> dict[str, float]:
    """Scaled parameters from the linear least-squares quadratic (exact when curvatures > 0)."""
    design = np.column_stack([np.ones_like(s), s, s * s, t, t * t])
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(design * sw[:, None], eta * sw, rcond=None)
    best = int(np.argmax(eta))
    start = {}
    for key, c1, c2, x in (("s", coef[1], coef[2], s), ("t", coef[3], coef[4], t)):
        if c2 < -1e-9:
            curv, centre = -c2, c1 / (-2.0 * c2)
        else:  # not concave along this axis: start gently curved at the best point
            curv, centre = 1e-3, float(x[best])
        start[f"b_{key}"], start[f"c_{key}"] = float(curv), float(np.clip(centre, -2.4, 2.4))
    start["b0"] = float(np.clip(coef[0] + start["b_s"] * start["c_s"] ** 2 + start["b_t"] * start["c_t"] ** 2, 1e-3, 100.0))
    return start


def _model_scaled(p: dict, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    return p["b0"] - p["b_s"] * (s - p["c_s"]) ** 2 - p["b_t"] * (t - p["c_t"]) ** 2


def _hinge(model: np.ndarray, eta: np.ndarray, cens: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Residual ``model - eta`` with censored points one-sided (0 on the right side of their
    bound), and the mask of the points whose residual is active."""
    r = model - eta
    if cens is None:
        return r, np.ones(r.shape, dtype=bool)
    active = (cens == 0) | ((cens < 0) & (r > 0)) | ((cens > 0) & (r < 0))
    return np.where(active, r, 0.0), active


def _nonlinear(speed, torque, eta, w, options: FitOptions, cens: np.ndarray | None = None):
    """lmfit on scaled axes; returns (values, covariance or None, info dict) or a FailedEstimate."""
    n0, sn, t0, st = _scales(speed, torque)
    s, t = (speed - n0) / sn, (torque - t0) / st
    sw = np.sqrt(w)
    exact = np.ones(s.shape, dtype=bool) if cens is None else cens == 0
    start = _linear_start(s[exact], t[exact], eta[exact], w[exact])
    params = lmfit.Parameters()
    params.add("b0", value=start["b0"], min=0.0, max=100.0)
    params.add("b_s", value=start["b_s"], min=0.0)
    params.add("b_t", value=start["b_t"], min=0.0)
    params.add("c_s", value=start["c_s"], min=-2.5, max=2.5)
    params.add("c_t", value=start["c_t"], min=-2.5, max=2.5)

    def residual(p):
        return sw * _hinge(_model_scaled(p.valuesdict(), s, t), eta, cens)[0]

    def jacobian(p):
        v = p.valuesdict()
        ds, dt = s - v["c_s"], t - v["c_t"]
        active = _hinge(_model_scaled(v, s, t), eta, cens)[1]
        cols = [np.ones_like(s), -ds * ds, -dt * dt, 2.0 * v["b_s"] * ds, 2.0 * v["b_t"] * dt]
        return np.column_stack(cols) * (sw * active)[:, None]

    with warnings.catch_warnings():
        # lmfit takes square roots of a singular covariance's diagonal; that case is handled below
        warnings.simplefilter("ignore", RuntimeWarning)
        out = lmfit.minimize(residual, params, method="least_squares", Dfun=jacobian, max_nfev=options.max_nfev)
    if not out.success or getattr(out, "aborted", False):
        return FailedEstimate("efficiency", f"no convergence after {out.nfev} evaluations ({out.message})")
    v = {k: out.params[k].value for k in ("b0", "b_s", "b_t", "c_s", "c_t")}
    values = {
        "b0_pct": v["b0"], "b1_per_rpm2": v["b_s"] / sn**2, "b2_per_nm2": v["b_t"] / st**2,
        "speed_center_rpm": n0 + v["c_s"] * sn, "torque_center_nm": t0 + v["c_t"] * st,
    }
    cov = None
    if (out.covar is not None and int(exact.sum()) > N_PARAMETERS and np.all(np.isfinite(out.covar))
            and np.all(np.diag(out.covar) > 0)):
        scale = np.diag([1.0, 1.0 / sn**2, 1.0 / st**2, sn, st])
        cov = scale @ out.covar @ scale
    at_bound = [k for k in ("b0", "b_s", "b_t", "c_s", "c_t")
                if np.isclose(out.params[k].value, out.params[k].min, atol=1e-9) or np.isclose(out.params[k].value, out.params[k].max, atol=1e-9)]
    names = dict(zip(("b0", "b_s", "b_t", "c_s", "c_t"), PARAM_NAMES))
    return values, cov, {"nfev": int(out.nfev), "at_bound": [names[k] for k in at_bound],
                         "dof": int(exact.sum() - N_PARAMETERS)}


def _island_centre(speed, torque, eta, drop_pct: float) -> tuple[float, float, int, float]:
    """Centre of the highest-efficiency island: (speed, torque, n points, level)."""
    level = float(np.percentile(eta, 99)) - drop_pct
    island = eta >= level
    us, ut = np.unique(speed), np.unique(torque)
    if us.size * ut.size <= 4 * speed.size:  # points on a (possibly partial) grid: keep one connected piece
        from scipy.ndimage import label

        image = np.zeros((ut.size, us.size), dtype=bool)
        ii, jj = np.searchsorted(ut, torque), np.searchsorted(us, speed)
        image[ii[island], jj[island]] = True
        labels, count = label(image, structure=np.ones((3, 3)))
        if count > 1:
            lab = labels[ii, jj]
            score = [float(np.sum((eta - level)[island & (lab == k)])) for k in range(1, count + 1)]
            island &= lab == (int(np.argmax(score)) + 1)
    wgt = eta[island] - level + 1e-9
    return (float(np.average(speed[island], weights=wgt)), float(np.average(torque[island], weights=wgt)),
            int(island.sum()), level)


def _centroid(speed, torque, eta, w, options: FitOptions, cens: np.ndarray | None = None):
    exact = np.ones(speed.shape, dtype=bool) if cens is None else cens == 0
    nc, tc, n_island, level = _island_centre(speed[exact], torque[exact], eta[exact], options.island_drop_pct)
    design = np.column_stack([np.ones_like(speed), -(speed - nc) ** 2, -(torque - tc) ** 2])
    sw = np.sqrt(w)
    # censored points as one-sided constraints: an active set, the points on the wrong side of
    # their bound held at it, until no more change (a few rounds)
    use = exact.copy()
    for _ in range(20):
        coef, *_ = np.linalg.lstsq(design[use] * sw[use, None], eta[use] * sw[use], rcond=None)
        if cens is None:
            break
        active = _hinge(design @ coef, eta, cens)[1]
        if np.array_equal(active, use):
            break
        use = active
    b0, b1, b2 = (float(c) for c in coef)
    if b1 < 0 or b2 < 0:
        axis = "speed" if b1 < 0 else "torque"
        return FailedEstimate("efficiency", f"linear least squares around the island centre gave a negative {axis} "
                              "curvature (the map does not fall off that way); use `method` nonlinear")
    dof = int(exact.sum()) - 3
    cov3 = None
    if dof > 0:
        resid = (eta[use] - design[use] @ coef) * sw[use]
        cov3 = float(resid @ resid) / dof * np.linalg.pinv((design[use] * w[use, None]).T @ design[use])
    values = {"b0_pct": b0, "b1_per_rpm2": b1, "b2_per_nm2": b2, "speed_center_rpm": nc, "torque_center_nm": tc}
    return values, cov3, {"island_points": n_island, "island_level_pct": level, "at_bound": [], "dof": int(dof)}


def fit_efficiency(
    samples,
    torque_nm: np.ndarray | None = None,
    efficiency_pct: np.ndarray | None = None,
    options: FitOptions | None = None,
    *,
    weights: np.ndarray | None = None,
    censored: np.ndarray | None = None,
) -> FitResult | FailedEstimate:
    """Fit the paraboloid to efficiency samples.

    Parameters
    ----------
    samples
        Speeds in rpm (array), or a frame / :class:`EfficiencyMap` with ``speed_rpm``,
        ``torque_nm``, ``efficiency_pct`` (then leave ``torque_nm`` and ``efficiency_pct`` out).
    torque_nm, efficiency_pct
        Torques (Nm, negative = generating) and efficiencies (percent, NaN = infeasible).
    options
        :class:`FitOptions` (method, region, selection, weighting, floor).
    weights
        Optional per-point weights (multiplied with ``options.weight``).
    censored
        Optional per-point -1 / 0 / +1: at or below / equal to / at or above ``efficiency_pct``
        (default: a frame's ``censored`` column, or the map's ``censored``); handled as
        ``options.censored`` says.

    Returns
    -------
    FitResult
        ``values``: ``b0_pct, b1_per_rpm2, b2_per_nm2, speed_center_rpm, torque_center_nm``
        with ``stderr`` and ``correlation`` (that order; centres have no standard error with the
        centroid method); ``quality``: RMS/mean/min/max error (surface - map) over the fitted
        points, R^2, AIC/BIC; ``residuals``: map - surface at the fitted points. Censored
        points are counted (``n_censored_low/high``) and their bound crossings summarised
        (``censored_violation_rms_pct``), never in the error figures. A
        :class:`FailedEstimate` when the points cannot support a paraboloid or the fit fails.

    Example
    -------
    >>> from ecobench.synth.efficiency_map import paraboloid_map
    >>> res = fit_efficiency(paraboloid_map(seed=1, noise_pct=0.2))
    >>> round(res.values["speed_center_rpm"]), round(res.values["torque_center_nm"])
    (158, 73)
    """
    options = options or FitOptions()
    speed, torque, eta, cens_all = _arrays(samples, torque_nm, efficiency_pct, censored)
    mask, torque_fit, counts = select_points(speed, torque, eta, options, cens_all)
    s, t, e = speed[mask], torque_fit[mask], eta[mask]
    cens = None if cens_all is None or not np.any(cens_all[mask]) else cens_all[mask]
    exact = np.ones(s.shape, dtype=bool) if cens is None else cens == 0
    failed = _check_support(s[exact], t[exact], options.region)
    if failed is not None:
        if counts["n_in_region"] < N_PARAMETERS <= counts["n_feasible"]:
            other = "generating" if options.region == "motoring" else "motoring"
            failed.reason += f" ({counts['n_feasible']} feasible points in the whole map: try `region` {other} or both)"
        return failed
    w = np.ones_like(e) if options.weight == "none" else np.maximum(e, 1e-3) / 100.0
    if weights is not None:
        w = w * np.asarray(weights, dtype=float)[mask]
        if not (np.isfinite(w).all() and (w >= 0).all() and w.sum() > 0):
            raise InputError("weights must be finite, >= 0 and not all zero")
    fitted = (_nonlinear if options.method == "nonlinear" else _centroid)(s, t, e, w, options, cens)
    if isinstance(fitted, FailedEstimate):
        return fitted
    values, cov, info = fitted
    return _result(values, cov, info, s, t, e, w, counts, options, cens)


def _arrays(samples, torque_nm, efficiency_pct, censored=None):
    """(speed, torque, efficiency, censored or None) as flat float arrays."""
    if isinstance(samples, EfficiencyMap):
        c = samples.censored if censored is None else censored
        return samples.speed_rpm, samples.torque_nm, samples.efficiency_pct, _censored(c, samples.speed_rpm.size)
    if isinstance(samples, pd.DataFrame):
        missing = [c for c in ("speed_rpm", "torque_nm", "efficiency_pct") if c not in samples.columns]
        if missing:
            raise InputError(f"samples lack column(s) {', '.join(missing)}")
        if censored is None and "censored" in samples.columns:
            censored = samples["censored"].to_numpy()
        samples, torque_nm, efficiency_pct = samples["speed_rpm"], samples["torque_nm"], samples["efficiency_pct"]
    if torque_nm is None or efficiency_pct is None:
        raise InputError("give speed, torque and efficiency arrays (or one frame with all three)")
    arrays = [np.asarray(a, dtype=float).ravel() for a in (samples, torque_nm, efficiency_pct)]
    if len({a.size for a in arrays}) != 1:
        raise InputError("speed, torque and efficiency arrays have different lengths")
    if not (np.isfinite(arrays[0]).all() and np.isfinite(arrays[1]).all()):
        raise InputError("speed and torque must be finite numbers (mark infeasible points with NaN efficiency)")
    return arrays[0], arrays[1], arrays[2], _censored(censored, arrays[0].size)


def _censored(censored, size: int) -> np.ndarray | None:
    if censored is None:
        return None
    c = np.asarray(censored, dtype=float).ravel()
    if c.size != size or not np.isin(c, (-1, 0, 1)).all():
        raise InputError("censored flags must be -1, 0 or +1, one per point")
    return c.astype(np.int8)


def error_stats(model_pct: np.ndarray, data_pct: np.ndarray) -> dict:
    """Mean, RMS, min, max of ``model - data`` (percentage points) and the point count."""
    err = np.asarray(model_pct, dtype=float) - np.asarray(data_pct, dtype=float)
    if err.size == 0:
        return {"n_points": 0, "mean_error_pct": None, "rms_error_pct": None, "min_error_pct": None, "max_error_pct": None}
    return {"n_points": int(err.size), "mean_error_pct": float(err.mean()), "rms_error_pct": float(np.sqrt(np.mean(err**2))),
            "min_error_pct": float(err.min()), "max_error_pct": float(err.max())}


def _result(values, cov, info, s, t, e, w, counts, options: FitOptions, cens=None) -> FitResult:
    model_all = paraboloid_pct(s, t, **values)
    exact = np.ones(s.shape, dtype=bool) if cens is None else cens == 0
    e_all = e
    model, e, w = model_all[exact], e[exact], w[exact]
    stats = error_stats(model, e)
    rss = float(np.sum(w * (e - model) ** 2))
    n = e.size
    k = N_PARAMETERS if options.method == "nonlinear" else 3
    tss = float(np.sum(w * (e - np.average(e, weights=w)) ** 2))
    quality = {
        "rms_error_pct": stats["rms_error_pct"], "mean_error_pct": stats["mean_error_pct"],
        "min_error_pct": stats["min_error_pct"], "max_error_pct": stats["max_error_pct"],
        "r_squared": 1.0 - rss / tss if tss > 0 else float("nan"),
        "aic": n * np.log(max(rss, 1e-300) / n) + 2 * k, "bic": n * np.log(max(rss, 1e-300) / n) + np.log(n) * k,
        "chi_square": rss, **counts,
    }
    if "nfev" in info:
        quality["evaluations"] = info["nfev"]
    if cens is not None:
        crossing = _hinge(model_all, e_all, cens)[0][~exact]
        quality["censored_violation_rms_pct"] = float(np.sqrt(np.mean(crossing**2))) if crossing.size else 0.0
        quality["n_censored_violated"] = int(np.count_nonzero(np.abs(crossing) > 1e-9))
    stderr: dict[str, float | None] = {name: None for name in PARAM_NAMES}
    correlation = None
    caveats: list[str] = []
    if cov is not None:
        size = cov.shape[0]
        for i, name in enumerate(PARAM_NAMES[:size]):
            stderr[name] = float(np.sqrt(max(cov[i, i], 0.0)))
        correlation = correlation_from_covariance(cov) if size == N_PARAMETERS else None
    elif info.get("dof", 1) <= 0:
        caveats.append("standard errors unavailable: as many parameters as points (no degree of freedom left)")
    elif options.method == "nonlinear":
        caveats.append("standard errors unavailable: the fit's covariance matrix is singular (a parameter is not determined by the data)")
    for name in info.get("at_bound", []):
        caveats.append(f"{name} ended at a bound of the fit (the unconstrained optimum lies beyond it)")
    extra = {"method": options.method, "region": options.region, "weight": options.weight,
             "floor_pct": options.floor_pct, "parameter_order": list(PARAM_NAMES)}
    if counts.get("n_censored_low", 0) or counts.get("n_censored_high", 0):
        extra["censored"] = {
            "mode": options.censored, "n_low": counts["n_censored_low"], "n_high": counts["n_censored_high"],
            "treatment": ("one-sided bounds: a censored point counts only when the surface is on the wrong side of it"
                          if options.censored == "bound" else "left out of the fit"),
        }
    if options.method == "centroid":
        extra["island"] = {"n_points": info["island_points"], "level_pct": info["island_level_pct"]}
    return FitResult(kind="efficiency", values={k2: float(v) for k2, v in values.items()}, stderr=stderr,
                     correlation=correlation, residuals=e - model, quality=quality, extra=extra, warnings=caveats)


# ---------------------------------------------------------------------------------------------
# error analysis


def as_section(result: FitResult) -> SimpleNamespace:
    """The fitted values as an object :func:`ecobench.models.efficiency.efficiency_pct` accepts."""
    return SimpleNamespace(**result.values, floor_pct=result.extra.get("floor_pct", 5.0))


def model_pct(result: FitResult, speed_rpm, torque_nm) -> np.ndarray:
    """The fitted model as the simulator evaluates it (|T|, clipped to ``[floor_pct, B0]``)."""
    section = as_section(result)
    floor = min(section.floor_pct, section.b0_pct - 1e-9)
    return np.clip(efficiency_pct(speed_rpm, torque_nm, section), floor, section.b0_pct)


def map_errors(result: FitResult, emap: EfficiencyMap) -> dict:
    """Error analysis (a): the surface as fitted against every feasible map point of the region
    (exact points; censored ones are counted with how many the surface crosses)."""
    in_region, torque_fit = region_torque(emap.torque_nm, result.extra["region"])
    m = in_region & emap.feasible
    cens = emap.censored
    exact = m if cens is None else m & (cens == 0)
    surface = paraboloid_pct(emap.speed_rpm[exact], torque_fit[exact], **result.values)
    stats = error_stats(surface, emap.efficiency_pct[exact])
    if cens is not None:
        c = m & (cens != 0)
        crossing = _hinge(paraboloid_pct(emap.speed_rpm[c], torque_fit[c], **result.values),
                          emap.efficiency_pct[c], cens[c])[0]
        stats["n_censored"] = int(c.sum())
        stats["n_censored_violated"] = int(np.count_nonzero(np.abs(crossing) > 1e-9))
    return stats


def _exact_map(emap: EfficiencyMap) -> EfficiencyMap:
    """The map without its censored points (they carry bounds, not values to interpolate)."""
    if emap.censored is None or not np.any(emap.censored):
        return emap
    eta = np.where(emap.censored == 0, emap.efficiency_pct, np.nan)
    return EfficiencyMap(emap.speed_rpm, emap.torque_nm, eta, emap.source, emap.format, list(emap.notes),
                         list(emap.warnings), emap.speed_axis_rpm, emap.torque_axis_nm)


def _on_map_errors(result: FitResult, emap: EfficiencyMap, speed: np.ndarray, torque: np.ndarray,
                   use: np.ndarray) -> dict:
    lookup_t = torque if emap.has_generating else np.abs(torque)
    data = np.full(speed.shape, np.nan)
    if use.any():
        data[use] = emap.interpolate(speed[use], lookup_t[use])
    on_map = use & np.isfinite(data)
    stats = error_stats(model_pct(result, speed[on_map], torque[on_map]), data[on_map])
    stats.update({"n_in_region": int(use.sum()), "n_outside_map": int((use & ~on_map).sum())})
    return stats


def operating_point_errors(result: FitResult, emap: EfficiencyMap, points: pd.DataFrame) -> dict:
    """Error analysis (b)/(c): clipped model against the map interpolated at operating points.

    The figures are over the points of the fitted region (by the sign of torque); points where
    the map has no value (outside its feasible area) are counted and left out. With the
    motoring region, ``braking`` gives the same figures over the braking points, where the
    simulator also uses the paraboloid (at ``|T|``): they are compared with the map's generating
    region when it has one, else with the motoring map at ``|T|`` (docs/method.md §2).
    """
    speed = np.asarray(points["speed_rpm"], dtype=float)
    torque = np.asarray(points["torque_nm"], dtype=float)
    region = result.extra["region"]
    emap = _exact_map(emap)
    use = {"motoring": torque > 0, "generating": torque < 0}.get(region, torque != 0)
    stats = _on_map_errors(result, emap, speed, torque, use)
    stats["n_total"] = int(speed.size)
    if region == "motoring" and (torque < 0).any():
        stats["braking"] = _on_map_errors(result, emap, speed, torque, torque < 0)
    return stats


def fit_efficiency_map(
    emap: EfficiencyMap,
    options: FitOptions | None = None,
    *,
    cycle_points: pd.DataFrame | None = None,
    cycle_name: str | None = None,
    trace_points: pd.DataFrame | None = None,
    trace_name: str | None = None,
) -> FitResult | FailedEstimate:
    """Fit a map and run the thesis's error analysis.

    Parameters
    ----------
    emap
        The map (:func:`ecobench.data.efficiency_map.load_efficiency_map` or ``map_from_samples``).
    cycle_points
        Operating points of a drive cycle (:func:`ecobench.models.operating_points.cycle_operating_points`).
    trace_points
        Operating points from a trace (:func:`ecobench.data.efficiency_map.load_operating_points`).

    Returns
    -------
    FitResult
        As :func:`fit_efficiency`, with ``extra["error_analysis"]`` holding ``map`` and, when
        given, ``cycle`` and ``operating_points``; ``quality`` ``rms/mean/min/max_error_pct``
        are the map figures (a) (``fit_*`` the same over the fitted points only);
        ``extra["map"]`` describes the map and what was assumed reading it.
    """
    options = options or FitOptions()
    result = fit_efficiency(emap, options=options)
    if isinstance(result, FailedEstimate):
        return result
    analysis = {"map": map_errors(result, emap)}
    for stat in ("rms", "mean", "min", "max"):  # figures over the fitted points kept as fit_*
        result.quality[f"fit_{stat}_error_pct"] = result.quality[f"{stat}_error_pct"]
        result.quality[f"{stat}_error_pct"] = analysis["map"][f"{stat}_error_pct"]
    for key, points, name in (("cycle", cycle_points, cycle_name), ("operating_points", trace_points, trace_name)):
        if points is None:
            continue
        stats = operating_point_errors(result, emap, points)
        if name:
            stats["source"] = name
        if key == "cycle" and "clipped" in points:
            stats["n_torque_clipped"] = int(np.asarray(points["clipped"]).sum())
        analysis[key] = stats
        if stats["n_in_region"] and stats["n_outside_map"] > OUTSIDE_WARN_FRACTION * stats["n_in_region"]:
            result.warnings.append(f"{stats['n_outside_map']} of {stats['n_in_region']} {key.replace('_', ' ')} points "
                                   f"fall outside the map's feasible area and were left out of the error figures")
        if stats["n_points"] == 0:
            result.warnings.append(f"no {key.replace('_', ' ')} point lies on the map in the {options.region} region")
    result.extra["error_analysis"] = analysis
    result.extra["map"] = emap.summary()
    result.checks += efficiency_checks(result, emap, options)
    result.warnings[:0] = list(emap.warnings)
    return result


def efficiency_section(result: FitResult) -> dict:
    """The ``[efficiency]`` table for a fitted result (provenance added by the caller)."""
    v = result.values
    section = {name: float(v[name]) for name in PARAM_NAMES}
    section.update({f"{name}_stderr": result.stderr.get(name) for name in PARAM_NAMES})
    section = {k: val for k, val in section.items() if val is not None}
    analysis = result.extra.get("error_analysis", {})
    section.update({
        "floor_pct": float(min(result.extra["floor_pct"], v["b0_pct"] - 1e-6)),
        "rms_error_pct": float(result.quality["rms_error_pct"]),
        "region": result.extra["region"], "method": result.extra["method"],
        "n_points": int(result.quality["n_fitted"]),
    })
    if "map" in analysis and analysis["map"]["n_points"]:
        section["mean_error_pct"] = analysis["map"]["mean_error_pct"]
        section["max_abs_error_pct"] = max(abs(analysis["map"]["min_error_pct"]), abs(analysis["map"]["max_error_pct"]))
    if analysis.get("cycle", {}).get("rms_error_pct") is not None:
        section["cycle_rms_error_pct"] = analysis["cycle"]["rms_error_pct"]
        if analysis["cycle"].get("source"):
            section["cycle_name"] = analysis["cycle"]["source"]
    if result.correlation is not None:
        corr = np.asarray(result.correlation, dtype=float)
        corr = 0.5 * (corr + corr.T)
        np.fill_diagonal(corr, 1.0)
        section["correlation"] = [[round(float(x), 6) for x in row] for row in corr]
    return section


# ---------------------------------------------------------------------------------------------
# self-checks of a fit to a table (a picture's own checks are made where it is read)

#: a centre this close (in scaled units) to the lmfit box of the nonlinear fit is on it
CENTRE_BOUND_SCALED = 2.5 - 1e-6
#: least fall of the surface across half the fitted spread of an axis (percentage points)
MIN_CURVATURE_DROP_PCT = 0.01


def efficiency_checks(result: FitResult, emap: EfficiencyMap, options: FitOptions) -> list:
    """Self-checks of the paraboloid fitted to a map table (thesis eq. 3.6, ``docs/method.md``).

    ``b0_pct_below_100``: the peak efficiency is < 100 % (on the fit's bound of 100 % the
    data are not percent, or the map is not an efficiency); ``b1_per_rpm2_off_bound`` and
    ``b2_per_nm2_off_bound``: the surface curves down along both axes (0 is the bound: the
    map does not fall away from its best point along that axis in the fitted window);
    ``speed_center_rpm_off_bound`` / ``torque_center_nm_off_bound`` (nonlinear method): the
    centre is not pinned on the search box; ``r_squared_positive``: the surface explains more than the mean.
    A paraboloid is an approximation of a real map (R^2 0.4-0.9 on the shipped maps), so the
    fit quality is held only to beating the mean. Pictures of maps are left to their reader.
    """
    from ecobench.checks import at_least, at_most, holds

    if str(getattr(emap, "format", "")).startswith("image"):
        return []
    v = result.values
    speed, torque, eta, _ = _arrays(emap, None, None)
    mask, torque_fit, _ = select_points(speed, torque, eta, options)
    n0, sn, t0, st = _scales(speed[mask], torque_fit[mask])
    # how far the surface falls across half the fitted spread of each axis (percentage points)
    drop_s = v["b1_per_rpm2"] * (np.ptp(speed[mask]) / 2) ** 2
    drop_t = v["b2_per_nm2"] * (np.ptp(torque_fit[mask]) / 2) ** 2
    checks = [
        at_most("b0_pct_below_100", v["b0_pct"], 100.0 - 1e-6,
                f"peak efficiency {v['b0_pct']:.4g} % on the 100 % bound: check the efficiency unit (`efficiency_unit`) "
                "and that the table is an efficiency map"),
        at_least("b1_per_rpm2_off_bound", float(drop_s), MIN_CURVATURE_DROP_PCT,
                 f"the surface falls {drop_s:.3g} percentage points across the fitted speeds (b1 on its bound 0): the map "
                 "does not fall away from a best speed there; widen the speed window or check the speed axis"),
        at_least("b2_per_nm2_off_bound", float(drop_t), MIN_CURVATURE_DROP_PCT,
                 f"the surface falls {drop_t:.3g} percentage points across the fitted torques (b2 on its bound 0): the map "
                 "does not fall away from a best torque there; widen the torque window or check the torque axis and region"),
    ]
    if options.method == "nonlinear":
        for name, centre, mid, scale in (("speed_center_rpm", v["speed_center_rpm"], n0, sn),
                                         ("torque_center_nm", v["torque_center_nm"], t0, st)):
            scaled = (centre - mid) / scale if scale > 0 else 0.0
            checks.append(holds(f"{name}_off_bound", abs(scaled) < CENTRE_BOUND_SCALED, value=float(centre),
                                limit=[float(mid - 2.5 * scale), float(mid + 2.5 * scale)],
                                message=f"{name} = {centre:.4g} ended on the edge of its search range: the best point lies "
                                        "outside the fitted data; give a map that contains the efficiency peak"))
    r2 = result.quality.get("r_squared")
    checks.append(at_least("r_squared_positive", float(r2) if r2 is not None else float("nan"), 1e-6,
                           "the paraboloid explains less than the mean efficiency: the map is not a single-peaked island "
                           "(check the axes, units and region)"))
    return checks
