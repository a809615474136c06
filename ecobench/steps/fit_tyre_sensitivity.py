"""Step ``fit-tyre sensitivity``: the four linear tyre coefficients by the one-at-a-time sweep of
thesis §3.4 (Tables 3.9, 3.10) against reference runs (docs/method.md §6)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_params_target, check_target,
                                 output_field, require_finite, threshold_at_most, write_figure, write_sections)

COMMAND = "fit-tyre sensitivity"


@dataclass
class SensitivityInputs:
    """Inputs of :func:`run`. ``ranges`` are ``NAME=START:STOP:STEP`` texts (:mod:`ecobench.ranges`)
    replacing Table 3.9 for those coefficients; ``weights`` maps vx / vy / yaw to their weight."""

    references: tuple[Path, ...]
    params: Path | None = None
    ranges: tuple[str, ...] = ()
    columns: dict[str, str] | None = None
    sweep: tuple[str, ...] = ("cf1", "cr1", "cf2", "cr2")
    weights: dict[str, float] = field(default_factory=lambda: {"vx": 1.0, "vy": 1.0, "yaw": 1.0})
    passes: int = 1
    max_step_s: float = 0.025
    update: bool = False
    max_yaw_error_pct: float | None = None
    plot: Path | None = output_field()


def parse_weights(text: str) -> dict[str, float]:
    """``"vx=1,vy=1,yaw=1"`` -> the weights of the combined error."""
    out = {}
    for part in str(text).split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in ("vx", "vy", "yaw"):
            raise InputError(f"`weights` '{text}': expected vx=W,vy=W,yaw=W")
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"`weights` '{text}': '{value}' is not a number") from None
    check_weights(out)
    return out


def check_weights(weights: dict[str, float]) -> None:
    """Weights must be finite and >= 0, at least one > 0."""
    for name, value in weights.items():
        if name not in ("vx", "vy", "yaw"):
            raise InputError(f"`weights`: unknown signal '{name}'; expected vx, vy, yaw")
        require_finite("weights", value, non_negative=True)
    if sum(weights.values()) <= 0:
        raise InputError("`weights`: at least one weight must be > 0")


def a_priori_set(params: Path | None):
    """The parameter set giving the vehicle and the a-priori ``[tyre]``, and where it came from."""
    from ecobench.params.io import load_params
    from ecobench.params.presets import load_preset

    if params is not None and Path(params).exists():
        pset = load_params(params)
        if pset.vehicle is not None and pset.lateral is not None:
            return pset, str(params)
        if pset.tyre is not None:
            base = load_preset("lateral-study")
            return base.model_copy(update={"tyre": pset.tyre}), f"{params} [tyre] with lateral-study vehicle"
        raise InputError(f"{params}: needs [vehicle] and [lateral] (or [tyre]); start from the lateral-study preset")
    return load_preset("lateral-study"), "preset lateral-study"


def run(inputs: SensitivityInputs, context: StepContext | None = None) -> StepOutcome:
    """Sweep, check, write what was asked (see the module docstring)."""
    from ecobench.data.reference_run import load_reference
    from ecobench.fit.result import FailedEstimate
    from ecobench.fit.tyre_sensitivity import TABLE_3_9, parse_coefficient_range, sensitivity_sweep, tuned_tyre_section
    from ecobench.models.lateral import LateralVehicle
    from ecobench.params.io import make_provenance

    context = context or StepContext()
    if inputs.update and inputs.params is None:
        raise InputError("`update` needs `params` to write the tuned [tyre] into")
    if not inputs.references:
        raise InputError("give at least one reference run in `references`")
    if isinstance(inputs.passes, bool) or not isinstance(inputs.passes, int) or not 1 <= inputs.passes <= 20:
        raise InputError(f"`passes` {inputs.passes}: expected 1 to 20")
    require_finite("max_step_s", inputs.max_step_s, positive=True)
    if not 1e-4 <= inputs.max_step_s <= 1.0:
        raise InputError(f"`max_step_s` {inputs.max_step_s:g}: expected 1e-4 to 1 s")
    require_finite("max_yaw_error_pct", inputs.max_yaw_error_pct, non_negative=True)
    check_weights(inputs.weights)
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    if inputs.update:
        check_params_target(inputs.params)
    names = [s.strip().lower() for s in inputs.sweep if s.strip()]
    unknown = [n for n in names if n not in TABLE_3_9]
    if unknown or not names:
        raise InputError(f"`sweep` {','.join(inputs.sweep)}: expected a subset of {', '.join(TABLE_3_9)}")
    grid = {n: TABLE_3_9[n] for n in names}
    for text in inputs.ranges:
        name, spec = parse_coefficient_range(text, "`ranges`")
        grid[name] = spec
    pset, source = a_priori_set(inputs.params)
    pset.require("tyre")
    runs = [load_reference(r, columns=inputs.columns) for r in inputs.references]
    vehicle = LateralVehicle.from_params(pset)
    t = pset.tyre
    a_priori = {"cf1": t.front_cornering_n_per_rad, "cr1": t.rear_cornering_n_per_rad,
                "cf2": t.front_camber_n_per_rad, "cr2": t.rear_camber_n_per_rad}
    result = sensitivity_sweep(vehicle, runs if len(runs) > 1 else runs[0], a_priori, grid, weights=dict(inputs.weights),
                               passes=inputs.passes, max_step_s=inputs.max_step_s)
    if isinstance(result, FailedEstimate):
        result.raise_for_failure(", ".join(map(str, inputs.references)))
    summary = result.summary() | {"a_priori_source": source}
    checks = list(result.checks) + threshold_at_most("tuned_yaw_error_pct", result.extra["tuned"]["yaw_error_pct"],
                                                     inputs.max_yaw_error_pct, "tuned yaw error (%)", "max_yaw_error_pct")
    outcome = StepOutcome(COMMAND, result, summary, checks)

    def figure():
        from ecobench.report.tyre import plot_sensitivity

        return plot_sensitivity(result)

    write_figure(outcome, "plot", inputs.plot, figure)
    if inputs.update:
        existing = t.model_dump(mode="json", exclude_none=True)
        quality = {k: v for k, v in result.quality.items() if isinstance(v, (int, float, str, bool))}
        section = tuned_tyre_section(result, existing) | {"provenance": make_provenance(
            context.provenance_command(COMMAND), input_file=inputs.references[0], quality=quality)}
        write_sections(outcome, inputs.params, {"tyre": section})
    return outcome
