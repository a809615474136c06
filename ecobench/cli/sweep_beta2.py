"""``ecobench sweep-beta2``: the open-loop energy coefficient versus beta2 (Table 5.5)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import DebugOpt, JsonOpt, PlotOpt, QuietOpt, cli_errors, emit, progress, require_writable
from ecobench.errors import InputError

HELP = """Sweep beta2 in open loop (NMPC on the nominal plant, no noise) over drive cycles, urban and
rural parts separately: energy coefficient, mean speed, motor efficiency and expected autonomy per
cell (thesis Table 5.5, Figures 4.12-4.15) - the xi(beta2) curves the energy loop uses.

--beta2 takes START:STOP:STEP (inclusive) or a comma list.

Examples:

  ecobench sweep-beta2 --cycles wltc-class-1 --beta2 0:2:0.5

  ecobench sweep-beta2 --params bench.params.toml --cycles wltc-class-1,manhattan --beta2 0:2:0.25 --distance-km 10 --json
"""


def parse_grid(text: str) -> list[float]:
    """``"0:2:0.25"`` (inclusive) or ``"0,0.5,1"`` as a sorted list of beta2 values >= 0."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(round((stop - start) / step)) + 1
            values = [round(start + i * step, 10) for i in range(n)]
        else:
            values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--beta2 '{text}': expected START:STOP:STEP with STEP > 0 and STOP >= START, or a comma list") from None
    if not values or min(values) < 0:
        raise InputError(f"--beta2 '{text}': values must be >= 0")
    return sorted(set(values))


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
        from ecobench.data.cycles import load_cycle
        from ecobench.data.files import atomic_write_text
        from ecobench.params.io import load_params
        from ecobench.params.presets import load_preset
        from ecobench.sim.beta2_sweep import PARTS, sweep_table

        grid = parse_grid(beta2)
        part_list = [p.strip() for p in parts.split(",") if p.strip()]
        bad = [p for p in part_list if p not in PARTS]
        if bad or not part_list:
            raise InputError(f"--parts '{parts}': expected a comma list of {', '.join(PARTS)}")
        if not 0 < soc <= 1:
            raise InputError(f"--soc {soc:g}: must be in (0, 1]")
        if distance_km is not None and distance_km <= 0:
            raise InputError(f"--distance-km {distance_km:g}: must be > 0")
        if workers < 1:
            raise InputError(f"--workers {workers}: must be >= 1")
        require_writable(table_out, "table")
        require_writable(plot, "plot")
        names = [c.strip() for c in cycles.split(",") if c.strip()]
        for name in names:
            load_cycle(name)  # unknown names fail here, before any work
        pset = load_params(params) if params is not None else load_preset("forest-litio")
        total = sum(len(grid) * len(part_list) for _ in names)
        with progress("beta2 sweep", total, quiet or json_out, unit="cells") as advance:
            table = sweep_table(pset, names, grid, parts=part_list, initial_soc=soc, distance_km=distance_km,
                                workers=workers, progress=advance)
        monotone = {f"{c}:{p}": bool((g["xi_ws_per_m"].diff().dropna() <= 1e-9).all())
                    for (c, p), g in table.groupby(["cycle", "part"], sort=False)}
        result = {"beta2": grid, "rows": table.to_dict(orient="records"), "xi_monotone_non_increasing": monotone}
        if table_out is not None:
            atomic_write_text(table_out, table.to_csv(index=False))
            result["table_file"] = str(table_out)
        if plot is not None:
            from ecobench.data.files import save_figure
            from ecobench.report.sweep import plot_sweep

            save_figure(plot_sweep(table), plot)
            result["plot_file"] = str(plot)

        def render(console):
            from rich.table import Table

            t = Table(title="Open-loop beta2 sweep")
            for col in ("cycle", "part", "beta2", "xi Ws/m", "mean km/h", "motor eff %", "autonomy km", "gain %"):
                t.add_column(col)
            for r in result["rows"]:
                t.add_row(r["cycle"], r["part"], f"{r['beta2']:g}", f"{r['xi_ws_per_m']:.2f}", f"{r['mean_speed_kmh']:.1f}",
                          f"{r['motor_efficiency_pct']:.1f}", f"{r['expected_autonomy_km']:.1f}", f"{r['autonomy_gain_pct']:+.1f}")
            console.print(t)
            for key, ok in monotone.items():
                if not ok:
                    console.print(f"warning: xi is not monotone in beta2 for {key}", markup=False)

        emit(result, as_json=json_out, quiet=quiet, render=render)
