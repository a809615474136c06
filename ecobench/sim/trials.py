"""Trip-completion probability by Monte Carlo trials (thesis §5.3.3).

One trial is one closed-loop trip (:func:`ecobench.sim.trip.run_trip`) whose uncertain inputs are
drawn from the trial's own seed (:func:`ecobench.sim.executors.seed_sequence`), so a trial's outcome
depends only on the run seed and its index, whatever the worker count or backend:

* the disturbance seed of the trip (actuator and speed-sensor noise);
* the cycle the rider actually drives, from a stated set with weights (:class:`TrialSpec`);
* the phase of the style estimator's windows (where in the cycle the trip starts);
* the initial / ambient temperature (uniform in a range);
* the fitted parameters, from the uncertainty the fits stored in the parameter set (see
  :func:`perturb_params`): a multivariate normal truncated to the schema's physical ranges.

>>> from ecobench.sim.trials import wilson_interval
>>> [round(x, 3) for x in wilson_interval(98, 100)]
[0.93, 0.994]

The summary puts the completion probability with its Wilson 95% interval beside the thesis's 98%
(style well estimated) and 78.4% (estimate wrong, before the road-category fallback).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from pydantic import ValidationError

from ecobench import interrupts
from ecobench.errors import InputError
from ecobench.params.schema import ParameterSet
from ecobench.cache import source_fingerprint
from ecobench.sim.executors import LocalPool, check_seed, iter_seeded, resolve_workers
from ecobench.sim.results_journal import ResultsJournal

__all__ = ["TrialSpec", "TrialsResult", "run_trip_trials", "perturb_params", "draw_trial", "trip_row", "ambient_range",
           "prebuild_tables",
           "wilson_interval", "THESIS_COMPLETION"]

#: the thesis's headline probabilities (§5.3.3): trip completed with < 1.5% distance error
THESIS_COMPLETION = {"style_estimated_correctly": 0.98, "style_estimate_wrong_no_fallback": 0.784}
#: columns that measure the machine, not the trip; excluded when comparing runs for identity
TIMING_COLUMNS = ("wall_s", "cpu_s", "solve_time_median_s", "solve_time_p99_s", "solve_time_max_s")
#: correlated groups: section -> (value keys in the order of its ``correlation`` matrix)
CORRELATED = {"efficiency": ("b0_pct", "b1_per_rpm2", "b2_per_nm2", "speed_center_rpm", "torque_center_nm")}
#: redraws of a section before its nominal values are kept (a draw outside the physical range)
MAX_REDRAWS = 200
#: TripConfig field names that may carry the estimator-window phase (the first one present is used)
PHASE_FIELDS = ("start_offset_s", "cycle_offset_s", "window_offset_s")


@dataclasses.dataclass(frozen=True)
class TrialSpec:
    """What varies between trials.

    Parameters
    ----------
    driven_cycles
        Cycle name -> weight for the cycle the rider actually drives; ``None``: always the
        config's (``driven_cycle`` or ``cycle``). Weights are normalised.
    ambient_c_range
        Uniform range of the initial / ambient temperature; ``None``: the config's ``ambient_c``
        (or 25 C) +- 5 C.
    phase_max_s
        Upper bound of the uniform start phase (s) of the estimator windows in the cycle.
    uncertain_sections
        Parameter sections drawn from their stored uncertainty; others are held fixed.
    tolerance_pct
        Distance error counted as completed: obtained >= required * (1 - tolerance).
    """

    driven_cycles: dict[str, float] | None = None
    ambient_c_range: tuple[float, float] | None = None
    phase_max_s: float = 100.0
    uncertain_sections: tuple[str, ...] = ("efficiency", "torque_limit", "thermal")
    tolerance_pct: float = 1.5

    def __post_init__(self) -> None:
        if self.driven_cycles is not None:
            weights = np.array(list(self.driven_cycles.values()), dtype=float)
            if not self.driven_cycles or not np.isfinite(weights).all() or (weights < 0).any() or weights.sum() <= 0:
                raise InputError(f"driven cycle weights must be >= 0 with a positive sum, got {self.driven_cycles}")
        if self.ambient_c_range is not None:
            lo, hi = self.ambient_c_range
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise InputError(f"ambient temperature range must be finite with low <= high, got {self.ambient_c_range}")
        if not (np.isfinite(self.phase_max_s) and self.phase_max_s >= 0):
            raise InputError(f"estimator-window phase range `phase_max_s` must be >= 0 s, got {self.phase_max_s}")
        if not (np.isfinite(self.tolerance_pct) and self.tolerance_pct >= 0):
            raise InputError(f"tolerance must be >= 0 %, got {self.tolerance_pct}")


def check_driven_cycles(spec: TrialSpec) -> None:
    """Load every cycle of ``spec.driven_cycles`` once, so an unknown name stops the run before any
    trial starts (one line naming the cycle) instead of failing inside the workers."""
    from ecobench.data.cycles import load_profile

    for name in spec.driven_cycles or {}:
        try:
            load_profile(name)
        except InputError as exc:
            raise InputError(f"driven cycles: {exc}") from None


# ------------------------------------------------------------------ parameter uncertainty


def _covariance(stderr: np.ndarray, correlation: Any) -> np.ndarray:
    """D R D, with R repaired to the nearest positive semi-definite matrix if needed."""
    n = stderr.size
    r = np.eye(n) if correlation is None else np.asarray(correlation, dtype=float)
    if r.shape != (n, n) or not np.isfinite(r).all():
        r = np.eye(n)
    r = 0.5 * (r + r.T)
    w, v = np.linalg.eigh(r)
    r = (v * np.clip(w, 0.0, None)) @ v.T
    return r * np.outer(stderr, stderr)


def _scalar_uncertainties(section: dict) -> list[tuple[str, str]]:
    """(value key, stderr key) pairs: ``x_stderr_unit`` or ``x_unit_stderr`` next to ``x_unit``."""
    pairs = []
    for key, value in section.items():
        if "_stderr" not in key or not isinstance(value, (int, float)) or isinstance(value, bool):
            continue
        base = key.replace("_stderr", "", 1)
        if isinstance(section.get(base), (int, float)) and not isinstance(section.get(base), bool):
            pairs.append((base, key))
    return pairs


def _draw_section(name: str, section: dict, rng: np.random.Generator) -> tuple[dict, dict]:
    """One draw of a section's uncertain values (nominal dict in, perturbed dict + drawn values out)."""
    out = json.loads(json.dumps(section))
    drawn: dict[str, float] = {}
    group = [k for k in CORRELATED.get(name, ()) if section.get(f"{k}_stderr")]
    if group:
        order = list(CORRELATED[name])
        idx = [order.index(k) for k in group]
        corr = section.get("correlation")
        corr = None if corr is None else np.asarray(corr, dtype=float)[np.ix_(idx, idx)]
        sd = np.array([section[f"{k}_stderr"] for k in group], dtype=float)
        z = rng.multivariate_normal(np.zeros(len(group)), _covariance(sd, corr), method="eigh")
        for k, dz in zip(group, z):
            out[k] = section[k] + float(dz)
            drawn[k] = out[k]
    for base, key in _scalar_uncertainties(section):
        if base in group or not section[key]:
            continue
        out[base] = section[base] + float(rng.normal(0.0, section[key]))
        drawn[base] = out[base]
    _draw_lists(section, out, drawn, rng)
    return out, drawn


