"""Step ``fit-efficiency``: the paraboloid efficiency model from a map (docs/method.md §3, thesis §4.2).

``data`` is a tidy CSV, a wide grid CSV, a MATLAB ``.mat`` file in the NREL ADVISOR convention, or
a picture of the map (read through its colour bar or iso-line levels). The fit reports the
thesis's error analysis: (a) over every feasible map point, (b) along a drive cycle driven by the
parameter set's ``[vehicle]``, (c) at given operating points; ``max_rms`` holds (a) to a limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_params_target, check_target,
                                 load_params_if_exists, output_field, require_finite, threshold_at_most, write_figure,
                                 write_sections)

COMMAND = "fit-efficiency"
Range = tuple[float, float]
Box = tuple[int, int, int, int]
Ref = tuple[float, float, float, float]

#: inputs that only a picture of the map can use
#: largest speed (rpm) or torque (Nm) an axis may show: larger is a typing mistake and overflows the fit
MAX_AXIS_VALUE = 1e6
IMAGE_INPUTS = ("speed_range", "torque_range", "colorbar_range", "plot_box", "colorbar_box", "speed_ref", "torque_ref",
                "levels", "colorbar_levels", "line_colour", "max_pixels", "overlay")


@dataclass
class EfficiencyInputs:
    """Inputs of :func:`run` (see the module docstring and the command's help)."""

    data: Path
    params: Path | None = None
    format: str = "auto"
    rows: str | None = None
    speed_col: str | None = None
    torque_col: str | None = None
    efficiency_col: str | None = None
    columns: dict[str, str] | None = None
    speed_unit: str | None = None
    efficiency_unit: str = "auto"
    mat_vars: tuple[str, str, str] | None = None
    drop_zero_axes: bool | None = None
    blank_value: tuple[float, ...] = ()
    envelope: Path | None = None
    envelope_factor: float = 1.0
    method: str = "nonlinear"
    region: str = "motoring"
    min_efficiency: float | None = None
    speed_window: Range | None = None
    torque_window: Range | None = None
    weight: str = "none"
    floor_pct: float = 5.0
    island_drop: float = 2.0
    max_evaluations: int | None = None
    cycle: str | None = None
    route: str | None = None
    gear_ratio: float = 1.0
    operating_points: Path | None = None
    max_rms: float | None = None
    plot: Path | None = output_field()
    samples_out: Path | None = output_field()
    overlay: Path | None = output_field()
    speed_range: Range | None = None
    torque_range: Range | None = None
    colorbar_range: Range | None = None
    plot_box: Box | None = None
    colorbar_box: Box | None = None
    speed_ref: Ref | None = None
    torque_ref: Ref | None = None
    levels: tuple[float, ...] | None = None
    colorbar_levels: tuple[float, ...] | None = None
    line_colour: str | None = None
    max_pixels: int | None = None


def parse_levels(text: str | None, name: str = "levels") -> tuple[float, ...] | None:
    """``"80,84,88"`` -> ``(80.0, 84.0, 88.0)`` (efficiency levels in %, for input ``name``)."""
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in str(text).replace(";", ",").split(",") if x.strip())
    except ValueError:
        raise InputError(f"`{name}` '{text}': expected comma-separated efficiencies in %, e.g. \"80,84,88\"") from None
    if not values:
        raise InputError(f"`{name}` '{text}': no level given")
    return values


def parse_mat_vars(text: str | None) -> tuple[str, str, str] | None:
    """``"SPEED,TORQUE,EFFICIENCY"`` -> the three MAT variable names."""
    if text is None:
        return None
    names = tuple(x.strip() for x in str(text).split(","))
    if len(names) != 3 or not all(names):
        raise InputError(f"`mat_vars` '{text}': expected three names SPEED,TORQUE,EFFICIENCY")
    return names  # type: ignore[return-value]


