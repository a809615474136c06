"""``ecobench optimize-trip``: whole-trip open-loop optimal control with IPOPT (Table 4.6)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, emit, info, kv_table, require_writable
from ecobench.data.files import atomic_write_text
from ecobench.errors import InputError
from ecobench.params.io import load_params
from ecobench.params.presets import load_preset

HELP = """Optimise one pass of a drive cycle at once (open loop, IPOPT through CasADi) under one of
the thesis's cost functions J0-J4 (Table 4.6), then drive the optimum through the full plant and
report autonomy, losses by component and travel time.

J0 tracking; J1 efficiency only; J2 efficiency + Q3 dT^2; J3 efficiency + Q2 tracking;
J4 efficiency + Q2 tracking + Q3 |dT|.

Examples:

  ecobench optimize-trip --cost J3 --cycle wltc-class-1

  ecobench optimize-trip --params bench.params.toml --cycle ece-15 --cost J0 --json
"""


def command(
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set (default: the forest-litio preset).")] = None,
    cycle: Annotated[str, typer.Option(help="Bundled cycle name or CSV (time_s, speed_*).")] = "wltc-class-1",
    cost: Annotated[str, typer.Option(help="Cost function: J0, J1, J2, J3, J4.")] = "J3",
    q1: Annotated[float, typer.Option(help="Weight of the efficiency reward.")] = 1.0,
    q2: Annotated[float, typer.Option(help="Weight of the tracking error.")] = 1.0,
    q3: Annotated[float, typer.Option(help="Weight of the torque-change penalty.")] = 1e-3,
    soc: Annotated[float, typer.Option(help="Initial state of charge (0, 1] for the autonomy figure.")] = 1.0,
    grade_pct: Annotated[float, typer.Option(help="Constant road grade (percent).")] = 0.0,
    trace_out: Annotated[Path | None, typer.Option(help="Write the optimised trace (CSV).")] = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.sim.optimize import COSTS, CostWeights, optimize_trip

        if cost not in COSTS:
            raise InputError(f"--cost {cost}: expected one of {', '.join(COSTS)}")
        if min(q1, q2, q3) < 0:
            raise InputError("--q1/--q2/--q3 must be >= 0")
        require_writable(trace_out, "trace")
        require_writable(plot, "plot")
        pset = load_params(params) if params is not None else load_preset("forest-litio")
        info(f"optimising {cycle} under {cost} with IPOPT ...", quiet or json_out)
        result = optimize_trip(pset, cycle, cost, weights=CostWeights(q1, q2, q3), initial_soc=soc, grade_pct=grade_pct)
        summary = result.summary()
        if trace_out is not None:
            atomic_write_text(trace_out, result.trace.to_csv(index=False))
            summary["trace_file"] = str(trace_out)
        if plot is not None:
            from ecobench.data.files import save_figure
            from ecobench.report.optimize import plot_optimum

            save_figure(plot_optimum(result), plot)
            summary["plot_file"] = str(plot)

        def render(console):
            rows = [("cost", cost), ("cycle", summary["cycle"]), ("IPOPT status", summary["solver"]["status"]),
                    ("solve time (s)", summary["solver"]["solve_time_s"]), ("distance per pass (km)", summary["distance_km"]),
                    ("energy coefficient (Ws/m)", summary["xi_ws_per_m"]), ("autonomy (km)", summary["autonomy_km"]),
                    ("travel time (h)", summary["travel_time_h"]), ("mean motor efficiency (%)", summary["mean_motor_efficiency_pct"]),
                    ("RMS tracking error (m/s)", summary["rms_tracking_error_mps"])]
            rows += [(f"{k} losses (% of energy)", v) for k, v in summary["losses_pct_of_energy"].items()]
            rows += [("thesis autonomy / travel time", f"{summary['thesis']['autonomy_km']} km / {summary['thesis']['travel_time_h']} h (Table 4.6, another trip)")]
            console.print(kv_table("Open-loop trip optimisation", rows))

        emit(summary, as_json=json_out, quiet=quiet, render=render)