def _draw_lists(section: dict, out: dict, drawn: dict, rng: np.random.Generator) -> None:
    """Per-item standard errors stored beside a list (``lines`` / ``line_stderr``, ``stages`` / ``stage_stderr``)."""
    for items_key, err_key in (("lines", "line_stderr"), ("stages", "stage_stderr")):
        errors = section.get(err_key) or []
        for i, (item, err) in enumerate(zip(section.get(items_key) or [], errors)):
            for k, s in (err or {}).items():
                if k in item and s and math.isfinite(s):
                    out[items_key][i][k] = item[k] + float(rng.normal(0.0, s))
                    drawn[f"{items_key}{i + 1}.{k}"] = out[items_key][i][k]


def _valid(model_cls: type, data: dict) -> Any | None:
    try:
        return model_cls.model_validate(data)
    except ValidationError:
        return None


def perturb_params(params: ParameterSet, rng: np.random.Generator,
                   sections: tuple[str, ...] = ("efficiency", "torque_limit", "thermal")) -> tuple[ParameterSet, dict]:
    """A draw of the parameter set from the uncertainty its fits stored.

    Correlated groups (``[efficiency]``: the ``*_stderr`` keys with ``correlation``) are drawn
    from a multivariate normal; other ``*_stderr`` keys and per-item lists (``line_stderr``,
    ``stage_stderr``) independently (their correlations were not stored). A draw the schema refuses
    (outside a physical range, e.g. a negative curvature or ``b0_pct`` above 100) is redrawn: the
    normal is truncated to the valid region. Sections without uncertainty are held fixed.

    Returns
    -------
    (ParameterSet, dict)
        The drawn set and ``{"section.key": value}`` of every drawn value.
    """
    updates: dict[str, Any] = {}
    drawn_all: dict[str, float] = {}
    fields = ParameterSet.model_fields
    unknown = [s for s in sections if s not in fields or s == "meta"]
    if unknown:
        raise InputError(f"unknown parameter section(s) {unknown}; known: {', '.join(n for n in fields if n != 'meta')}")
    for name in sections:
        value = getattr(params, name, None)
        if not value:
            continue
        if name == "thermal":
            nets = {}
            for net_name, net in value.items():
                model, drawn = _draw_valid(type(net), net.model_dump(mode="json"), rng, f"thermal.{net_name}")
                nets[net_name] = model
                drawn_all.update(drawn)
            updates["thermal"] = nets
            continue
        model, drawn = _draw_valid(type(value), value.model_dump(mode="json"), rng, name)
        updates[name] = model
        drawn_all.update(drawn)
    return params.model_copy(update=updates), drawn_all


