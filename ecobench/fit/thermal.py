"""Identify Foster networks from temperature logs (docs/method.md §5, thesis §3.3).

Given time, dissipated power, measured temperature(s) and ambient, fit ``R_i > 0`` and
``tau_i > 0`` (ordered, distinct) of ``Z_th(t) = sum_i R_i (1 - exp(-t / tau_i))`` for ANY power
profile: the network is simulated exactly under zero-order hold
(:func:`ecobench.models.thermal.simulate_foster`) and the temperature residuals are minimised
with lmfit (Levenberg-Marquardt).

Parametrisation (all box bounds, so ordering and distinctness cannot be violated):
``log tau_n`` of the slowest stage in ``[log tau_min + (n-1) g, log tau_max]`` and, from the top
down, ``log tau_k = log tau_min + f_k (log tau_{k+1} - g - log tau_min)`` with ``f_k in [0, 1]``;
``g = log 1.2`` is the smallest ratio between neighbouring time constants. The resistances are
bounded below by zero, and the initial temperature rise (stages at the matching steady state)
is fitted too.

Starting values come from a non-negative least-squares fit on a dense grid of time constants
(the model is linear in R given tau), clustered into ``n`` stages. The order is chosen by BIC
(or AIC) when ``stages="auto"``. Standard errors of R, tau, C and the total R follow from the fit
covariance by the delta method; ``bootstrap=N`` adds seeded moving-block residual-bootstrap
intervals.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import lmfit
import numpy as np
from scipy.optimize import nnls

from ecobench.data.thermal_log import ThermalLog, noise_estimate_k
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate, FitResult, correlation_from_covariance
from ecobench.models.thermal import (
    constant_power_response,
    foster_impedance,
    foster_to_cauer,
    simulate_foster,
)

MIN_RATIO = 1.2
MAX_AUTO_STAGES = 4
#: fewest samples per fitted parameter
SAMPLES_PER_PARAMETER = 10
CRITERIA = ("bic", "aic")
#: a stage whose resistance is below this fraction of the total carries no heat
ZERO_STAGE_FRACTION = 1e-6


def _params_from(r: np.ndarray, tau: np.ndarray, rise0: float, tau_min: float, tau_max: float) -> lmfit.Parameters:
    """lmfit parameters for stages (R, tau) sorted by tau, clipped into the feasible box."""
    n = r.size
    lo, hi, g = math.log(tau_min), math.log(tau_max), math.log(MIN_RATIO)
    lt = np.log(np.sort(tau))
    pars = lmfit.Parameters()
    top = float(np.clip(lt[-1], lo + (n - 1) * g, hi))
    pars.add(f"log_tau{n}", value=top, min=lo + (n - 1) * g, max=hi)
    above = top
    fracs = {}
    for k in range(n - 1, 0, -1):
        room = above - g - lo
        f = float(np.clip((lt[k - 1] - lo) / room, 0.0, 1.0)) if room > 0 else 0.0
        fracs[k] = f
        above = lo + f * room
    for k in range(1, n):
        pars.add(f"frac{k}", value=fracs[k], min=0.0, max=1.0)
    for k in range(n):
        pars.add(f"r{k + 1}", value=max(float(r[np.argsort(tau)][k]), 1e-6), min=0.0)
    pars.add("rise0", value=rise0)
    return pars


def _unpack(values: dict[str, float], n: int, tau_min: float) -> tuple[np.ndarray, np.ndarray, float]:
    lo, g = math.log(tau_min), math.log(MIN_RATIO)
    lt = np.empty(n)
    lt[-1] = values[f"log_tau{n}"]
    for k in range(n - 1, 0, -1):
        lt[k - 1] = lo + values[f"frac{k}"] * (lt[k] - g - lo)
    r = np.array([values[f"r{k + 1}"] for k in range(n)])
    return r, np.exp(lt), float(values["rise0"])


# --------------------------------------------------------------------------------------------
# Fit
# --------------------------------------------------------------------------------------------

@dataclass
class _Data:
    time_s: np.ndarray
    power_w: np.ndarray
    ambient_c: np.ndarray
    temperature_c: np.ndarray
    tau_min: float
    tau_max: float

    def model(self, r: np.ndarray, tau: np.ndarray, rise0: float) -> np.ndarray:
        return simulate_foster(self.time_s, self.power_w, r, tau, self.ambient_c, rise0)


def _start(data: _Data, n: int) -> Iterator[lmfit.Parameters]:
    """Starting points (lazily): NNLS on a grid of time constants, clustered; a plain log spacing."""
    grid = np.geomspace(data.tau_min, data.tau_max, 36)
    rise0 = float(data.temperature_c[0] - data.ambient_c[0])
    t = data.time_s
    design = np.column_stack([simulate_foster(t, data.power_w, [1.0], [tg], 0.0) for tg in grid]
                             + [np.exp(-(t - t[0]) / tg) for tg in grid[::6]])
    weights, _ = nnls(design, data.temperature_c - data.ambient_c)
    w = weights[:grid.size]
    if w.sum() > 0:
        cum = np.cumsum(w) / w.sum()
        groups = np.minimum((cum * n - 1e-9).astype(int), n - 1)
        r = np.array([w[groups == k].sum() for k in range(n)])
        tau = np.array([np.exp(np.average(np.log(grid[groups == k]), weights=w[groups == k] + 1e-30)) if (groups == k).any() else grid[0] for k in range(n)])
        if (r > 0).all():
            yield _params_from(r, tau, rise0, data.tau_min, data.tau_max)
    total = max(float(w.sum()), 1e-3)
    spaced = np.geomspace(data.tau_min * 2, data.tau_max / 2, n) if n > 1 else np.array([math.sqrt(data.tau_min * data.tau_max)])
    yield _params_from(np.full(n, total / n), spaced, rise0, data.tau_min, data.tau_max)


def _minimise(data: _Data, n: int, pars: lmfit.Parameters, tol: float = 1.5e-8) -> lmfit.minimizer.MinimizerResult:
    def residual(p: lmfit.Parameters) -> np.ndarray:
        r, tau, rise0 = _unpack(p.valuesdict(), n, data.tau_min)
        return data.model(r, tau, rise0) - data.temperature_c

    # MINPACK Levenberg-Marquardt (bounds by lmfit's transforms): its QR needs no threaded BLAS,
    # which keeps a 7,000-sample fit fast on a busy machine (the trust-region solver's SVD is not).
    # The evaluation cap stops an over-ordered network (a redundant stage) from wandering.
    return lmfit.minimize(residual, pars, method="leastsq", max_nfev=150 * (2 * n + 2), ftol=tol, xtol=tol)


def _extended(prev, data: _Data, n: int) -> lmfit.Parameters:
    """Start for ``n`` stages from the ``n - 1`` stage fit: a small stage in the widest gap."""
    r, tau, rise0 = _unpack(prev.params.valuesdict(), n - 1, data.tau_min)
    edges = np.log(np.concatenate([[data.tau_min], tau, [data.tau_max]]))
    gap = int(np.argmax(np.diff(edges)))
    new_tau = float(np.exp(0.5 * (edges[gap] + edges[gap + 1])))
    return _params_from(np.append(r, 1e-3 * r.sum()), np.append(tau, new_tau), rise0, data.tau_min, data.tau_max)


def _fit_order(data: _Data, n: int, prev=None) -> lmfit.minimizer.MinimizerResult | None:
    """Best of the starting points; later ones are only tried when the first fits badly.

    With the fit of one stage fewer (``prev``, order selection), its extension is the first start,
    and the fit is run to a looser tolerance: only its criterion is needed unless it wins, and
    then it is refined.
    """
    best = None
    noise = noise_estimate_k(data.temperature_c)
    starts = itertools.chain([_extended(prev, data, n)] if prev is not None else [], _start(data, n))
    for pars in starts:
        out = _minimise(data, n, pars, tol=1e-6 if prev is not None else 1.5e-8)
        if best is None or out.chisqr < best.chisqr:
            best = out
        if best.success and math.sqrt(best.chisqr / best.ndata) < 1.5 * max(noise, 1e-3):
            break
    return best


def _derived(values: dict[str, float], n: int, tau_min: float) -> np.ndarray:
    r, tau, rise0 = _unpack(values, n, tau_min)
    return np.concatenate([r, tau, tau / np.where(r > 0, r, np.nan), [r.sum(), rise0]])


def _derived_names(n: int) -> list[str]:
    return ([f"r{k}_k_per_w" for k in range(1, n + 1)] + [f"tau{k}_s" for k in range(1, n + 1)]
            + [f"c{k}_j_per_k" for k in range(1, n + 1)] + ["total_resistance_k_per_w", "initial_rise_k"])


def _covariance(out, n: int, tau_min: float) -> np.ndarray | None:
    """Delta-method covariance of the derived values from the fit covariance."""
    if out.covar is None:
        return None
    base = out.params.valuesdict()
    names = out.var_names
    jac = np.empty((3 * n + 2, len(names)))
    for j, name in enumerate(names):
        h = 1e-6 * max(abs(base[name]), 1e-3)
        up, dn = dict(base), dict(base)
        up[name] += h
        dn[name] -= h
        jac[:, j] = (_derived(up, n, tau_min) - _derived(dn, n, tau_min)) / (2 * h)
    cov = jac @ out.covar @ jac.T
    return cov if np.isfinite(cov).all() else None


def resolve_tau_range(
    time_s: np.ndarray, stages: int, tau_min_s: float | None, tau_max_s: float | None, where: str = "log"
) -> tuple[float, float]:
    """Time-constant search range; refuses a log too short for the slowest requested one."""
    duration = float(time_s[-1] - time_s[0])
    dt = float(np.median(np.diff(time_s)))
    lo = 0.5 * dt if tau_min_s is None else float(tau_min_s)
    hi = duration if tau_max_s is None else float(tau_max_s)
    if not (lo > 0 and hi > 0):
        raise InputError(f"time-constant range [{lo:g}, {hi:g}] s: both ends must be > 0")
    if hi > duration:
        raise InputError(
            f"{where}: the log lasts {duration:g} s, shorter than the slowest requested time constant {hi:g} s "
            f"(`tau_max_s`); record at least {hi:g} s or lower `tau_max_s`"
        )
    need = lo * MIN_RATIO ** (stages - 1) * 2
    if hi < need:
        raise InputError(
            f"{where}: time-constant range [{lo:g}, {hi:g}] s is too narrow for {stages} distinct stages "
            f"(log of {duration:g} s sampled every {dt:g} s); use fewer stages or a longer log"
        )
    return lo, hi


def fit_foster(
    time_s: np.ndarray,
    power_w: np.ndarray,
    temperature_c: np.ndarray,
    ambient_c: np.ndarray | float,
    *,
    stages: int | str = 3,
    criterion: str = "bic",
    max_stages: int = MAX_AUTO_STAGES,
    tau_min_s: float | None = None,
    tau_max_s: float | None = None,
    bootstrap: int = 0,
    seed: int = 0,
    node: str = "junction",
    where: str = "log",
) -> FitResult | FailedEstimate:
    """Fit a Foster network to one measured temperature.

    Parameters
    ----------
    time_s, power_w, temperature_c, ambient_c
        The log (SI; power held between samples, ambient scalar or per sample).
    stages
        Number of RC stages, or ``"auto"`` to choose 1..``max_stages`` by ``criterion``.
    criterion
        ``"bic"`` or ``"aic"``.
    tau_min_s, tau_max_s
        Search range of the time constants (default half the median sample interval to the log
        duration). A ``tau_max_s`` longer than the log is refused.
    bootstrap, seed
        Number of moving-block residual-bootstrap refits and their seed (0: none).

    Returns
    -------
    FitResult
        ``values``: ``r{i}_k_per_w``, ``tau{i}_s``, ``c{i}_j_per_k`` (stages by increasing
        tau), ``total_resistance_k_per_w``, ``initial_rise_k``; ``stderr`` by the delta method;
        ``quality``: ``rms_error_k``, ``max_abs_error_k``, ``aic``, ``bic``, ``noise_estimate_k``,
        counts; ``extra``: ``stages`` (list of dicts), ``cauer`` ladder, ``zth`` curve,
        ``order_selection``, ``bootstrap``.
        A :class:`FailedEstimate` when the log cannot support the fit.

    Example
    -------
    >>> from ecobench.synth.thermal import training_log, INVERTER_TRUTH
    >>> log = training_log(INVERTER_TRUTH, seed=1)
    >>> res = fit_foster(log.time_s.to_numpy(), log.power_w.to_numpy(), log.temperature_c.to_numpy(), 25.0)
    >>> abs(res.values["total_resistance_k_per_w"] / sum(INVERTER_TRUTH["resistances_k_per_w"]) - 1) < 0.02
    True
    """
    if criterion not in CRITERIA:
        raise InputError(f"criterion '{criterion}': expected one of {', '.join(CRITERIA)}")
    if bootstrap < 0:
        raise InputError(f"`bootstrap` {bootstrap}: must be >= 0")
    orders = _orders(stages, max_stages)
    t = np.asarray(time_s, dtype=float)
    amb = np.broadcast_to(np.asarray(ambient_c, dtype=float), t.shape).astype(float)
    lo, hi = resolve_tau_range(t, orders[0], tau_min_s, tau_max_s, where)
    need = SAMPLES_PER_PARAMETER * (2 * orders[0] + 1)
    if t.size < need:
        return FailedEstimate("thermal", f"{t.size} samples are too few for {orders[0]} stage(s); need at least {need}", cause="data")
    data = _Data(t, np.asarray(power_w, dtype=float), amb, np.asarray(temperature_c, dtype=float), lo, hi)
    fits, table = {}, []
    for n in orders:
        if t.size < SAMPLES_PER_PARAMETER * (2 * n + 1) or hi < lo * MIN_RATIO ** (n - 1) * 2:
            continue
        out = _fit_order(data, n, fits.get(n - 1))
        if out is None:
            continue
        fits[n] = out
        table.append({"stages": n, "aic": float(out.aic), "bic": float(out.bic),
                      "rms_error_k": float(math.sqrt(out.chisqr / out.ndata))})
        if len(fits) > 1 and getattr(out, criterion) > getattr(fits[max(k for k in fits if k < n)], criterion):
            break  # the criterion got worse: a further stage will not pay for itself either
    if not fits:
        return FailedEstimate("thermal", "no stage count could be fitted", cause="fit")
    # an order with a stage of (nearly) zero resistance is a smaller order in disguise: not a candidate
    def carries_heat(k: int) -> bool:
        r = _unpack(fits[k].params.valuesdict(), k, data.tau_min)[0]
        return bool(np.all(r >= ZERO_STAGE_FRACTION * r.sum()))

    candidates = [k for k in fits if carries_heat(k)] or list(fits)
    n = min(candidates, key=lambda k: (getattr(fits[k], criterion), k))
    if n - 1 in fits:  # fitted to a loose tolerance for the comparison: refine the winner
        fits[n] = _minimise(data, n, fits[n].params)
    return _result(data, fits[n], n, table, criterion, bootstrap, seed, node)


def _orders(stages: int | str, max_stages: int) -> list[int]:
    if isinstance(stages, str):
        if stages.strip().lower() == "auto":
            if not 1 <= max_stages <= 8:
                raise InputError(f"max stages {max_stages}: expected 1..8")
            return list(range(1, max_stages + 1))
        try:
            stages = int(stages)
        except ValueError:
            raise InputError(f"`stages` '{stages}': expected a number of stages (1..8) or 'auto'") from None
    if not 1 <= int(stages) <= 8:
        raise InputError(f"`stages` {stages}: expected 1..8 or 'auto'")
    return [int(stages)]


def _result(data: _Data, out, n: int, table: list, criterion: str, bootstrap: int, seed: int, node: str) -> FitResult:
    r, tau, rise0 = _unpack(out.params.valuesdict(), n, data.tau_min)
    names = _derived_names(n)
    vals = dict(zip(names, _derived(out.params.valuesdict(), n, data.tau_min).tolist()))
    cov = _covariance(out, n, data.tau_min)
    stderr = {k: (float(math.sqrt(max(cov[i, i], 0.0))) if cov is not None else None) for i, k in enumerate(names)}
    resid = data.temperature_c - data.model(r, tau, rise0)
    warnings = []
    if cov is None:
        warnings.append("standard errors unavailable (singular fit covariance)")
    if not out.success:
        warnings.append(f"solver: {out.message}")
    warnings += _edge_warnings(r, tau, data)
    try:
        pos = r > 0
        cauer = foster_to_cauer(r[pos], tau[pos] / r[pos])
    except (InputError, FloatingPointError, ZeroDivisionError):
        cauer = None
        warnings.append("no Cauer ladder: the expansion broke down for these time constants")
    zt = np.geomspace(max(tau[0] / 20, 1e-6), tau[-1] * 10, 41)
    extra = {
        "node": node,
        "stages": [{"resistance_k_per_w": float(ri), "capacitance_j_per_k": float(ti / ri) if ri > 0 else None, "tau_s": float(ti)} for ri, ti in zip(r, tau)],
        "cauer": cauer,
        "zth": {"time_s": zt.tolist(), "zth_k_per_w": foster_impedance(zt, r, tau).tolist()},
        "order_selection": table,
        "tau_range_s": [data.tau_min, data.tau_max],
    }
    if bootstrap:
        extra["bootstrap"] = _bootstrap(data, out, n, resid, bootstrap, seed)
    quality = {
        "stages": n, "criterion": criterion,
        "rms_error_k": float(np.sqrt(np.mean(resid**2))), "max_abs_error_k": float(np.max(np.abs(resid))),
        "aic": float(out.aic), "bic": float(out.bic), "chi_square": float(out.chisqr),
        "noise_estimate_k": noise_estimate_k(data.temperature_c), "n_points": int(data.time_s.size),
        "n_function_evals": int(out.nfev), "duration_s": float(data.time_s[-1] - data.time_s[0]),
    }
    return FitResult(kind="thermal", values=vals, stderr=stderr, correlation=correlation_from_covariance(cov),
                     residuals=resid, quality=quality, extra=extra, warnings=warnings,
                     message="fit converged" if out.success else f"fit stopped: {out.message}",
                     checks=thermal_checks(data, r, tau, resid, getattr(out, "covar", None), quality["noise_estimate_k"]))


#: largest RMS error in multiples of the noise estimated from the log (sample-to-sample spread)
RMS_NOISE_LIMIT = 3.0
#: fewest residual runs along time (z score); logs have thousands of samples
RUNS_Z_LIMIT = -4.0
#: a time constant this close to an end of the search range (ratio) is on it
EDGE_RATIO = 1.02


def thermal_checks(data: _Data, r: np.ndarray, tau: np.ndarray, resid: np.ndarray, cov, noise_k: float) -> list:
    """Self-checks of a Foster network fit (thesis §3.3).

    ``tau_fastest_s_within_sampling`` / ``tau_slowest_s_within_log``: the time constants lie
    inside what the log resolves (not on the search range's ends: half the sample period and
    the log's duration); ``resistance_<i>_nonzero``: every stage carries heat (a zero stage means
    fewer stages describe the log); ``covariance_nonsingular``; ``rms_vs_noise`` (against the
    sample-to-sample noise of the log); ``residual_runs`` along time.
    """
    from ecobench.checks import at_least, at_most
    from ecobench.fit.selfchecks import covariance_check, noise_ratio_check, runs_check

    checks = [
        at_least("tau_fastest_s_within_sampling", float(tau[0]), EDGE_RATIO * data.tau_min,
                 f"the fastest time constant {tau[0]:.4g} s sits on the bottom of the range ({data.tau_min:g} s): faster than "
                 "the sampling resolves; sample faster or fit fewer stages"),
        at_most("tau_slowest_s_within_log", float(tau[-1]), data.tau_max / EDGE_RATIO,
                f"the slowest time constant {tau[-1]:.4g} s sits on the top of the range ({data.tau_max:g} s): the log is too "
                "short to see it settle; record longer (until the temperature levels off)"),
    ]
    total = float(r.sum())
    for i, ri in enumerate(r, start=1):
        checks.append(at_least(f"resistance_{i}_nonzero", float(ri), ZERO_STAGE_FRACTION * total,
                               f"stage {i} has (nearly) zero resistance ({ri:.3g} K/W): fewer stages describe this log "
                               "(`stages` auto)"))
    # the fitted parameters' own covariance (R, C and the totals derive from them)
    checks.append(covariance_check(cov, what="thermal network"))
    rms = float(np.sqrt(np.mean(resid**2)))
    checks.append(noise_ratio_check(rms, max(noise_k, 1e-3), limit=RMS_NOISE_LIMIT, what="thermal network", unit=" K"))
    checks.append(runs_check(resid, data.time_s, what="thermal network", limit=RUNS_Z_LIMIT, negligible=max(noise_k, 1e-3)))
    return checks


def _edge_warnings(r: np.ndarray, tau: np.ndarray, data: _Data) -> list[str]:
    out = []
    if (r < 1e-6 * r.sum()).any():
        out.append("a stage has (nearly) zero resistance: fewer stages describe this log")
    if tau[-1] > 0.98 * data.tau_max:
        out.append(f"slowest time constant at the top of the search range ({data.tau_max:g} s): the log may be too short to see it settle")
    if tau[0] < 1.02 * data.tau_min:
        out.append(f"fastest time constant at the bottom of the search range ({data.tau_min:g} s): faster than the sampling resolves")
    return out


def _bootstrap(data: _Data, out, n: int, resid: np.ndarray, count: int, seed: int) -> dict:
    """Moving-block residual bootstrap: refit ``count`` resampled logs from the best fit."""
    rng = np.random.default_rng(seed)
    fitted = data.temperature_c - resid
    size = resid.size
    block = max(1, int(round(size ** (1 / 3))))
    names = _derived_names(n)
    draws, failed = [], 0
    for _ in range(count):
        starts = rng.integers(0, size - block + 1, size=-(-size // block))
        sample = np.concatenate([resid[s:s + block] for s in starts])[:size]
        boot = _Data(data.time_s, data.power_w, data.ambient_c, fitted + sample, data.tau_min, data.tau_max)
        res = _minimise(boot, n, out.params)
        if not res.success:
            failed += 1
            continue
        draws.append(_derived(res.params.valuesdict(), n, data.tau_min))
    if not draws:
        return {"n": count, "seed": seed, "failed": failed, "intervals_95": {}}
    arr = np.array(draws)
    lo, hi = np.nanpercentile(arr, [2.5, 97.5], axis=0)
    return {"n": count, "seed": seed, "failed": failed, "block_length": block,
            "intervals_95": {k: [float(a), float(b)] for k, a, b in zip(names, lo, hi)},
            "stderr": {k: float(s) for k, s in zip(names, np.nanstd(arr, axis=0, ddof=1 if len(draws) > 1 else 0))}}


# --------------------------------------------------------------------------------------------
# Using a fitted network: validation, datasheet check, parameter-set table
# --------------------------------------------------------------------------------------------

def network_of(result: FitResult) -> tuple[np.ndarray, np.ndarray]:
    """(R_i, tau_i) of a fitted result."""
    stages = result.extra["stages"]
    return np.array([s["resistance_k_per_w"] for s in stages]), np.array([s["tau_s"] for s in stages])


def validate_network(r: np.ndarray, tau: np.ndarray, log: ThermalLog, node: str | None = None) -> dict:
    """Predict another log with a network and report the errors.

    The network starts at the steady state matching the log's first temperature rise (usually
    zero: a log that starts at ambient). Nothing is refitted.
    """
    name, temp = log.temperature(node)
    pred = simulate_foster(log.time_s, log.power_w, r, tau, log.ambient_c, float(temp[0] - log.ambient_c[0]))
    err = temp - pred
    return {"file": log.path, "node": name, "rms_error_k": float(np.sqrt(np.mean(err**2))),
            "max_abs_error_k": float(np.max(np.abs(err))), "n_points": int(err.size),
            "noise_estimate_k": noise_estimate_k(temp)}


def datasheet_check(r: np.ndarray, tau: np.ndarray, power_w: float, limit_c: float, ambient_c: float, duration_s: float) -> dict:
    """Thesis §3.3.4: run the maximum datasheet power constantly and compare with the limit.

    Returns steady and transient-peak temperature (after ``duration_s``), their margins to
    ``limit_c`` (positive: below the limit), and the time at which the limit is reached (if).
    """
    if power_w < 0:
        raise InputError(f"`constant_power` {power_w:g}: must be >= 0 W")
    if duration_s <= 0:
        raise InputError(f"datasheet-check duration {duration_s:g} s: must be > 0")
    resp = constant_power_response(power_w, r, tau, ambient_c, duration_s)
    reach = None
    if power_w > 0 and resp["steady_c"] > limit_c:
        grid = np.geomspace(tau[0] / 1000, max(duration_s, 20 * tau[-1]), 4000)
        temp = ambient_c + power_w * foster_impedance(grid, r, tau)
        reach = float(grid[int(np.argmax(temp >= limit_c))]) if (temp >= limit_c).any() else None
    return {
        "constant_power_w": float(power_w), "limit_c": float(limit_c), "ambient_c": float(ambient_c), "duration_s": float(duration_s),
        "steady_c": resp["steady_c"], "peak_c": resp["peak_c"],
        "steady_margin_k": float(limit_c - resp["steady_c"]), "peak_margin_k": float(limit_c - resp["peak_c"]),
        "time_to_limit_s": reach, "time_to_95pct_s": resp["time_to_95pct_s"],
        "within_limit": bool(resp["peak_c"] <= limit_c),
    }


def fit_thermal_log(
    log: ThermalLog,
    *,
    node: str | None = None,
    validation: ThermalLog | None = None,
    constant_power_w: float | None = None,
    limit_c: float | None = None,
    duration_s: float | None = None,
    **options,
) -> dict[str, FitResult | FailedEstimate]:
    """Fit every measured node of a log (or just ``node``), with the optional checks.

    ``options`` go to :func:`fit_foster`. Validation RMS/max error and the datasheet check are
    added to each result's ``extra`` (``validation``, ``datasheet_check``) and ``quality``.
    """
    if (constant_power_w is None) != (limit_c is None):
        raise InputError("the datasheet check needs both `constant_power` (W) and `limit_c` (C)")
    nodes = [log.temperature(node)[0]] if node is not None else list(log.temperatures)
    results = {}
    for name in nodes:
        temp = log.temperatures[name]
        res = fit_foster(log.time_s, log.power_w, temp, log.ambient_c, node=name, where=log.path, **options)
        if res:
            _attach_checks(res, log, name, validation, constant_power_w, limit_c, duration_s)
        results[name] = res
    return results


def _attach_checks(res: FitResult, log: ThermalLog, name: str, validation: ThermalLog | None,
                   power: float | None, limit: float | None, duration: float | None) -> None:
    r, tau = network_of(res)
    if validation is not None:
        val_node = name if name in validation.temperatures else None
        if val_node is None and len(validation.temperatures) > 1:
            raise InputError(f"{validation.path}: no temperature column for node '{name}'")
        res.extra["validation"] = validate_network(r, tau, validation, val_node)
        res.quality["validation_rms_error_k"] = res.extra["validation"]["rms_error_k"]
        res.quality["validation_max_abs_error_k"] = res.extra["validation"]["max_abs_error_k"]
    if power is not None:
        ambient = float(np.mean(log.ambient_c))
        res.extra["datasheet_check"] = datasheet_check(r, tau, power, limit, ambient, duration or 10 * float(tau[-1]))


def thermal_section(result: FitResult, *, ambient_c: float, limit_c: float | None = None) -> dict:
    """The ``[thermal.NAME]`` table for a fitted result (provenance added by the caller)."""
    # a stage the fit drove to (nearly) zero resistance carries no heat (< 1e-6 of the total): it
    # is left out of the table
    floor = 1e-6 * result.values["total_resistance_k_per_w"]
    kept = [k for k, s in enumerate(result.extra["stages"], start=1) if s["resistance_k_per_w"] > floor and s["capacitance_j_per_k"]]
    stages = [{"resistance_k_per_w": result.extra["stages"][k - 1]["resistance_k_per_w"],
               "capacitance_j_per_k": result.extra["stages"][k - 1]["capacitance_j_per_k"]} for k in kept]
    stderr = []
    for k in kept:
        entry = {key: result.stderr.get(name) for key, name in
                 (("resistance_k_per_w", f"r{k}_k_per_w"), ("capacitance_j_per_k", f"c{k}_j_per_k"), ("tau_s", f"tau{k}_s"))}
        stderr.append({kk: float(v) for kk, v in entry.items() if v is not None and math.isfinite(v)})
    section = {
        "ambient_c": float(ambient_c), "stages": stages,
        "stage_stderr": stderr if any(stderr) else None,
        "node": result.extra.get("node", ""),
        "total_resistance_k_per_w": result.values["total_resistance_k_per_w"],
        "rms_error_k": result.quality["rms_error_k"],
        "cauer": result.extra.get("cauer"),
        "limit_c": limit_c,
    }
    return {k: v for k, v in section.items() if v is not None}
