"""``ecobench calibrate-throttle``: fit the throttle voltage <-> speed line (SPEC §7)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, PolePairsOpt, QuietOpt, cli_errors, emit, info, kv_table,
                                 raise_for_checks, require_writable)
from ecobench.errors import CheckFailed, InputError
from ecobench.params.io import load_params, make_provenance, update_section

HELP = """Fit the throttle voltage <-> wheel speed line from steady-state points (SPEC §7).

DATA is a CSV (or - for standard input) with columns voltage_v and speed_mps (or speed_kmh,
or speed_rpm with --wheel-radius-m, or erpm with --pole-pairs and --wheel-radius-m); other
names are mapped with --column KEY=NAME. A file with a time_s column is a time series, reduced
to its steady points first. The line is fitted robustly; the dead band (lowest voltage that moves the
motor) and the saturation voltage are found from the data. With --params the \\[throttle] table
of that parameter set is written (other tables are kept).

Examples:

  ecobench calibrate-throttle datasets/bench/throttle_sweep.csv --params bench.params.toml

  ecobench calibrate-throttle sweep.csv --max-rms 0.5 --plot throttle.png --json

  ecobench calibrate-throttle --inverse 7.5 --params bench.params.toml
"""


def command(
    data: Annotated[Path | None, typer.Argument(help="CSV of steady-state points (voltage_v, speed_*).", show_default=False)] = None,
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write \\[throttle] into (created if missing); with --inverse, the one to read.")] = None,
    wheel_radius_m: Annotated[float | None, typer.Option(help="Wheel radius to convert speed_rpm to m/s.")] = None,
    max_rms: Annotated[float | None, typer.Option(help="Exit 1 when the RMS speed error (m/s) is above this.")] = None,
    inverse: Annotated[float | None, typer.Option(help="Print the voltage to command for this speed (m/s) and exit.")] = None,
    column: ColumnOpt = None,
    pole_pairs: PolePairsOpt = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.fit.throttle import fit_throttle, throttle_section
        from ecobench.data.throttle_points import load_throttle_points
        from ecobench.fit.result import FailedEstimate

        if inverse is not None:
            _inverse(inverse, params, data, json_out, quiet)
            return
        if data is None:
            raise InputError("give a DATA file to fit (or --inverse SPEED with --params)")
        if wheel_radius_m is not None and wheel_radius_m <= 0:
            raise InputError(f"--wheel-radius-m {wheel_radius_m:g}: must be > 0")
        require_writable(plot, "plot")
        if params is not None and params.exists():
            load_params(params)  # refuse an invalid parameter set before doing any work
        from ecobench.data.tables import parse_column_options

        volts, speed = load_throttle_points(data, wheel_radius_m, pole_pairs=pole_pairs, columns=parse_column_options(column))
        result = fit_throttle(volts, speed)
        if isinstance(result, FailedEstimate):
            result.raise_for_failure(str(data))
        raise_for_checks(result)
        summary = result.summary()
        if params is not None:
            section = throttle_section(result) | {"provenance": make_provenance(input_file=data, quality=result.quality)}
            update_section(params, "throttle", section)
            summary["params_file"] = str(params)
        if plot is not None:
            from ecobench.data.files import save_figure
            from ecobench.report.throttle import plot_throttle

            save_figure(plot_throttle(volts, speed, result), plot)
            summary["plot_file"] = str(plot)

        def render(console):
            console.print(kv_table("Throttle calibration", [*result.values.items(), *result.quality.items()]))
            for w in result.warnings:
                console.print(f"[yellow]warning:[/] {w}")
            if params is not None:
                console.print(f"wrote [throttle] to {params}", markup=False)

        emit(summary, as_json=json_out, quiet=quiet, render=render)
        rms = result.quality["rms_error_mps"]
        if max_rms is not None and rms > max_rms:
            raise CheckFailed(f"RMS speed error {rms:.4g} m/s is above --max-rms {max_rms:g}")


def _inverse(speed: float, params: Path | None, data: Path | None, json_out: bool, quiet: bool) -> None:
    from ecobench.models.throttle import throttle_voltage

    if params is None:
        raise InputError("--inverse needs --params FILE with a [throttle] table")
    if data is not None:
        raise InputError("give either DATA (to fit) or --inverse (to use a fitted line), not both")
    if speed < 0:
        raise InputError(f"--inverse {speed:g}: speed must be >= 0 m/s")
    pset = load_params(params)
    pset.require("throttle")
    t = pset.throttle
    volts = float(throttle_voltage(speed, t.volts_per_mps, t.offset_v, t.dead_band_v, t.saturation_v))
    clipped = volts in (t.dead_band_v, t.saturation_v) and speed > 0
    out = {"speed_mps": speed, "voltage_v": volts, "clipped": bool(clipped)}
    emit(out, as_json=json_out, quiet=quiet, render=lambda c: c.print(f"{speed:g} m/s -> {volts:.4f} V" + (" (clipped)" if clipped else "")))
    if clipped:
        info(f"note: {speed:g} m/s is outside the calibrated line; voltage clipped to {volts:.4f} V", quiet)
