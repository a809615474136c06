"""Step ``fit-torque-limit``: the torque-speed limit lines from a rotor-blocking log (docs/method.md §4,
thesis §5.2.4, Table 5.2), written as ``[torque_limit]``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_params_target, check_target,
                                 load_params_if_exists, output_field, require_finite, write_figure, write_sections)

COMMAND = "fit-torque-limit"


@dataclass
class TorqueLimitInputs:
    """Inputs of :func:`run`. ``lines`` is a whole number or ``"auto"`` (chosen by ``criterion``)."""

    log: Path
    params: Path | None = None
    lines: int | str = "auto"
    criterion: str = "bic"
    torque_max_nm: float | None = None
    speed_max_mps: float | None = None
    wheel_radius_m: float | None = None
    pole_pairs: int | None = None
    columns: dict[str, str] | None = None
    torque_per_amp: float | None = None
    friction_nm: float = 0.0
    window_s: float = 2.0
    min_duration_s: float = 3.0
    power_max_w: float | None = None
    eta_bat: float | None = None
    eta_inv: float | None = None
    eta_mot: float | None = None
    plot: Path | None = output_field()


def parse_lines(text: int | str) -> int | str:
    """``"auto"`` or a whole number >= 1."""
    if text == "auto":
        return "auto"
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise InputError(f"`lines` '{text}': expected a whole number >= 1 or 'auto'") from None
    if isinstance(text, float) or value < 1:
        raise InputError(f"`lines` {text}: expected a whole number >= 1 or 'auto'")
    return value


def run(inputs: TorqueLimitInputs, context: StepContext | None = None) -> StepOutcome:
    """Reduce the log to steady points, fit the envelope, check it, write what was asked."""
    from ecobench.data.rotor_blocking import RotorBlockingLog, load_torque_limit_input
    from ecobench.fit.result import FailedEstimate
    from ecobench.fit.torque_limit import CRITERIA, fit_torque_limit_log, torque_limit_section
    from ecobench.params.io import make_provenance

    context = context or StepContext()
    n_lines = parse_lines(inputs.lines)
    if inputs.criterion not in CRITERIA:
        raise InputError(f"`criterion` '{inputs.criterion}': expected one of {', '.join(CRITERIA)}")
    for name in ("torque_max_nm", "speed_max_mps", "wheel_radius_m", "torque_per_amp", "window_s", "min_duration_s",
                 "power_max_w"):
        require_finite(name, getattr(inputs, name), positive=True)
    require_finite("friction_nm", inputs.friction_nm)
    for name in ("eta_bat", "eta_inv", "eta_mot"):
        value = getattr(inputs, name)
        require_finite(name, value, positive=True)
        if value is not None and value > 1:
            raise InputError(f"`{name}` {value:g}: a mean efficiency is a fraction in (0, 1]")
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    check_params_target(inputs.params)
    pset = load_params_if_exists(inputs.params)
    t_max = _torque_max(inputs.torque_max_nm, pset)
    radius = inputs.wheel_radius_m if inputs.wheel_radius_m is not None else (
        float(pset.vehicle.wheel_radius_m) if pset is not None and pset.vehicle is not None else None)
    power = _power_limit(inputs, radius)
    data = load_torque_limit_input(inputs.log, wheel_radius_m=radius, torque_per_amp=inputs.torque_per_amp,
                                   friction_nm=inputs.friction_nm, pole_pairs=inputs.pole_pairs, columns=inputs.columns)
    result = fit_torque_limit_log(data, torque_max_nm=t_max, n_lines=n_lines, criterion=inputs.criterion,
                                  speed_max_mps=inputs.speed_max_mps, window_s=inputs.window_s,
                                  min_duration_s=inputs.min_duration_s, power_limit=power)
    if isinstance(result, FailedEstimate):
        result.raise_for_failure(str(inputs.log))
    outcome = StepOutcome(COMMAND, result, result.summary(), list(result.checks))

    def figure():
        from ecobench.report.torque_limit import plot_torque_limit

        return plot_torque_limit(result, data if isinstance(data, RotorBlockingLog) else None)

    write_figure(outcome, "plot", inputs.plot, figure)
    section = torque_limit_section(result) | {"provenance": make_provenance(
        context.provenance_command(COMMAND), input_file=inputs.log, quality=result.quality)}
    write_sections(outcome, inputs.params, {"torque_limit": section})
    return outcome


def _torque_max(given: float | None, pset) -> float:
    if given is not None:
        return given
    for section in (getattr(pset, "torque_limit", None), getattr(pset, "vehicle", None)):
        if section is not None and getattr(section, "torque_max_nm", None):
            return float(section.torque_max_nm)
    raise InputError("give `torque_max_nm` (the motor's maximum torque), or `params` with [torque_limit] or "
                     "[vehicle] torque_max_nm")


def _power_limit(inputs: TorqueLimitInputs, wheel_radius_m: float | None) -> dict | None:
    etas = {"eta_bat": inputs.eta_bat, "eta_inv": inputs.eta_inv, "eta_mot": inputs.eta_mot}
    if inputs.power_max_w is None:
        given = [f"`{k}`" for k, v in etas.items() if v is not None]
        if given:
            raise InputError(f"{', '.join(given)} given without `power_max_w` (the eq. 4.6 comparison needs all four)")
        return None
    missing = [f"`{k}`" for k, v in etas.items() if v is None]
    if missing:
        raise InputError(f"`power_max_w` needs the mean efficiencies {', '.join(missing)} (fractions in (0, 1])")
    if wheel_radius_m is None:
        raise InputError("`power_max_w` needs `wheel_radius_m` (or `params` with [vehicle] wheel_radius_m) to turn "
                         "speed into rpm")
    return {"power_max_w": inputs.power_max_w, **etas, "wheel_radius_m": wheel_radius_m}
