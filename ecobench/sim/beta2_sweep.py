"""Open-loop beta2 sweeps (thesis Table 5.5, Figures 4.12-4.15): xi, mean speed and motor
efficiency per cycle part and beta2, the table behind the energy loop's curves."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import pandas as pd

from ecobench.data.cycles import load_cycle
from ecobench.params.schema import ParameterSet
from ecobench.sim.open_loop import open_loop_run
from ecobench.sim.plant import Plant


def beta2_sweep(params: ParameterSet, profile: str, grid: Sequence[float], *, initial_soc: float = 0.6,
                substep_s: float = 0.1) -> pd.DataFrame:
    """Open-loop runs of ``profile`` for each beta2: xi, distance, energy, RMS tracking error.

    The ``autonomy_km`` column is the usable energy from ``initial_soc`` divided by xi.
    """
    usable = Plant(params, initial_soc=initial_soc, substep_s=substep_s).usable_energy_ws
    rows = []
    for b in grid:
        r = open_loop_run(params, profile, float(b), initial_soc=initial_soc, substep_s=substep_s)
        rows.append({"beta2": r.beta2, "xi_ws_per_m": r.xi_ws_per_m, "distance_m": r.distance_m,
                     "energy_ws": r.energy_ws, "rms_tracking_mps": r.rms_tracking_mps,
                     "autonomy_km": usable / r.xi_ws_per_m / 1000.0})
    return pd.DataFrame(rows)


#: part labels of :func:`sweep_table`: a cycle's urban and rural parts, or the whole cycle
PARTS = ("urban", "rural", "whole")


def _sweep_cell(cells: tuple, params: ParameterSet, initial_soc: float, index: int, _seed) -> dict:
    cycle, part, beta2 = cells[index]
    profile = cycle if part == "whole" else f"{cycle}:{part}"
    run = open_loop_run(params, profile, beta2, initial_soc=initial_soc)
    return {"cycle": cycle, "part": part, "beta2": beta2, "xi_ws_per_m": run.xi_ws_per_m,
            "mean_speed_kmh": run.mean_speed_mps * 3.6, "motor_efficiency_pct": run.motor_efficiency_pct,
            "rms_tracking_mps": run.rms_tracking_mps, "distance_per_pass_km": run.distance_m / 1000.0}


def sweep_table(params: ParameterSet, cycles: Sequence[str], grid: Sequence[float], *, parts: Sequence[str] = ("urban", "rural"),
                initial_soc: float = 1.0, distance_km: float | None = None, workers: int | None = 1,
                progress: Callable[[float], None] | None = None) -> pd.DataFrame:
    """Open-loop beta2 sweep (thesis Table 5.5, Figures 4.12-4.15): one row per cycle, part and beta2.

    Columns: energy coefficient, mean speed, energy-weighted motor efficiency, RMS tracking error,
    ``expected_autonomy_km`` (usable energy from ``initial_soc`` / xi), ``autonomy_gain_pct`` against
    the first beta2 of the grid, and, with ``distance_km``, whether that distance is reached. Cells
    run in parallel through :func:`ecobench.sim.executors.map_seeded` (deterministic for any ``workers``).
    A cycle with no part of a requested road type is skipped for that part.
    """
    from functools import partial

    from ecobench.sim.executors import map_seeded

    cells = []
    for cycle in cycles:
        c = load_cycle(cycle)
        for part in parts:
            if part != "whole" and not any(p.road == part for p in c.parts):
                continue
            cells += [(cycle, part, float(b)) for b in grid]
    usable = Plant(params, initial_soc=initial_soc).usable_energy_ws
    results = map_seeded(partial(_sweep_cell, tuple(cells), params, initial_soc), len(cells), seed=0,
                         workers=workers, progress=progress)
    table = pd.DataFrame([results[i] for i in range(len(cells))])
    table["expected_autonomy_km"] = usable / table["xi_ws_per_m"] / 1000.0
    first = table.groupby(["cycle", "part"])["expected_autonomy_km"].transform("first")
    table["autonomy_gain_pct"] = 100.0 * (table["expected_autonomy_km"] / first - 1.0)
    if distance_km is not None:
        table["reaches_distance"] = table["expected_autonomy_km"] >= distance_km
    return table


def xi_monotone(table: pd.DataFrame, tol_ws_per_m: float = 1e-9) -> dict[str, bool]:
    """Per ``cycle:part``: whether xi never rises with beta2 (thesis Fig. 4.10, Table 5.5)."""
    return {f"{c}:{p}": bool((g["xi_ws_per_m"].diff().dropna() <= tol_ws_per_m).all())
            for (c, p), g in table.groupby(["cycle", "part"], sort=False)}
