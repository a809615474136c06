"""``ecobench fit-efficiency``: paraboloid efficiency model from an efficiency map (SPEC §3)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from ecobench.cli.common import DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, emit, kv_table, require_writable
from ecobench.errors import CheckFailed, InputError
from ecobench.fit.result import FailedEstimate

HELP = (
    "Fit the paraboloid efficiency model eta = B0 - B1 (n - n_c)^2 - B2 (T - T_c)^2 to a motor efficiency map "
    "and report the thesis's error analysis (thesis §4.2, §4.2.1).\n\n"
    "DATA is a tidy CSV (speed_rpm or speed_rad_s, torque_nm, efficiency_pct or efficiency), a wide grid CSV "
    "(one axis down the first column, the other across the header; the corner cell names them, e.g. "
    "torque_nm\\speed_rpm, or give --rows), a MATLAB .mat file in the NREL ADVISOR convention, or a picture "
    "of the map (.png/.jpg, read through the colour bar, --colorbar-levels for a banded bar, or --levels and "
    "--line-colour for iso-lines; the reading's self-checks must pass). Blank/NaN cells are infeasible. "
    "With --params the \\[efficiency] table is written (other tables are kept).\n\n"
    "Error = fitted surface - map, in percentage points: (a) over every feasible map point of the region, "
    "(b) along --cycle driven by the parameter set's \\[vehicle], (c) at the points of --operating-points. "
    "--max-rms checks (a).\n\n"
    "Examples:\n\n"
    "  ecobench fit-efficiency fea_map.csv --params bench.params.toml --cycle wltc-class-1 --plot eff.png\n\n"
    "  ecobench fit-efficiency MC_PM8_eff_map.csv --method centroid --max-rms 8 --json\n\n"
    "  ecobench fit-efficiency datasheet.png --speed-range 0 800 --torque-range 0 185 --colorbar-range 60 96 "
    "--overlay check.png\n"
)

Range = tuple[float, float]
Box = tuple[int, int, int, int]
Ref = tuple[float, float, float, float]


def command(
    data: Annotated[Path, typer.Argument(help="Efficiency map: tidy CSV, grid CSV, .mat or a picture.", show_default=False)],
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write \\[efficiency] into (created if missing); its \\[vehicle] drives --cycle.")] = None,
    fmt: Annotated[str, typer.Option("--format", help="auto, tidy, grid, mat or image.")] = "auto",
    rows: Annotated[str | None, typer.Option(help="Grid orientation: 'speed' or 'torque' down the first column (default: corner label).")] = None,
    speed_col: Annotated[str | None, typer.Option(help="Tidy CSV: name of the speed column.")] = None,
    torque_col: Annotated[str | None, typer.Option(help="Tidy CSV: name of the torque column (Nm).")] = None,
    efficiency_col: Annotated[str | None, typer.Option(help="Tidy CSV: name of the efficiency column.")] = None,
    speed_unit: Annotated[str | None, typer.Option(help="Speed unit of the file or picture axis: rpm or rad_s (default: from names, else detected).")] = None,
    efficiency_unit: Annotated[str, typer.Option(help="auto, pct or fraction.")] = "auto",
    mat_vars: Annotated[str | None, typer.Option(help="MAT variable names SPEED,TORQUE,EFFICIENCY (default mc_map_spd,mc_map_trq,mc_eff_map).")] = None,
    drop_zero_axes: Annotated[bool | None, typer.Option("--drop-zero-axes/--keep-zero-axes", help="Drop points at zero speed or torque (default: only for ADVISOR files, whose zero rows are placeholders).")] = None,
    blank_value: Annotated[list[float] | None, typer.Option(help="Efficiency value that marks an infeasible cell in this file (e.g. 0 or -1); repeatable.")] = None,
    envelope: Annotated[Path | None, typer.Option(help="Torque-speed envelope CSV (speed_rpm|speed_rad_s, torque_max_nm|max_trq_Nm[, torque_min_nm|max_gen_trq_Nm]): points above it are infeasible.")] = None,
    envelope_factor: Annotated[float, typer.Option(help="Multiplier of --envelope (e.g. ADVISOR's overtorque factor for peak torque).")] = 1.0,
    method: Annotated[str, typer.Option(help="nonlinear (all five parameters, lmfit) or centroid (thesis: island centre, then linear LS).")] = "nonlinear",
    region: Annotated[str, typer.Option(help="motoring (T >= 0), generating (T <= 0, fitted on |T|) or both.")] = "motoring",
    min_efficiency: Annotated[float | None, typer.Option(help="Fit only points at or above this efficiency (percent).")] = None,
    speed_window: Annotated[Range | None, typer.Option(help="Fit only speeds in MIN MAX (rpm).")] = None,
    torque_window: Annotated[Range | None, typer.Option(help="Fit only torques in MIN MAX (Nm, |T| for generating).")] = None,
    weight: Annotated[str, typer.Option(help="none (every point alike, the thesis) or efficiency (favour the high-efficiency region).")] = "none",
    floor_pct: Annotated[float, typer.Option(help="Lower clip of the model in simulation (%), recorded in [efficiency].")] = 5.0,
    island_drop: Annotated[float, typer.Option(help="Centroid method: island = points within this many % of the top of the map.")] = 2.0,
    max_evaluations: Annotated[int | None, typer.Option(help="Most residual evaluations of the nonlinear fit.")] = None,
    cycle: Annotated[str | None, typer.Option(help="Drive cycle (name or CSV) for error analysis (b); needs --params with \\[vehicle].")] = None,
    route: Annotated[str | None, typer.Option(help="Route (name or CSV) giving the grade along --cycle (default: flat).")] = None,
    gear_ratio: Annotated[float, typer.Option(help="Motor turns per wheel turn for --cycle and road-speed traces (1: hub motor).")] = 1.0,
    operating_points: Annotated[Path | None, typer.Option(help="Trace CSV (speed_rpm or speed_mps, torque_nm) for error analysis (c).")] = None,
    max_rms: Annotated[float | None, typer.Option(help="Exit 1 when the RMS error over the map (a) is above this (percentage points).")] = None,
    plot: PlotOpt = None,
    samples_out: Annotated[Path | None, typer.Option(help="Write the map's feasible points as a tidy CSV (speed_rpm, torque_nm, efficiency_pct).")] = None,
    overlay: Annotated[Path | None, typer.Option(help="Pictures: write the picture with what was read and the fitted contours (PNG).")] = None,
    speed_range: Annotated[Range | None, typer.Option(help="Pictures: speed at the plot frame's left and right edges.")] = None,
    torque_range: Annotated[Range | None, typer.Option(help="Pictures: torque (Nm) at the frame's bottom and top edges.")] = None,
    colorbar_range: Annotated[Range | None, typer.Option(help="Pictures: efficiency (%) at the colour bar's low and high ends.")] = None,
    plot_box: Annotated[Box | None, typer.Option(help="Pictures: plot frame X0 Y0 X1 Y1 in pixels (default: detected).")] = None,
    colorbar_box: Annotated[Box | None, typer.Option(help="Pictures: colour bar X0 Y0 X1 Y1 in pixels (default: detected).")] = None,
    speed_ref: Annotated[Ref | None, typer.Option(help="Pictures: two x pixels and their speeds: PX VALUE PX VALUE.")] = None,
    torque_ref: Annotated[Ref | None, typer.Option(help="Pictures: two y pixels and their torques: PX VALUE PX VALUE.")] = None,
    levels: Annotated[str | None, typer.Option(help="Pictures without colour bar: iso-efficiency levels, e.g. \"80,84,88\".")] = None,
    colorbar_levels: Annotated[str | None, typer.Option(help="Pictures with a banded colour bar: its band edges low to high, e.g. \"54.28,70,75,80,85,90,91,92\" (needed when the bands are not equal steps).")] = None,
    line_colour: Annotated[str | None, typer.Option(help="Iso-line pictures: colour of the iso-efficiency lines (tab:blue, red, #1f77b4 or R,G,B); other lines and the grid are ignored.")] = None,
    max_pixels: Annotated[int | None, typer.Option(help="Pictures: largest picture decoded, width x height (default 40000000), checked from the file header.")] = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.data.efficiency_map import apply_envelope, detect_format, load_efficiency_map, map_from_image, tidy_csv_text
        from ecobench.fit.efficiency import FitOptions, efficiency_section, fit_efficiency_map, model_pct
        from ecobench.params.io import load_params, make_provenance

        for path, what in ((plot, "plot"), (samples_out, "samples CSV"), (overlay, "overlay")):
            require_writable(path, what)
        options = FitOptions(method=method, region=region, min_efficiency_pct=min_efficiency,
                             speed_window_rpm=speed_window, torque_window_nm=torque_window, weight=weight,
                             floor_pct=floor_pct, island_drop_pct=island_drop, max_nfev=max_evaluations)
        pset = load_params(params) if params is not None and params.exists() else None
        vehicle = pset.vehicle if pset is not None else None
        if cycle is not None and vehicle is None:
            raise InputError("--cycle needs --params FILE with a [vehicle] table (torque comes from the longitudinal model)")
        if route is not None and cycle is None:
            raise InputError("--route gives the grade along --cycle; give --cycle too")
        kind = fmt if fmt != "auto" else detect_format(data, (speed_col, torque_col, efficiency_col))
        image_opts = {"speed_range": speed_range, "torque_range": torque_range, "colorbar_range": colorbar_range,
                      "plot_box": plot_box, "colorbar_box": colorbar_box, "speed_ref": speed_ref,
                      "torque_ref": torque_ref, "levels": _levels(levels),
                      "colorbar_levels": _levels(colorbar_levels, "--colorbar-levels"), "line_colour": line_colour}
        if max_pixels is not None:
            image_opts["max_pixels"] = max_pixels
        extraction = None
        if kind == "image":
            from ecobench.data.map_image import ImageOptions

            emap, extraction = map_from_image(data, ImageOptions(**image_opts, speed_unit=speed_unit or "rpm"))
        else:
            given = [k for k, v in image_opts.items() if v is not None] + (["overlay"] if overlay is not None else [])
            if given:
                raise InputError(f"--{given[0].replace('_', '-')} is for pictures; {data} is read as a {kind} table")
            emap = load_efficiency_map(data, fmt=kind, rows=rows, speed_col=speed_col, torque_col=torque_col,
                                       efficiency_col=efficiency_col, speed_unit=speed_unit,
                                       efficiency_unit=efficiency_unit, mat_vars=_mat_vars(mat_vars),
                                       drop_zero_axes=drop_zero_axes, blank_values=tuple(blank_value or ()))
        if envelope is not None:
            emap = apply_envelope(emap, envelope, envelope_factor)
        cycle_points, trace_points = _operating_points(cycle, route, operating_points, vehicle, gear_ratio)
        result = fit_efficiency_map(emap, options, cycle_points=cycle_points, cycle_name=cycle,
                                    trace_points=trace_points,
                                    trace_name=str(operating_points) if operating_points is not None else None)
        if isinstance(result, FailedEstimate):
            result.raise_for_failure(str(data))
        if extraction is not None:
            from ecobench.models.efficiency import paraboloid_pct

            # the picture's own checks and the round trip of the surface as fitted
            result.checks.extend(extraction.check_fit(lambda n, t: paraboloid_pct(n, t, **result.values)))
        summary = result.summary()
        if extraction is not None:
            summary["image"] = extraction.summary()
        failed = result.failed_check
        if failed is not None:
            # the overlay shows what was misread; nothing else is written
            if overlay is not None:
                from ecobench.data.files import atomic_write_bytes

                atomic_write_bytes(overlay, extraction.overlay_png(lambda n, t: model_pct(result, n, t)))
            emit(summary, as_json=json_out, quiet=True, render=lambda console: None)
            from ecobench.checks import failure_line

            raise CheckFailed(failure_line(failed) + (f" (see {overlay})" if overlay is not None else ""))

        # everything is computed before the first file is written
        figure = overlay_png = None
        if plot is not None:
            from ecobench.report.efficiency import plot_efficiency

            figure = plot_efficiency(emap, result, cycle_points=cycle_points, trace_points=trace_points)
        if overlay is not None:
            overlay_png = extraction.overlay_png(lambda n, t: model_pct(result, n, t))
        section = None
        if params is not None:
            section = efficiency_section(result) | {"provenance": make_provenance(input_file=data, quality=_scalars(result))}
        _write_outputs(summary, params, section, plot, figure, samples_out, tidy_csv_text(emap) if samples_out else None,
                       overlay, overlay_png)
        emit(summary, as_json=json_out, quiet=quiet, render=lambda console: _render(console, result, summary))
        rms = result.quality["rms_error_pct"]
        if max_rms is not None and rms > max_rms:
            raise CheckFailed(f"RMS efficiency error over the map {rms:.4g} % is above --max-rms {max_rms:g}")


def _levels(text: str | None, flag: str = "--levels") -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(x) for x in text.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{flag} '{text}': expected comma-separated efficiencies in %, e.g. \"80,84,88\"") from None
    if not values:
        raise InputError(f"{flag} '{text}': no level given")
    return values


def _mat_vars(text: str | None) -> tuple[str, str, str] | None:
    if text is None:
        return None
    names = tuple(x.strip() for x in text.split(","))
    if len(names) != 3 or not all(names):
        raise InputError(f"--mat-vars '{text}': expected three names SPEED,TORQUE,EFFICIENCY")
    return names  # type: ignore[return-value]


def _operating_points(cycle, route, trace, vehicle, gear_ratio: float):
    cycle_points = trace_points = None
    if cycle is not None:
        from ecobench.data.cycles import load_cycle, load_route
        from ecobench.models.operating_points import cycle_operating_points

        cycle_points = cycle_operating_points(load_cycle(cycle), vehicle, load_route(route) if route else None,
                                              gear_ratio=gear_ratio)
    if trace is not None:
        from ecobench.data.efficiency_map import load_operating_points

        trace_points = load_operating_points(trace, vehicle.wheel_radius_m if vehicle is not None else None, gear_ratio)
    return cycle_points, trace_points


def _scalars(result) -> dict:
    q = result.quality
    out = {k: q[k] for k in ("rms_error_pct", "mean_error_pct", "min_error_pct", "max_error_pct", "r_squared", "n_fitted") if k in q}
    cyc = result.extra.get("error_analysis", {}).get("cycle")
    if cyc and cyc.get("rms_error_pct") is not None:
        out["cycle_rms_error_pct"] = cyc["rms_error_pct"]
    return out


def _write_outputs(summary, params, section, plot, figure, samples_out, samples_text, overlay, overlay_png) -> None:
    from ecobench.data.files import atomic_write_bytes, atomic_write_text, save_figure
    from ecobench.params.io import update_section

    if params is not None:
        update_section(params, "efficiency", section)
        summary["params_file"] = str(params)
    if figure is not None:
        save_figure(figure, plot)
        summary["plot_file"] = str(plot)
    if samples_text is not None:
        atomic_write_text(samples_out, samples_text)
        summary["samples_file"] = str(samples_out)
    if overlay_png is not None:
        atomic_write_bytes(overlay, overlay_png)
        summary["overlay_file"] = str(overlay)


def _render(console, result, summary) -> None:
    rows = []
    for name, value in result.values.items():
        err = result.stderr.get(name)
        rows.append((name, f"{value:.6g}" + (f" +/- {err:.3g}" if err is not None else "")))
    console.print(kv_table(f"Efficiency paraboloid ({result.extra['method']}, {result.extra['region']})", rows))
    analysis = result.extra["error_analysis"]
    table_rows = []
    for key, stats in analysis.items():
        table_rows.append((key, _stats_line(stats)))
        if "braking" in stats:
            table_rows.append((f"{key} (braking, |T|)", _stats_line(stats["braking"])))
    console.print(kv_table("Error (surface - map, percentage points)", table_rows))
    for note in result.extra["map"]["notes"]:
        console.print(f"note: {note}", markup=False, highlight=False)
    if "censored" in result.extra:
        c = result.extra["censored"]
        console.print(f"censored: {c['n_low']} low, {c['n_high']} high; {c['treatment']}", markup=False, highlight=False)
    for check in result.checks:
        value = f"{check.value:.3g}" if isinstance(check.value, float) else str(check.value)
        console.print(f"check {check.name}: {'passed' if check.passed else 'FAILED'} (value {value}, limit {check.limit})",
                      markup=False, highlight=False)
    for w in result.warnings:
        console.print(f"[yellow]warning:[/] {escape(w)}")
    for key in ("params_file", "plot_file", "samples_file", "overlay_file"):
        if key in summary:
            console.print(f"wrote {summary[key]}", markup=False)


def _stats_line(stats: dict) -> str:
    if not stats["n_points"]:
        return "no point on the map"
    return (f"n={stats['n_points']}  mean {stats['mean_error_pct']:.3g}  RMS {stats['rms_error_pct']:.3g}  "
            f"min {stats['min_error_pct']:.3g}  max {stats['max_error_pct']:.3g}")
