"""Throttle calibration: fit the voltage <-> speed line with dead band and saturation (docs/method.md §7).

The model is the clipped line of :mod:`ecobench.models.throttle`. The fit is robust (soft-L1
loss, so a few bad steady-state readings do not tilt the line) and done in two passes:

1. classify points: stationary (speed near zero), linear, saturated (speed no longer rising);
2. fit the hinge model ``v = clip((V - offset) / k, 0, v_sat)`` with lmfit on all points, then
   report slope and offset with standard errors from an ordinary least-squares refit of the
   linear region (the thesis's "line through the DAC points").
"""

from __future__ import annotations

import lmfit
import numpy as np

from ecobench.fit.result import FailedEstimate, FitResult, correlation_from_covariance

MIN_LINEAR_POINTS = 3


def _hinge(params: lmfit.Parameters, volts: np.ndarray) -> np.ndarray:
    p = params.valuesdict()
    return np.clip((volts - p["offset_v"]) / p["volts_per_mps"], 0.0, p["speed_sat_mps"])


def _classify(volts: np.ndarray, speed: np.ndarray) -> tuple[np.ndarray, float]:
    """Boolean mask of moving points and the speed threshold that separates them from zero."""
    threshold = max(0.02 * float(speed.max()), 0.05)
    return speed > threshold, threshold


