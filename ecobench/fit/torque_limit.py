"""Torque-speed limit lines from a rotor-blocking bench log (docs/method.md §4, thesis §5.2.4, Table 5.2).

Pipeline (each step a public function):

1. :func:`load_torque_limit_input` reads either a time series (``time_s``, a speed column, and
   ``torque_nm`` or ``brake_current_a`` with the brake model ``torque = k * I + friction``) or
   already-reduced steady points (no ``time_s`` column); bad input is refused with one line.
2. :func:`find_steady_segments` finds the stretches where the load is held and the speed has
   settled (no drift beyond the noise between the two halves of a sliding window; the noise of
   that drift is measured, so filtered sensors with coloured noise work too), splits a stretch
   where a load step too small for the window shows in its means, drops the transients and the
   rotor at rest, and reduces each segment to one (speed, torque) point with its spread.
3. :func:`fit_torque_limit` fits the upper envelope ``min(T_max, max(0, max_i(m_i v + b_i)))``
   with K lines (given, or chosen by AICc/BIC): an optimal contiguous partition of the points
   (dynamic programming), then max-affine refinement (each point belongs to the line that is on
   top there; each line is the weighted least-squares line of its points). Weights use the
   effective variance ``sd_T^2 + m^2 sd_v^2`` of each steady point, so steep lines are not judged
   by speed noise seen through their slope.
4. :func:`compare_power_limit` compares with the constant-power limit of eq. 4.6 and reports the
   speed ranges where that curve is optimistic (above the measured envelope).

:func:`fit_torque_limit_log` chains 2-4 and adds the test's safety rule (warn when the rotor went
below 30 % of the maximum speed). The lines are ordered by speed: line 1 is active at the lowest
speeds (the steepest), the last line reaches zero torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ecobench.data.rotor_blocking import RotorBlockingLog, SteadyPoints
from ecobench.data.steady_segments import SteadyDetection, find_steady_segments, robust_noise, true_runs  # noqa: F401 (part of this fit's API)
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate, FitResult, correlation_from_covariance
from ecobench.models.efficiency import wheel_speed_to_rpm
from ecobench.models.torque_limit import envelope_nm, envelope_pieces, power_limited_torque_nm, zero_torque_speed_mps

#: the test's safety rule (§5.2.4): the rotor must not fall below this fraction of the top speed
SAFETY_SPEED_FRACTION = 0.3
MIN_POINTS_PER_LINE = 2
MAX_AUTO_LINES = 6
#: below this many steady points the result carries a warning
FEW_POINTS = 8
#: a two-wheeler hub motor on a roller bench does not settle faster than this (m/s, 180 km/h)
IMPLAUSIBLE_SPEED_MPS = 50.0
#: more reduced points than this is a raw log without its time column (the fit is O(n^2) in points)
MAX_STEADY_POINTS = 2000
CRITERIA = ("bic", "aic")


def check_steady_points(points: SteadyPoints) -> None:
    """Refuse steady points that cannot come from a rotor-blocking test.

    Raises
    ------
    InputError
        No point at all; more than ``MAX_STEADY_POINTS`` (a raw log read as points); speed rising
        with load (Spearman rank correlation >= 0: wrong sign or swapped columns).
    """
    if points.size == 0:
        raise InputError(f"{points.where}: no steady segment found (load held with the speed settled); "
                         "check the log, or lower `min_duration_s` / raise `window_s`")
    if points.size > MAX_STEADY_POINTS:
        raise InputError(f"{points.where}: {points.size} steady points, more than {MAX_STEADY_POINTS}; "
                         "is this a raw log without a time_s column?")
    if points.size >= 3:
        rho = _spearman(points.speed_mps, points.torque_nm)
        if rho >= 0:
            raise InputError(f"{points.where}: speed rises with load across the steady points (rank correlation {rho:+.2f}); "
                             "expected speed to fall as the brake load rises (wrong sign or swapped columns?)")


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx = pd.Series(x).rank().to_numpy()
    ry = pd.Series(y).rank().to_numpy()
    if np.std(rx) == 0 or np.std(ry) == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


# ----------------------------------------------------------------------------------------------
# envelope fit
# ----------------------------------------------------------------------------------------------


@dataclass
class _LinesFit:
    slopes: np.ndarray  # ordered by speed: steepest (lowest speed) first
    intercepts: np.ndarray
    assign: np.ndarray  # line index of each (speed-sorted) point
    chi2: float
    covs: list[np.ndarray | None]


def _wls_line(v: np.ndarray, T: np.ndarray, w: np.ndarray) -> tuple[float, float, np.ndarray | None]:
    """Weighted least-squares line T = m v + b and (X'WX)^-1 (None when singular)."""
    sw, swv, swvv = w.sum(), (w * v).sum(), (w * v * v).sum()
    swT, swvT = (w * T).sum(), (w * v * T).sum()
    det = sw * swvv - swv**2
    if det <= 1e-12 * max(sw * swvv, 1e-300):
        return 0.0, float(swT / sw), None
    m = (sw * swvT - swv * swT) / det
    b = (swvv * swT - swv * swvT) / det
    return float(m), float(b), np.array([[sw, -swv], [-swv, swvv]]) / det


def _segment_costs(v: np.ndarray, T: np.ndarray, w: np.ndarray) -> np.ndarray:
    """cost[i, j]: weighted RSS of the best line through points i..j-1 (inf if fewer than 2)."""
    n = v.size
    cs = [np.concatenate([[0.0], np.cumsum(q)]) for q in (w, w * v, w * v * v, w * T, w * v * T, w * T * T)]
    i, j = np.triu_indices(n + 1, k=MIN_POINTS_PER_LINE)
    sw, swv, swvv, swT, swvT, swTT = (c[j] - c[i] for c in cs)
    det = sw * swvv - swv**2
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where(det > 0, (sw * swvT - swv * swT) / det, 0.0)
        b = np.where(det > 0, (swvv * swT - swv * swvT) / det, swT / sw)
    rss = swTT - 2 * m * swvT - 2 * b * swT + m * m * swvv + 2 * m * b * swv + b * b * sw
    cost = np.full((n + 1, n + 1), np.inf)
    cost[i, j] = np.maximum(rss, 0.0)
    return cost


def _partition(cost: np.ndarray, k: int) -> list[tuple[int, int]]:
    """Optimal split of points 0..n-1 into k contiguous groups (dynamic programming)."""
    n = cost.shape[0] - 1
    best = np.full((k + 1, n + 1), np.inf)
    arg = np.zeros((k + 1, n + 1), dtype=int)
    best[0, 0] = 0.0
    for g in range(1, k + 1):
        for j in range(MIN_POINTS_PER_LINE * g, n + 1):
            cand = best[g - 1, :j] + cost[:j, j]
            arg[g, j] = int(np.argmin(cand))
            best[g, j] = cand[arg[g, j]]
    bounds, j = [], n
    for g in range(k, 0, -1):
        i = arg[g, j]
        bounds.append((i, j))
        j = i
    return bounds[::-1]


def _max_affine_chi2(m, b, v, T, w) -> tuple[float, np.ndarray]:
    vals = m[:, None] * v[None, :] + b[:, None]
    assign = np.argmax(vals, axis=0)
    return float(np.sum(w * (T - vals.max(axis=0)) ** 2)), assign


def _fit_lines(v: np.ndarray, T: np.ndarray, w: np.ndarray, k: int, max_iter: int = 50) -> _LinesFit:
    """K-line max-affine fit of speed-sorted points: DP partition, then refinement."""
    groups = _partition(_segment_costs(v, T, w), k)
    m = np.empty(k)
    b = np.empty(k)
    for g, (i, j) in enumerate(groups):
        m[g], b[g], _ = _wls_line(v[i:j], T[i:j], w[i:j])
    # refinement: each point belongs to the line on top there; refit each line on its points;
    # stop when that no longer lowers chi-square or a line loses its points
    best_chi2, _ = _max_affine_chi2(m, b, v, T, w)
    best_m, best_b = m.copy(), b.copy()
    for _ in range(max_iter):
        _, assign = _max_affine_chi2(m, b, v, T, w)
        if np.bincount(assign, minlength=k).min() < MIN_POINTS_PER_LINE:
            break
        for g in range(k):
            sel = assign == g
            m[g], b[g], _ = _wls_line(v[sel], T[sel], w[sel])
        chi2, _ = _max_affine_chi2(m, b, v, T, w)
        if chi2 >= best_chi2 * (1 - 1e-12):
            break
        best_chi2, best_m, best_b = chi2, m.copy(), b.copy()
    m, b = best_m, best_b
    order = np.argsort(m, kind="stable")  # steepest first = lowest speeds first
    m, b = m[order], b[order]
    chi2, assign = _max_affine_chi2(m, b, v, T, w)
    covs = [_wls_line(v[assign == g], T[assign == g], w[assign == g])[2] if (assign == g).sum() >= 2 else None for g in range(k)]
    return _LinesFit(m, b, assign, chi2, covs)


def _weights(points: SteadyPoints, slope: np.ndarray | float) -> np.ndarray:
    """Inverse effective variances; a floor keeps one very quiet point from dominating."""
    var = points.torque_se_nm**2 + (np.asarray(slope) * points.speed_se_mps) ** 2
    positive = var[var > 0]
    floor = 0.25 * float(np.median(positive)) if positive.size else 1.0
    return 1.0 / np.maximum(var, floor)


def _information(chi2: float, n: int, k: int) -> dict[str, float]:
    p = 2 * k
    base = n * math.log(max(chi2, 1e-300) / n)
    aicc = base + 2 * p + (2 * p * (p + 1) / (n - p - 1) if n - p - 1 > 0 else math.inf)
    return {"aic": aicc, "bic": base + p * math.log(n)}


def _fit_k(points: SteadyPoints, order: np.ndarray, k: int) -> _LinesFit:
    v, T = points.speed_mps[order], points.torque_nm[order]
    sub = SteadyPoints(v, T, points.speed_sd_mps[order], points.torque_sd_nm[order], points.n_samples[order],
                       points.start_s[order], points.end_s[order], points.where)
    first = _fit_lines(v, T, _weights(sub, 0.0), k)
    # second pass: effective variance with the slope of the line each point belongs to
    return _fit_lines(v, T, _weights(sub, first.slopes[first.assign]), k)


def _scaled_covs(fit: _LinesFit, dof: int) -> list[np.ndarray | None]:
    if dof <= 0:
        return [None] * len(fit.covs)
    s2 = fit.chi2 / dof
    return [None if c is None else s2 * c for c in fit.covs]


def fit_torque_limit(
    points: SteadyPoints,
    *,
    torque_max_nm: float,
    n_lines: int | str = "auto",
    criterion: str = "bic",
    max_lines: int = MAX_AUTO_LINES,
) -> FitResult | FailedEstimate:
    """Fit the clipped upper envelope of K straight lines to steady (speed, torque) points.

    Parameters
    ----------
    points
        Steady points (from :func:`find_steady_segments` or :func:`load_steady_points`).
    torque_max_nm
        Motor maximum torque ``T_max`` (the upper clip; not estimated from the test, which stays
        below 90 % of it).
    n_lines
        Number of lines K, or ``"auto"`` to choose 1..``max_lines`` by ``criterion``.
    criterion
        ``"bic"`` or ``"aic"`` (small-sample corrected AICc).

    Returns
    -------
    FitResult
        ``values``: ``slope_<i>_nm_per_mps``, ``intercept_<i>_nm`` (line 1 at the lowest speeds),
        ``breakpoint_<i>_mps``, ``zero_torque_speed_mps``, with standard errors and correlations;
        ``residuals``: torque minus envelope at each point (speed order); ``extra["lines"]``: the
        lines with the speed interval over which each is active. A :class:`FailedEstimate`
        (cause ``"data"``) with too few points for K lines.

    Example
    -------
    >>> from ecobench.synth.torque_limit import steady_points
    >>> from ecobench.data.rotor_blocking import SteadyPoints
    >>> f = steady_points(seed=3)
    >>> pts = SteadyPoints(*(f[c].to_numpy() for c in ("speed_mps", "torque_nm", "speed_sd_mps", "torque_sd_nm")),
    ...                    np.ones(len(f)), np.full(len(f), np.nan), np.full(len(f), np.nan))
    >>> res = fit_torque_limit(pts, torque_max_nm=98.0, n_lines=4)
    >>> abs(res.values["zero_torque_speed_mps"] - 14.0) < 0.2
    True
    """
    if criterion not in CRITERIA:
        raise InputError(f"criterion '{criterion}': expected one of {', '.join(CRITERIA)}")
    n = points.size
    if isinstance(n_lines, str):
        if n_lines != "auto":
            raise InputError(f"`lines` '{n_lines}': expected a whole number >= 1 or 'auto'")
        candidates = list(range(1, min(max_lines, (n - 1) // MIN_POINTS_PER_LINE) + 1))
        if not candidates:
            return FailedEstimate("torque_limit", f"only {n} steady point(s); at least {MIN_POINTS_PER_LINE + 1} are needed for one line", cause="data")
    else:
        if n_lines < 1:
            raise InputError(f"`lines` {n_lines}: expected a whole number >= 1 or 'auto'")
        if n < MIN_POINTS_PER_LINE * n_lines + 1:
            return FailedEstimate("torque_limit", f"only {n} steady point(s): too few for {n_lines} lines "
                                  f"(need at least {MIN_POINTS_PER_LINE * n_lines + 1}); use fewer `lines` or more load steps", cause="data")
        candidates = [int(n_lines)]
    order = np.argsort(points.speed_mps, kind="stable")
    fits = {k: _fit_k(points, order, k) for k in candidates}
    table = [{"n_lines": k, "chi_square": f.chi2, **_information(f.chi2, n, k)} for k, f in fits.items()]
    # a line through fewer than two points is not determined: such a K is no candidate of its own
    identified = [row for row in table if all(c is not None for c in fits[row["n_lines"]].covs)] or table
    chosen = min(identified, key=lambda row: (row[criterion], row["n_lines"]))["n_lines"]
    return _result(points, order, fits[chosen], torque_max_nm, criterion, table, auto=len(candidates) > 1)


def _derived(m: np.ndarray, b: np.ndarray, pieces) -> tuple[list[tuple[str, float, np.ndarray]], float]:
    """Breakpoints and zero-torque speed, each with its gradient w.r.t. (m_1, b_1, ..., m_K, b_K)."""
    k = m.size
    out = []
    line_pieces = [p for p in pieces if p.kind == "line"]
    count = 0
    for a, c in zip(line_pieces, line_pieces[1:]):
        if a.end_mps != c.start_mps:
            continue
        i, j = a.line, c.line
        x = a.end_mps
        g = np.zeros(2 * k)
        den = m[j] - m[i]
        g[2 * i], g[2 * i + 1], g[2 * j], g[2 * j + 1] = x / den, 1 / den, -x / den, -1 / den
        count += 1
        out.append((f"breakpoint_{count}_mps", x, g))
    v0 = zero_torque_speed_mps(m, b)
    g = np.zeros(2 * k)
    if math.isfinite(v0) and v0 > 0:
        last = int(np.argmax(np.where(m < 0, -b / np.where(m < 0, m, -1.0), -np.inf)))
        g[2 * last], g[2 * last + 1] = b[last] / m[last] ** 2, -1 / m[last]
    out.append(("zero_torque_speed_mps", v0, g))
    return out, v0


def _result(points, order, fit: _LinesFit, torque_max_nm, criterion, table, *, auto: bool) -> FitResult:
    v, T = points.speed_mps[order], points.torque_nm[order]
    m, b, k, n = fit.slopes, fit.intercepts, fit.slopes.size, v.size
    dof = n - 2 * k
    covs = _scaled_covs(fit, dof)
    pieces = envelope_pieces(m, b, torque_max_nm)
    derived, v0 = _derived(m, b, pieces)
    theta_cov = np.zeros((2 * k, 2 * k))
    known = all(c is not None for c in covs)
    for g, c in enumerate(covs):
        if c is not None:
            theta_cov[2 * g:2 * g + 2, 2 * g:2 * g + 2] = c
    names = [nm for g in range(k) for nm in (f"slope_{g + 1}_nm_per_mps", f"intercept_{g + 1}_nm")]
    values = {nm: float(x) for nm, x in zip(names, np.column_stack([m, b]).ravel())}
    grad = [np.eye(2 * k)[r] for r in range(2 * k)]
    for name, x, g in derived:
        values[name] = float(x)
        names.append(name)
        grad.append(g)
    jac = np.array(grad)
    cov = jac @ theta_cov @ jac.T if known else None
    stderr = {nm: (float(math.sqrt(max(cov[r, r], 0.0))) if cov is not None and math.isfinite(values[nm]) else None) for r, nm in enumerate(names)}
    model = envelope_nm(v, m, b, torque_max_nm)
    resid = T - model
    lines = _line_table(m, b, pieces, fit.assign)
    warnings = _fit_warnings(lines, v, T, v0, torque_max_nm)
    quality = {
        "rms_error_nm": float(np.sqrt(np.mean(resid**2))), "max_abs_error_nm": float(np.max(np.abs(resid))),
        "chi_square": fit.chi2, "reduced_chi_square": fit.chi2 / dof if dof > 0 else None,
        "aic": next(r["aic"] for r in table if r["n_lines"] == k), "bic": next(r["bic"] for r in table if r["n_lines"] == k),
        "n_points": int(n), "n_lines": int(k), "n_lines_chosen_by": criterion if auto else "given",
        "measured_speed_min_mps": float(v.min()), "measured_speed_max_mps": float(v.max()),
        "measured_torque_max_nm": float(T.max()),
    }
    steady = points.to_frame().iloc[order].assign(residual_nm=resid, line=fit.assign + 1)
    extra = {
        "torque_max_nm": float(torque_max_nm), "lines": lines,
        "breakpoints_mps": [x for nm, x, _ in derived if nm.startswith("breakpoint")], "zero_torque_speed_mps": v0,
        "selection": table, "steady_points": steady.to_dict(orient="records"),
    }
    checks = torque_limit_checks(points, order, m, b, resid, quality, theta_cov if known else None)
    return FitResult("torque_limit", values, stderr, correlation_from_covariance(cov), resid, quality, extra,
                     message=f"{k} line(s) fitted to {n} steady points", warnings=warnings, checks=checks)


#: largest reduced chi-square (residuals against the segments' own spread)
REDUCED_CHI2_LIMIT = 10.0
#: largest RMS error in multiples of the noise estimated from the points (no spreads given)
RMS_NOISE_LIMIT = 5.0
#: fewest residual runs along the speed (z score)
RUNS_Z_LIMIT = -3.0


def torque_limit_checks(points: SteadyPoints, order: np.ndarray, m: np.ndarray, b: np.ndarray, resid: np.ndarray,
                        quality: dict, cov: np.ndarray | None) -> list:
    """Self-checks of the torque-limit lines (thesis §5.2.4).

    ``slope_<i>_negative`` and ``intercept_<i>_positive``: each line of the limit curve loses
    torque with speed from a positive torque at standstill (a positive slope is a load read with
    the wrong sign or a mixed-up column); ``covariance_nonsingular``; fit quality:
    ``reduced_chi_square`` against the segments' own spread when the points carry one, else
    ``rms_vs_noise`` against the noise estimated from the points; ``residual_runs`` along speed.
    """
    from ecobench.checks import at_most, holds
    from ecobench.fit.selfchecks import covariance_check, difference_noise, noise_ratio_check, runs_check

    checks = []
    for g, (mg, bg) in enumerate(zip(m, b), start=1):
        checks.append(holds(f"slope_{g}_negative", bool(mg < 0), value=float(mg), limit="< 0",
                            message=f"line {g} gains torque with speed ({mg:.4g} Nm per m/s): the limit curve falls with speed; "
                                    "check the sign of the load column and the brake model, or fit fewer lines"))
        checks.append(holds(f"intercept_{g}_positive", bool(bg > 0), value=float(bg), limit="> 0",
                            message=f"line {g} meets zero speed at {bg:.4g} Nm, not a positive torque; check the load column "
                                    "and the brake model"))
    # the lines' own parameters (the derived breakpoints are functions of them, singular by construction)
    checks.append(covariance_check(cov, what="torque-limit lines (a line with fewer than 3 points, too many `lines`?)"))
    v, T = points.speed_mps[order], points.torque_nm[order]
    rms = quality["rms_error_nm"]
    if np.any(points.torque_sd_nm > 0) and quality["reduced_chi_square"] is not None:
        rc = float(quality["reduced_chi_square"])
        checks.append(at_most("reduced_chi_square", rc, REDUCED_CHI2_LIMIT,
                              f"the lines miss the points by {np.sqrt(rc):.3g} times their own spread: the envelope does not follow "
                              "the data (more `lines`, or segments from different tests mixed)"))
    elif v.size >= 6:
        noise = max(difference_noise(T, v), 0.005 * float(np.ptp(T)))
        checks.append(noise_ratio_check(rms, noise, limit=RMS_NOISE_LIMIT, what="torque-limit lines", unit=" Nm"))
    if v.size >= 8:
        checks.append(runs_check(resid, v, what="torque-limit lines", limit=RUNS_Z_LIMIT))
    return checks


def _line_table(m, b, pieces, assign) -> list[dict]:
    rows = []
    for g in range(m.size):
        spans = [p for p in pieces if p.line == g]
        rows.append({
            "line": g + 1, "slope_nm_per_mps": float(m[g]), "intercept_nm": float(b[g]),
            "start_mps": spans[0].start_mps if spans else None, "end_mps": spans[-1].end_mps if spans else None,
            "n_points": int((assign == g).sum()),
        })
    return rows


def _fit_warnings(lines, v, T, v0, torque_max_nm) -> list[str]:
    out = []
    for row in lines:
        if row["start_mps"] is None:
            out.append(f"line {row['line']} is never on the envelope (redundant); try fewer lines")
        elif row["end_mps"] < v.min() or row["start_mps"] > v.max():
            out.append(f"line {row['line']} is active only outside the measured speeds "
                       f"{v.min():.3g}-{v.max():.3g} m/s (extrapolated)")
    if not math.isfinite(v0):
        out.append("the envelope never reaches zero torque (the fastest line does not fall)")
    elif v0 > 1.2 * v.max():
        out.append(f"zero-torque speed {v0:.3g} m/s is extrapolated well beyond the fastest steady point ({v.max():.3g} m/s)")
    if T.max() > torque_max_nm:
        out.append(f"steady torque {T.max():.4g} Nm is above T_max {torque_max_nm:g} Nm")
    elif T.max() > 0.9 * torque_max_nm:
        out.append(f"steady torque {T.max():.4g} Nm is above 90% of T_max ({torque_max_nm:g} Nm): the test's safety limit")
    return out


# ----------------------------------------------------------------------------------------------
# safety rule, eq. 4.6 comparison, the whole pipeline
# ----------------------------------------------------------------------------------------------


def safety_warning(speeds_mps: np.ndarray, speed_max_mps: float) -> str | None:
    """The test's rule: the rotor must stay at or above 30 % of the maximum speed (§5.2.4)."""
    floor = SAFETY_SPEED_FRACTION * speed_max_mps
    low = speeds_mps < floor
    if not low.any():
        return None
    return (f"speeds below 30% of the maximum speed ({floor:.3g} of {speed_max_mps:.3g} m/s, "
            f"lowest {float(speeds_mps.min()):.3g} m/s): the test's safety rule was broken (torque may exceed 90% of T_max)")


def compare_power_limit(
    slopes, intercepts, torque_max_nm: float, *,
    power_max_w: float, eta_bat: float, eta_inv: float, eta_mot: float, wheel_radius_m: float,
    speed_end_mps: float | None = None, n_grid: int = 4001, tolerance_nm: float = 0.01,
) -> dict:
    """Where the constant-power limit of eq. 4.6 (clipped to T_max) lies above the envelope.

    Both are shaft torques; wheel speed is turned into rpm with ``wheel_radius_m``.

    Returns
    -------
    dict
        ``optimistic_ranges_mps`` (list of [start, end] speed intervals, up to ``speed_end_mps``,
        default the zero-torque speed; beyond it the envelope is zero and the curve is always
        optimistic), ``max_excess_nm`` and ``speed_at_max_excess_mps``, and the inputs.
    """
    if not wheel_radius_m > 0:
        raise InputError(f"wheel radius {wheel_radius_m:g} m: must be > 0")
    v0 = zero_torque_speed_mps(slopes, intercepts)
    end = speed_end_mps if speed_end_mps is not None else v0
    if not math.isfinite(end):
        raise InputError("the envelope never reaches zero torque: give the speed range to compare over")
    grid = np.linspace(0.0, end, n_grid)
    power = np.minimum(torque_max_nm, power_limited_torque_nm(wheel_speed_to_rpm(grid, wheel_radius_m), power_max_w, eta_bat, eta_inv, eta_mot))
    excess = power - envelope_nm(grid, slopes, intercepts, torque_max_nm)
    ranges = [[_edge(grid, excess, a, tolerance_nm), _edge(grid, excess, c - 1, tolerance_nm, upper=True)]
              for a, c in true_runs(excess > tolerance_nm)]
    top = int(np.argmax(excess))
    return {
        "power_max_w": power_max_w, "eta_bat": eta_bat, "eta_inv": eta_inv, "eta_mot": eta_mot, "wheel_radius_m": wheel_radius_m,
        "optimistic_ranges_mps": ranges, "optimistic_beyond_mps": float(end),
        "max_excess_nm": float(max(excess[top], 0.0)), "speed_at_max_excess_mps": float(grid[top]) if excess[top] > 0 else None,
    }


def _edge(grid, excess, i, tol, upper=False) -> float:
    """Speed where ``excess`` crosses ``tol`` next to grid index ``i`` (linear interpolation)."""
    j = i + 1 if upper else i - 1
    if j < 0 or j >= grid.size:
        return float(grid[i])
    e0, e1 = excess[j] - tol, excess[i] - tol
    return float(grid[j] + (grid[i] - grid[j]) * (-e0) / (e1 - e0)) if e1 != e0 else float(grid[i])


def fit_torque_limit_log(
    data: RotorBlockingLog | SteadyPoints,
    *,
    torque_max_nm: float,
    n_lines: int | str = "auto",
    criterion: str = "bic",
    speed_max_mps: float | None = None,
    window_s: float = 2.0,
    min_duration_s: float = 3.0,
    power_limit: dict | None = None,
) -> FitResult | FailedEstimate:
    """The whole identification: steady segments, envelope fit, safety rule, eq. 4.6 comparison.

    Parameters
    ----------
    data
        A log (steady segments are found) or already-reduced steady points.
    speed_max_mps
        The motor's maximum speed for the 30 % rule; default the fitted zero-torque speed (or
        the fastest steady speed when the envelope never reaches zero).
    power_limit
        Keyword arguments of :func:`compare_power_limit` (``power_max_w``, ``eta_bat``,
        ``eta_inv``, ``eta_mot``, ``wheel_radius_m``), or ``None`` to skip the comparison.

    Raises
    ------
    InputError
        No steady segment, speed rising with load (see :func:`check_steady_points`).
    """
    detection = None
    if isinstance(data, RotorBlockingLog):
        detection = find_steady_segments(data, window_s=window_s, min_duration_s=min_duration_s)
        points = detection.points
    else:
        points = data
    check_steady_points(points)
    result = fit_torque_limit(points, torque_max_nm=torque_max_nm, n_lines=n_lines, criterion=criterion)
    if not result:
        return result
    v0 = result.values["zero_torque_speed_mps"]
    reference = speed_max_mps or (v0 if math.isfinite(v0) else float(points.speed_mps.max()))
    speeds = points.speed_mps
    if detection is not None:
        # from the first to the last steady segment (the spin-up from rest and the stop after
        # the test are not part of it), averaged over the detection window so that sensor noise
        # alone does not trip the rule
        h = max(1, detection.stats["window_samples"] // 2)
        running = np.convolve(data.speed_mps, np.ones(h) / h, mode="valid")
        first, last = detection.segments[0][0], detection.segments[-1][1]
        speeds = np.concatenate([points.speed_mps, running[first:max(first + 1, last - h + 1)]])
        result.quality.update(detection.stats)
        result.quality["speed_noise_mps"] = detection.speed_noise_mps
        result.quality["torque_noise_nm"] = detection.torque_noise_nm
    warning = safety_warning(speeds, reference)
    if warning:
        result.warnings.append(warning)
    if float(points.speed_mps.max()) > IMPLAUSIBLE_SPEED_MPS:
        result.warnings.append(f"steady speeds up to {float(points.speed_mps.max()):.4g} m/s: is the speed column in m/s "
                               "(or are speed and load swapped)?")
    if points.size < FEW_POINTS:
        result.warnings.append(f"only {points.size} steady points: the envelope is poorly determined (use more load steps)")
    result.quality["safety_speed_floor_mps"] = SAFETY_SPEED_FRACTION * reference
    result.extra["input"] = "log" if detection is not None else "steady points"
    result.extra["segments"] = [[int(a), int(b)] for a, b in detection.segments] if detection is not None else None
    if power_limit is not None:
        m = [row["slope_nm_per_mps"] for row in result.extra["lines"]]
        b = [row["intercept_nm"] for row in result.extra["lines"]]
        result.extra["power_limit_comparison"] = compare_power_limit(m, b, torque_max_nm, **power_limit)
    return result


def torque_limit_section(result: FitResult) -> dict:
    """The ``[torque_limit]`` table for a fitted result (provenance added by the caller)."""
    lines = result.extra["lines"]
    v0 = result.extra["zero_torque_speed_mps"]
    q = result.quality
    k = len(lines)
    stderr = [{"slope_nm_per_mps": result.stderr.get(f"slope_{i}_nm_per_mps"), "intercept_nm": result.stderr.get(f"intercept_{i}_nm")}
              for i in range(1, k + 1)]
    section = {
        "torque_max_nm": result.extra["torque_max_nm"],
        "speed_max_mps": v0 if math.isfinite(v0) else q["measured_speed_max_mps"],
        "lines": [{"slope_nm_per_mps": row["slope_nm_per_mps"], "intercept_nm": row["intercept_nm"]} for row in lines],
        "breakpoints_mps": list(result.extra["breakpoints_mps"]),
        "rms_error_nm": q["rms_error_nm"],
        "measured_speed_min_mps": q["measured_speed_min_mps"], "measured_speed_max_mps": q["measured_speed_max_mps"],
    }
    if math.isfinite(v0) and v0 > 0:
        section["zero_torque_speed_mps"] = v0
        if result.stderr.get("zero_torque_speed_mps") is not None:
            section["zero_torque_speed_stderr_mps"] = result.stderr["zero_torque_speed_mps"]
    if all(s["slope_nm_per_mps"] is not None for s in stderr):
        section["line_stderr"] = stderr
    return section
