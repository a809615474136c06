"""Named, cited parameter sets.

Each preset lives in its own module whose docstring and ``sources`` tables say where every number
came from (a thesis table, a datasheet, or "assumed" with the reason). Look them up by name:

>>> from ecobench.params.presets import load_preset
>>> load_preset("forest-litio").vehicle.mass_kg
150.0
"""

from __future__ import annotations

from collections.abc import Callable

from ecobench.errors import InputError
from ecobench.params.presets import forest_litio, lateral_study, test_bench
from ecobench.params.schema import ParameterSet

_PRESETS: dict[str, tuple[Callable[[], dict], str]] = {
    "forest-litio": (forest_litio.build, forest_litio.SUMMARY),
    "test-bench": (test_bench.build, test_bench.SUMMARY),
    "lateral-study": (lateral_study.build, lateral_study.SUMMARY),
}


def preset_names() -> list[str]:
    """Names of the shipped presets."""
    return sorted(_PRESETS)


def preset_summary(name: str) -> str:
    """One-line description of a preset."""
    return _lookup(name)[1]


def _lookup(name: str) -> tuple[Callable[[], dict], str]:
    try:
        return _PRESETS[name]
    except KeyError:
        raise InputError(f"unknown preset '{name}'; known presets: {', '.join(preset_names())}") from None


def load_preset(name: str) -> ParameterSet:
    """The preset ``name`` as a validated :class:`ParameterSet`."""
    build, _ = _lookup(name)
    return ParameterSet.model_validate(build())
