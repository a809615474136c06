"""``ecobench fit-thermal``: Foster RC networks from temperature logs (SPEC §5)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from ecobench.cli.common import ColumnOpt, DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, emit, kv_table, raise_for_checks, require_writable
from ecobench.errors import CheckFailed, InputError
from ecobench.fit.result import FailedEstimate
from ecobench.params.io import load_or_new, load_params, make_provenance, save_params, with_section

HELP = """Fit a Foster RC network to a temperature log (SPEC §5, thesis §3.3).

LOG is a CSV with time_s, power_w (dissipated power held until the next row; or current_a with
--resistance-ohm), temperature_c (or several temperature_<node>_c columns, one network each) and
ambient_c (or --ambient-c). Sampling may be irregular; any power profile works. The network is
simulated exactly and R_i > 0, tau_i (ordered, distinct) fitted with standard errors; --stages auto
picks the order by BIC (or --criterion aic). Reports C_i, total R, Z_th(t) and the Cauer ladder.
With --params the table thermal.COMPONENT is written (one table thermal.COMPONENT_NODE per
node when the log has several); other tables are kept.

Examples:

  ecobench fit-thermal datasets/bench/inverter_temperature.csv --component inverter --params bench.params.toml

  ecobench fit-thermal log.csv --stages auto --validate other.csv --plot thermal.png --json

  ecobench fit-thermal log.csv --constant-power 35 --limit-c 80 --bootstrap 50 --seed 1
