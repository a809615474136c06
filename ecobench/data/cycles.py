"""Drive cycles and routes: the bundled registry and user files.

>>> from ecobench.data.cycles import load_cycle
>>> cycle = load_cycle("wltc-class-1")
>>> round(cycle.distance_m / 1000, 2)
11.43

A cycle is a speed trace sampled in time (``time_s``, ``speed_mps``) with named parts, each marked
urban or rural (docs/method.md §8 uses the road type). A route is a grade profile over distance.
"""

from __future__ import annotations

import difflib
import os
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from ecobench.data.tables import numeric_column, pick_column, read_table, require_increasing, unit_column
from ecobench.errors import InputError

SPEED_UNITS = {"speed_mps": 1.0, "speed_kmh": 1 / 3.6, "speed_mph": 0.44704}


@dataclass(frozen=True)
class CyclePart:
    name: str
    road: str  # "urban" | "rural"
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Cycle:
    """A drive cycle: speed over time, with urban/rural parts."""

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    parts: tuple[CyclePart, ...] = field(default=())
    description: str = ""
    source: str = ""

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        return float(np.trapezoid(self.speed_mps, self.time_s))

    @property
    def mean_speed_mps(self) -> float:
        return self.distance_m / self.duration_s

    def road_at(self, t_s: np.ndarray | float) -> np.ndarray:
        """Road type ("urban"/"rural") at the given times (cycle time, wrapped for repeats)."""
        t = np.mod(np.asarray(t_s, dtype=float) - self.time_s[0], self.duration_s) + self.time_s[0]
        out = np.full(t.shape, "urban", dtype=object)
        for part in self.parts:
            out[(t >= part.start_s) & (t <= part.end_s)] = part.road
        return out

    def part(self, road: str) -> Cycle:
        """The sub-cycle made of the parts of one road type, joined end to end."""
        keep = [p for p in self.parts if p.road == road]
        if not keep:
            raise InputError(f"cycle '{self.name}' has no {road} part")
        pieces_t, pieces_v, offset = [], [], 0.0
        for p in keep:
            m = (self.time_s >= p.start_s) & (self.time_s <= p.end_s)
            t = self.time_s[m] - p.start_s + offset
            if pieces_t:  # drop the joint sample so time stays strictly increasing
                t, v = t[1:], self.speed_mps[m][1:]
            else:
                v = self.speed_mps[m]
            pieces_t.append(t)
            pieces_v.append(v)
            offset = t[-1]
        t_all, v_all = np.concatenate(pieces_t), np.concatenate(pieces_v)
        return Cycle(f"{self.name}:{road}", t_all, v_all, (CyclePart(road, road, 0.0, float(t_all[-1])),),
                     self.description, self.source)

    def resample(self, dt_s: float = 1.0) -> Cycle:
        """The cycle interpolated on a uniform time grid."""
        t = np.arange(self.time_s[0], self.time_s[-1] + 1e-9, dt_s)
        return Cycle(self.name, t, np.interp(t, self.time_s, self.speed_mps), self.parts, self.description, self.source)

    def speed_at(self, t_s: np.ndarray | float, repeat: bool = True) -> np.ndarray:
        """Reference speed at time(s) ``t_s``; the cycle repeats end to end when ``repeat``."""
        t = np.asarray(t_s, dtype=float) - self.time_s[0]
        if repeat:
            t = np.mod(t, self.duration_s)
        return np.interp(t + self.time_s[0], self.time_s, self.speed_mps)

    def scaled(self, factor: float) -> Cycle:
        """Speeds multiplied by ``factor`` (e.g. to fit a bench's speed range)."""
        return Cycle(f"{self.name}x{factor:g}", self.time_s, self.speed_mps * factor, self.parts,
                     self.description, self.source)


@dataclass(frozen=True)
class Route:
    """Road grade (percent) over distance."""

    name: str
    distance_m: np.ndarray
    grade_pct: np.ndarray
    elevation_m: np.ndarray | None = None
    description: str = ""

    @property
    def length_m(self) -> float:
        return float(self.distance_m[-1] - self.distance_m[0])

    def grade_at(self, d_m: np.ndarray | float, repeat: bool = False) -> np.ndarray:
        """Grade (percent) at distance(s); beyond the end the route repeats or holds its last value."""
        d = np.asarray(d_m, dtype=float)
        if repeat:
            d = np.mod(d - self.distance_m[0], self.length_m) + self.distance_m[0]
        return np.interp(d, self.distance_m, self.grade_pct)


def _dataset_root() -> Path:
    """The bundled ``datasets/`` folder: installed as ``ecobench.datasets``, or beside the package
    when running from a source tree that is not installed (``python -m pytest`` in a clone)."""
    source_tree = Path(__file__).resolve().parents[2] / "datasets"
    if (source_tree / "registry.toml").is_file():
        return source_tree
    return Path(str(resources.files("ecobench.datasets")))


