"""``ecobench fit-efficiency``: the flags of :mod:`ecobench.steps.fit_efficiency`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, finish, kv_table, render_checks,
                                 step_context, translate)

HELP = (
    "Fit the paraboloid efficiency model eta = B0 - B1 (n - n_c)^2 - B2 (T - T_c)^2 to a motor efficiency map "
    "and report the thesis's error analysis (docs/method.md §3, thesis §4.2.1).\n\n"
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
    "  ecobench params preset test-bench -o bench.params.toml\n\n"
    "  ecobench fit-efficiency \"$(ecobench datasets path bench/efficiency_map_grid)\" --params bench.params.toml --cycle wltc-class-1 --plot eff.png\n\n"
    "  ecobench fit-efficiency \"$(ecobench datasets path motor_maps/advisor-pm8)\" --method centroid --max-rms 8 --json\n\n"
    "  ecobench fit-efficiency \"$(ecobench datasets path maps/datasheet-viridis-continuous)\" --speed-range 0 800 --torque-range 0 190 --colorbar-range 40 96 "
    "--overlay check.png\n"
)

Range = tuple[float, float]
Box = tuple[int, int, int, int]
Ref = tuple[float, float, float, float]


def command(
    data: Annotated[Path, typer.Argument(help="Efficiency map: tidy CSV, grid CSV, .mat or a picture.", show_default=False)],
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write \\[efficiency] into (created if missing); its \\[vehicle] drives --cycle.")] = None,
    format: Annotated[str, typer.Option("--format", help="auto, tidy, grid, mat or image.")] = "auto",
    rows: Annotated[str | None, typer.Option(help="Grid orientation: 'speed' or 'torque' down the first column (default: corner label).")] = None,
    speed_col: Annotated[str | None, typer.Option(help="Tidy CSV: name of the speed column.")] = None,
    torque_col: Annotated[str | None, typer.Option(help="Tidy CSV: name of the torque column (Nm).")] = None,
    efficiency_col: Annotated[str | None, typer.Option(help="Tidy CSV: name of the efficiency column.")] = None,
    speed_unit: Annotated[str | None, typer.Option(help="Speed unit of the file or picture axis: rpm or rad_s (default: from names, else detected).")] = None,
    efficiency_unit: Annotated[str, typer.Option(help="auto, pct or fraction.")] = "auto",
    mat_vars_text: Annotated[str | None, typer.Option("--mat-vars", help="MAT variable names SPEED,TORQUE,EFFICIENCY (default mc_map_spd,mc_map_trq,mc_eff_map).")] = None,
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
    floor_pct: Annotated[float, typer.Option(help="Lower clip of the model in simulation (%), recorded in \\[efficiency].")] = 5.0,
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
    colorbar_levels_text: Annotated[str | None, typer.Option("--colorbar-levels", help="Pictures with a banded colour bar: its band edges low to high, e.g. \"54.28,70,75,80,85,90,91,92\" (needed when the bands are not equal steps).")] = None,
    line_colour: Annotated[str | None, typer.Option(help="Iso-line pictures: colour of the iso-efficiency lines (tab:blue, red, #1f77b4 or R,G,B); other lines and the grid are ignored.")] = None,
    max_pixels: Annotated[int | None, typer.Option(help="Pictures: largest picture decoded, width x height (default 40000000), checked from the file header.")] = None,
    levels_text: Annotated[str | None, typer.Option("--levels", help="Pictures without colour bar: iso-efficiency levels, e.g. \"80,84,88\".")] = None,
    column: ColumnOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.data.tables import parse_column_options
        from ecobench.steps.fit_efficiency import EfficiencyInputs, parse_levels, parse_mat_vars, run

        values = dict(locals())
        inputs = EfficiencyInputs(**{k: values[k] for k in INPUTS},
                                  mat_vars=parse_mat_vars(mat_vars_text), levels=parse_levels(levels_text),
                                  colorbar_levels=parse_levels(colorbar_levels_text, "colorbar_levels"),
                                  blank_value=tuple(blank_value or ()), columns=parse_column_options(column))
        outcome = run(inputs, step_context(quiet))
        finish(outcome, as_json=json_out, quiet=quiet, render=lambda console: _render(console, outcome))


#: flags passed to the step as they are
INPUTS = ("data", "params", "format", "rows", "speed_col", "torque_col", "efficiency_col", "speed_unit", "efficiency_unit",
          "drop_zero_axes", "envelope", "envelope_factor", "method", "region", "min_efficiency", "speed_window",
          "torque_window", "weight", "floor_pct", "island_drop", "max_evaluations", "cycle", "route", "gear_ratio",
          "operating_points", "max_rms", "plot", "samples_out", "overlay", "speed_range", "torque_range", "colorbar_range",
          "plot_box", "colorbar_box", "speed_ref", "torque_ref", "line_colour", "max_pixels")


def _render(console, outcome) -> None:
    result = outcome.result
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
    for w in result.warnings:
        console.print(f"[yellow]warning:[/] {escape(translate(w))}")
    for check in outcome.checks:
        value = f"{check.value:.3g}" if isinstance(check.value, float) else str(check.value)
        console.print(f"check {check.name}: {'passed' if check.passed else 'FAILED'} (value {value}, limit {check.limit})",
                      markup=False, highlight=False)
    render_checks(console, outcome)


def _stats_line(stats: dict) -> str:
    if not stats["n_points"]:
        return "no point on the map"
    return (f"n={stats['n_points']}  mean {stats['mean_error_pct']:.3g}  RMS {stats['rms_error_pct']:.3g}  "
            f"min {stats['min_error_pct']:.3g}  max {stats['max_error_pct']:.3g}")
