"""``ecobench calibrate-throttle``: the flags of :mod:`ecobench.steps.calibrate_throttle`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, PolePairsOpt, QuietOpt, cli_errors, finish, info, kv_table, render_checks,
                                 step_context, translate)

HELP = """Fit the throttle voltage <-> wheel speed line from steady-state points (docs/method.md §7).

DATA is a CSV (or - for standard input) with columns voltage_v and speed_mps (or speed_kmh,
or speed_rpm with --wheel-radius-m, or erpm with --pole-pairs and --wheel-radius-m); other
names are mapped with --column KEY=NAME. A file with a time_s column is a time series, reduced
to its steady points first. The line is fitted robustly; the dead band (lowest voltage that moves the
motor) and the saturation voltage are found from the data. With --params the \\[throttle] table
of that parameter set is written (other tables are kept).

Examples:

  ecobench calibrate-throttle "$(ecobench datasets path bench/throttle_sweep)" --params bench.params.toml

  ecobench calibrate-throttle "$(ecobench datasets path bench/throttle_sweep)" --max-rms 0.5 --plot throttle.png --json

  ecobench calibrate-throttle --inverse 7.5 --params bench.params.toml
"""


def command(
    data: Annotated[Path | None, typer.Argument(help="CSV of steady-state points (voltage_v, speed_*).", show_default=False)] = None,
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write \\[throttle] into (created if missing); with --inverse, the one to read.")] = None,
    wheel_radius_m: Annotated[float | None, typer.Option(help="Wheel radius to convert speed_rpm to m/s.")] = None,
    column: ColumnOpt = None,
    pole_pairs: PolePairsOpt = None,
    max_rms: Annotated[float | None, typer.Option(help="Exit 1 when the RMS speed error (m/s) is above this.")] = None,
    inverse_speed_mps: Annotated[float | None, typer.Option("--inverse", help="Print the voltage to command for this speed (m/s) and exit.")] = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.data.tables import parse_column_options
        from ecobench.steps.calibrate_throttle import ThrottleInputs, run

        inputs = ThrottleInputs(data=data, params=params, wheel_radius_m=wheel_radius_m, pole_pairs=pole_pairs,
                                columns=parse_column_options(column), max_rms=max_rms,
                                inverse_speed_mps=inverse_speed_mps, plot=plot)
        outcome = run(inputs, step_context(quiet))
        if inverse_speed_mps is not None:
            s = outcome.summary
            finish(outcome, as_json=json_out, quiet=quiet, render=lambda c: c.print(
                f"{s['speed_mps']:g} m/s -> {s['voltage_v']:.4f} V" + (" (clipped)" if s["clipped"] else "")))
            if s["clipped"]:
                info(f"note: {s['speed_mps']:g} m/s is outside the calibrated line; voltage clipped to {s['voltage_v']:.4f} V", quiet)
            return
        result = outcome.result

        def render(console):
            console.print(kv_table("Throttle calibration", [*result.values.items(), *result.quality.items()]))
            for w in result.warnings:
                console.print(f"[yellow]warning:[/] {escape(translate(w))}")
            render_checks(console, outcome)

        finish(outcome, as_json=json_out, quiet=quiet, render=render)
