"""Self-checks shared by the fits: parameters on bounds, a singular covariance, residual structure
and fit quality against the data's own noise (see :mod:`ecobench.checks`, ``docs/method.md``).

Each helper returns :class:`~ecobench.checks.Check` rows with stable names; a fit appends them to
``FitResult.checks``. The limits are loose on purpose: a passing fit of honest data must not
fail them, a fit that returned a wrong answer (a parameter pinned on a bound, a model that does
not follow the data) must.

Example
-------
>>> import numpy as np
>>> x = np.linspace(0, 1, 50)
>>> runs_check(np.sin(40 * x), x).passed, runs_check(x - 0.5, x).passed
(True, False)
"""

from __future__ import annotations

import math

import numpy as np

from ecobench.checks import Check, at_least, at_most, holds

#: a parameter this close to a bound, relative to the bound interval (or to its value), is "on" it
BOUND_TOLERANCE = 1e-4
#: fewest residual runs tolerated, in standard deviations below the count expected of noise
RUNS_Z_LIMIT = -4.0
#: largest condition number of a correlation matrix before the covariance counts as singular
CONDITION_LIMIT = 1e12


def off_bound_checks(params, names=None, *, what: str = "fit") -> list[Check]:
    """``<name>_off_bound`` for every varied lmfit parameter (or those in ``names``).

    A parameter that ends on its bound did not find an optimum inside the range: the data do not
    determine it (or their sign convention or units are not what the model expects).
    """
    checks = []
    for name, p in params.items():
        if (names is not None and name not in names) or not p.vary:
            continue
        lo, hi = p.min, p.max
        span = hi - lo if math.isfinite(lo) and math.isfinite(hi) else max(abs(p.value), 1.0)
        tol = BOUND_TOLERANCE * span
        on = None
        if math.isfinite(lo) and p.value - lo <= tol:
            on = lo
        elif math.isfinite(hi) and hi - p.value <= tol:
            on = hi
        checks.append(holds(
            f"{name}_off_bound", on is None, value=float(p.value), limit=[float(lo), float(hi)],
            message="" if on is None else (f"{what}: {name} = {p.value:.4g} ended on its bound {on:g}; the data do not determine it "
                                           "(check the sign convention, units and the range the data cover)"),
        ))
    return checks


def covariance_check(covar, *, what: str = "fit") -> Check:
    """``covariance_nonsingular``: the fit's covariance exists and is well conditioned."""
    if covar is None:
        return holds("covariance_nonsingular", False, value=None, limit=CONDITION_LIMIT,
                     message=f"{what}: no covariance (singular Jacobian): the parameters are not separately identified by these data; "
                             "give data that move each parameter (wider range, more points)")
    c = np.asarray(covar, dtype=float)
    d = np.sqrt(np.clip(np.diag(c), 0, None))
    if not np.all(np.isfinite(c)) or np.any(d == 0):
        cond = math.inf
    else:
        corr = c / np.outer(d, d)
        cond = float(np.linalg.cond(corr))
    return at_most("covariance_nonsingular", cond, CONDITION_LIMIT,
                   f"{what}: the covariance is singular (condition number {cond:.3g}): the parameters are not separately "
                   "identified by these data; give data that move each parameter (wider range, more points)")


def runs_z(resid: np.ndarray, order_by: np.ndarray) -> float:
    """Wald-Wolfowitz z score of the signs of ``resid`` ordered along ``order_by``.

    Strongly negative: too few sign changes, the residuals follow a pattern the model misses.
    """
    r = np.asarray(resid, dtype=float)[np.argsort(np.asarray(order_by), kind="stable")]
    r = r[r != 0]
    pos, neg = int((r > 0).sum()), int((r < 0).sum())
    n = pos + neg
    if pos == 0 or neg == 0:
        return -math.inf if n >= 10 else 0.0
    runs = 1 + int(np.sum(np.diff(np.sign(r)) != 0))
    mean = 2 * pos * neg / n + 1
    var = (mean - 1) * (mean - 2) / (n - 1)
    return float((runs - mean) / math.sqrt(var)) if var > 0 else 0.0


def runs_check(resid: np.ndarray, order_by: np.ndarray, *, what: str = "fit", limit: float = RUNS_Z_LIMIT,
               name: str = "residual_runs", negligible: float = 0.0) -> Check:
    """``residual_runs``: the residuals' signs change about as often as noise would (runs test).

    ``negligible``: an RMS residual at or below this passes whatever its pattern (a model that
    is an approximation leaves structured residuals that do not matter when they are tiny).
    """
    z = runs_z(resid, order_by)
    rms = float(np.sqrt(np.mean(np.square(resid)))) if np.size(resid) else 0.0
    if rms <= negligible:
        return holds(name, True, value=z, limit=limit, message=f"structured residuals below the negligible RMS {negligible:.3g}")
    return at_least(name, z, limit,
                    f"{what}: the residuals run in long same-sign stretches (runs-test z = {z:.3g}): the model misses a "
                    "systematic pattern in the data (wrong model, sign convention or units; or data from two regimes)")


def lag1_autocorrelation(resid: np.ndarray, order_by: np.ndarray) -> float:
    """Lag-1 autocorrelation of ``resid`` ordered along ``order_by`` (0 for white residuals)."""
    r = np.asarray(resid, dtype=float)[np.argsort(np.asarray(order_by), kind="stable")]
    r = r - r.mean()
    den = float(np.sum(r * r))
    return float(np.sum(r[1:] * r[:-1]) / den) if den > 0 and r.size > 2 else 0.0


def difference_noise(y: np.ndarray, order_by: np.ndarray) -> float:
    """The noise level of ``y`` estimated from the data alone: the robust spread of its successive
    second differences along ``order_by`` (a smooth curve cancels out; white noise of deviation
    s gives differences of deviation s * sqrt(6))."""
    v = np.asarray(y, dtype=float)[np.argsort(np.asarray(order_by), kind="stable")]
    if v.size < 4:
        return math.nan
    d2 = np.diff(v, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6))


def noise_ratio_check(rms: float, noise: float, *, limit: float, what: str = "fit", unit: str = "",
                      name: str = "rms_vs_noise") -> Check:
    """``rms_vs_noise``: the fit's RMS error is within ``limit`` times the data's own noise level."""
    floor = max(noise, 1e-12) if math.isfinite(noise) else math.nan
    ratio = rms / floor if math.isfinite(floor) else math.nan
    if not math.isfinite(ratio):
        return holds(name, True, value=None, limit=limit, message="too few points to estimate the noise")
    return at_most(name, ratio, limit,
                   f"{what}: RMS error {rms:.4g}{unit} is {ratio:.3g} times the noise of the data ({noise:.3g}{unit}): "
                   "the model does not follow the data (wrong columns, units, sign convention or model)")
