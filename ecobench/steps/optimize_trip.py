"""Step ``optimize-trip``: one pass of a cycle optimised at once in open loop (IPOPT through CasADi)
under one of the thesis's cost functions J0-J4 (thesis §4.3.4-4.3.5, Table 4.6) or ecobench's
``losses`` cost (tracking against the energy drawn, the shipped NMPC's form: docs/method.md §9)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.checks import holds
from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_target, output_field,
                                 require_finite, write_figure, write_text)

COMMAND = "optimize-trip"
#: the largest cost weight accepted (the terms are of order one; far larger weights overflow IPOPT)
MAX_WEIGHT = 1e6
#: the energy weight of the ``losses`` cost when none is given: +19.5 % autonomy over J0 at 1.27x its
#: travel time on the Manhattan cycle (1.0: +27 % at 1.43x; docs/method.md §9)
DEFAULT_Q1 = {"losses": 0.5}


@dataclass
class OptimizeInputs:
    """Inputs of :func:`run`."""

    params: Path | None = None
    cycle: str = "wltc-class-1"
    cost: str = "J3"
    q1: float | None = None   # default: DEFAULT_Q1 of the cost (1.0 for J0-J4)
    q2: float = 1.0
    q3: float = 1e-3
    soc: float = 1.0
    grade_pct: float = 0.0
    trace_out: Path | None = output_field()
    plot: Path | None = output_field()


def run(inputs: OptimizeInputs, context: StepContext | None = None) -> StepOutcome:
    """Optimise, drive the optimum through the plant, report (see the module docstring)."""
    from ecobench.sim.optimize import COSTS, CostWeights, optimize_trip
    from ecobench.steps.run_trip import load_trip_params

    if inputs.cost not in COSTS:
        raise InputError(f"`cost` {inputs.cost}: expected one of {', '.join(COSTS)}")
    for name in ("q1", "q2", "q3"):
        require_finite(name, getattr(inputs, name), non_negative=True)
        value = getattr(inputs, name)
        if value is not None and value > MAX_WEIGHT:
            raise InputError(f"`{name}` {value:g}: a cost weight above {MAX_WEIGHT:g} only overflows the solver")
    q1 = DEFAULT_Q1.get(inputs.cost, 1.0) if inputs.q1 is None else inputs.q1
    require_finite("soc", inputs.soc)
    require_finite("grade_pct", inputs.grade_pct)
    if not 0 < inputs.soc <= 1:
        raise InputError(f"`soc` {inputs.soc:g}: must be in (0, 1]")
    check_target(inputs.trace_out, "trace_out", (".csv",))
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    pset = load_trip_params(inputs.params)
    context = context or StepContext()
    with context.progress_bar(f"optimising {inputs.cycle} under {inputs.cost} with IPOPT", None):
        result = optimize_trip(pset, inputs.cycle, inputs.cost, weights=CostWeights(q1, inputs.q2, inputs.q3),
                               initial_soc=inputs.soc, grade_pct=inputs.grade_pct)
    summary = result.summary()
    status = str(summary["solver"]["status"])
    solved = summary["solver"].get("success", status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"))
    checks = [holds("ipopt_solved", bool(solved), status, "Solve_Succeeded",
                    f"IPOPT ended with '{status}': the trace is not an optimum; try another cost weight or cycle")]
    outcome = StepOutcome(COMMAND, result, summary, checks)
    write_text(outcome, "trace", inputs.trace_out, lambda: result.trace.to_csv(index=False))

    def figure():
        from ecobench.report.optimize import plot_optimum

        return plot_optimum(result)

    write_figure(outcome, "plot", inputs.plot, figure)
    return outcome