@lru_cache(maxsize=1)
def registry() -> dict:
    """The bundled dataset registry (``datasets/registry.toml``)."""
    return tomllib.loads((_dataset_root() / "registry.toml").read_text(encoding="utf-8"))


def bench_manifest() -> dict:
    """Entries of the synthetic bench logs (``datasets/bench/manifest.toml``), empty if absent."""
    path = _dataset_root() / "bench" / "manifest.toml"
    if not path.is_file():
        return {}
    return tomllib.loads(path.read_text(encoding="utf-8")).get("bench", {})


def cycle_names() -> list[str]:
    """Names of the bundled cycles."""
    return sorted(registry()["cycles"])


def route_names() -> list[str]:
    return sorted(registry()["routes"])


def dataset_path(relative: str) -> Path:
    """Absolute path of a file inside the bundled ``datasets/`` folder."""
    return _dataset_root() / relative


def _unknown(kind: str, name: str, known: list[str]) -> InputError:
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return InputError(f"unknown {kind} '{name}'; {hint}known {kind}s: {', '.join(known)} (or give a CSV file)")


#: bundled cycles already parsed, by name: their files ship with the package, and one closed-loop
#: trial loads its cycles five times (~5 ms each); the arrays are read-only, so the one object
#: can be handed out again
_BUNDLED: dict[str, Cycle] = {}


def load_cycle(name_or_path: str | os.PathLike) -> Cycle:
    """A bundled cycle by name (``ecobench datasets list``) or a CSV file with time and speed.

    A CSV needs ``time_s`` and one of ``speed_mps``, ``speed_kmh``, ``speed_mph``; an optional
    ``road`` column (urban/rural per row) defines its parts, otherwise it is taken as urban.
    A bundled cycle is parsed once per process (its arrays are read-only).
    """
    text = str(name_or_path)
    if text in _BUNDLED:
        return _BUNDLED[text]
    entry = registry()["cycles"].get(text)
    if entry is not None:
        cycle = _cycle_from_csv(dataset_path(entry["file"]), text)
        parts = tuple(CyclePart(p["name"], p["road"], p["start_s"], p["end_s"]) for p in entry["parts"])
        for values in (cycle.time_s, cycle.speed_mps):
            values.flags.writeable = False
        _BUNDLED[text] = Cycle(text, cycle.time_s, cycle.speed_mps, parts, entry["description"], entry["source"])
        return _BUNDLED[text]
    if text.lower().endswith(".csv") or Path(text).exists():
        return _cycle_from_csv(Path(text), Path(text).stem)
    raise _unknown("cycle", text, cycle_names())


def _cycle_from_csv(path: Path, name: str) -> Cycle:
    frame = read_table(path, min_rows=2)
    t = numeric_column(frame, pick_column(frame, ["time_s"], what="time"))
    v, col = unit_column(frame, SPEED_UNITS, what="speed")
    require_increasing(t, where=str(path), column="time_s")
    if (v < 0).any():
        raise InputError(f"{path}: column '{col}' has negative speeds")
    if not (v > 0).any():
        raise InputError(f"{path}: column '{col}' is zero throughout: a drive cycle must move")
    parts: tuple[CyclePart, ...] = (CyclePart("whole", "urban", float(t[0]), float(t[-1])),)
    if "road" in frame.columns:
        road = frame["road"].astype(str).str.strip().str.lower().to_numpy()
        bad = ~np.isin(road, ["urban", "rural"])
        if bad.any():
            raise InputError(f"{path}: column 'road' row {int(np.flatnonzero(bad)[0]) + 2}: expected 'urban' or 'rural'")
        edges = np.flatnonzero(road[1:] != road[:-1]) + 1
        starts = np.r_[0, edges]
        ends = np.r_[edges, len(t) - 1]
        parts = tuple(CyclePart(f"part{i + 1}", road[s], float(t[s]), float(t[e])) for i, (s, e) in enumerate(zip(starts, ends)))
    return Cycle(name, t, v, parts, f"user cycle {path.name}", str(path))


def load_route(name_or_path: str | os.PathLike) -> Route:
    """A bundled route by name or a CSV with ``distance_m`` (or ``distance_km``) and ``grade_pct``
    (or ``grade_decimal``) or ``elevation_m`` (grade then derived)."""
    text = str(name_or_path)
    entry = registry()["routes"].get(text)
    path = dataset_path(entry["file"]) if entry else Path(text)
    if entry is None and not (text.lower().endswith(".csv") or path.exists()):
        raise _unknown("route", text, route_names())
    frame = read_table(path, min_rows=2)
    d, _ = unit_column(frame, {"distance_m": 1.0, "distance_km": 1000.0}, what="distance")
    require_increasing(d, where=str(path), column="distance")
    elev = None
    if "grade_pct" in frame.columns or "grade_decimal" in frame.columns:
        grade, _ = unit_column(frame, {"grade_pct": 1.0, "grade_decimal": 100.0}, what="grade")
    else:
        elev = numeric_column(frame, pick_column(frame, ["elevation_m", "grade_pct", "grade_decimal"], what="grade or elevation"))
        grade = np.gradient(elev, d) * 100.0
    if "elevation_m" in frame.columns and elev is None:
        elev = numeric_column(frame, "elevation_m")
    if (np.abs(grade) > 40).any():
        raise InputError(f"{path}: grades above 40 % found; is the grade in percent (grade_pct) or as a fraction (grade_decimal)?")
    return Route(path.stem if entry is None else text, d, grade, elev, entry["description"] if entry else str(path))


