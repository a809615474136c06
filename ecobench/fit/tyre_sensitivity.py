"""The linear tyre coefficients by the one-at-a-time sensitivity sweep (thesis §3.4, Tables 3.9, 3.10).

Each linear coefficient in turn is swept over its grid with the other three at their a-priori
values; every value is simulated along a reference run with the linear lateral model, all values
of all four grids in ONE vectorised simulation. Errors per signal (longitudinal speed, lateral
speed, yaw angle) are mean percentage errors::

    e = mean_k 100 |model_k - ref_k| / max(|ref_k|, 0.1 max_k |ref_k|)

(the floor keeps a signal that crosses zero, as the lateral speed and the yaw of a figure of
eight do, from dividing by zero). The combined error minimised is the weighted mean
``(w_vx e_vx + w_vy e_vy + w_yaw e_yaw) / (w_vx + w_vy + w_yaw)``, weights 1, 1, 1 unless stated.
The prediction horizon is the time from the start over which the running mean of the yaw
percentage error stays under 10 % (the thesis's 8 s before and 66 s after tuning).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ecobench.data.reference_run import ReferenceRun
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate, FitResult
from ecobench.models.lateral import LateralVehicle, LinearTyres, State, simulate
from ecobench.ranges import grid_values, parse_named_grid

COEFFICIENTS = ("cf1", "cr1", "cf2", "cr2")
#: Table 3.9: (minimum, maximum, step) in N/rad
TABLE_3_9 = {"cf1": (5000.0, 90000.0, 100.0), "cr1": (5000.0, 90000.0, 100.0), "cf2": (0.0, 10000.0, 50.0), "cr2": (0.0, 10000.0, 50.0)}
SIGNALS = ("vx", "vy", "yaw")
HORIZON_ERROR_PCT = 10.0
FLOOR_FRACTION = 0.1


def parse_coefficient_range(text: str, what: str = "tyre coefficient range") -> tuple[str, tuple[float, float, float]]:
    """``"cf1=5000:90000:100"`` -> ``("cf1", (5000, 90000, 100))`` (the grammar of :mod:`ecobench.ranges`).

    Raises
    ------
    InputError
        Unknown coefficient, malformed numbers, ``min >= max``, ``step <= 0``, negative values,
        more than 100000 values.
    """
    name, (lo, hi, stp) = parse_named_grid(text, what, COEFFICIENTS)
    if lo >= hi:
        raise InputError(f"{what} '{text}': min {lo:g} >= max {hi:g}; expected min < max")
    if lo < 0:
        raise InputError(f"{what} '{text}': min {lo:g}; tyre coefficients must be >= 0")
    return name, (lo, hi, stp)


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
    >>> from ecobench.data.reference_run import load_reference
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
        checks=sensitivity_checks(best),
        curves=curves | {"running_yaw_error_pct": {"time_s": runs[0].time_s[1:] - runs[0].time_s[0], "a_priori": run_first[:, 0], "one_at_a_time": run_first[:, 1], "tuned": run_tuned}},
    )


def sensitivity_checks(best: dict) -> list:
    """Self-checks of the tuned coefficients (thesis §3.4, Table 3.9).

    ``cf1_positive`` / ``cr1_positive``: the lateral model's cornering stiffnesses are > 0;
    ``cf2_nonnegative`` / ``cr2_nonnegative``: its camber coefficients are >= 0 (a swept range
    may reach below). A minimum at the end of a swept range stays a warning: on the shipped
    reference runs the Table 3.9 range of ``cr1`` ends while the error still falls slowly, and
    the value written is then the best set simulated, not an extrapolation.
    """
    from ecobench.checks import at_least

    checks = []
    for name in ("cf1", "cr1"):
        checks.append(at_least(f"{name}_positive", float(best[name]), 1e-9, f"{name} = {best[name]:g}: a cornering stiffness must be > 0; "
                               "sweep a range of positive values"))
    for name in ("cf2", "cr2"):
        checks.append(at_least(f"{name}_nonnegative", float(best[name]), 0.0, f"{name} = {best[name]:g}: a camber coefficient must be >= 0; "
                               "sweep a range of values >= 0"))
    return checks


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