def _draw_valid(model_cls: type, nominal: dict, rng: np.random.Generator, label: str) -> tuple[Any, dict]:
    for _ in range(MAX_REDRAWS):
        data, drawn = _draw_section(label.split(".")[0], nominal, rng)
        if not drawn:
            return model_cls.model_validate(nominal), {}
        model = _valid(model_cls, data)
        if model is not None:
            return model, {f"{label}.{k}": v for k, v in drawn.items()}
    return model_cls.model_validate(nominal), {f"{label}.redraws_exhausted": 1.0}


# ------------------------------------------------------------------ one trial


def ambient_range(config: Any, spec: TrialSpec) -> tuple[float, float]:
    """The range the trials' ambient temperatures are drawn from (see :class:`TrialSpec`)."""
    if spec.ambient_c_range is not None:
        lo, hi = spec.ambient_c_range
        return float(lo), float(hi)
    centre = getattr(config, "ambient_c", None)
    centre = 25.0 if centre is None else float(centre)
    return centre - 5.0, centre + 5.0


def draw_trial(params: ParameterSet, config: Any, spec: TrialSpec, ss: np.random.SeedSequence) -> tuple[ParameterSet, Any, dict]:
    """The drawn parameter set, trip config and a record of every draw for one trial."""
    rng = np.random.default_rng(ss)
    trip_seed = int(rng.integers(0, 2**31 - 1))
    base_cycle = getattr(config, "driven_cycle", None) or getattr(config, "cycle", "")
    cycles = spec.driven_cycles or {base_cycle: 1.0}
    names = list(cycles)
    weights = np.array([cycles[n] for n in names], dtype=float)
    driven = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    lo, hi = ambient_range(config, spec)
    ambient = float(rng.uniform(lo, hi))
    phase = float(rng.uniform(0.0, spec.phase_max_s))
    params_i, drawn = perturb_params(params, rng, spec.uncertain_sections)
    changes: dict[str, Any] = {"seed": trip_seed, "driven_cycle": driven, "ambient_c": ambient}
    names_present = {f.name for f in dataclasses.fields(config)}
    phase_field = next((f for f in PHASE_FIELDS if f in names_present), None)
    if phase_field:
        changes[phase_field] = phase
    config_i = dataclasses.replace(config, **{k: v for k, v in changes.items() if k in names_present})
    record = {"trip_seed": trip_seed, "driven_cycle": driven, "ambient_c": ambient,
              "phase_s": phase if phase_field else float("nan")}
    record.update({f"param.{k}": v for k, v in sorted(drawn.items())})
    return params_i, config_i, record


