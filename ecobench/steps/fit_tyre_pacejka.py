"""Step ``fit-tyre pacejka``: magic-formula coefficients from force-slip data or a ``.tir`` file
(docs/method.md §6, thesis §3.4), and the axle's linear coefficients in ``[tyre]``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_params_target, check_target,
                                 load_params_if_exists, output_field, require_finite, threshold_at_most, write_figure,
                                 write_sections)

COMMAND = "fit-tyre pacejka"


@dataclass
class PacejkaInputs:
    """Inputs of :func:`run`."""

    data: Path
    axle: str = "front"
    params: Path | None = None
    nominal_load_n: float | None = None
    convention: str = "auto"
    columns: dict[str, str] | None = None
    tir_out: Path | None = output_field()
    max_rms_fraction: float | None = None
    plot: Path | None = output_field()


def force_slip_points(data: Path, columns: dict[str, str] | None = None):
    """Force-slip points from a CSV, or sampled from a ``.tir`` file (with its nominal load)."""
    from ecobench.data.force_slip import ForceSlip, load_force_slip

    if Path(data).suffix.lower() != ".tir":
        return load_force_slip(data, columns=columns), None
    from ecobench.data.tir import force_slip_from_tir, read_tir_lateral

    lat = read_tir_lateral(data)
    fz0 = lat.nominal_load_n
    table = force_slip_from_tir(lat, [f * fz0 for f in (0.5, 0.75, 1.0, 1.25, 1.5)], (0.0, 0.05, 0.1))
    return ForceSlip(*(table[c].to_numpy() for c in ("slip_angle_rad", "camber_rad", "fz_n", "fy_n")), where=str(data)), fz0


def axle_load_n(pset, axle: str) -> float | None:
    """The static load on ``axle`` from ``[vehicle]`` and ``[lateral]``, when the set has both."""
    if pset is None or pset.vehicle is None or pset.lateral is None:
        return None
    from ecobench.models.lateral import LateralVehicle

    front, rear = LateralVehicle.from_params(pset).static_loads_n()
    return front if axle == "front" else rear


def run(inputs: PacejkaInputs, context: StepContext | None = None) -> StepOutcome:
    """Fit the magic formula, check it, write what was asked."""
    from ecobench.fit.magic_formula import fit_pacejka, tyre_section
    from ecobench.fit.result import FailedEstimate
    from ecobench.params.io import make_provenance
    from ecobench.params.presets.lateral_study import A_PRIORI

    context = context or StepContext()
    if inputs.axle not in ("front", "rear"):
        raise InputError(f"`axle` {inputs.axle}: expected 'front' or 'rear'")
    require_finite("nominal_load_n", inputs.nominal_load_n, positive=True)
    require_finite("max_rms_fraction", inputs.max_rms_fraction, non_negative=True)
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    check_target(inputs.tir_out, "tir_out", (".tir",))
    check_params_target(inputs.params)
    pset = load_params_if_exists(inputs.params)
    points, tir_load = force_slip_points(inputs.data, inputs.columns)
    nominal = inputs.nominal_load_n or axle_load_n(pset, inputs.axle) or tir_load
    result = fit_pacejka(points, nominal, convention=inputs.convention)
    if isinstance(result, FailedEstimate):
        result.raise_for_failure(str(inputs.data))
    checks = list(result.checks) + threshold_at_most(
        "rms_error_fraction_of_d", result.quality["rms_error_fraction_of_d"], inputs.max_rms_fraction,
        "RMS force error / D", "max_rms_fraction")
    outcome = StepOutcome(COMMAND, result, result.summary(), checks)

    def figure():
        from ecobench.report.tyre import plot_pacejka

        return plot_pacejka(points, result)

    write_figure(outcome, "plot", inputs.plot, figure)
    if inputs.tir_out is not None:
        from ecobench.data.tir import write_tir

        v = result.values
        write_tir(inputs.tir_out, v["b"], v["c"], v["mu"], v["e"], v["camber_per_n"], v["nominal_load_n"],
                  comment=f"fitted to {Path(inputs.data).name}")
        outcome.files["tir"] = Path(inputs.tir_out)
    existing = pset.tyre.model_dump(mode="json", exclude_none=True) if pset is not None and pset.tyre else None
    section = tyre_section(result, inputs.axle, existing, A_PRIORI) | {"provenance": make_provenance(
        context.provenance_command(COMMAND), input_file=inputs.data, quality=result.quality)}
    write_sections(outcome, inputs.params, {"tyre": section})
    return outcome
