"""The magic-formula tyre fit (thesis §3.4, §2.3.2): lateral force versus slip, camber and load.

B, C, mu (D = mu Fz), E and the camber-thrust coefficient are fitted with lmfit to force-slip
points across all the loads present (residuals divided by Fz, so every load counts alike); a
per-load refit (C held at the global value) gives the cornering stiffness B*C*D per load; the
linear coefficients of the lateral model follow at the nominal load: ``C1 = B C mu Fz_nom``,
``C2 = camber_per_n Fz_nom``.
"""

from __future__ import annotations

import lmfit
import numpy as np

from ecobench.data.force_slip import ForceSlip
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate, FitResult, correlation_from_covariance
from ecobench.models.tyre import cornering_stiffness_n_per_rad, magic_formula_fy

MIN_POINTS_PER_LOAD = 8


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


CONVENTIONS = ("auto", "sae", "iso")


def zero_slip_slope(d: ForceSlip) -> float:
    """Slope of ``Fy / Fz`` against slip at small slip (1/rad), camber accounted for.

    Positive in ecobench's convention (force with the slip angle, :mod:`ecobench.models.tyre`),
    negative in the ISO-W one (:mod:`ecobench.data.tir`).
    """
    fn = d.fy_n / d.fz_n
    small = np.abs(d.alpha_rad) <= max(0.02, float(np.quantile(np.abs(d.alpha_rad), 0.15)))
    if small.sum() < 3:
        small = np.ones(d.alpha_rad.size, dtype=bool)
    design = np.column_stack([d.alpha_rad[small], d.gamma_rad[small], np.ones(small.sum())])
    return float(np.linalg.lstsq(design, fn[small], rcond=None)[0][0])


def to_ecobench_convention(d: ForceSlip, convention: str = "auto") -> tuple[ForceSlip, str, float]:
    """The points in ecobench's sign convention, the convention they were in, and the zero-slip slope.

    ``"iso"`` (ISO-W: lateral force opposite to the slip angle, inclination the other way):
    slip and camber are negated, the force kept, as :func:`ecobench.data.tir.pac2002_fy` does.
    ``"sae"``: ecobench's own (force with the slip angle), kept. ``"auto"``: found from the sign
    of the slope at zero slip.
    """
    if convention not in CONVENTIONS:
        raise InputError(f"`convention` {convention}: expected one of {', '.join(CONVENTIONS)}")
    slope = zero_slip_slope(d)
    found = convention if convention != "auto" else ("iso" if slope < 0 else "sae")
    if found == "iso":
        d = ForceSlip(-d.alpha_rad, -d.gamma_rad, d.fz_n, d.fy_n, d.where)
    return d, found, slope


def fit_pacejka(d: ForceSlip, nominal_load_n: float | None = None, *, convention: str = "auto") -> FitResult | FailedEstimate:
    """Fit the magic formula with camber term across loads (see module docstring).

    Parameters
    ----------
    d
        Force-slip points (:func:`load_force_slip`).
    nominal_load_n
        Load at which the linear coefficients are given; defaults to the median load (a warning says so).
    convention
        Sign convention of the data: ``"sae"`` (ecobench's: force with the slip angle), ``"iso"``
        (ISO-W: force against it) or ``"auto"`` (from the slope at zero slip); stated in
        ``extra["convention"]`` and checked (``sign_convention``).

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
    d_in = d
    d, found, slope = to_ecobench_convention(d, convention)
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
        extra={"per_load": per_load, "correlation_order": free, "convention": found, "zero_slip_slope_per_rad": slope},
        warnings=warnings,
        checks=pacejka_checks(d, d_in, out, resid, v, convention, found, slope),
    )


#: least R^2 of the force over all points
R_SQUARED_LIMIT = 0.9
#: largest RMS force error in multiples of the noise estimated from the data
RMS_NOISE_LIMIT = 5.0
#: resolution of the simple magic formula, as a fraction of the peak force: it has no
#: load-dependent shape, and across 0.5-1.5 x the nominal load of the real Chrono tyre files it
#: leaves 3-7 % of the peak force RMS (1-3 % at one load); the noise estimate is floored here
MODEL_RESOLUTION_FRACTION = 0.02
#: residual structure below this RMS fraction of the peak force is the model's approximation
NEGLIGIBLE_FRACTION_OF_D = 0.10


def pacejka_checks(d: ForceSlip, d_in: ForceSlip, out, resid: np.ndarray, v: dict, convention: str, found: str, slope: float) -> list:
    """Self-checks of a magic-formula fit (thesis §3.4).

    ``sign_convention``: the slope at zero slip is positive once the data are in ecobench's
    convention (an ISO-sign file read as SAE fits a curve pinned on its bounds with R^2 ~ 0);
    ``<param>_off_bound`` for B, C, mu, camber (E may rest on its physical limit 1; B, C and
    mu have positive lower bounds, so the stiffness B*C*mu is > 0 when they are off them);
    ``r_squared``; ``rms_vs_noise`` (noise from the second
    differences of each load-camber sweep); ``residual_runs`` along slip within each sweep.
    """
    from ecobench.checks import at_least, holds
    from ecobench.fit.selfchecks import difference_noise, noise_ratio_check, off_bound_checks, runs_z

    after = zero_slip_slope(d)
    other = "sae" if found == "iso" else "iso"
    checks = [holds(
        "sign_convention", after > 0, value=found, limit="force rises with slip at zero slip",
        message=(f"the lateral force falls with the slip angle at zero slip (slope {slope:.3g} /rad) though the data were "
                 f"declared `convention` {convention}: pass `convention` {other} or auto" if convention != "auto"
                 else f"no slope at zero slip (slope {slope:.3g} /rad): the data do not show the linear region; give a slip sweep through 0"),
    )]
    checks += off_bound_checks(out.params, ["b", "c", "mu", "camber_per_n"], what="magic formula")
    ss_tot = float(np.sum((d.fy_n - d.fy_n.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 0.0
    checks.append(at_least("r_squared", r2, R_SQUARED_LIMIT,
                           f"the magic formula explains R^2 = {r2:.3g} of the force: check the sign convention, the columns and units"))
    # each sweep (one load, one camber) ordered along slip: its own noise and residual pattern
    keys = np.round(d.fz_n, 3) + 1e6 * np.round(d.gamma_rad, 6)
    noises, zs = [], []
    for key in np.unique(keys):
        m = keys == key
        if m.sum() >= 8:
            noises.append(difference_noise(d.fy_n[m], d.alpha_rad[m]))
            zs.append((runs_z(resid[m], d.alpha_rad[m]), int(m.sum())))
    peak = float(np.max(np.abs(d.fy_n)))
    rms = float(np.sqrt(np.mean(resid**2)))
    if noises:
        noise = max(float(np.median(noises)), MODEL_RESOLUTION_FRACTION * peak)
        checks.append(noise_ratio_check(rms, noise, limit=RMS_NOISE_LIMIT, what="magic formula", unit=" N"))
        # Stouffer combination of the per-sweep runs tests
        z = float(sum(zi * np.sqrt(n) for zi, n in zs) / np.sqrt(sum(n for _, n in zs))) if zs else 0.0
        negligible = NEGLIGIBLE_FRACTION_OF_D * peak
        checks.append(at_least("residual_runs", z if rms > negligible else max(z, -3.0), -3.0,
                               f"the residuals run in long same-sign stretches along the slip (runs-test z = {z:.3g}) and are "
                               f"{rms:.3g} N RMS: the magic formula misses the shape of the data (camber or load effects, units)"))
    return checks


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
        raise InputError(f"`axle` {axle}: expected 'front' or 'rear'")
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