def _get(summary: dict, path: str, default: Any = float("nan")) -> Any:
    node: Any = summary
    for part in path.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return default if node is None else node


def trip_row(result: Any, config: Any, tolerance_pct: float = 1.5) -> dict:
    """The scalar outcome of one trip, from a :class:`~ecobench.sim.trip.TripResult` or its summary dict.

    ``completed`` is the trip's own verdict (``|distance error| <= tolerance``, docs/method.md §8) when the
    summary has it; ``reached`` (error >= -tolerance) and ``energy_left`` (error > 0) are the
    one-sided views.
    """
    s = result if isinstance(result, dict) else result.summary()
    required_km = float(_get(s, "required_km", getattr(config, "distance_km", float("nan"))))
    obtained_km = float(_get(s, "obtained_km"))
    error = float(_get(s, "distance_error_pct", 100.0 * (obtained_km - required_km) / required_km))
    finite = bool(np.isfinite(error))
    nmpc = _get(s, "nmpc", {}) or {}
    timing = _get(s, "timing", {}) or {}

    def seconds(key: str) -> float:
        # nmpc.solve_time_*_s (current TripResult) or timing.solve_time_*_ms (older summaries)
        if key in nmpc:
            return float(nmpc[key])
        return float(timing.get(key[:-2] + "_ms", float("nan"))) / 1e3
    return {
        "required_km": required_km, "obtained_km": obtained_km, "distance_error_pct": error,
        "completed": bool(_get(s, "completed", finite and abs(error) <= tolerance_pct)),
        "reached": finite and error >= -tolerance_pct,
        "energy_left": finite and error > 0.0,
        "outcome": str(_get(s, "outcome", "")),
        "final_soc": float(_get(s, "final_soc")),
        "road_fallback": bool(_get(s, "road_fallback", False)),
        "nmpc_failures": int(_get(s, "nmpc.failures", 0)),
        "nmpc_fallbacks": int(_get(s, "nmpc.fallbacks", 0)),
        "solve_time_median_s": seconds("solve_time_median_s"),
        "solve_time_p99_s": seconds("solve_time_p99_s"),
        "solve_time_max_s": seconds("solve_time_max_s"),
    }


def _default_trip_fn(params: ParameterSet, config: Any, nominal: ParameterSet | None = None) -> Any:
    """One trip: the plant runs the drawn parameters; the controller and its xi(beta2) estimate
    use the ``nominal`` (fitted) set, as on a real bike, so the estimate's curves are computed once
    per run and shared by every trial instead of once per draw. A trial keeps its summary only, so
    the trip keeps no per-step trace beyond what the summary reads."""
    from ecobench.sim.trip import run_trip   # imported late: the trip loop is heavy (CasADi)

    return run_trip(params, config, model_params=nominal, trace=False)


def _trial(index: int, ss: np.random.SeedSequence, *, params: ParameterSet, config: Any, spec: TrialSpec,
           trip_fn: Callable[[ParameterSet, Any], Any], run_seed: int, run_key: str,
           span_c: tuple | None = None) -> dict:
    """One trial, run in a worker: draw, run the trip, reduce to one flat row. ``span_c``: the run's
    start-temperature span, so every trial's xi tables share one set of corners (see
    :func:`run_trip_trials`)."""
    from ecobench.sim.xi_table import corner_span

    params_i, config_i, record = draw_trial(params, config, spec, ss)
    t0, c0 = time.perf_counter(), time.process_time()
    row: dict[str, Any] = {"trial": index, "run_seed": run_seed, "run_key": run_key, **record}
    try:
        with corner_span(span_c):
            result = (_default_trip_fn(params_i, config_i, nominal=params) if trip_fn is _default_trip_fn
                      else trip_fn(params_i, config_i))
        outcome = trip_row(result, config_i, spec.tolerance_pct)
        failure = ""
    except InputError:
        raise                      # a bad configuration fails every trial: stop the run
    except Exception as exc:       # a numerical failure of one draw is a result, not a crash
        interrupts.check()         # ... unless a signal caused it (a solver reports it as its own error)
        outcome = trip_row({"required_km": getattr(config_i, "distance_km", float("nan"))}, config_i, spec.tolerance_pct)
        outcome.update(completed=False, reached=False, energy_left=False, outcome="failed")
        failure = f"{type(exc).__name__}: {exc}"[:300]
    interrupts.check()             # a trip whose solver swallowed the signal is not a result either
    row.update(outcome)
    row["failure"] = failure
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0   # CPU of this trial: wall_s / cpu_s shows machine contention
    return row


