"""``ecobench fit-tyre pacejka / sensitivity``: the flags of :mod:`ecobench.steps.fit_tyre_pacejka` and
:mod:`ecobench.steps.fit_tyre_sensitivity`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rich.markup import escape

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, finish, info, kv_table, render_checks,
                                 step_context, translate)

app = typer.Typer(
    help="Tyre coefficients: fit the magic formula to force-slip data (pacejka), or tune the linear "
    "coefficients of the lateral model against a reference run (sensitivity).",
    no_args_is_help=True,
)

PACEJKA_HELP = """Fit the magic formula (B, C, mu with D = mu Fz, E, camber thrust) to force-slip data (docs/method.md §6).

DATA is a CSV with slip_angle_rad (or slip_angle_deg), fy_n, fz_n and optionally camber_rad
(or camber_deg), other names mapped with --column KEY=NAME (- reads standard input), in either
sign convention (--convention, found from the data by default), or a PAC2002 / MF 5.x .tir file (its pure lateral force is sampled at 0.5-1.5 x its nominal load
and fitted). Reports B*C*D per load and the linear coefficients at the nominal load (C1 = B C D,
C2 = camber thrust x load). With --params, \\[tyre] (this axle's linear coefficients) and
\\[tyre.pacejka_<axle>] / \\[tyre.pacejka] are written; other tables are kept.

Examples:

  ecobench fit-tyre pacejka "$(ecobench datasets path tyre/force_slip_front)" --axle front --params lateral.params.toml

  ecobench fit-tyre pacejka "$(ecobench datasets path tyres/mf_185_80R14)" --tir-out fitted.tir --json
"""

SENSITIVITY_HELP = """Tune the four linear tyre coefficients by the one-at-a-time sweep of thesis §3.4 (Table 3.9).

Each REFERENCE is a CSV with time_s, vx_mps, vy_mps, yaw_rad, steer_rad, roll_rad and optionally
torque_nm, grade_rad, bank_rad, yaw_rate_radps. Each coefficient is swept over its range with the
others at their a-priori values (the \\[tyre] table of --params, default the lateral-study preset),
all simulations vectorised. Reports the Table 3.10-like minimisers, the error reduction against
the a-priori set and the yaw prediction horizon (running yaw error under 10 %). With several
references (e.g. the constant-speed and the variable-speed runs) every value's errors are averaged.

Examples:

  ecobench fit-tyre sensitivity "$(ecobench datasets path tyre/reference_variable)" --plot sweep.png

  ecobench fit-tyre sensitivity "$(ecobench datasets path tyre/reference_variable)" --params lateral.params.toml --range cf1=20000:60000:50 --update
"""


@app.command("pacejka", help=PACEJKA_HELP)
def pacejka(
    data: Annotated[Path, typer.Argument(help="Force-slip CSV or .tir file.", show_default=False)],
    axle: Annotated[str, typer.Option(help="Which axle's tyre: front or rear.")] = "front",
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write \\[tyre] into (created if missing).")] = None,
    nominal_load_n: Annotated[float | None, typer.Option(help="Load for the linear coefficients (default: static axle load from --params, else the .tir nominal load, else the median load).")] = None,
    tir_out: Annotated[Path | None, typer.Option(help="Also write the fitted tyre as a PAC2002 .tir file.")] = None,
    max_rms_fraction: Annotated[float | None, typer.Option(help="Exit 1 when the RMS force error / D is above this.")] = None,
    convention: Annotated[str, typer.Option(help="Sign convention of the data: sae (force with the slip angle), iso (ISO-W, force against it) or auto (from the slope at zero slip).")] = "auto",
    column: ColumnOpt = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.fit_tyre_pacejka import PacejkaInputs, run

        from ecobench.data.tables import parse_column_options

        inputs = PacejkaInputs(data=data, axle=axle, params=params, nominal_load_n=nominal_load_n, convention=convention,
                               columns=parse_column_options(column), tir_out=tir_out,
                               max_rms_fraction=max_rms_fraction, plot=plot)
        outcome = run(inputs, step_context(quiet))
        finish(outcome, as_json=json_out, quiet=quiet, render=lambda c: _render_pacejka(c, outcome))


def _render_pacejka(console, outcome) -> None:
    result = outcome.result
    console.print(kv_table("Magic-formula fit", [*result.values.items(), *result.quality.items()]))
    from rich.table import Table

    t = Table(title="Cornering stiffness per load", title_justify="left")
    for col in ("Fz [N]", "points", "B*C*D per-load fit [N/rad]", "B*C*D global [N/rad]"):
        t.add_column(col)
    for row in result.extra["per_load"]:
        own = row["cornering_stiffness_n_per_rad"]
        t.add_row(f"{row['fz_n']:.0f}", str(row["n_points"]), "-" if own is None else f"{own:.5g}", f"{row['cornering_stiffness_global_n_per_rad']:.5g}")
    console.print(t)
    for w in result.warnings:
        console.print(f"[yellow]warning:[/] {escape(translate(w))}")
    render_checks(console, outcome)


@app.command("sensitivity", help=SENSITIVITY_HELP)
def sensitivity(
    references: Annotated[list[Path], typer.Argument(help="Reference run CSV(s); with several, errors are averaged over them.", show_default=False)],
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set with \\[vehicle], \\[lateral] and the a-priori \\[tyre] (default: the lateral-study preset).")] = None,
    ranges: Annotated[list[str] | None, typer.Option("--range", help="NAME=MIN:MAX:STEP, replaces Table 3.9 for that coefficient (repeatable).")] = None,
    sweep: Annotated[str, typer.Option(help="Coefficients to sweep, comma-separated.")] = "cf1,cr1,cf2,cr2",
    weights: Annotated[str, typer.Option(help="Weights of the combined error, e.g. vx=1,vy=1,yaw=1.")] = "vx=1,vy=1,yaw=1",
    passes: Annotated[int, typer.Option(help="1 = the thesis's test; more = sweep again around the best set (coordinate descent).")] = 1,
    max_step_s: Annotated[float, typer.Option(help="Largest integration step (s).")] = 0.025,
    update: Annotated[bool, typer.Option("--update", help="Write the tuned coefficients to \\[tyre] of --params.")] = False,
    column: ColumnOpt = None,
    max_yaw_error_pct: Annotated[float | None, typer.Option(help="Exit 1 when the tuned yaw error (%) is above this.")] = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.fit_tyre_sensitivity import SensitivityInputs, parse_weights, run

        from ecobench.data.tables import parse_column_options

        inputs = SensitivityInputs(references=tuple(references), params=params, ranges=tuple(ranges or ()),
                                   columns=parse_column_options(column),
                                   sweep=tuple(sweep.split(",")), weights=parse_weights(weights), passes=passes,
                                   max_step_s=max_step_s, update=update, max_yaw_error_pct=max_yaw_error_pct, plot=plot)
        outcome = run(inputs, step_context(quiet))
        info(f"a-priori coefficients and vehicle from {outcome.summary['a_priori_source']}", quiet or json_out)
        finish(outcome, as_json=json_out, quiet=quiet, render=lambda c: _render_sensitivity(c, outcome))


def _render_sensitivity(console, outcome) -> None:
    result = outcome.result
    from rich.table import Table

    t = Table(title="Sensitivity test (like thesis Table 3.10)", title_justify="left")
    for col in ("Coeff", "Iteration", "Value", "A priori", "vx err %", "vy err %", "yaw err %", "combined %"):
        t.add_column(col)
    for row in result.extra["table"]:
        t.add_row(row["coefficient"], str(row["iteration"]), f"{row['value']:g}", f"{row['a_priori']:g}",
                  f"{row['vx_error_pct']:.3g}", f"{row['vy_error_pct']:.3g}", f"{row['yaw_error_pct']:.3g}", f"{row['combined_error_pct']:.3g}")
    console.print(t)
    s = Table(title="A priori versus tuned", title_justify="left")
    for col in ("set", "cf1", "cr1", "cf2", "cr2", "vx err %", "vy err %", "yaw err %", "yaw horizon s"):
        s.add_column(col)
    for label in ("a_priori", "one_at_a_time", "tuned"):
        e = result.extra[label]
        c = e["coefficients"]
        s.add_row(label, *(f"{c[k]:g}" for k in ("cf1", "cr1", "cf2", "cr2")), f"{e['vx_error_pct']:.3g}", f"{e['vy_error_pct']:.3g}",
                  f"{e['yaw_error_pct']:.3g}", f"{e['yaw_horizon_s']:.3g}")
    console.print(s)
    q = result.quality
    console.print(f"error reduction against a priori: yaw {q['yaw_error_reduction_pct']:.1f} %, vy {q['vy_error_reduction_pct']:.1f} %, "
                  f"vx {q['vx_error_reduction_pct']:.1f} %, combined {q['combined_error_reduction_pct']:.1f} %  "
                  f"({q['n_simulations']} simulations)", markup=False)
    for w in result.warnings:
        console.print(f"[yellow]warning:[/] {escape(translate(w))}")
    render_checks(console, outcome)
