"""``ecobench run-trip``: the closed-loop NMPC eco-driving trial (SPEC §8, issue 8)."""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from ecobench.cli.common import DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, emit, kv_table, progress, require_writable
from ecobench.errors import CheckFailed, InputError

#: the documented default trip (README "main job"): the thesis's simulated motorcycle on WLTC class 1
DEFAULT_PRESET = "forest-litio"
DEFAULT_CYCLE = "wltc-class-1"
DEFAULT_SOC = 0.2
DEFAULT_DISTANCE_KM = 45.0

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

  ecobench run-trip --params bike.params.toml --cycle wltc-class-1 --soc 0.5 --distance-km 35

  ecobench run-trip --cycle wltc-class-1:urban --driven-cycle wltc-class-2:urban --route vail-to-golden --trace-out trip.csv --plot trip.png

  ecobench run-trip --beta2 2 --no-noise --json --check-error-pct 1.5

Monte Carlo trials (each trial draws its noise, the cycle driven, the estimator-window phase,
the ambient temperature and the parameters from their stored uncertainty, all from --seed):

  ecobench run-trip --trials 1000 --seed 1 --distance-km 20 --results-out trials.parquet

  ecobench run-trip --trials 200 --seed 1 --driven-cycles "wltc-class-1:0.8,wltc-class-2:urban:0.2" --ambient-range-c 15:35 --results-out trials.csv
