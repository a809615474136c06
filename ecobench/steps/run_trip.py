"""Step ``run-trip``: the closed-loop NMPC eco-driving trial (docs/method.md §8, thesis §4.5,
Tables 4.10 and 5.6), one trip or a Monte Carlo of many (``trials``).

Thresholds a pipeline can ask for: ``check_error_pct`` (|distance error| within the limit, the
thesis's criterion) and ``check_reach`` (the obtained distance reaches the required one: "can this
bike do 30 km"). Every trip also checks itself: its energy balance closes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from ecobench.checks import THRESHOLD, at_least, at_most, holds
from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_target, output_field,
                                 require_finite, write_figure)

COMMAND = "run-trip"
#: the documented default trip (README "main job"): the thesis's simulated motorcycle on WLTC class 1
DEFAULT_PRESET = "forest-litio"
DEFAULT_CYCLE = "wltc-class-1"
DEFAULT_SOC = 0.2
DEFAULT_DISTANCE_KM = 45.0
#: a trip's energy balance (drawn = traction + losses) must close within this share of the energy drawn
BALANCE_LIMIT_PCT = 0.5
#: the most trials one run may ask for (each is a whole trip)
MAX_TRIALS = 1_000_000
TRACE_SUFFIXES = (".csv", ".parquet")


@dataclass
class TripInputs:
    """Inputs of :func:`run` (see the command's help for each)."""

    params: Path | None = None
    cycle: str = DEFAULT_CYCLE
    soc: float = DEFAULT_SOC
    distance_km: float = DEFAULT_DISTANCE_KM
    distance_of_estimate: str | None = None
    distance_fraction: float = 1.0
    beta2: float | None = None
    driven_cycle: str | None = None
    route: str | None = None
    grade_pct: float = 0.0
    seed: int = 0
    no_noise: bool = False
    ambient_c: float | None = None
    tolerance_pct: float = 1.5
    run_to_empty: bool = False
    strict_reference: bool = False
    check_error_pct: float | None = None
    check_reach: bool = False
    trace_out: Path | None = output_field()
    plot: Path | None = output_field()
    trials: int | None = None
    workers: int | None = None
    scheduler: str | None = None
    results_out: Path | None = output_field()
    resume: bool = False
    driven_cycles: str | None = None
    ambient_range_c: str | None = None
    phase_max_s: float | None = None
    plant_model: str = "full"


def load_trip_params(params: Path | None):
    """The parameter set (default: the :data:`DEFAULT_PRESET` preset)."""
    if params is None:
        from ecobench.params.presets import load_preset

        return load_preset(DEFAULT_PRESET)
    from ecobench.params.io import load_params

    return load_params(params)


def trip_config(inputs: TripInputs):
    """The :class:`~ecobench.sim.trip.TripConfig` of the inputs (distance not yet from the estimate)."""
    from ecobench.sim.trip import TripConfig

    return TripConfig(cycle=inputs.cycle, driven_cycle=inputs.driven_cycle, initial_soc=inputs.soc,
                      distance_km=inputs.distance_km, beta2=inputs.beta2, route=inputs.route,
                      grade_pct=inputs.grade_pct, noise=not inputs.no_noise, seed=inputs.seed,
                      ambient_c=inputs.ambient_c, tolerance_pct=inputs.tolerance_pct, run_to_empty=inputs.run_to_empty,
                      strict_reference=inputs.strict_reference,
                      plant_model=inputs.plant_model)


def distance_from_estimate(pset, config, beta2_text: str, fraction: float):
    """The config with its required distance set from the estimator (the Table 4.10 / 5.6 protocol)."""
    from ecobench.params.schema import controller_section
    from ecobench.sim.trip import check_config, estimated_distance_km

    check_config(config)
    if str(beta2_text).strip().lower() == "max":
        b = controller_section(pset).beta2_max
    else:
        try:
            b = float(beta2_text)
        except ValueError:
            raise InputError(f"`distance_of_estimate` '{beta2_text}': expected a beta2 value or 'max'") from None
        require_finite("distance_of_estimate", b, non_negative=True)
    return replace(config, distance_km=estimated_distance_km(pset, config, b, fraction))


def _check_inputs(inputs: TripInputs) -> None:
    for name in ("soc", "distance_km", "distance_fraction", "beta2", "grade_pct", "ambient_c", "tolerance_pct",
                 "check_error_pct", "phase_max_s"):
        require_finite(name, getattr(inputs, name))
    require_finite("check_error_pct", inputs.check_error_pct, positive=True)
    require_finite("distance_km", inputs.distance_km, positive=True)
    require_finite("beta2", inputs.beta2, non_negative=True)
    if not 0.0 < inputs.soc <= 1.0:
        raise InputError(f"`soc` {inputs.soc:g}: a state of charge must be in (0, 1]")
    from ecobench.sim.trip import MAX_GRADE_PCT

    if abs(inputs.grade_pct) > MAX_GRADE_PCT:
        raise InputError(f"`grade_pct` {inputs.grade_pct:g} %: must be within +-{MAX_GRADE_PCT:g} % "
                         "(steeper than any road a two-wheeler climbs)")
    require_finite("tolerance_pct", inputs.tolerance_pct, positive=True)
    if isinstance(inputs.seed, bool) or not isinstance(inputs.seed, int) or inputs.seed < 0:
        raise InputError(f"`seed` {inputs.seed}: must be a whole number >= 0")
    if inputs.trials is not None and (isinstance(inputs.trials, bool) or not 1 <= inputs.trials <= MAX_TRIALS):
        raise InputError(f"`trials` {inputs.trials}: expected 1 to {MAX_TRIALS}")
    from ecobench.sim.constant_efficiency import PLANT_MODELS

    if inputs.plant_model not in PLANT_MODELS:
        raise InputError(f"`plant_model` '{inputs.plant_model}': expected one of {', '.join(PLANT_MODELS)}")
    from ecobench.data.cycles import load_profile, load_route

    for name, loader in (("cycle", load_profile), ("driven_cycle", load_profile), ("route", load_route)):
        if getattr(inputs, name) is not None:
            try:
                loader(getattr(inputs, name))
            except InputError as exc:
                raise InputError(f"`{name}`: {exc}") from None
    check_target(inputs.trace_out, "trace_out", TRACE_SUFFIXES)
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    check_target(inputs.results_out, "results_out", TRACE_SUFFIXES)


def run(inputs: TripInputs, context: StepContext | None = None) -> StepOutcome:
    """One trip, or ``trials`` of them (see the module docstring)."""
    context = context or StepContext()
    _check_inputs(inputs)
    pset = load_trip_params(inputs.params)
    if inputs.ambient_c is not None:
        from ecobench.models.lookup import check_temperature

        check_temperature(pset.battery, pset.inverter, inputs.ambient_c, "ambient_c")
    config = trip_config(inputs)
    if inputs.distance_of_estimate is not None:
        config = distance_from_estimate(pset, config, inputs.distance_of_estimate, inputs.distance_fraction)
    if inputs.trials is not None:
        if inputs.trace_out is not None or inputs.check_error_pct is not None or inputs.check_reach:
            raise InputError("`trace_out`, `check_error_pct` and `check_reach` are for one trip; with `trials` use "
                             "`results_out`")
        return _trials(pset, config, inputs, context)
    trial_only = ("workers", "scheduler", "results_out", "resume", "driven_cycles", "ambient_range_c", "phase_max_s")
    given = [f"`{name}`" for name in trial_only if getattr(inputs, name) not in (None, False)]
    if given:
        raise InputError(f"{', '.join(given)}: only go with `trials` (Monte Carlo trials), not with one trip")
    from ecobench.sim.trip import run_trip

    with context.progress_bar("trip", config.distance_km, "km") as advance:
        result = run_trip(pset, config, progress=advance)
    summary = result.summary()
    outcome = StepOutcome(COMMAND, result, summary, trip_checks(summary, inputs))
    if inputs.trace_out is not None:
        write_trace(result.trace, Path(inputs.trace_out))
        outcome.files["trace"] = Path(inputs.trace_out)
    write_figure(outcome, "plot", inputs.plot, lambda: _trip_figure(result))
    return outcome


def trip_checks(summary: dict, inputs: TripInputs) -> list:
    """The trip's self-check (energy balance) and the thresholds asked for."""
    balance = summary["energy"]["balance_error_pct"]
    checks = [at_most("energy_balance_error_pct", abs(balance) if math.isfinite(balance) else float("nan"),
                      BALANCE_LIMIT_PCT, "the energy drawn does not equal traction plus losses: a plant or "
                      "bookkeeping fault; rerun with a smaller substep and report it")]
    error, obtained, required = summary["distance_error_pct"], summary["obtained_km"], summary["required_km"]
    if inputs.check_error_pct is not None:
        checks.append(at_most("distance_error_pct", abs(error), inputs.check_error_pct,
                              f"distance error {error:+.2f} % is outside `check_error_pct` {inputs.check_error_pct:g} % "
                              f"({obtained:.2f} km obtained, {required:.2f} km required)", THRESHOLD))
    if inputs.check_reach:
        checks.append(at_least("obtained_km", obtained, required,
                               f"the trip reaches {obtained:.2f} km of the {required:.2f} km required "
                               f"(short by {required - obtained:.2f} km)", THRESHOLD))
    return checks


def write_trace(trace, path: Path) -> None:
    """The per-step trace in the format the suffix names (CSV or Parquet), atomically."""
    from ecobench.data.files import atomic_write

    if path.suffix.lower() == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise InputError(f"`trace_out` {path}: Parquet needs pyarrow (the parquet extra); or give a .csv name") from None
        atomic_write(path, lambda p: trace.to_parquet(p, index=False))
    else:
        atomic_write(path, lambda p: trace.to_csv(p, index=False))


def _trip_figure(result):
    from ecobench.report.trip import plot_trip

    return plot_trip(result)


def trial_spec(inputs: TripInputs):
    """The :class:`~ecobench.sim.trials.TrialSpec` of the trial inputs."""
    from ecobench.ranges import parse_interval, parse_weighted
    from ecobench.sim.trials import TrialSpec

    if inputs.driven_cycles is not None and inputs.driven_cycle is not None:
        raise InputError("give either `driven_cycle` (every trial) or `driven_cycles` (drawn per trial), not both")
    if inputs.ambient_range_c is not None and inputs.ambient_c is not None:
        raise InputError("give either `ambient_c` (centre of +-5 C) or `ambient_range_c` LOW:HIGH, not both")
    options = {}
    if inputs.driven_cycles is not None:
        options["driven_cycles"] = parse_weighted(inputs.driven_cycles, "`driven_cycles`")
    if inputs.ambient_range_c is not None:
        options["ambient_c_range"] = parse_interval(inputs.ambient_range_c, "`ambient_range_c`")
    if inputs.phase_max_s is not None:
        options["phase_max_s"] = inputs.phase_max_s
    return TrialSpec(**options)


def _trials(pset, config, inputs: TripInputs, context: StepContext) -> StepOutcome:
    from ecobench.sim.trials import run_trip_trials

    spec = trial_spec(inputs)
    if inputs.ambient_range_c is not None:
        from ecobench.models.lookup import check_temperature

        for end_c in spec.ambient_c_range:
            check_temperature(pset.battery, pset.inverter, end_c, "ambient_range_c")
    with context.progress_bar("trials", inputs.trials, "trials") as advance:
        result = run_trip_trials(pset, config, trials=inputs.trials, seed=inputs.seed, workers=inputs.workers,
                                 scheduler=inputs.scheduler, results_path=inputs.results_out, resume=inputs.resume,
                                 progress=advance, spec=spec)
    summary = result.summary()
    failed = int(summary.get("failed_trials", 0) or 0)
    checks = [holds("trials_failed", failed == 0, failed, 0,
                    f"{failed} trial(s) failed to run (see the results' failure column); rerun with `resume`")]
    outcome = StepOutcome(COMMAND, result, summary, checks)
    if inputs.results_out is not None:
        outcome.files["results"] = Path(inputs.results_out)
    write_figure(outcome, "plot", inputs.plot, lambda: _trials_figure(result))
    return outcome


def _trials_figure(result):
    from ecobench.report.trials import plot_trials

    return plot_trials(result)
