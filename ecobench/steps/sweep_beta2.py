"""Step ``sweep-beta2``: the open-loop energy coefficient versus beta2 per cycle part (thesis
Table 5.5, Figures 4.12-4.15), the xi(beta2) curves the energy loop uses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.checks import holds
from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_target, output_field,
                                 require_finite, write_figure, write_text)

COMMAND = "sweep-beta2"
#: the most beta2 values one sweep may hold (each is an open-loop run per cycle part)
MAX_BETA2_VALUES = 200


@dataclass
class SweepInputs:
    """Inputs of :func:`run`. ``beta2`` is ``START:STOP:STEP`` or a comma list (:mod:`ecobench.ranges`),
    or a sequence of values; ``cycles`` and ``parts`` are comma lists or sequences."""

    params: Path | None = None
    cycles: str | tuple[str, ...] = "wltc-class-1"
    beta2: str | tuple[float, ...] = "0:2:0.5"
    parts: str | tuple[str, ...] = "urban,rural"
    soc: float = 1.0
    distance_km: float | None = None
    workers: int = 1
    table_out: Path | None = output_field()
    plot: Path | None = output_field()


def _names(value, what: str) -> list[str]:
    items = value.split(",") if isinstance(value, str) else list(value)
    names = [str(x).strip() for x in items if str(x).strip()]
    if not names:
        raise InputError(f"`{what}` '{value}': give at least one name")
    return names


def run(inputs: SweepInputs, context: StepContext | None = None) -> StepOutcome:
    """Sweep, tabulate, check monotonicity, write what was asked."""
    from ecobench.data.cycles import load_cycle
    from ecobench.ranges import parse_values
    from ecobench.sim.beta2_sweep import PARTS, sweep_table, xi_monotone
    from ecobench.steps.run_trip import load_trip_params

    context = context or StepContext()
    if isinstance(inputs.beta2, str):
        grid = parse_values(inputs.beta2, "`beta2`", MAX_BETA2_VALUES)
    else:
        grid = sorted({float(b) for b in inputs.beta2})
        for b in grid:
            require_finite("beta2", b)
    if not grid or min(grid) < 0:
        raise InputError(f"`beta2` {inputs.beta2}: values must be >= 0")
    part_list = _names(inputs.parts, "parts")
    bad = [p for p in part_list if p not in PARTS]
    if bad:
        raise InputError(f"`parts` {','.join(part_list)}: expected a comma list of {', '.join(PARTS)}")
    require_finite("soc", inputs.soc)
    if not 0 < inputs.soc <= 1:
        raise InputError(f"`soc` {inputs.soc:g}: must be in (0, 1]")
    require_finite("distance_km", inputs.distance_km, positive=True)
    if isinstance(inputs.workers, bool) or not isinstance(inputs.workers, int) or inputs.workers < 1:
        raise InputError(f"`workers` {inputs.workers}: must be a whole number >= 1")
    check_target(inputs.table_out, "table_out", (".csv",))
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    names = _names(inputs.cycles, "cycles")
    for name in names:
        load_cycle(name)  # unknown names fail here, before any work
    pset = load_trip_params(inputs.params)
    total = len(grid) * len(part_list) * len(names)
    with context.progress_bar("beta2 sweep", total, "cells") as advance:
        table = sweep_table(pset, names, grid, parts=part_list, initial_soc=inputs.soc, distance_km=inputs.distance_km,
                            workers=inputs.workers, progress=advance)
    monotone = xi_monotone(table)
    summary = {"beta2": grid, "rows": table.to_dict(orient="records"), "xi_monotone_non_increasing": monotone}
    checks = [holds(f"xi_monotone.{key}", ok, ok, True,
                    f"xi rises with beta2 somewhere on {key} in open loop (thesis Fig. 4.10 says it never does): the "
                    "controller lost the profile at some beta2, see the rows' rms_tracking_mps")
              for key, ok in monotone.items()]
    outcome = StepOutcome(COMMAND, table, summary, checks)
    write_text(outcome, "table", inputs.table_out, lambda: table.to_csv(index=False))

    def figure():
        from ecobench.report.sweep import plot_sweep

        return plot_sweep(table)

    write_figure(outcome, "plot", inputs.plot, figure)
    return outcome
