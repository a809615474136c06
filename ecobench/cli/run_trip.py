"""``ecobench run-trip``: the flags of :mod:`ecobench.steps.run_trip`."""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ecobench import interrupts
from ecobench.cli.common import DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, finish, kv_table, render_checks, step_context
from ecobench.steps.run_trip import DEFAULT_CYCLE, DEFAULT_DISTANCE_KM, DEFAULT_PRESET, DEFAULT_SOC

HELP = f"""Run a closed-loop NMPC eco-driving trial and say whether the trip can be completed.

The bike drives the cycle (repeated) under the NMPC until the usable battery energy runs out; the
obtained autonomy is compared with the required distance (completed when the distance error is
within --tolerance-pct, 1.5 % by default). Without --beta2 the energy loop picks beta2 every
1000 s from the xi(beta2) curve of the estimated profile (open-loop runs, cached) and the
driving-style estimator follows the rider. Seeded actuator and speed-sensor noise is on unless
--no-noise.

With no options it runs the documented default: the {DEFAULT_PRESET} preset on {DEFAULT_CYCLE},
SoC {DEFAULT_SOC:g}, {DEFAULT_DISTANCE_KM:g} km required.

Examples:

  ecobench run-trip

  ecobench params preset forest-litio -o bike.params.toml

  ecobench run-trip --params bike.params.toml --cycle wltc-class-1 --soc 0.3 --distance-km 15

  ecobench run-trip --cycle wltc-class-1:urban --driven-cycle wltc-class-2:urban --route vail-to-golden --distance-km 10 --trace-out trip.csv --plot trip.png

  ecobench run-trip --beta2 2 --no-noise --json --check-reach

Monte Carlo trials (each trial draws its noise, the cycle driven, the estimator-window phase,
the ambient temperature and the parameters from their stored uncertainty, all from --seed):

  ecobench run-trip --trials 20 --seed 1 --distance-km 20 --workers 2 --results-out trials.parquet

  ecobench run-trip --trials 10 --seed 1 --driven-cycles "wltc-class-1:0.8,wltc-class-2:urban:0.2" --ambient-range-c 15:35 --results-out trials.csv
"""