"""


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


def _distance_from_estimate(pset, config, beta2_text: str, fraction: float):
    """The config with its required distance set from the estimator (``--distance-of-estimate``)."""
    from dataclasses import replace

    from ecobench.params.schema import controller_section
    from ecobench.sim.trip import check_config, estimated_distance_km

    check_config(config)
    if beta2_text.strip().lower() == "max":
        b = controller_section(pset).beta2_max
    else:
        try:
            b = float(beta2_text)
        except ValueError:
            raise InputError(f"--distance-of-estimate '{beta2_text}': expected a beta2 value or 'max'") from None
    return replace(config, distance_km=estimated_distance_km(pset, config, b, fraction))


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
    run_to_empty: Annotated[bool, typer.Option("--run-to-empty", help="Keep driving after a surplus is certain.")] = False,
    check_error_pct: Annotated[float | None, typer.Option(help="Exit 1 unless |distance error| <= this (%).")] = None,
    trace_out: Annotated[Path | None, typer.Option(help="Write the per-step trace (CSV).")] = None,
    plot: PlotOpt = None,
    trials: Annotated[int | None, typer.Option(help="Run this many Monte Carlo trials instead of one trip.")] = None,
    workers: Annotated[int | None, typer.Option(help="Local worker processes for --trials.")] = None,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address for --trials (tcp://host:8786).")] = None,
    results_out: Annotated[Path | None, typer.Option(help="Stream the trials' rows to this CSV/Parquet file.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the trials in --results-out.")] = False,
    driven_cycles: Annotated[str | None, typer.Option(help="With --trials: the cycle each trial drives, drawn from NAME:WEIGHT,NAME:WEIGHT (e.g. 'wltc-class-1:0.8,wltc-class-2:urban:0.2'; default: --driven-cycle or --cycle).")] = None,
    ambient_range_c: Annotated[str | None, typer.Option(help="With --trials: the initial/ambient temperature, uniform in LOW:HIGH C (default: --ambient-c or 25 C, +-5 C).")] = None,
    phase_max_s: Annotated[float | None, typer.Option(help="With --trials: the estimator-window phase (start offset in the cycle) is uniform in [0, this] s (default 100).")] = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.sim.trip import TripConfig

        pset = _load(params)
        for path, what in ((trace_out, "trace"), (plot, "plot"), (results_out, "results")):
            require_writable(path, what)
        if check_error_pct is not None and check_error_pct <= 0:
            raise InputError(f"--check-error-pct {check_error_pct:g}: must be > 0")
        config = TripConfig(cycle=cycle, driven_cycle=driven_cycle, initial_soc=soc, distance_km=distance_km,
                            beta2=beta2, route=route, grade_pct=grade_pct, noise=not no_noise, seed=seed,
                            ambient_c=ambient_c, tolerance_pct=tolerance_pct, run_to_empty=run_to_empty)
        if distance_of_estimate is not None:
            config = _distance_from_estimate(pset, config, distance_of_estimate, distance_fraction)
        if trials is not None:
            if trace_out is not None or check_error_pct is not None:
                raise InputError("--trace-out and --check-error-pct are for one trip; with --trials use --results-out")
            spec = _trial_spec(driven_cycle, driven_cycles, ambient_c, ambient_range_c, phase_max_s)
            _trials(pset, config, trials, seed, workers, scheduler, results_out, resume, plot, json_out, quiet, spec)
            return
        trial_only = {"--workers": workers, "--scheduler": scheduler, "--results-out": results_out, "--resume": resume,
                      "--driven-cycles": driven_cycles, "--ambient-range-c": ambient_range_c, "--phase-max-s": phase_max_s}
        given = [name for name, value in trial_only.items() if value not in (None, False)]
        if given:
            raise InputError(f"{', '.join(given)}: only go with --trials N (Monte Carlo trials), not with one trip")
        result = _run(pset, config, quiet or json_out)
        summary = result.summary()
        if trace_out is not None:
            from ecobench.data.files import atomic_write

            atomic_write(trace_out, lambda p: result.trace.to_csv(p, index=False))
            summary["trace_file"] = str(trace_out)
        if plot is not None:
            result.plot(plot)
            summary["plot_file"] = str(plot)
        emit(summary, as_json=json_out, quiet=quiet, render=lambda console: render_summary(console, summary))
        if check_error_pct is not None and abs(summary["distance_error_pct"]) > check_error_pct:
            raise CheckFailed(f"distance error {summary['distance_error_pct']:+.2f} % is outside --check-error-pct "
                              f"{check_error_pct:g} % ({summary['obtained_km']:.2f} km obtained, {summary['required_km']:.2f} km required)")


def _load(params: Path | None):
    if params is None:
        from ecobench.params.presets import load_preset

        return load_preset(DEFAULT_PRESET)
    from ecobench.params.io import load_params

    return load_params(params)


def _run(pset, config, quiet: bool):
    from ecobench.sim.trip import run_trip

    with _native_stdout_to_stderr(), progress("trip", config.distance_km, quiet, unit="km") as advance:
        return run_trip(pset, config, progress=advance)


def _trial_spec(driven_cycle, driven_cycles, ambient_c, ambient_range_c, phase_max_s):
    """The :class:`~ecobench.sim.trials.TrialSpec` of the --trials options."""
    from ecobench.sim.trials import TrialSpec, parse_range, parse_weighted

    if driven_cycles is not None and driven_cycle is not None:
        raise InputError("give either --driven-cycle (every trial) or --driven-cycles (drawn per trial), not both")
    if ambient_range_c is not None and ambient_c is not None:
        raise InputError("give either --ambient-c (centre of +-5 C) or --ambient-range-c LOW:HIGH, not both")
    options = {}
    if driven_cycles is not None:
        options["driven_cycles"] = parse_weighted(driven_cycles)
    if ambient_range_c is not None:
        options["ambient_c_range"] = parse_range(ambient_range_c, "--ambient-range-c")
    if phase_max_s is not None:
        options["phase_max_s"] = phase_max_s
    return TrialSpec(**options)


def _trials(pset, config, trials, seed, workers, scheduler, results_out, resume, plot, json_out, quiet, spec=None) -> None:
    from ecobench.sim.trials import run_trip_trials

    with _native_stdout_to_stderr(), progress("trials", trials, quiet or json_out, unit="trials") as advance:
        result = run_trip_trials(pset, config, trials=trials, seed=seed, workers=workers, scheduler=scheduler,
                                 results_path=results_out, resume=resume, progress=advance, spec=spec)
    summary = result.summary()
    if plot is not None:
        result.plot(plot)
        summary["plot_file"] = str(plot)
    emit(summary, as_json=json_out, quiet=quiet, render=lambda console: console.print(result.report(), markup=False))


# ------------------------------------------------------------------------------------------------
# The readable view
# ------------------------------------------------------------------------------------------------

def render_summary(console, s: dict) -> None:
    """Rich tables of a trip summary: outcome, energy by component, energy loop, styles, NMPC."""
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
    for key in ("trace_file", "plot_file"):
        if key in s:
            console.print(f"wrote {s[key]}", markup=False)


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