# ------------------------------------------------------------------ result


@dataclasses.dataclass
class TrialsResult:
    """All trials of a run (``table``, one row per trial in index order) and their statistics."""

    table: pd.DataFrame
    seed: int
    trials: int
    tolerance_pct: float = 1.5
    wall_s: float = 0.0
    resumed: int = 0
    backend: str = "local"
    workers: int = 1
    results_path: str | None = None
    run_key: str = ""
    notes: list[str] = dataclasses.field(default_factory=list)

    def to_pandas(self) -> pd.DataFrame:
        return self.table.copy()

    def deterministic_table(self) -> pd.DataFrame:
        """The table without the timing columns: identical for the same seed on any backend."""
        return self.table.drop(columns=[c for c in TIMING_COLUMNS if c in self.table.columns])

    def summary(self) -> dict:
        t = self.table
        n = len(t)
        completed = int(t["completed"].sum()) if n else 0
        lo, hi = wilson_interval(completed, n)
        err = t["distance_error_pct"].to_numpy(dtype=float) if n else np.array([])
        finite = err[np.isfinite(err)]
        return {
            "trials": n, "trials_requested": self.trials, "seed": self.seed, "run_key": self.run_key,
            "tolerance_pct": self.tolerance_pct,
            "completed": completed,
            "completion_probability": completed / n if n else None,
            "completion_wilson95": [lo, hi],
            **_outcome_shares(t),
            "reached_distance_share": float(t["reached"].mean()) if n else None,
            "energy_left_share": float(t["energy_left"].mean()) if n else None,
            "road_fallback_share": float(t["road_fallback"].mean()) if n else None,
            "distance_error_pct": _distribution(finite),
            "failed_trials": int((t["failure"].astype(str).str.len() > 0).sum()) if n else 0,
            "solve_time_s": _solve_stats(t),
            "thesis_completion": dict(THESIS_COMPLETION),
            "by_driven_cycle": _by_group(t, "driven_cycle") if n else {},
            "wall_s": self.wall_s, "resumed_trials": self.resumed,
            "trial_cpu_s_total": float(t["cpu_s"].sum()) if "cpu_s" in t.columns and n else None,
            "trials_per_s": (n - self.resumed) / self.wall_s if self.wall_s > 0 else None,
            "backend": self.backend, "workers": self.workers, "results_path": self.results_path,
            "notes": list(self.notes),
        }

    def report(self) -> str:
        s = self.summary()
        p = s["completion_probability"]
        lo, hi = s["completion_wilson95"]
        d = s["distance_error_pct"]
        return "\n".join([
            f"{s['trials']} trials (seed {self.seed}): completed {s['completed']}"
            + (f" = {100 * p:.1f}% (Wilson 95% {100 * lo:.1f}-{100 * hi:.1f}%)" if p is not None else ""),
            *([f"short {s['short']} = {100 * s['short_share']:.1f}% (Wilson 95% {100 * s['short_wilson95'][0]:.1f}-"
               f"{100 * s['short_wilson95'][1]:.1f}%), surplus {s['surplus']} = {100 * s['surplus_share']:.1f}%"]
              if s["trials"] else []),
            f"thesis: {100 * THESIS_COMPLETION['style_estimated_correctly']:.0f}% (style estimated correctly), "
            f"{100 * THESIS_COMPLETION['style_estimate_wrong_no_fallback']:.1f}% (wrong, no fallback)",
            "distance error %: " + ", ".join(f"{k} {v:.2f}" for k, v in d.items() if v is not None),
            *(f"  driven {name}: {g['completed']}/{g['trials']} completed, {g['short']} short, {g['surplus']} surplus"
              for name, g in s["by_driven_cycle"].items()),
        ])

    def plot(self, path: str | Path) -> Path:
        from ecobench.data.files import save_figure
        from ecobench.report.trials import plot_trials

        return save_figure(plot_trials(self), path)


