"""``ecobench optimize-trip``: the flags of :mod:`ecobench.steps.optimize_trip`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, finish, kv_table, render_checks, step_context

HELP = """Optimise one pass of a drive cycle at once (open loop, IPOPT through CasADi) under one of
the thesis's cost functions J0-J4 (Table 4.6), then drive the optimum through the full plant and
report autonomy, losses by component and travel time.

J0 tracking; J1 efficiency only; J2 efficiency + Q3 dT^2; J3 efficiency + Q2 tracking;
J4 efficiency + Q2 tracking + Q3 |dT|; losses: tracking + Q1 x (motor losses + energy drawn), the
shipped NMPC's form (not a thesis cost): the eco trip. It runs J0's pass, then searches the pace
(the share of the cycle's distance covered in its time, above 1 where the profile allows) with the
most autonomy whose travel time (Table 4.6's: the time to drive the whole autonomy) is at most
--max-time-ratio x J0's; it reports the pace, the autonomy against J0's and the time ratio, and
exits 1 when no pace meets the budget.

Examples:

  ecobench optimize-trip --cost J3 --cycle wltc-class-1

  ecobench params preset test-bench -o bench.params.toml

  ecobench optimize-trip --params bench.params.toml --cycle ece-15 --cost J0 --json

  ecobench optimize-trip --cost losses --cycle ece-15 --max-time-ratio 1.2
"""


def command(
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set (default: the forest-litio preset).")] = None,
    cycle: Annotated[str, typer.Option(help="Bundled cycle name or CSV (time_s, speed_*).")] = "wltc-class-1",
    cost: Annotated[str, typer.Option(help="Cost function: J0, J1, J2, J3, J4 (Table 4.6) or losses (an eco trip).")] = "J3",
    q1: Annotated[float | None, typer.Option(help="Weight of the efficiency reward (1.0), or of the energy term for --cost losses (2.0).")] = None,
    q2: Annotated[float, typer.Option(help="Weight of the tracking error.")] = 1.0,
    q3: Annotated[float, typer.Option(help="Weight of the torque-change penalty.")] = 1e-3,
    soc: Annotated[float, typer.Option(help="Initial state of charge (0, 1] for the autonomy figure.")] = 1.0,
    grade_pct: Annotated[float, typer.Option(help="Constant road grade (percent).")] = 0.0,
    max_time_ratio: Annotated[float, typer.Option(help="--cost losses: travel time at most this x J0's (Table 4.6's travel time).")] = 1.3,
    trace_out: Annotated[Path | None, typer.Option(help="Write the optimised trace (CSV).")] = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.optimize_trip import OptimizeInputs, run

        inputs = OptimizeInputs(params=params, cycle=cycle, cost=cost, q1=q1, q2=q2, q3=q3, soc=soc, grade_pct=grade_pct,
                                max_time_ratio=max_time_ratio, trace_out=trace_out, plot=plot)
        outcome = run(inputs, step_context(quiet))
        summary = outcome.summary

        def render(console):
            eco = summary.get("eco")
            if eco is not None and not eco["met"]:
                render_checks(console, outcome)
                return
            rows = [("cost", cost), ("cycle", summary["cycle"]), ("IPOPT status", summary["solver"]["status"]),
                    ("solve time (s)", summary["solver"]["solve_time_s"]), ("distance per pass (km)", summary["distance_km"]),
                    ("energy coefficient (Ws/m)", summary["xi_ws_per_m"]), ("autonomy (km)", summary["autonomy_km"]),
                    ("travel time (h)", summary["travel_time_h"]), ("mean motor efficiency (%)", summary["mean_motor_efficiency_pct"]),
                    ("RMS tracking error (m/s)", summary["rms_tracking_error_mps"])]
            rows += [(f"{k} losses (% of energy)", v) for k, v in summary["losses_pct_of_energy"].items()]
            if eco is not None:
                rows += [("pace share (of the cycle's distance in its time)", eco["pace_share"]),
                         ("J0 autonomy (km)", eco["j0_autonomy_km"]), ("autonomy vs J0 (%)", eco["autonomy_vs_j0_pct"]),
                         ("travel time / J0's", eco["time_ratio"]), ("budget (x J0's travel time)", eco["max_time_ratio"]),
                         ("passes (J0 not counted)", len(eco["passes"]))]
            rows += [("thesis autonomy / travel time", f"{summary['thesis']['autonomy_km']} km / {summary['thesis']['travel_time_h']} h (Table 4.6, another trip)")] if summary["thesis"]["autonomy_km"] is not None else []
            console.print(kv_table("Open-loop trip optimisation", rows))
            render_checks(console, outcome)

        finish(outcome, as_json=json_out, quiet=quiet, render=render)