def command(
    params: Annotated[Path | None, typer.Option("--params", "-p", help=f"Parameter-set TOML file (default: the {DEFAULT_PRESET} preset).")] = None,
    cycle: Annotated[str, typer.Option(help="Estimated/intended drive cycle (bundled name or CSV).")] = DEFAULT_CYCLE,
    soc: Annotated[float, typer.Option(help="Initial state of charge, in (0, 1].")] = DEFAULT_SOC,
    distance_km: Annotated[float, typer.Option(help="Required trip distance (km).")] = DEFAULT_DISTANCE_KM,
    distance_of_estimate: Annotated[str | None, typer.Option(help="Instead of --distance-km: require --distance-fraction of the estimator's expected autonomy at this beta2 ('max' for beta2_max), the thesis's Table 4.10 / 5.6 protocol.")] = None,
    distance_fraction: Annotated[float, typer.Option(help="Fraction of the estimate used with --distance-of-estimate (0.9 for the max-beta2 row).")] = 1.0,
    beta2: Annotated[float | None, typer.Option(help="Fixed efficiency weight (energy loop off).")] = None,
    driven_cycle: Annotated[str | None, typer.Option(help="The cycle the rider actually drives (default: --cycle); NAME:urban or NAME:rural for a part.")] = None,
    route: Annotated[str | None, typer.Option(help="Route with distance and grade/elevation (bundled name or CSV); repeated when shorter.")] = None,
    grade_pct: Annotated[float, typer.Option(help="Constant road grade (%) when no route is given.")] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed of the disturbances.")] = 0,
    no_noise: Annotated[bool, typer.Option("--no-noise", help="No actuator or speed-sensor noise.")] = False,
    ambient_c: Annotated[float | None, typer.Option(help="Ambient temperature (C).")] = None,
    tolerance_pct: Annotated[float, typer.Option(help="Distance error counted as completed (%).")] = 1.5,
    strict_reference: Annotated[bool, typer.Option("--strict-reference", help="Refuse a cycle faster than the vehicle's top speed (default: cap the reference there, with a note).")] = False,
    run_to_empty: Annotated[bool, typer.Option("--run-to-empty", help="Keep driving after a surplus is certain.")] = False,
    check_error_pct: Annotated[float | None, typer.Option(help="Exit 1 unless |distance error| <= this (%).")] = None,
    check_reach: Annotated[bool, typer.Option("--check-reach", help="Exit 1 unless the obtained distance reaches the required one (energy to spare is fine).")] = False,
    trace_out: Annotated[Path | None, typer.Option(help="Write the per-step trace (.csv or .parquet, by the suffix).")] = None,
    plot: PlotOpt = None,
    trials: Annotated[int | None, typer.Option(help="Run this many Monte Carlo trials instead of one trip.")] = None,
    workers: Annotated[int | None, typer.Option(help="Local worker processes for --trials.")] = None,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address for --trials (tcp://host:8786).")] = None,
    results_out: Annotated[Path | None, typer.Option(help="Stream the trials' rows to this CSV/Parquet file.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the trials in --results-out.")] = False,
    driven_cycles: Annotated[str | None, typer.Option(help="With --trials: the cycle each trial drives, drawn from NAME:WEIGHT,NAME:WEIGHT (e.g. 'wltc-class-1:0.8,wltc-class-2:urban:0.2'; default: --driven-cycle or --cycle).")] = None,
    ambient_range_c: Annotated[str | None, typer.Option(help="With --trials: the initial/ambient temperature, uniform in LOW:HIGH C (default: --ambient-c or 25 C, +-5 C).")] = None,
    phase_max_s: Annotated[float | None, typer.Option(help="With --trials: the estimator-window phase (start offset in the cycle) is uniform in [0, this] s (default 100).")] = None,
    plant_model: Annotated[str, typer.Option(help="Plant: 'full' (efficiency map, Thevenin battery, temperatures) or 'constant-efficiency' (fixed component efficiencies, thesis Table 3.5).")] = "full",
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.run_trip import TripInputs, run

        values = dict(locals())
        inputs = TripInputs(**{k: values[k] for k in INPUTS})
        with _native_stdout_to_stderr():
            outcome = run(inputs, step_context(quiet or json_out))
        interrupts.check()   # a signal during the trip: no result is reported, even if a solver swallowed it
        if trials is not None:
            finish(outcome, as_json=json_out, quiet=quiet,
                   render=lambda console: (console.print(outcome.result.report(), markup=False), render_checks(console, outcome)))
        else:
            finish(outcome, as_json=json_out, quiet=quiet, render=lambda console: render_summary(console, outcome))


INPUTS = ("params", "cycle", "soc", "distance_km", "distance_of_estimate", "distance_fraction", "beta2", "driven_cycle",
          "route", "grade_pct", "seed", "no_noise", "ambient_c", "tolerance_pct", "run_to_empty", "strict_reference", "check_error_pct",
          "check_reach", "trace_out", "plot", "trials", "workers", "scheduler", "results_out", "resume", "driven_cycles",
          "ambient_range_c", "phase_max_s", "plant_model")


@contextmanager
def _native_stdout_to_stderr():
    """Send C-level writes to fd 1 (solver banners) to stderr, so ``--json`` stays one document."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a real file (tests): nothing to protect
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    os.dup2(sys.stderr.fileno(), fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, fd)
        os.close(saved)


# ------------------------------------------------------------------------------------------------
# The readable view
# ------------------------------------------------------------------------------------------------

def render_summary(console, outcome) -> None:
    """Rich tables of a trip summary: outcome, energy by component, energy loop, styles, NMPC."""
    s = outcome.to_json()
    colour = {"completed": "green", "short": "red", "surplus": "yellow"}[s["outcome"]]
    road = s["route"] or f"constant grade {s['grade_pct']:g} %"
    rows = [
        ("profile / driven", f"{s['cycle']} / {s['driven_cycle']}"), ("road", road),
        ("SoC start -> end", f"{s['initial_soc']:.1%} -> {s['final_soc']:.1%}"),
        ("required", f"{s['required_km']:.2f} km"),
        ("obtained autonomy", f"{s['obtained_km']:.2f} km" + (" (extrapolated)" if s["autonomy_extrapolated"] else "")),
        ("expected (estimator)", f"{s['expected_autonomy_km']:.2f} km at the start"),
        ("distance error", f"{s['distance_error_pct']:+.2f} % (tolerance {s['tolerance_pct']:g} %)"),
        ("outcome", f"[{colour}]{s['outcome']}[/]" + (f", short by {s['shortfall_km']:.2f} km" if s["outcome"] == "short" else "")),
        ("travel time", _hms(s["travel_time_s"])), ("mean speed", f"{s['mean_speed_kmh']:.1f} km/h"),
        ("RMS tracking error", f"{s['rms_tracking_mps']:.3f} m/s"),
        ("beta2", f"{s['beta2_mode']}, mean {s['beta2_mean']:.3g}"),
        ("energy coefficient xi", f"{s['xi_ws_per_m']:.2f} Ws/m"),
    ]
    console.print(kv_table("Trip", rows))
    console.print(_energy(s["energy"], s["usable_energy_wh"]))
    if s["energy_loop_history"]:
        console.print(_loop_table(s["energy_loop_history"]))
    styles = ", ".join(f"{k} {v}" for k, v in sorted(s["style_counts"].items())) or "none"
    n = s["nmpc"]
    console.print(kv_table("Estimator and controller", [
        ("style windows", styles), ("road-category fallback", "used" if s["road_fallback"] else "not needed"),
        ("NMPC solves", f"{n['steps']} (not converged {n['failures']}: a feasible plan was applied; "
                        f"fallbacks to the shifted plan {n['fallbacks']})"),
        ("solve time median / p99 / max", f"{1e3 * n['solve_time_median_s']:.2f} / {1e3 * n['solve_time_p99_s']:.2f} / "
                                          f"{1e3 * n['solve_time_max_s']:.2f} ms"),
        ("max temperature battery / inverter", f"{s['temperatures_c']['battery_max']:.1f} / {s['temperatures_c']['inverter_max']:.1f} C"),
        *([("battery loss share (energy account)", f"{acct['battery_loss_share']:.1%} of the energy drawn, referred "
                                                   f"to the xi curves' SoC {acct['soc_ref']:.0%}")]
          if (acct := s.get("energy_account")) else []),
    ]))
    for note in s["notes"]:
        console.print(f"[yellow]note:[/] {note}", highlight=False)
    render_checks(console, outcome)


def _energy(e: dict, usable_wh: float) -> Table:
    table = Table(title=f"Energy (usable at start {usable_wh:.1f} Wh)", title_justify="left")
    for col in ("", "Wh", "% of drawn"):
        table.add_column(col, justify="right" if col else "left")
    table.add_row("traction (wheel work, net)", f"{e['traction_wh']:.1f}", f"{100 * e['traction_wh'] / e['drawn_wh']:.1f}" if e["drawn_wh"] else "-")
    for name in ("motor", "inverter", "battery"):
        table.add_row(f"{name} losses", f"{e[f'{name}_loss_wh']:.1f}", f"{e[f'{name}_loss_pct']:.1f}")
    table.add_row("[bold]drawn from the battery[/]", f"{e['drawn_wh']:.1f}", "100.0")
    table.add_row("regenerated at the wheel / into the pack", f"{e['regen_wheel_wh']:.1f} / {e['regen_battery_wh']:.1f}", "")
    return table


def _loop_table(history: list[dict]) -> Table:
    table = Table(title="Energy loop (beta2 and xi)", title_justify="left")
    for col in ("time", "xi measured", "xi required", "beta2", "xi(beta2)", "profile"):
        table.add_column(col, justify="left" if col == "profile" else "right")
    for h in history:
        table.add_row(_hms(h["time_s"]), _num(h["xi_measured"]), _num(h["xi_required"]), f"{h['beta2']:.2f}",
                      _num(h["xi_estimate"]), str(h.get("profile", "")))
    return table


def _num(x) -> str:
    return "-" if x is None or x != x or x in (float("inf"), float("-inf")) else f"{x:.2f}"


def _hms(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"