def _ols(x: np.ndarray, y: np.ndarray) -> tuple[tuple[float, float], np.ndarray | None]:
    """Straight-line least squares ``y = a x + b`` with the parameter covariance (None if n <= 2)."""
    design = np.column_stack([x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    dof = x.size - 2
    if dof <= 0:
        return (float(coef[0]), float(coef[1])), None
    sigma2 = float(np.sum((y - design @ coef) ** 2)) / dof
    return (float(coef[0]), float(coef[1])), sigma2 * np.linalg.inv(design.T @ design)


def fit_throttle(volts: np.ndarray, speed_mps: np.ndarray) -> FitResult | FailedEstimate:
    """Fit the throttle line.

    Parameters
    ----------
    volts
        Throttle voltages (V), strictly increasing.
    speed_mps
        Steady wheel speeds (m/s) at those voltages.

    Returns
    -------
    FitResult
        ``values``: ``volts_per_mps``, ``offset_v``, ``dead_band_v``, ``saturation_v``,
        ``speed_max_mps``; ``quality``: ``rms_error_mps`` (linear region), counts;
        ``extra["region"]``: per-point class ("dead", "linear", "saturated", "outlier").
        A :class:`FailedEstimate` when fewer than three points lie on the line.

    Example
    -------
    >>> from ecobench.synth.throttle import throttle_sweep
    >>> pts = throttle_sweep(seed=1)
    >>> res = fit_throttle(pts.voltage_v.to_numpy(), pts.speed_mps.to_numpy())
    >>> round(1 / res.values["volts_per_mps"], 1)
    9.3
    """
    moving, threshold = _classify(volts, speed_mps)
    if not moving.any():
        return FailedEstimate("throttle", "all points are in the dead band (the motor never turned)", cause="data")
    if moving.sum() < MIN_LINEAR_POINTS:
        return FailedEstimate("throttle", f"only {int(moving.sum())} points with the motor turning; need at least {MIN_LINEAR_POINTS}", cause="data")

    # starting values: straight line through the moving points below the top 10 % of speed
    vmax = float(speed_mps.max())
    start_mask = moving & (speed_mps < 0.9 * vmax)
    if start_mask.sum() < 2:
        start_mask = moving
    k0, c0 = np.polyfit(speed_mps[start_mask], volts[start_mask], 1)
    if k0 <= 0:
        return FailedEstimate("throttle", "speed does not rise with voltage (check the columns)", cause="data")
    params = lmfit.Parameters()
    params.add("volts_per_mps", value=k0, min=1e-6)
    params.add("offset_v", value=c0)
    params.add("speed_sat_mps", value=vmax, min=threshold, max=2 * vmax)
    out = lmfit.minimize(lambda p: _hinge(p, volts) - speed_mps, params, method="least_squares", loss="soft_l1", f_scale=0.2)
    if not out.success:
        return FailedEstimate("throttle", f"no convergence: {out.message}")
    k, c, vsat = (out.params[n].value for n in ("volts_per_mps", "offset_v", "speed_sat_mps"))
    sat_v = k * vsat + c

    region = np.where(~moving, "dead", np.where(volts > sat_v + 1e-9, "saturated", "linear"))
    saturation_seen = bool((region == "saturated").any())
    linear = region == "linear"
    if linear.sum() < MIN_LINEAR_POINTS:
        return FailedEstimate("throttle", f"only {int(linear.sum())} points in the linear region; need at least {MIN_LINEAR_POINTS}", cause="data")

    # ordinary least squares of speed on voltage over the linear region (the noise is in the
    # speed reading, so this direction is unbiased), then inverted to V = k v + c
    # outliers (a bad steady-state reading) are dropped beyond 4 robust standard deviations
    (a, b), cov_ab = _ols(volts[linear], speed_mps[linear])
    resid = speed_mps - (a * volts + b)
    scale = 1.4826 * float(np.median(np.abs(resid[linear] - np.median(resid[linear]))))
    outlier = linear & (np.abs(resid) > 4.0 * max(scale, 1e-6))
    if outlier.any() and (linear & ~outlier).sum() >= MIN_LINEAR_POINTS:
        linear = linear & ~outlier
        region = np.where(outlier, "outlier", region)
        (a, b), cov_ab = _ols(volts[linear], speed_mps[linear])
    k_ls, c_ls = 1.0 / a, -b / a
    # delta method: d(k, c)/d(a, b)
    jac = np.array([[-1.0 / a**2, 0.0], [b / a**2, -1.0 / a]])
    cov = jac @ cov_ab @ jac.T if cov_ab is not None else None
    # dead band: lowest voltage that moves the motor; between the last stationary and first moving point
    first_moving = int(np.flatnonzero(moving)[0])
    intercept_v = float(c_ls)
    if first_moving > 0:
        dead_band = max(min(intercept_v, volts[first_moving]), volts[first_moving - 1])
    else:
        dead_band = min(intercept_v, float(volts[0]))
    speed_model = np.clip((volts - c_ls) / k_ls, 0.0, None)
    resid_lin = speed_mps[linear] - speed_model[linear]
    rms = float(np.sqrt(np.mean(resid_lin**2)))
    saturation_v = float(sat_v) if saturation_seen else float(volts[-1])
    warnings = []
    if not saturation_seen:
        warnings.append(f"no saturation seen up to {volts[-1]:g} V; saturation_v set to the highest voltage measured")
    if first_moving == 0:
        warnings.append("no stationary point: the dead band is extrapolated from the line")
    stderr = {"volts_per_mps": None, "offset_v": None}
    if cov is not None:
        stderr = {"volts_per_mps": float(np.sqrt(cov[0, 0])), "offset_v": float(np.sqrt(cov[1, 1]))}
    full_model = np.where(volts < dead_band, 0.0, np.clip((np.minimum(volts, saturation_v) - c_ls) / k_ls, 0.0, None))
    checks = throttle_checks(volts, speed_mps, linear, float(k_ls), float(c_ls), float(dead_band), saturation_v,
                             resid_lin, out.params, stationary_seen=first_moving > 0)
    return FitResult(
        kind="throttle",
        values={
            "volts_per_mps": float(k_ls), "offset_v": float(c_ls), "dead_band_v": float(dead_band),
            "saturation_v": saturation_v, "speed_max_mps": float((saturation_v - c_ls) / k_ls),
        },
        stderr=stderr,
        correlation=correlation_from_covariance(cov),
        residuals=speed_mps - full_model,
        quality={
            "rms_error_mps": rms, "max_abs_error_mps": float(np.max(np.abs(resid_lin))),
            "n_points": int(volts.size), "n_linear": int(linear.sum()),
            "n_dead_band": int((region == "dead").sum()), "n_saturated": int((region == "saturated").sum()),
            "n_outliers": int((region == "outlier").sum()),
        },
        extra={"region": region.tolist(), "saturation_observed": saturation_seen},
        warnings=warnings,
        checks=checks,
    )


#: largest RMS error of the linear region, in multiples of the noise estimated from the data
RMS_NOISE_LIMIT = 5.0
#: fewest residual runs along the voltage (z score); a sweep has tens of points, not hundreds
RUNS_Z_LIMIT = -3.0


def throttle_checks(volts, speed_mps, linear, k, c, dead_band, saturation_v, resid_lin, params, *, stationary_seen: bool) -> list:
    """Self-checks of a throttle fit (physical ranges, fit quality, residual structure).

    ``dead_band_v_nonnegative``: a throttle voltage is >= 0; a negative dead band is a line
    extrapolated far below the data (binned ride data with no point at rest, whose slow bins
    tilt the line). ``dead_band_below_saturation`` and ``volts_per_mps_positive`` hold the
    clipped line of thesis §5.2.3 in shape; ``dead_band_within_data`` refuses a dead band
    extrapolated more than the voltage span of the data below the lowest point;
    ``speed_sat_mps_off_bound`` the saturation speed pinned on its search bound;
    ``rms_vs_noise`` and ``residual_runs`` judge the linear region against its own noise.
    """
    from ecobench.checks import at_least, holds
    from ecobench.fit.selfchecks import difference_noise, noise_ratio_check, off_bound_checks, runs_check

    span = float(np.ptp(volts))
    checks = [
        at_least("volts_per_mps_positive", k, 1e-12, "speed must rise with the throttle voltage (check the columns)"),
        at_least("dead_band_v_nonnegative", dead_band, 0.0,
                 f"the line reaches zero speed at {c:.4g} V, below 0 V: the data do not show the dead band "
                 "(no point at rest, or binned ride data whose slow bins tilt the line); add points at rest "
                 "and a sweep from 0 V, or give steady bench points"),
        holds("dead_band_below_saturation", dead_band < saturation_v, value=dead_band, limit=saturation_v,
              message=f"dead band {dead_band:.4g} V is not below the saturation {saturation_v:.4g} V: the line is not a throttle "
                      "curve (check the columns)"),
    ]
    if not stationary_seen:
        low = float(volts[0]) - span
        checks.append(at_least("dead_band_within_data", dead_band, low,
                               f"dead band {dead_band:.4g} V extrapolated more than the data's span below the lowest point "
                               f"{volts[0]:.4g} V; add points at rest"))
    checks += off_bound_checks(params, ["speed_sat_mps"], what="throttle")
    lin_v, lin_s = volts[linear], speed_mps[linear]
    if lin_v.size >= 6:
        noise = difference_noise(lin_s, lin_v)
        rms = float(np.sqrt(np.mean(resid_lin**2)))
        # the noise estimate is a floor: a reading resolution of 1 % of the speed range
        noise = max(noise, 0.01 * float(np.ptp(lin_s)))
        checks.append(noise_ratio_check(rms, noise, limit=RMS_NOISE_LIMIT, what="throttle line", unit=" m/s"))
        checks.append(runs_check(resid_lin, lin_v, what="throttle line", limit=RUNS_Z_LIMIT, negligible=0.5 * noise))
    return checks


def throttle_section(result: FitResult) -> dict:
    """The ``[throttle]`` table for a fitted result (provenance added by the caller)."""
    v = result.values
    return {
        "volts_per_mps": v["volts_per_mps"], "offset_v": v["offset_v"], "dead_band_v": v["dead_band_v"],
        "saturation_v": v["saturation_v"], "speed_max_mps": v["speed_max_mps"],
        "rms_error_mps": result.quality["rms_error_mps"],
    }