"""


def command(
    log_file: Annotated[Path, typer.Argument(metavar="LOG", help="CSV temperature log.", show_default=False)],
    component: Annotated[str | None, typer.Option("--component", "-c", help="Component name of the [thermal.NAME] table (battery, inverter, motor...).")] = None,
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write [thermal.NAME] into (created if missing).")] = None,
    stages: Annotated[str, typer.Option(help="Number of RC stages (1-8) or 'auto'.")] = "3",
    criterion: Annotated[str, typer.Option(help="Order criterion for --stages auto: bic or aic.")] = "bic",
    max_stages: Annotated[int, typer.Option(help="Highest order tried by --stages auto.")] = 4,
    node: Annotated[str | None, typer.Option(help="Fit only this node (temperature_<node>_c; 'junction' for temperature_c).")] = None,
    resistance_ohm: Annotated[float | None, typer.Option(help="Resistance turning a current_a column into power I^2 R.")] = None,
    ambient_c: Annotated[float | None, typer.Option(help="Ambient temperature (C) when the log has no ambient_c column (wins over it).")] = None,
    tau_min_s: Annotated[float | None, typer.Option(help="Fastest time constant looked for (default half the sample interval).")] = None,
    tau_max_s: Annotated[float | None, typer.Option(help="Slowest time constant looked for (default and upper limit: the log duration).")] = None,
    bootstrap: Annotated[int, typer.Option(help="Residual-bootstrap refits for 95 % intervals (0: none).")] = 0,
    seed: Annotated[int, typer.Option(help="Seed of the bootstrap.")] = 0,
    validate: Annotated[Path | None, typer.Option(help="Another log to predict with the fitted network (RMS and max error).")] = None,
    constant_power: Annotated[float | None, typer.Option(help="Datasheet check: constant power (W) from ambient...")] = None,
    limit_c: Annotated[float | None, typer.Option(help="...against this maximum temperature (C); exit 1 when the peak exceeds it.")] = None,
    duration_s: Annotated[float | None, typer.Option(help="Duration of the datasheet check (default 10 x the slowest tau).")] = None,
    column: ColumnOpt = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.fit.thermal import fit_thermal_log
        from ecobench.data.thermal_log import load_thermal_log

        if params is not None and component is None:
            raise InputError("--params needs --component NAME (the [thermal.NAME] table to write)")
        require_writable(plot, "plot")
        if params is not None and params.exists():
            load_params(params)  # refuse an invalid parameter set before doing any work
        from ecobench.data.tables import parse_column_options

        columns = parse_column_options(column)
        log = load_thermal_log(log_file, resistance_ohm=resistance_ohm, ambient_c=ambient_c, columns=columns)
        other = (load_thermal_log(validate, resistance_ohm=resistance_ohm, ambient_c=ambient_c, columns=columns)
                 if validate is not None else None)
        results = fit_thermal_log(
            log, node=node, validation=other, constant_power_w=constant_power, limit_c=limit_c, duration_s=duration_s,
            stages=stages, criterion=criterion, max_stages=max_stages, tau_min_s=tau_min_s, tau_max_s=tau_max_s,
            bootstrap=bootstrap, seed=seed,
        )
        for res in results.values():
            if isinstance(res, FailedEstimate):
                res.raise_for_failure(str(log_file))
            raise_for_checks(res)
        single = len(results) == 1
        summary = next(iter(results.values())).summary() if single else {"nodes": {n: r.summary() for n, r in results.items()}}
        if params is not None:
            _write(params, component, results, log_file, float(np.mean(log.ambient_c)), limit_c)
            summary["params_file"] = str(params)
        if plot is not None:
            from ecobench.data.files import save_figure
            from ecobench.report.thermal import plot_thermal

            save_figure(plot_thermal(log, next(iter(results.values())), other), plot)
            summary["plot_file"] = str(plot)
        emit(summary, as_json=json_out, quiet=quiet, render=lambda console: _render(console, results, params, component))
        _check(results)


def _table_names(component: str, results: dict) -> dict[str, str]:
    if len(results) == 1:
        return {next(iter(results)): f"thermal.{component}"}
    return {n: f"thermal.{component}_{n}" for n in results}


def _write(params: Path, component: str, results: dict, log_file: Path, ambient: float, limit_c: float | None) -> None:
    from ecobench.fit.thermal import thermal_section

    pset = load_or_new(params)
    for node, table in _table_names(component, results).items():
        res = results[node]
        section = thermal_section(res, ambient_c=ambient, limit_c=limit_c) | {"provenance": make_provenance(input_file=log_file, quality=res.quality)}
        pset = with_section(pset, table, section)
    save_params(pset, params)


def _render(console, results: dict, params: Path | None, component: str | None) -> None:
    for node, res in results.items():
        rows = [*res.values.items(), *((k, v) for k, v in res.quality.items() if k in ("stages", "rms_error_k", "max_abs_error_k", "bic", "validation_rms_error_k", "validation_max_abs_error_k"))]
        console.print(kv_table(f"Foster network, node {node}", rows))
        if res.extra.get("cauer"):
            console.print("Cauer ladder (C [J/K], R [K/W]): " + ", ".join(f"({s['capacitance_j_per_k']:.4g}, {s['resistance_k_per_w']:.4g})" for s in res.extra["cauer"]), markup=False)
        check = res.extra.get("datasheet_check")
        if check:
            console.print(f"datasheet check {check['constant_power_w']:g} W: steady {check['steady_c']:.2f} C, peak {check['peak_c']:.2f} C "
                          f"after {check['duration_s']:g} s, margin {check['peak_margin_k']:.2f} K to {check['limit_c']:g} C", markup=False)
        for w in res.warnings:
            console.print(f"[yellow]warning:[/] {w}")
    if params is not None:
        names = ", ".join(f"[{t}]" for t in _table_names(component, results).values())
        console.print(f"wrote {names} to {params}", markup=False)


def _check(results: dict) -> None:
    for node, res in results.items():
        check = res.extra.get("datasheet_check")
        if check and not check["within_limit"]:
            raise CheckFailed(
                f"node {node}: {check['constant_power_w']:g} W reaches {check['peak_c']:.2f} C, above --limit-c {check['limit_c']:g} "
                f"(margin {check['peak_margin_k']:.2f} K)"
            )
