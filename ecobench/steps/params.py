"""Steps ``params show``, ``params validate`` and ``params preset``: read, check and create
parameter-set files (docs/method.md §11)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecobench.errors import InputError
from ecobench.steps.base import StepContext, StepOutcome, check_target, output_field


@dataclass
class ShowInputs:
    """Inputs of :func:`show` and :func:`validate`."""

    file: Path


@dataclass
class PresetInputs:
    """Inputs of :func:`preset`: ``name`` of a shipped preset (``None`` or ``list_only`` lists them)."""

    name: str | None = None
    output: Path | None = output_field()
    force: bool = False
    list_only: bool = False


def show(inputs: ShowInputs, context: StepContext | None = None) -> StepOutcome:
    """The parameter set as plain tables (what the JSON document prints)."""
    from ecobench.params.io import load_params

    data = load_params(inputs.file).to_toml_dict()
    return StepOutcome("params show", data, data)


def validate(inputs: ShowInputs, context: StepContext | None = None) -> StepOutcome:
    """Check a parameter set against the schema (bad input raises with the key's path)."""
    from ecobench.params.io import load_params

    pset = load_params(inputs.file)
    sections = [k for k, v in pset.to_toml_dict().items() if k != "meta" and v]
    summary = {"file": str(inputs.file), "valid": True, "sections": sections}
    return StepOutcome("params validate", pset, summary)


def preset(inputs: PresetInputs, context: StepContext | None = None) -> StepOutcome:
    """Write a shipped preset to ``output`` (an existing file only with ``force``), or list them."""
    from ecobench.params.io import save_params
    from ecobench.params.presets import load_preset, preset_names, preset_summary

    if inputs.list_only or inputs.name is None:
        rows = {n: preset_summary(n) for n in preset_names()}
        return StepOutcome("params preset", rows, {"presets": rows})
    pset = load_preset(inputs.name)
    if inputs.output is None:
        raise InputError("give `output` (the file to write the preset to)")
    check_target(inputs.output, "output", (".toml",))
    if Path(inputs.output).exists() and not inputs.force:
        raise InputError(f"{inputs.output}: exists; use `force` to overwrite")
    save_params(pset, inputs.output)
    outcome = StepOutcome("params preset", pset, {"preset": inputs.name, "file": str(inputs.output)})
    outcome.files["params"] = Path(inputs.output)
    return outcome
