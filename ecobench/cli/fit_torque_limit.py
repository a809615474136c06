"""``ecobench fit-torque-limit``: torque-speed limit lines from a rotor-blocking log (SPEC §4)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, PolePairsOpt, QuietOpt, cli_errors, emit, kv_table,
                                 raise_for_checks, require_writable)
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate
from ecobench.params.io import load_params, make_provenance, update_section

HELP = """Fit the torque-speed limit lines from a rotor-blocking bench log (SPEC §4, Table 5.2).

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

  ecobench fit-torque-limit datasets/bench/rotor_blocking.csv --torque-max-nm 98 --params bench.params.toml

  ecobench fit-torque-limit log.csv --lines 5 --power-max-w 1200 --eta-bat 0.95 --eta-inv 0.98 --eta-mot 0.85 --wheel-radius-m 0.29 --plot tl.png
"""


def _lines_option(text: str) -> int | str:
    if text == "auto":
        return "auto"
    try:
        value = int(text)
    except ValueError:
        raise InputError(f"--lines '{text}': expected a whole number >= 1 or 'auto'") from None
    if value < 1:
        raise InputError(f"--lines {value}: expected a whole number >= 1 or 'auto'")
    return value


def _positive(name: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise InputError(f"{name} {value:g}: must be > 0")


def _from_params(params: Path | None):
    """The existing parameter set (validated before any work), or None."""
    return load_params(params) if params is not None and params.exists() else None


def _torque_max(option: float | None, pset) -> float:
    if option is not None:
        return option
    for section in (getattr(pset, "torque_limit", None), getattr(pset, "vehicle", None)):
        if section is not None and getattr(section, "torque_max_nm", None):
            return float(section.torque_max_nm)
    raise InputError("give --torque-max-nm (the motor's maximum torque), or --params with [torque_limit] or [vehicle] torque_max_nm")


def _wheel_radius(option: float | None, pset) -> float | None:
    if option is not None:
        return option
    vehicle = getattr(pset, "vehicle", None)
    return float(vehicle.wheel_radius_m) if vehicle is not None else None


def _power_limit(power_max_w, eta_bat, eta_inv, eta_mot, wheel_radius_m) -> dict | None:
    etas = {"--eta-bat": eta_bat, "--eta-inv": eta_inv, "--eta-mot": eta_mot}
    if power_max_w is None:
        given = [k for k, v in etas.items() if v is not None]
        if given:
            raise InputError(f"{', '.join(given)} given without --power-max-w (the eq. 4.6 comparison needs all four)")
        return None
    missing = [k for k, v in etas.items() if v is None]
    if missing:
        raise InputError(f"--power-max-w needs the mean efficiencies {', '.join(missing)} (fractions in (0, 1])")
    if wheel_radius_m is None:
        raise InputError("--power-max-w needs --wheel-radius-m (or --params with [vehicle] wheel_radius_m) to turn speed into rpm")
    return {"power_max_w": power_max_w, "eta_bat": eta_bat, "eta_inv": eta_inv, "eta_mot": eta_mot, "wheel_radius_m": wheel_radius_m}


def command(
    log: Annotated[Path, typer.Argument(help="Rotor-blocking log CSV (time series), or steady points (no time_s).", show_default=False)],
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set to write [torque_limit] into (created if missing).")] = None,
    lines: Annotated[str, typer.Option("--lines", help="Number of lines K, or 'auto' (chosen by --criterion).")] = "auto",
    criterion: Annotated[str, typer.Option(help="Information criterion for --lines auto: bic or aic (AICc).")] = "bic",
    torque_max_nm: Annotated[float | None, typer.Option(help="Motor maximum torque T_max (default from --params).")] = None,
    speed_max_mps: Annotated[float | None, typer.Option(help="Maximum speed for the 30% safety rule (default: fitted zero-torque speed).")] = None,
    wheel_radius_m: Annotated[float | None, typer.Option(help="Wheel radius: converts speed_rpm and the eq. 4.6 curve (default from --params [vehicle]).")] = None,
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
        from ecobench.fit.torque_limit import CRITERIA, fit_torque_limit_log, torque_limit_section
        from ecobench.data.rotor_blocking import RotorBlockingLog, load_torque_limit_input

        n_lines = _lines_option(lines)
        if criterion not in CRITERIA:
            raise InputError(f"--criterion '{criterion}': expected one of {', '.join(CRITERIA)}")
        for name, value in (("--torque-max-nm", torque_max_nm), ("--speed-max-mps", speed_max_mps), ("--wheel-radius-m", wheel_radius_m),
                            ("--torque-per-amp", torque_per_amp), ("--window-s", window_s), ("--min-duration-s", min_duration_s)):
            _positive(name, value)
        require_writable(plot, "plot")
        pset = _from_params(params)
        t_max = _torque_max(torque_max_nm, pset)
        radius = _wheel_radius(wheel_radius_m, pset)
        power = _power_limit(power_max_w, eta_bat, eta_inv, eta_mot, radius)
        from ecobench.data.tables import parse_column_options

        data = load_torque_limit_input(log, wheel_radius_m=radius, torque_per_amp=torque_per_amp, friction_nm=friction_nm,
                                       pole_pairs=pole_pairs, columns=parse_column_options(column))
        result = fit_torque_limit_log(data, torque_max_nm=t_max, n_lines=n_lines, criterion=criterion, speed_max_mps=speed_max_mps,
                                      window_s=window_s, min_duration_s=min_duration_s, power_limit=power)
        if isinstance(result, FailedEstimate):
            result.raise_for_failure(str(log))
        raise_for_checks(result)
        summary = result.summary()
        if params is not None:
            section = torque_limit_section(result) | {"provenance": make_provenance(input_file=log, quality=result.quality)}
            update_section(params, "torque_limit", section)
            summary["params_file"] = str(params)
        if plot is not None:
            from ecobench.data.files import save_figure
            from ecobench.report.torque_limit import plot_torque_limit

            save_figure(plot_torque_limit(result, data if isinstance(data, RotorBlockingLog) else None), plot)
            summary["plot_file"] = str(plot)
        emit(summary, as_json=json_out, quiet=quiet, render=lambda console: _render(console, result, params))


def _render(console, result, params: Path | None) -> None:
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
        console.print(f"[yellow]warning:[/] {w}")
    if params is not None:
        console.print(f"wrote [torque_limit] to {params}", markup=False)