#: the road categories of a cycle's parts (thesis §4.4.1: the estimator's urban / rural)
ROADS = ("urban", "rural")


def split_profile(profile: str) -> tuple[str, str | None]:
    """``"wltc-class-1:rural"`` -> ``("wltc-class-1", "rural")``; a bare name -> ``(name, None)``.

    >>> split_profile("wltc-class-1:rural"), split_profile("hwfet")
    (('wltc-class-1', 'rural'), ('hwfet', None))
    """
    name, _, part = str(profile).rpartition(":")
    return (name, part) if name and part in ROADS else (str(profile), None)


def load_profile(profile: str | Cycle) -> Cycle:
    """A profile name (``"wltc-class-1"``, ``"wltc-class-1:urban"``, a CSV) as a cycle."""
    if isinstance(profile, Cycle):
        return profile
    name, road = split_profile(profile)
    cycle = load_cycle(name)
    return cycle.part(road) if road else cycle


#: folders of the datasets tree other than the registry's, with what their files are (their README says more)
DATASET_FOLDERS = {
    "bench": ("bench log", "synthetic", "synthetic test-bench logs generated from the thesis's published parameters"),
    "maps": ("map picture", "synthetic", "pictures of efficiency maps drawn from known maps"),
    "motor_maps": ("motor map", "real", "real motor/controller efficiency maps (NREL ADVISOR)"),
    "tyre": ("tyre data", "synthetic", "synthetic force-slip data and lateral reference runs"),
    "tyres": ("tyre file", "real", "magic-formula .tir tyre property files (Project Chrono, BSD-3)"),
}
DATA_SUFFIXES = (".csv", ".png", ".jpg", ".jpeg", ".tir", ".mat")


def bundled_files() -> list[dict]:
    """Every data file shipped in the datasets folder outside the registry (bench logs, motor maps,
    map pictures, tyre data), one row each: name, type, kind (real / synthetic), file, description,
    and the source (the bench manifest's generator and seed, else the folder's README)."""
    root = _dataset_root()
    manifest = {entry["file"]: (name, entry) for name, entry in bench_manifest().items()}
    rows = []
    for folder, (kind_type, kind, what) in DATASET_FOLDERS.items():
        for path in sorted((root / folder).glob("*")):
            if path.suffix.lower() not in DATA_SUFFIXES:
                continue
            notes = next((f"datasets/{folder}/{n}" for n in ("README.md", "PROVENANCE.md") if (root / folder / n).is_file()), "")
            row = {"name": f"{folder}/{path.stem}", "type": kind_type,
                   "kind": "synthetic" if "synthetic" in path.name else kind, "file": f"{folder}/{path.name}",
                   "description": what, "source": notes, "licence": notes}
            if folder == "bench" and path.name in manifest:
                name, entry = manifest[path.name]
                row.update(name=name, description=entry["description"],
                           source=f"{entry['generator']} (seed {entry['seed']})",
                           licence="synthetic, generated by ecobench (same licence as ecobench)")
            rows.append(row)
    return rows


def capped_profile(cycle: Cycle, speed_max_mps: float) -> tuple[Cycle, float]:
    """The cycle with its speed capped at ``speed_max_mps`` and the time (s) the cap holds it.

    A rider cannot ride faster than the bike: where a cycle asks for more (WMTC's 125 km/h on a
    108 km/h motorcycle) the reference is the top speed. Sample values are capped, so the linear
    interpolation between samples stays below the cap too. The cycle is returned unchanged (the
    same object) when it never exceeds the cap.

    >>> c = Cycle("ramp", np.array([0.0, 10.0, 20.0]), np.array([0.0, 40.0, 0.0]))
    >>> capped, held_s = capped_profile(c, 30.0)
    >>> capped.speed_mps.tolist(), held_s
    ([0.0, 30.0, 0.0], 5.0)
    """
    v = cycle.speed_mps
    if not (v > speed_max_mps).any():
        return cycle, 0.0
    capped = np.minimum(v, speed_max_mps)
    # time above the cap on the piecewise-linear trace: per sample interval, the share above
    a, b, dt = v[:-1] - speed_max_mps, v[1:] - speed_max_mps, np.diff(cycle.time_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.where(a * b < 0, np.maximum(a, b) / np.abs(b - a), 0.0)
    share = np.where((a >= 0) & (b >= 0) & ((a > 0) | (b > 0)), 1.0, cross)
    held_s = float(np.sum(share * dt))
    return Cycle(cycle.name, cycle.time_s, capped, cycle.parts, cycle.description, cycle.source), held_s
