"""Step ``fit-thermal``: Foster RC networks from a temperature log (docs/method.md §5, thesis §3.3).

Writes ``[thermal.COMPONENT]`` (one ``[thermal.COMPONENT_NODE]`` per node when the log has several).
With ``constant_power`` and ``limit_c`` the datasheet check of the thesis (the maximum constant
power from ambient against the datasheet's maximum temperature) is a threshold check.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ecobench.checks import THRESHOLD, Check, holds
from ecobench.errors import InputError
from ecobench.steps.base import (FIGURE_SUFFIXES, StepContext, StepOutcome, check_params_target, check_target,
                                 output_field, require_finite, write_figure, write_sections)

COMMAND = "fit-thermal"


@dataclass
class ThermalInputs:
    """Inputs of :func:`run`. ``stages`` is 1-8 or ``"auto"`` (chosen by ``criterion``)."""

    log: Path
    component: str | None = None
    params: Path | None = None
    stages: int | str = 3
    criterion: str = "bic"
    max_stages: int = 4
    node: str | None = None
    resistance_ohm: float | None = None
    columns: dict[str, str] | None = None
    ambient_c: float | None = None
    tau_min_s: float | None = None
    tau_max_s: float | None = None
    bootstrap: int = 0
    seed: int = 0
    validate: Path | None = None
    constant_power: float | None = None
    limit_c: float | None = None
    duration_s: float | None = None
    plot: Path | None = output_field()


def table_names(component: str, nodes: list[str]) -> dict[str, str]:
    """Node -> the parameter-set table it is written to."""
    if len(nodes) == 1:
        return {nodes[0]: f"thermal.{component}"}
    return {n: f"thermal.{component}_{n}" for n in nodes}


def run(inputs: ThermalInputs, context: StepContext | None = None) -> StepOutcome:
    """Fit every node of the log, check, write what was asked (see the module docstring)."""
    from ecobench.data.thermal_log import load_thermal_log
    from ecobench.fit.result import FailedEstimate
    from ecobench.fit.thermal import fit_thermal_log, thermal_section
    from ecobench.params.io import make_provenance

    context = context or StepContext()
    if inputs.params is not None and inputs.component is None:
        raise InputError("`params` needs `component` (the [thermal.NAME] table to write)")
    for name in ("resistance_ohm", "tau_min_s", "tau_max_s", "duration_s"):
        require_finite(name, getattr(inputs, name), positive=True)
    for name in ("ambient_c", "limit_c", "constant_power"):
        require_finite(name, getattr(inputs, name))
    if isinstance(inputs.seed, bool) or not isinstance(inputs.seed, int) or inputs.seed < 0:
        raise InputError(f"`seed` {inputs.seed}: must be a whole number >= 0")
    check_target(inputs.plot, "plot", FIGURE_SUFFIXES)
    check_params_target(inputs.params)
    log = load_thermal_log(inputs.log, resistance_ohm=inputs.resistance_ohm, ambient_c=inputs.ambient_c, columns=inputs.columns)
    other = (load_thermal_log(inputs.validate, resistance_ohm=inputs.resistance_ohm, ambient_c=inputs.ambient_c,
                              columns=inputs.columns)
             if inputs.validate is not None else None)
    results = fit_thermal_log(log, node=inputs.node, validation=other, constant_power_w=inputs.constant_power,
                              limit_c=inputs.limit_c, duration_s=inputs.duration_s, stages=inputs.stages,
                              criterion=inputs.criterion, max_stages=inputs.max_stages, tau_min_s=inputs.tau_min_s,
                              tau_max_s=inputs.tau_max_s, bootstrap=inputs.bootstrap, seed=inputs.seed)
    for res in results.values():
        if isinstance(res, FailedEstimate):
            res.raise_for_failure(str(inputs.log))
    single = len(results) == 1
    checks: list[Check] = []
    for node, res in results.items():
        prefix = "" if single else f"{node}."
        checks += [Check(prefix + c.name, c.value, c.limit, c.passed, c.message, c.kind) for c in res.checks]
        sheet = res.extra.get("datasheet_check")
        if sheet:
            checks.append(holds(prefix + "datasheet_peak_c", sheet["within_limit"], sheet["peak_c"], sheet["limit_c"],
                                f"node {node}: {sheet['constant_power_w']:g} W reaches {sheet['peak_c']:.2f} C, above "
                                f"`limit_c` {sheet['limit_c']:g} (margin {sheet['peak_margin_k']:.2f} K)", THRESHOLD))
    summary = next(iter(results.values())).summary() if single else {"nodes": {n: r.summary() for n, r in results.items()}}
    outcome = StepOutcome(COMMAND, results, summary, checks)

    def figure():
        from ecobench.report.thermal import plot_thermal

        return plot_thermal(log, next(iter(results.values())), other)

    write_figure(outcome, "plot", inputs.plot, figure)
    if inputs.params is not None:
        ambient = float(np.mean(log.ambient_c))
        sections = {}
        for node, table in table_names(inputs.component, list(results)).items():
            res = results[node]
            sections[table] = thermal_section(res, ambient_c=ambient, limit_c=inputs.limit_c) | {
                "provenance": make_provenance(context.provenance_command(COMMAND), input_file=inputs.log,
                                              quality=res.quality)}
        write_sections(outcome, inputs.params, sections)
    return outcome
