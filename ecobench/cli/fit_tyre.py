"""``ecobench fit-tyre``: magic-formula tyre fit and the linear-coefficient sensitivity sweep (SPEC §6)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import (ColumnOpt, DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, emit, info, kv_table, raise_for_checks,
                                 require_writable)
from ecobench.errors import CheckFailed, InputError
from ecobench.fit.result import FailedEstimate

app = typer.Typer(
    help="Tyre coefficients: fit the magic formula to force-slip data (pacejka), or tune the linear "
    "coefficients of the lateral model against a reference run (sensitivity).",
    no_args_is_help=True,
)

PACEJKA_HELP = """Fit the magic formula (B, C, mu with D = mu Fz, E, camber thrust) to force-slip data (SPEC §6).

DATA is a CSV with slip_angle_rad (or slip_angle_deg), fy_n, fz_n and optionally camber_rad
(or camber_deg), other names mapped with --column KEY=NAME (- reads standard input), in either
sign convention (--convention, found from the data by default), or a PAC2002 / MF 5.x .tir file (its pure lateral force is sampled at 0.5-1.5 x its nominal load
and fitted). Reports B*C*D per load and the linear coefficients at the nominal load (C1 = B C D,
C2 = camber thrust x load). With --params, \\[tyre] (this axle's linear coefficients) and
\\[tyre.pacejka_<axle>] / \\[tyre.pacejka] are written; other tables are kept.

Examples:

  ecobench fit-tyre pacejka datasets/tyre/force_slip_front.csv --axle front --params lateral.params.toml

  ecobench fit-tyre pacejka datasets/tyres/mf_185_80R14.tir --tir-out fitted.tir --json
"""

SENSITIVITY_HELP = """Tune the four linear tyre coefficients by the one-at-a-time sweep of thesis §3.4 (Table 3.9).

Each REFERENCE is a CSV with time_s, vx_mps, vy_mps, yaw_rad, steer_rad, roll_rad and optionally
torque_nm, grade_rad, bank_rad, yaw_rate_radps. Each coefficient is swept over its range with the
others at their a-priori values (the \\[tyre] table of --params, default the lateral-study preset),
all simulations vectorised. Reports the Table 3.10-like minimisers, the error reduction against
the a-priori set and the yaw prediction horizon (running yaw error under 10 %). With several
references (e.g. the constant-speed and the variable-speed runs) every value's errors are averaged.

Examples:

  ecobench fit-tyre sensitivity datasets/tyre/reference_variable.csv --plot sweep.png

  ecobench fit-tyre sensitivity ref.csv --params lateral.params.toml --range cf1=20000:60000:50 --update
"""


def _params_or_preset(params: Path | None):
    from ecobench.params.io import load_params
    from ecobench.params.presets import load_preset

    if params is not None and params.exists():
        pset = load_params(params)
        if pset.vehicle is not None and pset.lateral is not None:
            return pset, str(params)
        if pset.tyre is not None:
            base = load_preset("lateral-study")
            return base.model_copy(update={"tyre": pset.tyre}), f"{params} [tyre] with lateral-study vehicle"
        raise InputError(f"{params}: needs [vehicle] and [lateral] (or [tyre]); start from: ecobench params preset lateral-study")
    return load_preset("lateral-study"), "preset lateral-study"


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
        from ecobench.fit.magic_formula import fit_pacejka, tyre_section
        from ecobench.data.force_slip import load_force_slip
        from ecobench.params.io import load_params, make_provenance, update_section
        from ecobench.params.presets.lateral_study import A_PRIORI

        if axle not in ("front", "rear"):
            raise InputError(f"--axle {axle}: expected 'front' or 'rear'")
        if nominal_load_n is not None and nominal_load_n <= 0:
            raise InputError(f"--nominal-load-n {nominal_load_n:g}: must be > 0")
        require_writable(plot, "plot")
        require_writable(tir_out, ".tir file")
        pset = load_params(params) if params is not None and params.exists() else None
        from ecobench.data.tables import parse_column_options

        columns = parse_column_options(column)
        d, tir_load = _force_slip(data, lambda path: load_force_slip(path, columns=columns))
        nominal = nominal_load_n or _axle_load(pset, axle) or tir_load
        result = fit_pacejka(d, nominal, convention=convention)
        if isinstance(result, FailedEstimate):
            result.raise_for_failure(str(data))
        raise_for_checks(result)
        summary = result.summary()
        if params is not None:
            existing = pset.tyre.model_dump(mode="json", exclude_none=True) if pset is not None and pset.tyre else None
            section = tyre_section(result, axle, existing, A_PRIORI) | {"provenance": make_provenance(input_file=data, quality=result.quality)}
            update_section(params, "tyre", section)
            summary["params_file"] = str(params)
        if tir_out is not None:
            from ecobench.data.tir import write_tir

            v = result.values
            write_tir(tir_out, v["b"], v["c"], v["mu"], v["e"], v["camber_per_n"], v["nominal_load_n"], comment=f"fitted to {Path(data).name}")
            summary["tir_file"] = str(tir_out)
        if plot is not None:
            from ecobench.data.files import save_figure
            from ecobench.report.tyre import plot_pacejka

            save_figure(plot_pacejka(d, result), plot)
            summary["plot_file"] = str(plot)
        emit(summary, as_json=json_out, quiet=quiet, render=lambda c: _render_pacejka(c, result, params))
        frac = result.quality["rms_error_fraction_of_d"]
        if max_rms_fraction is not None and frac > max_rms_fraction:
            raise CheckFailed(f"RMS force error {frac:.4g} of D is above --max-rms-fraction {max_rms_fraction:g}")


def _force_slip(data: Path, load_csv):
    """Force-slip points from a CSV, or sampled from a .tir file (with its nominal load)."""
    if data.suffix.lower() != ".tir":
        return load_csv(data), None
    from ecobench.data.tir import force_slip_from_tir, read_tir_lateral
    from ecobench.data.force_slip import ForceSlip

    lat = read_tir_lateral(data)
    fz0 = lat.nominal_load_n
    table = force_slip_from_tir(lat, [f * fz0 for f in (0.5, 0.75, 1.0, 1.25, 1.5)], (0.0, 0.05, 0.1))
    return ForceSlip(*(table[c].to_numpy() for c in ("slip_angle_rad", "camber_rad", "fz_n", "fy_n")), where=str(data)), fz0


def _axle_load(pset, axle: str) -> float | None:
    if pset is None or pset.vehicle is None or pset.lateral is None:
        return None
    from ecobench.models.lateral import LateralVehicle

    front, rear = LateralVehicle.from_params(pset).static_loads_n()
    return front if axle == "front" else rear


def _render_pacejka(console, result, params) -> None:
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
        console.print(f"[yellow]warning:[/] {w}")
    if params is not None:
        console.print(f"wrote [tyre] to {params}", markup=False)


@app.command("sensitivity", help=SENSITIVITY_HELP)
def sensitivity(
    references: Annotated[list[Path], typer.Argument(help="Reference run CSV(s); with several, errors are averaged over them.", show_default=False)],
    params: Annotated[Path | None, typer.Option("--params", "-p", help="Parameter set with \\[vehicle], \\[lateral] and the a-priori \\[tyre] (default: the lateral-study preset).")] = None,
    range_: Annotated[list[str] | None, typer.Option("--range", help="NAME=MIN:MAX:STEP, replaces Table 3.9 for that coefficient (repeatable).")] = None,
    sweep: Annotated[str, typer.Option(help="Coefficients to sweep, comma-separated.")] = "cf1,cr1,cf2,cr2",
    weights: Annotated[str, typer.Option(help="Weights of the combined error, e.g. vx=1,vy=1,yaw=1.")] = "vx=1,vy=1,yaw=1",
    passes: Annotated[int, typer.Option(help="1 = the thesis's test; more = sweep again around the best set (coordinate descent).")] = 1,
    max_step_s: Annotated[float, typer.Option(help="Largest integration step (s).")] = 0.025,
    update: Annotated[bool, typer.Option("--update", help="Write the tuned coefficients to \\[tyre] of --params.")] = False,
    max_yaw_error_pct: Annotated[float | None, typer.Option(help="Exit 1 when the tuned yaw error (%) is above this.")] = None,
    column: ColumnOpt = None,
    plot: PlotOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.fit.tyre_sensitivity import TABLE_3_9, sensitivity_sweep, tuned_tyre_section
        from ecobench.fit.tyre_sensitivity import parse_coefficient_range as parse_range
        from ecobench.data.reference_run import load_reference
        from ecobench.models.lateral import LateralVehicle
        from ecobench.params.io import make_provenance, update_section

        if update and params is None:
            raise InputError("--update needs --params FILE to write the tuned [tyre] into")
        if passes < 1 or passes > 20:
            raise InputError(f"--passes {passes}: expected 1 to 20")
        if not 1e-4 <= max_step_s <= 1.0:
            raise InputError(f"--max-step-s {max_step_s:g}: expected 1e-4 to 1 s")
        require_writable(plot, "plot")
        grid = _grid(sweep, range_ or [], TABLE_3_9, parse_range)
        w = _weights(weights)
        pset, source = _params_or_preset(params)
        pset.require("tyre")
        from ecobench.data.tables import parse_column_options

        columns = parse_column_options(column)
        runs = [load_reference(r, columns=columns) for r in references]
        vehicle = LateralVehicle.from_params(pset)
        t = pset.tyre
        a_priori = {"cf1": t.front_cornering_n_per_rad, "cr1": t.rear_cornering_n_per_rad, "cf2": t.front_camber_n_per_rad, "cr2": t.rear_camber_n_per_rad}
        info(f"a-priori coefficients and vehicle from {source}", quiet)
        result = sensitivity_sweep(vehicle, runs if len(runs) > 1 else runs[0], a_priori, grid, weights=w, passes=passes, max_step_s=max_step_s)
        if isinstance(result, FailedEstimate):
            result.raise_for_failure(", ".join(map(str, references)))
        raise_for_checks(result)
        summary = result.summary()
        if update:
            existing = t.model_dump(mode="json", exclude_none=True)
            section = tuned_tyre_section(result, existing) | {"provenance": make_provenance(input_file=references[0], quality=_scalar(result.quality))}
            update_section(params, "tyre", section)
            summary["params_file"] = str(params)
        if plot is not None:
            from ecobench.data.files import save_figure
            from ecobench.report.tyre import plot_sensitivity

            save_figure(plot_sensitivity(result), plot)
            summary["plot_file"] = str(plot)
        emit(summary, as_json=json_out, quiet=quiet, render=lambda c: _render_sensitivity(c, result))
        yaw = result.extra["tuned"]["yaw_error_pct"]
        if max_yaw_error_pct is not None and yaw > max_yaw_error_pct:
            raise CheckFailed(f"tuned yaw error {yaw:.4g} % is above --max-yaw-error-pct {max_yaw_error_pct:g}")


def _scalar(quality: dict) -> dict:
    return {k: v for k, v in quality.items() if isinstance(v, (int, float, str, bool))}


def _grid(sweep: str, ranges: list[str], table: dict, parse_range) -> dict:
    names = [s.strip().lower() for s in sweep.split(",") if s.strip()]
    unknown = [n for n in names if n not in table]
    if unknown or not names:
        raise InputError(f"--sweep '{sweep}': expected a comma-separated subset of {', '.join(table)}")
    grid = {n: table[n] for n in names}
    for text in ranges:
        name, spec = parse_range(text)
        grid[name] = spec
    return grid


def _weights(text: str) -> dict[str, float]:
    out = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in ("vx", "vy", "yaw"):
            raise InputError(f"--weights '{text}': expected vx=W,vy=W,yaw=W")
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"--weights '{text}': '{value}' is not a number") from None
        if not out[name] >= 0:
            raise InputError(f"--weights '{text}': weights must be >= 0")
    if sum(out.values()) <= 0:
        raise InputError(f"--weights '{text}': at least one weight must be > 0")
    return out


def _render_sensitivity(console, result) -> None:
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
        console.print(f"[yellow]warning:[/] {w}")
