"""``ecobench fit-thermal``: the flags of :mod:`ecobench.steps.fit_thermal`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, finish, kv_table, render_checks,
                                 step_context, translate)

HELP = """Fit a Foster RC network to a temperature log (docs/method.md §5, thesis §3.3).

LOG is a CSV with time_s, power_w (dissipated power held until the next row; or current_a with
--resistance-ohm), temperature_c (or several temperature_<node>_c columns, one network each) and
ambient_c (or --ambient-c). Sampling may be irregular; any power profile works. The network is
simulated exactly and R_i > 0, tau_i (ordered, distinct) fitted with standard errors; --stages auto
picks the order by BIC (or --criterion aic). Reports C_i, total R, Z_th(t) and the Cauer ladder.
With --params the table thermal.COMPONENT is written (one table thermal.COMPONENT_NODE per
node when the log has several); other tables are kept.

Examples:

  ecobench fit-thermal "$(ecobench datasets path bench/inverter_temperature)" --component inverter --params bench.params.toml

  ecobench fit-thermal "$(ecobench datasets path bench/battery_temperature)" --component battery --stages auto --validate "$(ecobench datasets path bench/battery_temperature_validation)" --plot thermal.png --json

  ecobench fit-thermal "$(ecobench datasets path bench/inverter_temperature)" --constant-power 35 --limit-c 80 --bootstrap 50 --seed 1
"""


def command(
    log: Annotated[Path, typer.Argument(metavar="LOG", help="CSV temperature log.", show_default=False)],
    component: Annotated[str | None, typer.Option("--component", "-c", help="Component name of the \\[thermal.NAME] table (battery, inverter, motor...).")] = None,
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write \\[thermal.NAME] into (created if missing).")] = None,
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
        from ecobench.steps.fit_thermal import ThermalInputs, run

        values = dict(locals())
        from ecobench.data.tables import parse_column_options

        inputs = ThermalInputs(**{k: values[k] for k in INPUTS}, stages=_stages(stages), columns=parse_column_options(column))
        outcome = run(inputs, step_context(quiet))
        finish(outcome, as_json=json_out, quiet=quiet, render=lambda console: _render(console, outcome))


INPUTS = ("log", "component", "params", "criterion", "max_stages", "node", "resistance_ohm", "ambient_c", "tau_min_s",
          "tau_max_s", "bootstrap", "seed", "validate", "constant_power", "limit_c", "duration_s", "plot")


def _stages(text: str) -> int | str:
    return int(text) if text.strip().isdigit() else text


def _render(console, outcome) -> None:
    for node, res in outcome.result.items():
        rows = [*res.values.items(), *((k, v) for k, v in res.quality.items() if k in ("stages", "rms_error_k", "max_abs_error_k", "bic", "validation_rms_error_k", "validation_max_abs_error_k"))]
        console.print(kv_table(f"Foster network, node {node}", rows))
        if res.extra.get("cauer"):
            console.print("Cauer ladder (C [J/K], R [K/W]): " + ", ".join(f"({s['capacitance_j_per_k']:.4g}, {s['resistance_k_per_w']:.4g})" for s in res.extra["cauer"]), markup=False)
        check = res.extra.get("datasheet_check")
        if check:
            console.print(f"datasheet check {check['constant_power_w']:g} W: steady {check['steady_c']:.2f} C, peak {check['peak_c']:.2f} C "
                          f"after {check['duration_s']:g} s, margin {check['peak_margin_k']:.2f} K to {check['limit_c']:g} C", markup=False)
        for w in res.warnings:
            console.print(f"[yellow]warning:[/] {escape(translate(w))}")
    render_checks(console, outcome)