def run(inputs: EfficiencyInputs, context: StepContext | None = None) -> StepOutcome:
    """Read the map, fit the paraboloid, check it, write what was asked (see the module docstring)."""
    from ecobench.data.efficiency_map import apply_envelope, detect_format, load_efficiency_map, map_from_image, tidy_csv_text
    from ecobench.fit.efficiency import FitOptions, efficiency_section, fit_efficiency_map, model_pct
    from ecobench.fit.result import FailedEstimate
    from ecobench.params.io import make_provenance

    context = context or StepContext()
    _check_inputs(inputs)
    data = Path(inputs.data)
    options = FitOptions(method=inputs.method, region=inputs.region, min_efficiency_pct=inputs.min_efficiency,
                         speed_window_rpm=inputs.speed_window, torque_window_nm=inputs.torque_window,
                         weight=inputs.weight, floor_pct=inputs.floor_pct, island_drop_pct=inputs.island_drop,
                         max_nfev=inputs.max_evaluations)
    pset = load_params_if_exists(inputs.params)
    vehicle = pset.vehicle if pset is not None else None
    if inputs.cycle is not None and vehicle is None:
        raise InputError("`cycle` needs `params` with a [vehicle] table (torque comes from the longitudinal model)")
    if inputs.route is not None and inputs.cycle is None:
        raise InputError("`route` gives the grade along `cycle`; give `cycle` too")
    columns = dict(inputs.columns or {})
    kind = inputs.format if inputs.format != "auto" else detect_format(
        data, (inputs.speed_col, inputs.torque_col, inputs.efficiency_col, *columns.values()))
    extraction = None
    if kind == "image":
        from ecobench.data.map_image import ImageOptions

        image = {name: getattr(inputs, name) for name in IMAGE_INPUTS if name != "overlay"}
        for name in ("levels", "colorbar_levels"):
            image[name] = list(image[name]) if image[name] is not None else None
        if image["max_pixels"] is None:
            del image["max_pixels"]
        emap, extraction = map_from_image(data, ImageOptions(**image, speed_unit=inputs.speed_unit or "rpm"))
    else:
        given = [name for name in IMAGE_INPUTS if getattr(inputs, name) is not None]
        if given:
            raise InputError(f"`{given[0]}` is for pictures; {data} is read as a {kind} table")
        emap = load_efficiency_map(data, fmt=kind, rows=inputs.rows, speed_col=inputs.speed_col,
                                   torque_col=inputs.torque_col, efficiency_col=inputs.efficiency_col,
                                   speed_unit=inputs.speed_unit, efficiency_unit=inputs.efficiency_unit,
                                   mat_vars=inputs.mat_vars, drop_zero_axes=inputs.drop_zero_axes,
                                   blank_values=tuple(inputs.blank_value), columns=columns)
    if inputs.envelope is not None:
        emap = apply_envelope(emap, inputs.envelope, inputs.envelope_factor)
    cycle_points, trace_points = _operating_points(inputs, vehicle)
    result = fit_efficiency_map(emap, options, cycle_points=cycle_points, cycle_name=inputs.cycle,
                                trace_points=trace_points,
                                trace_name=str(inputs.operating_points) if inputs.operating_points is not None else None)
    if isinstance(result, FailedEstimate):
        result.raise_for_failure(str(data))
    checks = list(result.checks)
    if extraction is not None:
        from ecobench.models.efficiency import paraboloid_pct

        # the reading's checks and the round trip of the surface as fitted through the picture's bar
        checks += extraction.check_fit(lambda n, t: paraboloid_pct(n, t, **result.values))
    summary = result.summary()
    if extraction is not None:
        summary["image"] = extraction.summary()
    checks += threshold_at_most("rms_error_pct", result.quality["rms_error_pct"], inputs.max_rms,
                                "RMS efficiency error over the map (%)", "max_rms")
    outcome = StepOutcome(COMMAND, result, summary, checks)

    def figure():
        from ecobench.report.efficiency import plot_efficiency

        return plot_efficiency(emap, result, cycle_points=cycle_points, trace_points=trace_points)

    if outcome.passed:   # a misread picture's samples and figure are not worth keeping; its overlay is
        write_figure(outcome, "plot", inputs.plot, figure)
        if inputs.samples_out is not None:
            from ecobench.steps.base import write_text

            write_text(outcome, "samples", inputs.samples_out, lambda: tidy_csv_text(emap))
    if inputs.overlay is not None:
        from ecobench.data.files import atomic_write_bytes

        atomic_write_bytes(inputs.overlay, extraction.overlay_png(lambda n, t: model_pct(result, n, t)))
        outcome.files["overlay"] = Path(inputs.overlay)
    section = efficiency_section(result) | {"provenance": make_provenance(
        context.provenance_command(COMMAND), input_file=data, quality=_scalars(result))}
    write_sections(outcome, inputs.params, {"efficiency": section})
    return outcome


def _check_inputs(inputs: EfficiencyInputs) -> None:
    for name in ("envelope_factor", "floor_pct", "island_drop", "gear_ratio", "max_rms", "min_efficiency"):
        require_finite(name, getattr(inputs, name))
    require_finite("gear_ratio", inputs.gear_ratio, positive=True)
    require_finite("envelope_factor", inputs.envelope_factor, positive=True)
    require_finite("max_rms", inputs.max_rms, non_negative=True)
    for name in ("speed_window", "torque_window", "speed_range", "torque_range", "colorbar_range", "speed_ref",
                 "torque_ref", "levels", "colorbar_levels", "blank_value"):
        for v in getattr(inputs, name) or ():
            require_finite(name, v)
    for name in ("speed_window", "torque_window", "speed_range", "torque_range", "speed_ref", "torque_ref"):
        if any(abs(v) > MAX_AXIS_VALUE for v in getattr(inputs, name) or ()):
            raise InputError(f"`{name}` {getattr(inputs, name)}: beyond {MAX_AXIS_VALUE:g} (rpm or Nm), no motor's map")
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    check_target(inputs.samples_out, "samples_out", (".csv",))
    check_target(inputs.overlay, "overlay", (".png",))
    check_params_target(inputs.params)


def _operating_points(inputs: EfficiencyInputs, vehicle):
    cycle_points = trace_points = None
    if inputs.cycle is not None:
        from ecobench.data.cycles import load_cycle, load_route
        from ecobench.models.operating_points import cycle_operating_points

        cycle_points = cycle_operating_points(load_cycle(inputs.cycle), vehicle,
                                              load_route(inputs.route) if inputs.route else None,
                                              gear_ratio=inputs.gear_ratio)
    if inputs.operating_points is not None:
        from ecobench.data.efficiency_map import load_operating_points

        trace_points = load_operating_points(inputs.operating_points,
                                             vehicle.wheel_radius_m if vehicle is not None else None, inputs.gear_ratio)
    return cycle_points, trace_points


def _scalars(result) -> dict:
    q = result.quality
    out = {k: q[k] for k in ("rms_error_pct", "mean_error_pct", "min_error_pct", "max_error_pct", "r_squared", "n_fitted") if k in q}
    cyc = result.extra.get("error_analysis", {}).get("cycle")
    if cyc and cyc.get("rms_error_pct") is not None:
        out["cycle_rms_error_pct"] = cyc["rms_error_pct"]
    return out


