"""Every ecobench command as a library function: ``run(inputs, context) -> StepOutcome``.

The CLI (``ecobench.cli``) maps its flags to a step's inputs, calls the step, prints the outcome and
sets the exit code; a recipe (:mod:`ecobench.recipe`) calls the same steps with the inputs of its
TOML table. Python users call them directly::

    from ecobench.steps import calibrate_throttle
    outcome = calibrate_throttle.run(calibrate_throttle.ThrottleInputs(data="sweep.csv", params="bench.params.toml"))
    outcome.passed, outcome.to_json()["values"]

:data:`STEPS` maps each command name to ``(inputs class, run function)``.
"""

from __future__ import annotations

from ecobench.steps import (calibrate_throttle, datasets, fit_efficiency, fit_thermal, fit_torque_limit,
                            fit_tyre_pacejka, fit_tyre_sensitivity, optimize_trip, params, run_trip, sweep_beta2)
from ecobench.steps.base import StepContext, StepOutcome, build_inputs

#: command name -> (inputs dataclass, run function)
STEPS = {
    "calibrate-throttle": (calibrate_throttle.ThrottleInputs, calibrate_throttle.run),
    "fit-efficiency": (fit_efficiency.EfficiencyInputs, fit_efficiency.run),
    "fit-torque-limit": (fit_torque_limit.TorqueLimitInputs, fit_torque_limit.run),
    "fit-thermal": (fit_thermal.ThermalInputs, fit_thermal.run),
    "fit-tyre pacejka": (fit_tyre_pacejka.PacejkaInputs, fit_tyre_pacejka.run),
    "fit-tyre sensitivity": (fit_tyre_sensitivity.SensitivityInputs, fit_tyre_sensitivity.run),
    "run-trip": (run_trip.TripInputs, run_trip.run),
    "sweep-beta2": (sweep_beta2.SweepInputs, sweep_beta2.run),
    "optimize-trip": (optimize_trip.OptimizeInputs, optimize_trip.run),
    "params show": (params.ShowInputs, params.show),
    "params validate": (params.ShowInputs, params.validate),
    "params preset": (params.PresetInputs, params.preset),
    "datasets list": (datasets.ListInputs, datasets.list_datasets),
    "datasets path": (datasets.PathInputs, datasets.dataset_file),
}

__all__ = ["STEPS", "StepContext", "StepOutcome", "build_inputs"]
