"""``ecobench sweep-beta2``: the flags of :mod:`ecobench.steps.sweep_beta2`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, finish, render_checks, step_context

HELP = """Sweep beta2 in open loop (NMPC on the nominal plant, no noise) over drive cycles, urban and
rural parts separately: energy coefficient, mean speed, motor efficiency and expected autonomy per
cell (thesis Table 5.5, Figures 4.12-4.15) - the xi(beta2) curves the energy loop uses.

--beta2 takes START:STOP:STEP (inclusive) or a comma list.

Examples:

  ecobench sweep-beta2 --cycles wltc-class-1 --beta2 0:2:0.5

  ecobench params preset test-bench -o bench.params.toml

  ecobench sweep-beta2 --params bench.params.toml --cycles wltc-class-1,manhattan --beta2 0:2:0.25 --distance-km 10 --json
"""


def command(
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set (default: the forest-litio preset).")] = None,
    cycles: Annotated[str, typer.Option(help="Comma-separated bundled cycle names or CSV files.")] = "wltc-class-1",
    beta2: Annotated[str, typer.Option("--beta2", help="START:STOP:STEP or a comma list.")] = "0:2:0.5",
    parts: Annotated[str, typer.Option(help="Comma list of urban, rural, whole.")] = "urban,rural",
    soc: Annotated[float, typer.Option(help="Initial SoC (0, 1] for the expected autonomy.")] = 1.0,
    distance_km: Annotated[float | None, typer.Option(help="Report whether each cell reaches this distance.")] = None,
    workers: Annotated[int, typer.Option(help="Parallel worker processes (results do not depend on it).")] = 1,
    table_out: Annotated[Path | None, typer.Option(help="Write the table (CSV).")] = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.sweep_beta2 import SweepInputs, run

        inputs = SweepInputs(params=params, cycles=cycles, beta2=beta2, parts=parts, soc=soc, distance_km=distance_km,
                             workers=workers, table_out=table_out, plot=plot)
        outcome = run(inputs, step_context(quiet or json_out))

        def render(console):
            from rich.table import Table

            t = Table(title="Open-loop beta2 sweep")
            for col in ("cycle", "part", "beta2", "xi Ws/m", "mean km/h", "motor eff %", "autonomy km", "gain %"):
                t.add_column(col)
            for r in outcome.summary["rows"]:
                t.add_row(r["cycle"], r["part"], f"{r['beta2']:g}", f"{r['xi_ws_per_m']:.2f}", f"{r['mean_speed_kmh']:.1f}",
                          f"{r['motor_efficiency_pct']:.1f}", f"{r['expected_autonomy_km']:.1f}", f"{r['autonomy_gain_pct']:+.1f}")
            console.print(t)
            render_checks(console, outcome)

        finish(outcome, as_json=json_out, quiet=quiet, render=render)
