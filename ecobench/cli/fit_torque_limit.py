"""``ecobench fit-torque-limit``: the flags of :mod:`ecobench.steps.fit_torque_limit`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rich.markup import escape

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, PolePairsOpt, QuietOpt, cli_errors, finish, kv_table, render_checks,
                                 step_context, translate)

HELP = """Fit the torque-speed limit lines from a rotor-blocking bench log (docs/method.md §4, Table 5.2).

LOG is a CSV time series with time_s, a wheel speed (speed_mps, speed_kmh, or speed_rpm with
--wheel-radius-m) and the brake load as torque_nm, or as brake_current_a with the brake model
torque = --torque-per-amp * current + --friction-nm. A file without time_s is read as
already-reduced steady points (optional speed_sd_mps, torque_sd_nm, n_samples columns).

Steady segments (load held, speed settled) are found and reduced to one point each; the upper
envelope T(v) = min(T_max, max(0, max_i(m_i v + b_i))) is fitted with --lines K lines, or with K
chosen by --criterion. Lines are ordered by speed (line 1 at the lowest speeds). The report gives
breakpoints, the zero-torque speed and residuals, and warns when the rotor went below 30% of the
maximum speed (the test's safety rule). With --power-max-w and the three mean efficiencies the
constant-power limit of eq. 4.6 (a shaft torque) is compared and the speeds where it is
optimistic are reported. With --params the torque_limit table is written (others are kept).

Examples:

  ecobench fit-torque-limit "$(ecobench datasets path bench/rotor_blocking)" --torque-max-nm 98 --params bench.params.toml

  ecobench fit-torque-limit "$(ecobench datasets path bench/rotor_blocking)" --lines 4 --torque-max-nm 98 --power-max-w 1200 --eta-bat 0.95 --eta-inv 0.98 --eta-mot 0.85 --wheel-radius-m 0.29 --plot tl.png
"""


def command(
    log: Annotated[Path, typer.Argument(help="Rotor-blocking log CSV (time series), or steady points (no time_s).", show_default=False)],
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write \\[torque_limit] into (created if missing).")] = None,
    lines: Annotated[str, typer.Option("--lines", help="Number of lines K, or 'auto' (chosen by --criterion).")] = "auto",
    criterion: Annotated[str, typer.Option(help="Information criterion for --lines auto: bic or aic (AICc).")] = "bic",
    torque_max_nm: Annotated[float | None, typer.Option(help="Motor maximum torque T_max (default from --params).")] = None,
    speed_max_mps: Annotated[float | None, typer.Option(help="Maximum speed for the 30% safety rule (default: fitted zero-torque speed).")] = None,
    wheel_radius_m: Annotated[float | None, typer.Option(help="Wheel radius: converts speed_rpm and the eq. 4.6 curve (default from --params \\[vehicle]).")] = None,
    torque_per_amp: Annotated[float | None, typer.Option(help="Brake model: Nm per A of brake_current_a.")] = None,
    friction_nm: Annotated[float, typer.Option(help="Brake model: friction torque added to the current term.")] = 0.0,
    window_s: Annotated[float, typer.Option(help="Steady detection: window over which speed and load must not drift.")] = 2.0,
    min_duration_s: Annotated[float, typer.Option(help="Steady detection: shortest steady segment kept.")] = 3.0,
    power_max_w: Annotated[float | None, typer.Option(help="Compare with eq. 4.6 for this maximum power (W).")] = None,
    eta_bat: Annotated[float | None, typer.Option(help="Mean battery efficiency for eq. 4.6 (fraction).")] = None,
    eta_inv: Annotated[float | None, typer.Option(help="Mean inverter efficiency for eq. 4.6 (fraction).")] = None,
    eta_mot: Annotated[float | None, typer.Option(help="Mean motor efficiency for eq. 4.6 (fraction).")] = None,
    column: ColumnOpt = None,
    pole_pairs: PolePairsOpt = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.fit_torque_limit import TorqueLimitInputs, run

        values = dict(locals())
        from ecobench.data.tables import parse_column_options

        inputs = TorqueLimitInputs(**{k: values[k] for k in INPUTS}, columns=parse_column_options(column))
        outcome = run(inputs, step_context(quiet))
        finish(outcome, as_json=json_out, quiet=quiet, render=lambda console: _render(console, outcome))


INPUTS = ("log", "params", "lines", "criterion", "torque_max_nm", "speed_max_mps", "wheel_radius_m", "torque_per_amp",
          "friction_nm", "window_s", "min_duration_s", "power_max_w", "eta_bat", "eta_inv", "eta_mot", "plot", "pole_pairs")


def _render(console, outcome) -> None:
    result = outcome.result
    q = result.quality
    rows = [("input", result.extra["input"]), ("steady points", q["n_points"])]
    if "n_segments" in q:
        rows += [("transient samples dropped", q["n_transient_samples"]), ("short segments dropped", q["n_segments_dropped_short"])]
    rows += [("lines", f"{q['n_lines']} ({q['n_lines_chosen_by']})"), ("T_max [Nm]", result.extra["torque_max_nm"])]
    for row in result.extra["lines"]:
        span = "never active" if row["start_mps"] is None else f"{row['start_mps']:.3f}-{row['end_mps']:.3f} m/s"
        rows.append((f"line {row['line']}", f"T = {row['slope_nm_per_mps']:.3f} v + {row['intercept_nm']:.3f}  ({span}, {row['n_points']} pts)"))
    rows += [("breakpoints [m/s]", ", ".join(f"{x:.3f}" for x in result.extra["breakpoints_mps"]) or "none"),
             ("zero-torque speed [m/s]", result.values["zero_torque_speed_mps"]),
             ("RMS error [Nm]", q["rms_error_nm"]), ("max |error| [Nm]", q["max_abs_error_nm"])]
    cmp = result.extra.get("power_limit_comparison")
    if cmp is not None:
        ranges = ", ".join(f"{a:.2f}-{b:.2f}" for a, b in cmp["optimistic_ranges_mps"]) or "none"
        rows += [("eq. 4.6 optimistic at [m/s]", f"{ranges} (and beyond {cmp['optimistic_beyond_mps']:.2f})"),
                 ("eq. 4.6 max excess [Nm]", cmp["max_excess_nm"])]
    console.print(kv_table("Torque-speed limit", rows))
    for w in result.warnings:
        console.print(f"[yellow]warning:[/] {escape(translate(w))}")
    render_checks(console, outcome)
