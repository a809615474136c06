"""Step ``optimize-trip``: one pass of a cycle optimised at once in open loop (IPOPT through CasADi)
under one of the thesis's cost functions J0-J4 (thesis §4.3.4-4.3.5, Table 4.6) or ecobench's
``losses`` cost (tracking against the energy drawn, the shipped NMPC's form: docs/method.md §9).

``losses`` is the eco trip: J0's pass, then a short search over the pace share for the most
autonomy whose travel time (Table 4.6's, the time to drive the whole autonomy) is at most
``max_time_ratio`` x J0's (:func:`ecobench.sim.optimize.eco_trip`). When no pace share meets the
budget, the ``time_ratio`` check fails and no trace or figure is written."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.checks import THRESHOLD, at_most, holds
from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_target, output_field,
                                 require_finite, write_figure, write_text)

COMMAND = "optimize-trip"
#: the largest cost weight accepted (the terms are of order one; far larger weights overflow IPOPT)
MAX_WEIGHT = 1e6
#: the energy weight of the ``losses`` cost when none is given: the eco trip's search weight, large
#: enough that the pace share sets the trade-off (docs/method.md §9)
DEFAULT_Q1 = {"losses": 2.0}
#: the eco trip's travel-time budget over J0's when none is given
DEFAULT_MAX_TIME_RATIO = 1.3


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
    max_time_ratio: float = DEFAULT_MAX_TIME_RATIO   # losses only: travel time at most this x J0's
    trace_out: Path | None = output_field()
    plot: Path | None = output_field()


def run(inputs: OptimizeInputs, context: StepContext | None = None) -> StepOutcome:
    """Optimise, drive the optimum through the plant, report (see the module docstring)."""
    from ecobench.sim.optimize import COSTS, CostWeights, eco_trip, optimize_trip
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
    require_finite("max_time_ratio", inputs.max_time_ratio)
    if inputs.max_time_ratio <= 0:
        raise InputError(f"`max_time_ratio` {inputs.max_time_ratio:g}: must be > 0 (J0's travel time is 1)")
    check_target(inputs.trace_out, "trace_out", (".csv",))
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    pset = load_trip_params(inputs.params)
    context = context or StepContext()
    weights = CostWeights(q1, inputs.q2, inputs.q3)
    if inputs.cost == "losses":
        return _eco(inputs, pset, weights, context, eco_trip)
    with context.progress_bar(f"optimising {inputs.cycle} under {inputs.cost} with IPOPT", None):
        result = optimize_trip(pset, inputs.cycle, inputs.cost, weights=weights,
                               initial_soc=inputs.soc, grade_pct=inputs.grade_pct)
    summary = result.summary()
    outcome = StepOutcome(COMMAND, result, summary, [_solved_check(summary)])
    _write(outcome, inputs, result)
    return outcome


def _solved_check(summary: dict):
    status = str(summary["solver"]["status"])
    solved = summary["solver"].get("success", status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"))
    return holds("ipopt_solved", bool(solved), status, "Solve_Succeeded",
                 f"IPOPT ended with '{status}': the trace is not an optimum; try another cost weight or cycle")


def _eco(inputs: OptimizeInputs, pset, weights, context: StepContext, eco_trip) -> StepOutcome:
    """The eco trip: the pace share with the most autonomy within the travel-time budget."""
    budget = inputs.max_time_ratio
    with context.progress_bar(f"eco trip on {inputs.cycle}: J0, then the pace within {budget:g}x its travel time", None):
        eco = eco_trip(pset, inputs.cycle, max_time_ratio=budget, weights=weights,
                       initial_soc=inputs.soc, grade_pct=inputs.grade_pct)
    summary = eco.summary()
    e = summary["eco"]
    if eco.best is None:
        lowest = e["lowest_time_ratio"]
        where = (f"the shortest was {lowest:.3f}x at pace share {e['lowest_time_ratio_pace_share']:g}"
                 if lowest is not None else "no pace share could be driven")
        if e["pace_limit"] is not None:
            where += f" (IPOPT converged at no share from {e['pace_limit']:g})"
        check = at_most("time_ratio", float("inf") if lowest is None else lowest, budget,
                        f"no eco pass on {inputs.cycle} keeps the travel time within {budget:g}x J0's: {where}; "
                        f"try a larger `max_time_ratio` or a lower `q1`", THRESHOLD)
        return StepOutcome(COMMAND, eco, summary, [check])
    checks = [_solved_check(summary),
              at_most("time_ratio", e["time_ratio"], budget,
                      f"travel time {e['time_ratio']:.3f}x J0's over the budget", THRESHOLD)]
    outcome = StepOutcome(COMMAND, eco, summary, checks)
    _write(outcome, inputs, eco.best)
    return outcome


def _write(outcome: StepOutcome, inputs: OptimizeInputs, result) -> None:
    write_text(outcome, "trace", inputs.trace_out, lambda: result.trace.to_csv(index=False))

    def figure():
        from ecobench.report.optimize import plot_optimum

        return plot_optimum(result)

    write_figure(outcome, "plot", inputs.plot, figure)
