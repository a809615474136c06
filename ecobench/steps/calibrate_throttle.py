"""Step ``calibrate-throttle``: the throttle voltage <-> wheel speed line (docs/method.md §7, thesis §5.2.3).

Fits the line with dead band and saturation to steady points and writes ``[throttle]``; or, with
``inverse_speed_mps``, answers the voltage to command for a speed from an existing ``[throttle]``.

>>> from ecobench.data.cycles import dataset_path
>>> out = run(ThrottleInputs(data=dataset_path("bench/throttle_sweep.csv")))
>>> out.passed, round(out.result.values["volts_per_mps"], 2)
(True, 0.11)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_params_target, check_target,
                                 output_field, require_finite, threshold_at_most, write_figure, write_sections)

COMMAND = "calibrate-throttle"


@dataclass
class ThrottleInputs:
    """Inputs of :func:`run` (see the module docstring)."""

    data: Path | None = None
    params: Path | None = None
    wheel_radius_m: float | None = None
    pole_pairs: int | None = None
    columns: dict[str, str] | None = None
    max_rms: float | None = None
    inverse_speed_mps: float | None = None
    plot: Path | None = output_field()


def run(inputs: ThrottleInputs, context: StepContext | None = None) -> StepOutcome:
    """Fit the throttle line (or answer an inverse query); see the module docstring."""
    context = context or StepContext()
    if inputs.inverse_speed_mps is not None:
        return _inverse(inputs)
    if inputs.data is None:
        raise InputError("give a `data` file to fit (or `inverse_speed_mps` with `params`)")
    require_finite("wheel_radius_m", inputs.wheel_radius_m, positive=True)
    require_finite("max_rms", inputs.max_rms, non_negative=True)
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    check_params_target(inputs.params)

    from ecobench.data.throttle_points import load_throttle_points
    from ecobench.fit.result import FailedEstimate
    from ecobench.fit.throttle import fit_throttle, throttle_section
    from ecobench.params.io import make_provenance

    volts, speed = load_throttle_points(inputs.data, inputs.wheel_radius_m, pole_pairs=inputs.pole_pairs,
                                        columns=inputs.columns)
    result = fit_throttle(volts, speed)
    if isinstance(result, FailedEstimate):
        result.raise_for_failure(str(inputs.data))
    checks = list(result.checks) + threshold_at_most("rms_error_mps", result.quality["rms_error_mps"], inputs.max_rms,
                                                     "RMS speed error (m/s)", "max_rms")
    outcome = StepOutcome(COMMAND, result, result.summary(), checks)

    def figure():
        from ecobench.report.throttle import plot_throttle

        return plot_throttle(volts, speed, result)

    write_figure(outcome, "plot", inputs.plot, figure)
    section = throttle_section(result) | {"provenance": make_provenance(
        context.provenance_command(COMMAND), input_file=inputs.data, quality=result.quality)}
    write_sections(outcome, inputs.params, {"throttle": section})
    return outcome


def _inverse(inputs: ThrottleInputs) -> StepOutcome:
    from ecobench.models.throttle import throttle_voltage
    from ecobench.params.io import load_params

    speed = inputs.inverse_speed_mps
    require_finite("inverse_speed_mps", speed, non_negative=True)
    if inputs.params is None:
        raise InputError("`inverse_speed_mps` needs `params` with a [throttle] table")
    if inputs.data is not None:
        raise InputError("give either `data` (to fit) or `inverse_speed_mps` (to use a fitted line), not both")
    pset = load_params(inputs.params)
    pset.require("throttle")
    t = pset.throttle
    volts = float(throttle_voltage(speed, t.volts_per_mps, t.offset_v, t.dead_band_v, t.saturation_v))
    clipped = volts in (t.dead_band_v, t.saturation_v) and speed > 0
    summary = {"speed_mps": speed, "voltage_v": volts, "clipped": bool(clipped)}
    return StepOutcome(COMMAND, summary, summary)