def _by_group(t: pd.DataFrame, column: str) -> dict:
    """Completion per value of ``column`` (e.g. the cycle driven: estimate right or wrong)."""
    out = {}
    for key, group in t.groupby(column, sort=True):
        k, m = int(group["completed"].sum()), len(group)
        out[str(key)] = {"trials": m, "completed": k, "completion_probability": k / m,
                         "completion_wilson95": list(wilson_interval(k, m)), **_outcome_shares(group)}
    return out


def _outcome_shares(t: pd.DataFrame) -> dict:
    """Trials short (energy ran out before the required distance, beyond the tolerance) and with
    a surplus, counted and as shares, the short share with its Wilson 95% interval: the thesis's
    claim is completion *on the side of energy left* (§4.5.3), so the short share is the figure
    that matters beside completion."""
    n = len(t)
    if n:
        # from the error's sign, as the trip calls it (a failed trial, NaN error, is neither)
        missed = ~t["completed"].astype(bool).to_numpy()
        err = t["distance_error_pct"].to_numpy(dtype=float)
        short, surplus = int((missed & (err < 0)).sum()), int((missed & (err > 0)).sum())
    else:
        short = surplus = 0
    return {"short": short, "short_share": short / n if n else None, "short_wilson95": list(wilson_interval(short, n)),
            "surplus": surplus, "surplus_share": surplus / n if n else None}


def _distribution(x: np.ndarray) -> dict:
    if not x.size:
        return {"mean": None, "p5": None, "p50": None, "p95": None, "worst": None}
    p5, p50, p95 = np.percentile(x, [5, 50, 95])
    return {"mean": float(x.mean()), "p5": float(p5), "p50": float(p50), "p95": float(p95),
            "worst": float(x.min())}   # the largest shortfall (most negative error)


def _solve_stats(t: pd.DataFrame) -> dict:
    def finite(col: str) -> np.ndarray:
        x = t[col].to_numpy(dtype=float) if col in t.columns else np.array([])
        return x[np.isfinite(x)]
    med, p99, mx = finite("solve_time_median_s"), finite("solve_time_p99_s"), finite("solve_time_max_s")
    return {"median": float(np.median(med)) if med.size else None,
            "p99_worst_trial": float(p99.max()) if p99.size else None,
            "max": float(mx.max()) if mx.size else None,
            "nmpc_failures": int(t["nmpc_failures"].sum()) if "nmpc_failures" in t.columns and len(t) else 0,
            "nmpc_fallbacks": int(t["nmpc_fallbacks"].sum()) if "nmpc_fallbacks" in t.columns and len(t) else 0}


# ------------------------------------------------------------------ the run


