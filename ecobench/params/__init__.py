"""The parameter set: one TOML file, one table per concern, the contract between commands."""

from ecobench.params.io import load_params, save_params, update_section
from ecobench.params.presets import load_preset, preset_names
from ecobench.params.schema import ParameterSet, Provenance

__all__ = [
    "ParameterSet",
    "Provenance",
    "load_params",
    "save_params",
    "update_section",
    "load_preset",
    "preset_names",
]
