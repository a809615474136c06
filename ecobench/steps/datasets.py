"""Steps ``datasets list`` and ``datasets path``: the bundled real drive cycles and routes, the
synthetic bench logs and every other file shipped under the datasets folder, with provenance."""

from __future__ import annotations

from dataclasses import dataclass

from ecobench.errors import InputError
from ecobench.steps.base import StepContext, StepOutcome


@dataclass
class ListInputs:
    """Inputs of :func:`list_datasets` (none)."""


@dataclass
class PathInputs:
    """Inputs of :func:`dataset_file`: a dataset ``name`` (``datasets list``) or a relative path."""

    name: str


def list_datasets(inputs: ListInputs | None = None, context: StepContext | None = None) -> StepOutcome:
    """Every bundled dataset: cycles, routes, bench logs, motor maps, map pictures, tyre files."""
    from ecobench.data.cycles import bundled_files, load_cycle, load_route, registry

    reg = registry()
    rows = []
    for name, entry in sorted(reg["cycles"].items()):
        c = load_cycle(name)
        rows.append({"name": name, "type": "cycle", "kind": entry["kind"], "file": entry["file"],
                     "duration_s": c.duration_s, "distance_km": round(c.distance_m / 1000, 3),
                     "max_speed_kmh": round(float(c.speed_mps.max()) * 3.6, 1),
                     "parts": ", ".join(f"{p['name']}={p['road']}" for p in entry["parts"]),
                     "description": entry["description"], "source": entry["source"], "licence": entry["licence"]})
    for name, entry in sorted(reg["routes"].items()):
        r = load_route(name)
        rows.append({"name": name, "type": "route", "kind": entry["kind"], "file": entry["file"],
                     "distance_km": round(r.length_m / 1000, 2), "description": entry["description"],
                     "source": entry["source"], "licence": entry["licence"]})
    listed = {row["file"] for row in rows}
    rows += [row for row in bundled_files() if row["file"] not in listed]
    summary = {"datasets": rows, "stand_ins": reg.get("stand_ins", {})}
    return StepOutcome("datasets list", rows, summary)


def dataset_file(inputs: PathInputs, context: StepContext | None = None) -> StepOutcome:
    """Where a bundled dataset is on this machine (by name or by its path in the datasets folder)."""
    from ecobench.data.cycles import dataset_path

    rows = list_datasets().result
    match = next((r for r in rows if inputs.name in (r["name"], r["file"], r["file"].rsplit(".", 1)[0])), None)
    if match is None:
        raise InputError(f"unknown dataset '{inputs.name}'; see the datasets list")
    path = dataset_path(match["file"])
    return StepOutcome("datasets path", str(path), {"name": match["name"], "path": str(path)})