def run_key(params: ParameterSet, config: Any, spec: TrialSpec, seed: int, trip_fn: Callable) -> str:
    """A short hash of everything that decides the trials' outcomes (not the trial count), the code
    included, so ``resume`` never mixes rows of two code versions."""
    blob = json.dumps({
        "code": source_fingerprint(),
        "params": params.model_dump(mode="json", exclude={"meta"}),
        "config": dataclasses.asdict(config) if dataclasses.is_dataclass(config) else repr(config),
        "spec": dataclasses.asdict(spec), "seed": seed,
        "trip_fn": f"{getattr(trip_fn, '__module__', '')}.{getattr(trip_fn, '__qualname__', repr(trip_fn))}",
    }, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def run_trip_trials(params: ParameterSet, config: Any, *, trials: int, seed: int, workers: int | None = None,
                    scheduler: Any = None, results_path: str | Path | None = None, resume: bool = False,
                    progress: Callable[[float], None] | None = None, spec: TrialSpec | None = None,
                    trip_fn: Callable[[ParameterSet, Any], Any] | None = None) -> TrialsResult:
    """Run ``trials`` seeded trips and estimate the trip-completion probability.

    Parameters
    ----------
    params, config
        The nominal parameter set and :class:`~ecobench.sim.trip.TripConfig`.
    trials, seed
        Number of trials and the run seed (trial ``i`` uses ``SeedSequence(seed, spawn_key=(i,))``).
    workers, scheduler
        Local processes (default: all cores) or a Dask scheduler address (``tcp://host:8786``).
    results_path
        ``.csv`` / ``.parquet`` file the rows stream to as trials finish.
    resume
        Read ``results_path`` and run only the trial indices it lacks.
    progress
        Called with the number of trials just finished (resumed ones once, at the start).
    spec
        What varies between trials (:class:`TrialSpec`).
    trip_fn
        ``trip_fn(params, config) -> TripResult | dict``; default :func:`ecobench.sim.trip.run_trip`.
        Must be picklable (module level) for more than one worker.

    Raises
    ------
    InputError
        Bad counts, seed or worker settings; an existing results file without ``resume``; a results
        file of another run; Dask missing or unreachable.
    """
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise InputError(f"`trials` must be a positive integer, got {trials!r}")
    seed = check_seed(seed)
    spec = spec or TrialSpec()
    spec = dataclasses.replace(spec, tolerance_pct=float(getattr(config, "tolerance_pct", spec.tolerance_pct)))
    trip_fn = trip_fn or _default_trip_fn
    if trip_fn is _default_trip_fn:
        check_driven_cycles(spec)
    if scheduler is None:
        n_workers = resolve_workers(workers)
    elif workers is not None:
        raise InputError("give either `workers` (local processes) or `scheduler` (Dask cluster), not both")
    if resume and results_path is None:
        raise InputError("`resume` needs `results_out` (the file of the run to continue)")
    key = run_key(params, config, spec, seed, trip_fn)
    journal = ResultsJournal(results_path, key, resume=resume) if results_path is not None else None
    previous = journal.previous if journal is not None else pd.DataFrame()
    done = journal.done_indices() if journal is not None else set()
    resumed = {i for i in done if i < int(trials)}
    todo = (i for i in range(int(trials)) if i not in done)     # lazy: never a list of every index
    if progress is not None and resumed:
        progress(float(len(resumed)))
    span = _start_span(params, config, spec)
    fn = functools.partial(_trial, params=params, config=config, spec=spec, trip_fn=trip_fn, run_seed=seed, run_key=key,
                           span_c=span)
    rows: list[dict] = []
    t0 = time.perf_counter()
    local = None if scheduler is not None else min(n_workers, max(1, int(trials) - len(resumed)))
    items = None
    # one pool for the table jobs and the trials: its workers start now and import while this
    # process compiles the NMPC (the first table pass); leaving the block shuts it down, or
    # terminates the workers when an exception (a signal) passes
    owned = LocalPool(local) if local is not None and local > 1 else contextlib.nullcontext()
    with owned as pool:
        try:
            if pool is not None:
                pool.start(_import_trip_modules if trip_fn is _default_trip_fn else None)
                if trip_fn is _default_trip_fn and int(trials) > len(resumed):
                    # the xi tables every trial reads, once, over the workers (an interruption
                    # here leaves the results file as it was: the finally below closes it)
                    prebuild_tables(params, config, span, local, ambient_c=0.5 * sum(ambient_range(config, spec)),
                                    pool=pool)
            items = iter_seeded(fn, todo, seed, workers=local, scheduler=scheduler, pool=pool)
            for _, row in items:
                rows.append(row)
                if journal is not None:
                    journal.append(row)
                if progress is not None:
                    progress(1.0)
        finally:
            # on an interruption: stop the workers first (closing the generator terminates them),
            # then flush and close the results file with every finished row and no unfinished one
            if items is not None:
                items.close()
            if journal is not None:
                journal.close()
    wall = time.perf_counter() - t0
    table = _assemble(previous, rows, int(trials))
    if journal is not None:
        everything = _assemble(previous, rows, None)
        journal.finish(everything)
    return TrialsResult(table, seed, int(trials), spec.tolerance_pct, wall, len(resumed),
                        "dask" if scheduler is not None else "local", 0 if scheduler is not None else n_workers,
                        str(results_path) if results_path is not None else None, key, _notes(table, config))


def _start_span(params: ParameterSet, config: Any, spec: TrialSpec) -> tuple | None:
    """The (battery, inverter) start-temperature span of the run's trials (``None``: not a
    :class:`~ecobench.sim.trip.TripConfig` trip with an ambient temperature)."""
    if not hasattr(config, "ambient_c"):
        return None
    from ecobench.sim.xi_table import start_span

    return start_span(params, ambient_range(config, spec))


def prebuild_tables(params: ParameterSet, config: Any, span_c: tuple | None, workers: int,
                    ambient_c: float | None = None, pool: LocalPool | None = None) -> int:
    """Build the xi tables every trial of the run reads (:mod:`ecobench.sim.xi_table`) once, before
    the trials, spread over ``workers`` processes, into the disk cache the trials then read.

    Without it each worker builds the same passes at the same time. The first pass runs here (it
    compiles the NMPC once for all workers), the rest on the pool. Only the estimated cycle's
    tables as the trip asks for them first; nothing without a disk cache (the workers could not
    share them) or for a config without the SoC table. ``ambient_c``: a trial's ambient temperature
    (the middle of the run's range); ``pool``: the run's :class:`~ecobench.sim.executors.LocalPool`
    (else one of its own). Returns the number of jobs run.
    """
    from ecobench.params.schema import controller_section
    from ecobench.sim.xi_curves import cache_dir
    from ecobench.sim.xi_table import build_table_job, table_jobs, trip_tables_args

    if not getattr(config, "xi_table", False) or cache_dir() is None:
        return 0
    if config.beta2 is not None and not config.estimate_autonomy:
        return 0
    grid = None if config.beta2 is None else (float(config.beta2),)
    if ambient_c is not None:   # a start inside the span: the corners are the span's alone
        config = dataclasses.replace(config, ambient_c=float(ambient_c))
    args = trip_tables_args(params, config, float(params.battery.soc_min), controller_section(params).sample_time_s,
                            grid, span_c)
    try:
        jobs = table_jobs(params, str(config.cycle), **args)
    except InputError:
        return 0        # the trips report it, one line, as they do without the prebuild
    passes = [j for j in jobs if j.kind == "pass"]
    if passes:          # compiles here once: the workers then load the compiled functions
        build_table_job(params, passes[0])
        jobs.remove(passes[0])
    fn = functools.partial(_table_job, params=params, jobs=tuple(jobs))
    items = iter_seeded(fn, range(len(jobs)), 0, workers=min(workers, max(1, len(jobs))), pool=pool)
    try:
        for _ in items:
            pass
    finally:
        items.close()
    return len(jobs) + bool(passes)


def _import_trip_modules() -> None:
    """A worker's first task: the trip's imports (casadi, pandas, the stepping objects), ~1.5 s."""
    import ecobench.sim.trip  # noqa: F401
    import ecobench.sim.xi_table  # noqa: F401


def _table_job(index: int, ss: np.random.SeedSequence, *, params: ParameterSet, jobs: tuple) -> None:
    from ecobench.sim.xi_table import build_table_job

    build_table_job(params, jobs[index])


def _notes(table: pd.DataFrame, config: Any) -> list[str]:
    """What a reader of the probability should know about how the trials were drawn."""
    notes = []
    drawn = sorted({c.split(".")[1] for c in table.columns if c.startswith("param.")})
    if drawn:
        notes.append(f"parameters drawn from their stored uncertainty: [{'], ['.join(drawn)}]; each trial's plant runs "
                     "its drawn set while the controller and its xi(beta2) curves use the nominal (fitted) set")
    else:
        notes.append("the parameter set stores no uncertainty (no *_stderr keys): parameters held fixed")
    if "phase_s" in table.columns and len(table) and table["phase_s"].isna().all():
        notes.append(f"the estimator-window phase is not drawn: {type(config).__name__} has none of the fields "
                     f"{', '.join(PHASE_FIELDS)}")
    return notes


def _assemble(previous: pd.DataFrame, rows: list[dict], trials: int | None) -> pd.DataFrame:
    new = pd.DataFrame(rows)
    frames = [f for f in (previous, new) if len(f)]
    if not frames:
        return new
    table = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0].copy()
    table = table.drop_duplicates("trial", keep="first").sort_values("trial", kind="stable").reset_index(drop=True)
    if "failure" in table.columns:
        table["failure"] = table["failure"].fillna("").astype(str)
    for col in ("completed", "reached", "energy_left", "road_fallback"):
        if col in table.columns:
            table[col] = table[col].astype(bool)
    if trials is not None:
        table = table[table["trial"] < trials].reset_index(drop=True)
    return table


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% by default); ``(0, 1)`` for ``n = 0``."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return lo, hi
