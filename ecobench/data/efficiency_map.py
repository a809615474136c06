"""Motor efficiency maps from the files engineers have: tidy CSV, wide grid CSV, ADVISOR ``.mat``.

Every loader returns an :class:`EfficiencyMap`: points (speed in rpm, torque in Nm, efficiency in
percent), with NaN efficiency where the point is infeasible (outside the torque limit, a blank
grid cell). Units are converted once, here; what was *assumed* about a file (orientation, speed
unit, efficiency as a fraction) is kept in ``notes`` and what looks wrong in ``warnings``.

>>> from ecobench.synth.efficiency_map import paraboloid_map
>>> emap = map_from_samples(paraboloid_map(seed=1), source="synthetic")
>>> emap.n_feasible > 100
True

Layouts read (``detect_format`` picks one from the content; ``fmt=`` overrides it):

* ``tidy``: one row per point, columns ``speed_rpm`` or ``speed_rad_s``, ``torque_nm``,
  ``efficiency_pct`` or ``efficiency`` (fraction or percent, detected); other names by argument.
* ``grid``: one axis down the first column, the other across the header row, cells the
  efficiency; blank/NaN cells are infeasible. The corner cell names the axes, rows first
  (``torque_nm\\speed_rpm``: torque down, speed across; ``speed_rad_s``: speed down, as ADVISOR
  writes it), or ``rows="speed"|"torque"`` says it.
* ``mat``: MATLAB file in the NREL ADVISOR motor convention (``mc_map_spd`` rad/s,
  ``mc_map_trq`` Nm, ``mc_eff_map`` fraction, indexed [speed, torque]); names configurable.

ADVISOR files (``.mat``, and grids whose corner is ``speed_rad_s``) carry placeholder values at
zero speed and zero torque; those rows and columns are dropped (``drop_zero_axes``).
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ecobench.data.files import atomic_write_text
from ecobench.data.tables import is_stdin, numeric_column, pick_column, read_table, read_text, sniff_format
from ecobench.errors import InputError

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
FORMATS = ("auto", "tidy", "grid", "mat", "image")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
SPEED_UNITS = ("rpm", "rad_s")
EFFICIENCY_UNITS = ("auto", "pct", "fraction")
ADVISOR_MAT_VARS = ("mc_map_spd", "mc_map_trq", "mc_eff_map")
TIDY_SPEED = ("speed_rpm", "speed_rad_s")
TIDY_TORQUE = ("torque_nm",)
TIDY_EFFICIENCY = ("efficiency_pct", "efficiency")
_MISSING = {"", "nan", "na", "n/a", "-", "--", "none", "null"}


@dataclass
class EfficiencyMap:
    """An efficiency map as points, SI-adjacent units (rpm, Nm, percent).

    Attributes
    ----------
    speed_rpm, torque_nm, efficiency_pct
        One entry per point; ``efficiency_pct`` is NaN where the point is infeasible.
    speed_axis_rpm, torque_axis_nm
        The axes when the points form a full rectangular grid (else ``None``); the grid of
        values is :meth:`grid_pct`.
    source, format
        File (or description) and layout the map came from.
    notes, warnings
        What was assumed when reading, and what looks suspicious.
    censored
        Optional, one entry per point: -1 when the efficiency is only known to be at or below
        ``efficiency_pct``, +1 at or above it, 0 exact (points read from a picture at its colour
        bar's ends, see :mod:`ecobench.data.map_image`); ``None``: every point exact.
    """

    speed_rpm: np.ndarray
    torque_nm: np.ndarray
    efficiency_pct: np.ndarray
    source: str = ""
    format: str = "tidy"
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    speed_axis_rpm: np.ndarray | None = None
    torque_axis_nm: np.ndarray | None = None
    censored: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.speed_rpm = np.asarray(self.speed_rpm, dtype=float).ravel()
        self.torque_nm = np.asarray(self.torque_nm, dtype=float).ravel()
        self.efficiency_pct = np.asarray(self.efficiency_pct, dtype=float).ravel()
        if not (self.speed_rpm.size == self.torque_nm.size == self.efficiency_pct.size):
            raise InputError(f"{self.source}: speed, torque and efficiency have different lengths")
        if self.censored is not None:
            self.censored = np.sign(np.asarray(self.censored, dtype=float).ravel()).astype(np.int8)
            if self.censored.size != self.speed_rpm.size:
                raise InputError(f"{self.source}: censored flags and points have different lengths")
        if self.speed_axis_rpm is None:
            self.speed_axis_rpm, self.torque_axis_nm = _grid_axes(self.speed_rpm, self.torque_nm)

    @property
    def feasible(self) -> np.ndarray:
        """Mask of points with a finite efficiency."""
        return np.isfinite(self.efficiency_pct)

    @property
    def n_feasible(self) -> int:
        return int(self.feasible.sum())

    @property
    def has_generating(self) -> bool:
        """True when the map has feasible points at negative torque."""
        return bool((self.feasible & (self.torque_nm < 0)).any())

    def samples(self) -> pd.DataFrame:
        """Feasible points as a tidy frame (``speed_rpm``, ``torque_nm``, ``efficiency_pct``)."""
        m = self.feasible
        frame = pd.DataFrame({"speed_rpm": self.speed_rpm[m], "torque_nm": self.torque_nm[m],
                              "efficiency_pct": self.efficiency_pct[m]})
        if self.censored is not None:
            frame["censored"] = self.censored[m]
        return frame

    def grid_pct(self) -> np.ndarray | None:
        """Efficiency as a ``[torque, speed]`` array when the map is a full grid, else ``None``."""
        if self.speed_axis_rpm is None:
            return None
        grid = np.full((self.torque_axis_nm.size, self.speed_axis_rpm.size), np.nan)
        i = np.searchsorted(self.torque_axis_nm, self.torque_nm)
        j = np.searchsorted(self.speed_axis_rpm, self.speed_rpm)
        grid[i, j] = self.efficiency_pct
        return grid

    def interpolate(self, speed_rpm: np.ndarray, torque_nm: np.ndarray) -> np.ndarray:
        """Map efficiency (percent) at arbitrary points, linear; NaN outside the feasible map.

        A full grid is interpolated bilinearly (a cell touching an infeasible node is
        infeasible); scattered points through a Delaunay triangulation of the feasible points.
        """
        s = np.asarray(speed_rpm, dtype=float)
        t = np.asarray(torque_nm, dtype=float)
        grid = self.grid_pct()
        if grid is not None and self.speed_axis_rpm.size >= 2 and self.torque_axis_nm.size >= 2:
            from scipy.interpolate import RegularGridInterpolator

            interp = RegularGridInterpolator((self.torque_axis_nm, self.speed_axis_rpm), grid,
                                             bounds_error=False, fill_value=np.nan)
            return interp(np.column_stack([t.ravel(), s.ravel()])).reshape(s.shape)
        from scipy.interpolate import LinearNDInterpolator

        from scipy.spatial import QhullError

        m = self.feasible
        try:
            interp = LinearNDInterpolator(np.column_stack([self.speed_rpm[m], self.torque_nm[m]]), self.efficiency_pct[m])
        except QhullError:
            raise InputError(f"{self.source}: the map's points do not span an area (all on one line?); "
                             "cannot interpolate the map at operating points") from None
        return interp(s, t)

    def subset(self, mask: np.ndarray, note: str | None = None) -> EfficiencyMap:
        """A map of the points where ``mask`` is true (notes and warnings kept)."""
        notes = [*self.notes, note] if note else list(self.notes)
        return EfficiencyMap(self.speed_rpm[mask], self.torque_nm[mask], self.efficiency_pct[mask],
                             self.source, self.format, notes, list(self.warnings))

    def summary(self) -> dict:
        """JSON-ready description of the map (counts, ranges, what was assumed)."""
        m = self.feasible
        return {
            "source": self.source, "format": self.format, "n_points": int(self.speed_rpm.size),
            "n_feasible": int(m.sum()), "grid": self.speed_axis_rpm is not None,
            "speed_range_rpm": [float(self.speed_rpm[m].min()), float(self.speed_rpm[m].max())] if m.any() else None,
            "torque_range_nm": [float(self.torque_nm[m].min()), float(self.torque_nm[m].max())] if m.any() else None,
            "efficiency_range_pct": [float(self.efficiency_pct[m].min()), float(self.efficiency_pct[m].max())] if m.any() else None,
            "notes": list(self.notes),
        }


def _grid_axes(speed: np.ndarray, torque: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Sorted unique axes if the points are a full rectangular grid, each node once."""
    us, ut = np.unique(speed), np.unique(torque)
    if us.size * ut.size != speed.size or speed.size == 0:
        return None, None
    pairs = np.unique(np.column_stack([speed, torque]), axis=0)
    if pairs.shape[0] != speed.size:
        return None, None
    return us, ut


# ---------------------------------------------------------------------------------------------
# units


def efficiency_to_pct(values: np.ndarray, unit: str, *, where: str, locate=None,
                      blank: tuple[float, ...] = ()) -> tuple[np.ndarray, str | None]:
    """Efficiency converted to percent, refusing impossible values.

    Parameters
    ----------
    values
        Efficiencies (NaN = infeasible).
    unit
        ``"pct"``, ``"fraction"`` or ``"auto"`` (all finite values <= 1 -> fraction, else percent).
    where
        File name for messages; ``locate(i)`` names the place of flat index ``i`` ("row 5").
    blank
        Values that mark an infeasible point in this file (e.g. 0 or -1), made NaN first.

    Returns
    -------
    pct, note
        Values in percent and a note saying what was assumed (``None`` when nothing was).

    Raises
    ------
    InputError
        Negative values, values above 100 %, a fraction above 1, "percent" values all <= 1.
    """
    if unit not in EFFICIENCY_UNITS:
        raise InputError(f"efficiency unit '{unit}': expected one of {', '.join(EFFICIENCY_UNITS)}")
    locate = locate or (lambda i: f"point {i + 1}")
    v = np.array(values, dtype=float)
    for marker in blank:
        v[v == marker] = np.nan
    finite = np.isfinite(v)
    if np.isinf(v).any():
        raise InputError(f"{where}: {locate(int(np.flatnonzero(np.isinf(v))[0]))}: infinite efficiency")
    if not finite.any():
        raise InputError(f"{where}: every efficiency value is blank or NaN (no feasible point in the map)")
    if (v[finite] < 0).any():
        i = int(np.flatnonzero(finite & (v < 0))[0])
        raise InputError(f"{where}: {locate(i)}: efficiency {v[i]:g} is negative; expected 0-100 % (or 0-1)")
    top = float(v[finite].max())
    if unit == "auto":
        unit = "fraction" if top <= 1.0 else "pct"
        note = (f"efficiency values are all <= 1 (max {top:g}): read as fractions"
                if unit == "fraction" else f"efficiency values up to {top:g}: read as percent")
    else:
        note = None
    if unit == "pct":
        if top > 100.0:
            i = int(np.flatnonzero(finite & (v > 100.0))[0])
            raise InputError(f"{where}: {locate(i)}: efficiency {v[i]:g} % is above 100 %")
        if top <= 1.0:
            raise InputError(f"{where}: efficiency given in percent but every value is <= 1 (max {top:g}); "
                             "these look like fractions: use `efficiency_unit` fraction (or name the column 'efficiency')")
        return v, note
    if top > 1.0:
        i = int(np.flatnonzero(finite & (v > 1.0))[0])
        hint = "; these look like percent: use `efficiency_unit` pct" if top <= 100.0 else ""
        raise InputError(f"{where}: {locate(i)}: efficiency {v[i]:g} is above 1 for a fraction{hint}")
    return v * 100.0, note


def looks_like_rad_s(values: np.ndarray) -> bool:
    """True when a speed axis is made of round rpm values (500, 1000...) written in rad/s.

    FEA and ADVISOR axes are laid out in round rpm; converted to rad/s they read 52.3599,
    104.72... Such numbers are almost never chosen as rpm breakpoints.
    """
    v = np.abs(np.asarray(values, dtype=float))
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 3:
        return False
    rpm = v * RPM_PER_RAD_S
    round_rpm = np.abs(rpm - np.round(rpm / 10.0) * 10.0) < 0.5
    integer = np.abs(v - np.round(v)) < 1e-6
    return bool(round_rpm.mean() >= 0.8 and integer.mean() < 0.5)


def speed_to_rpm(values: np.ndarray, unit: str | None, *, where: str, what: str = "speed") -> tuple[np.ndarray, list[str], list[str]]:
    """Speeds converted to rpm.

    ``unit`` is ``"rpm"``, ``"rad_s"`` or ``None`` (unknown: rad/s if :func:`looks_like_rad_s`,
    else rpm). Returns ``(rpm, notes, warnings)``; a claimed rpm axis that looks like rad/s gets
    a warning (it cannot be refused: the numbers are possible).
    """
    v = np.asarray(values, dtype=float)
    notes: list[str] = []
    warnings: list[str] = []
    if unit is not None and unit not in SPEED_UNITS:
        raise InputError(f"speed unit '{unit}': expected one of {', '.join(SPEED_UNITS)}")
    if unit is None:
        if looks_like_rad_s(v):
            unit = "rad_s"
            notes.append(f"{what} unit not stated; values are round rpm in rad/s: read as rad/s")
        else:
            unit = "rpm"
            notes.append(f"{what} unit not stated: read as rpm (use `speed_unit` rad_s if not)")
    elif unit == "rpm" and looks_like_rad_s(v):
        warnings.append(f"{where}: {what} values look like rad/s (round rpm values times 2*pi/60, "
                        f"e.g. {v[v > 0][0]:g}); read as rpm as stated (use `speed_unit` rad_s if wrong)")
    if (v[np.isfinite(v)] < 0).any():
        warnings.append(f"{where}: negative {what} values found (reverse rotation); kept as given")
    return (v * RPM_PER_RAD_S if unit == "rad_s" else v), notes, warnings


def _speed_unit_from_name(name: str) -> str | None:
    low = name.lower()
    if "rpm" in low or "1/min" in low or "min-1" in low or "min^-1" in low:
        return "rpm"
    if "rad" in low:
        return "rad_s"
    return None


# ---------------------------------------------------------------------------------------------
# format detection


_ALIASES = {
    "speed": re.compile(r"^(motor[ _]?|shaft[ _]?|rotor[ _]?)?(speed|spd|n|omega|rpm|rotational[ _]speed)(\b|_)", re.I),
    "torque": re.compile(r"^(motor[ _]?|shaft[ _]?)?(torque|t|trq|tq)(\b|_)", re.I),
    "efficiency": re.compile(r"^(motor[ _]?|system[ _]?)?(efficiency|eff|eta|\u03b7)(\b|_)", re.I),
}


def guess_columns(columns) -> dict[str, str] | None:
    """Speed, torque and efficiency columns recognised from common spellings ("Speed [rpm]",
    "T (Nm)", "eta %"), or ``None`` when one of the three is not recognised (or is ambiguous)."""
    found: dict[str, str] = {}
    for quantity, pattern in _ALIASES.items():
        hits = [c for c in columns if pattern.match(str(c).strip())]
        if len(hits) != 1:
            return None
        found[quantity] = hits[0]
    return found if len(set(found.values())) == 3 else None


def _efficiency_unit_from_name(name: str) -> str:
    low = name.lower()
    if "%" in low or "pct" in low or "percent" in low:
        return "pct"
    if "[-]" in low or "(-)" in low or "fraction" in low or "[1]" in low:
        return "fraction"
    return "auto"


def _first_line(path: Path) -> str:
    text = read_text(path, what="a CSV table, a .mat file or an image")
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            return line
    raise InputError(f"{path}: file is empty (expected an efficiency map)")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def detect_format(path: str | os.PathLike, columns: tuple[str | None, ...] = ()) -> str:
    """``"image"``, ``"mat"``, ``"tidy"`` or ``"grid"`` from the suffix and the header row.

    Raises
    ------
    InputError
        Missing file, or a CSV whose header is neither tidy columns nor a numeric axis.
    """
    p = Path(path)
    if not is_stdin(path) and not p.exists():
        raise InputError(f"{p}: file not found")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected an efficiency map file")
    suffix = p.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return "image"
    if suffix == ".mat":
        return "mat"
    if suffix in (".xlsx", ".xls", ".ods"):
        raise InputError(f"{p}: spreadsheet files are not read; save the sheet as CSV (comma-separated)")
    first = _first_line(p)
    try:
        sep, decimal = sniff_format(read_text(path))
    except InputError:
        sep, decimal = ",", "."
    header = [c.strip().replace(",", ".") if decimal == "," else c.strip() for c in next(csv.reader([first], delimiter=sep))]
    names = {*TIDY_SPEED, *TIDY_TORQUE, *TIDY_EFFICIENCY, *(c for c in columns if c)}
    rest = [c for c in header[1:] if c]
    if rest and sum(_is_number(c) for c in rest) >= 0.8 * len(rest):
        return "grid"
    if names & set(header) or guess_columns(header) is not None:
        return "tidy"
    if suffix in (".xlsx", ".xls", ".ods"):
        raise InputError(f"{p}: spreadsheet files are not read; save the sheet as CSV (comma-separated)")
    raise InputError(f"{p}: cannot tell the layout: the header has neither tidy columns "
                     f"({', '.join(TIDY_SPEED + TIDY_TORQUE + TIDY_EFFICIENCY)}) nor numeric axis values; "
                     "use `format` tidy|grid|mat or name the columns (`speed_col` ...)")


# ---------------------------------------------------------------------------------------------
# loaders


def load_efficiency_map(
    path: str | os.PathLike,
    *,
    fmt: str = "auto",
    rows: str | None = None,
    speed_col: str | None = None,
    torque_col: str | None = None,
    efficiency_col: str | None = None,
    speed_unit: str | None = None,
    efficiency_unit: str = "auto",
    mat_vars: tuple[str, str, str] | None = None,
    drop_zero_axes: bool | None = None,
    blank_values: tuple[float, ...] = (),
    columns: Mapping[str, str] | None = None,
) -> EfficiencyMap:
    """Read an efficiency map file (tidy CSV, grid CSV or ADVISOR ``.mat``).

    Parameters
    ----------
    fmt
        ``"auto"`` (from the content), ``"tidy"``, ``"grid"`` or ``"mat"``. Images are read by
        :mod:`ecobench.data.map_image`.
    rows
        Grid orientation, ``"speed"`` or ``"torque"`` down the first column (default: from the
        corner label).
    speed_unit
        ``"rpm"`` or ``"rad_s"``; default from the column name or corner label, else detected.
    efficiency_unit
        ``"pct"``, ``"fraction"`` or ``"auto"``.
    drop_zero_axes
        Drop points at zero speed or zero torque (ADVISOR placeholders). Default: true for
        ADVISOR files, false otherwise.
    blank_values
        Efficiency values that mark infeasible points in this file (exports that write 0 or -1
        outside the torque limit instead of leaving the cell blank).
    columns
        Tidy CSV: ``{KEY: NAME}``, the canonical column (``speed_rpm``, ``speed_rad_s``,
        ``torque_nm``, ``efficiency_pct``...) -> its name in this file.

    Raises
    ------
    InputError
        Anything that makes the map unreadable or impossible (ragged grid, non-monotonic axis,
        efficiency above 100 % or negative, all cells blank, a unit claim the values contradict).
    """
    if fmt not in FORMATS:
        raise InputError(f"`format` {fmt}: expected one of {', '.join(FORMATS)}")
    if rows is not None and rows not in ("speed", "torque"):
        raise InputError(f"`rows` {rows}: expected 'speed' or 'torque'")
    if fmt == "auto":
        fmt = detect_format(path, (speed_col, torque_col, efficiency_col, *(columns or {}).values()))
    if fmt == "image":
        raise InputError(f"{path}: images are read through ecobench.data.map_image (ecobench fit-efficiency does it)")
    if fmt == "mat":
        emap = read_mat(path, mat_vars or ADVISOR_MAT_VARS, speed_unit=speed_unit or "rad_s", efficiency_unit=efficiency_unit,
                        blank=blank_values)
        advisor = True
    elif fmt == "grid":
        emap = read_grid(path, rows=rows, speed_unit=speed_unit, efficiency_unit=efficiency_unit, blank=blank_values)
        advisor = emap.format == "grid-advisor"
    else:
        emap = read_tidy(path, speed_col=speed_col, torque_col=torque_col, efficiency_col=efficiency_col,
                         speed_unit=speed_unit, efficiency_unit=efficiency_unit, blank=blank_values, columns=columns)
        advisor = False
    if drop_zero_axes is None:
        drop_zero_axes = advisor
    if drop_zero_axes:
        keep = (emap.speed_rpm != 0) & (emap.torque_nm != 0)
        if not keep.all():
            emap = emap.subset(keep, f"dropped {int((~keep).sum())} points at zero speed or zero torque (placeholders)")
    if emap.n_feasible == 0:
        raise InputError(f"{path}: no feasible point left in the map")
    if blank_values:
        emap.notes.append(f"efficiency value(s) {', '.join(f'{b:g}' for b in blank_values)} read as infeasible (blank)")
    zeros = emap.feasible & (emap.efficiency_pct == 0) & (emap.speed_rpm != 0) & (emap.torque_nm != 0)
    if zeros.any():
        emap.warnings.append(f"{path}: {int(zeros.sum())} points have efficiency exactly 0 away from the axes; "
                             "if they mark infeasible points, pass `blank_value` 0")
    sibling = Path(path).with_name(Path(path).name.replace("_eff_map", "_max_torque"))
    if advisor and sibling != Path(path) and sibling.exists():
        emap.notes.append(f"the ADVISOR map covers the whole grid; {sibling.name} beside it is the torque limit "
                          "(pass `envelope` to leave out the points above it)")
    return emap


def read_tidy(
    path: str | os.PathLike,
    *,
    speed_col: str | None = None,
    torque_col: str | None = None,
    efficiency_col: str | None = None,
    speed_unit: str | None = None,
    efficiency_unit: str = "auto",
    blank: tuple[float, ...] = (),
    columns: Mapping[str, str] | None = None,
) -> EfficiencyMap:
    """Read a tidy CSV (one row per point); NaN or blank efficiency (or a ``blank`` value) marks
    an infeasible point. ``columns`` maps canonical names to the file's (:func:`read_table`)."""
    frame = read_table(path, min_rows=1, columns=columns)
    notes: list[str] = []
    guessed = guess_columns(frame.columns)
    standard = {"speed": TIDY_SPEED, "torque": TIDY_TORQUE, "efficiency": TIDY_EFFICIENCY}
    explicit = {"speed": speed_col, "torque": torque_col, "efficiency": efficiency_col}
    chosen = {}
    for quantity, names in standard.items():
        if explicit[quantity]:
            chosen[quantity] = [explicit[quantity]]
        elif not any(n in frame.columns for n in names) and guessed is not None:
            chosen[quantity] = [guessed[quantity]]
            notes.append(f"column '{guessed[quantity]}' read as {quantity}")
        else:
            chosen[quantity] = list(names)
    s_name = pick_column(frame, chosen["speed"], what="motor speed")
    t_name = pick_column(frame, chosen["torque"], what="torque")
    e_name = pick_column(frame, chosen["efficiency"], what="efficiency")
    where = frame.attrs["path"]
    speed_raw = numeric_column(frame, s_name)
    torque = numeric_column(frame, t_name)
    eta_raw = numeric_column(frame, e_name, allow_nan=True)
    claimed = efficiency_unit if efficiency_unit != "auto" else _efficiency_unit_from_name(e_name)
    eta, note = efficiency_to_pct(eta_raw, claimed, where=f"{where}: column '{e_name}'", locate=lambda i: f"row {i + 2}",
                                  blank=blank)
    unit = speed_unit or _speed_unit_from_name(s_name)
    speed, s_notes, warnings = speed_to_rpm(speed_raw, unit, where=where, what=f"column '{s_name}'")
    return EfficiencyMap(speed, torque, eta, where, "tidy", [n for n in [*notes, note, *s_notes] if n], warnings)


def _parse_corner(label: str) -> tuple[str | None, str | None]:
    """Which axis runs down the rows (the first quantity named), and the speed unit named."""
    low = label.strip().lower()
    speed = re.search(r"speed|\bspd|rpm|rad|omega|\u03c9|\bn\b", low)
    torque = re.search(r"torque|\btrq|n\.?m\b|n\*m|\bt\b", low)
    rows = None
    if speed and (not torque or speed.start() < torque.start()):
        rows = "speed"
    elif torque:
        rows = "torque"
    return rows, _speed_unit_from_name(low)


def _monotonic_axis(values: np.ndarray, *, where: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The axis sorted ascending and the order that sorts it; refuse repeats and zig-zags."""
    step = np.diff(values)
    if values.size >= 2 and ((step > 0).all() or (step < 0).all()):
        order = np.argsort(values)
        return values[order], order
    if values.size < 2:
        return values, np.arange(values.size)
    bad = int(np.flatnonzero(step == 0)[0]) if (step == 0).any() else int(np.flatnonzero(np.sign(step) != np.sign(step[0]))[0])
    kind = "repeated" if step[bad] == 0 else "out of order"
    raise InputError(f"{where}: {what} value {values[bad + 1]:g} is {kind}; the axis must be strictly increasing or decreasing")


def _cell(text: str, *, where: str, row: int, col: int, decimal: str = ".") -> float:
    t = text.strip().rstrip("%").strip()
    if decimal == ",":
        t = t.replace(",", ".")
    if t.lower() in _MISSING:
        return math.nan
    try:
        return float(t)
    except ValueError:
        raise InputError(f"{where}: row {row} column {col}: '{t}' is not a number (blank or NaN marks an infeasible cell)") from None


def _grid_rows(path: Path) -> tuple[list[list[str]], str]:
    """The grid's cells and its decimal mark (separator and decimal comma detected)."""
    text = read_text(path, what="a grid efficiency map")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{path}: file is empty (expected a grid efficiency map)")
    try:
        sep, decimal = sniff_format("\n".join(lines))
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    return list(csv.reader(io.StringIO("\n".join(lines)), delimiter=sep)), decimal


def read_grid(
    path: str | os.PathLike,
    *,
    rows: str | None = None,
    speed_unit: str | None = None,
    efficiency_unit: str = "auto",
    blank: tuple[float, ...] = (),
) -> EfficiencyMap:
    """Read a wide grid CSV: one axis down the first column, the other across the header row.

    Raises
    ------
    InputError
        Ragged rows, non-numeric axis values, non-monotonic axes, unknown orientation (no corner
        label and no ``rows``), impossible efficiencies.
    """
    p = Path(path)
    if not is_stdin(path) and not p.exists():
        raise InputError(f"{p}: file not found")
    where = "stdin" if is_stdin(path) else str(p)
    table, decimal = _grid_rows(p)
    header = [c.strip() for c in table[0]]
    while header and header[-1] == "":
        header.pop()
    width = len(header)
    if width < 2 or len(table) < 2:
        raise InputError(f"{where}: a grid needs a header row of axis values and at least one data row")
    col_axis = np.array([_cell(c, where=where, row=1, col=j + 1, decimal=decimal) for j, c in enumerate(header[1:], start=1)])
    if np.isnan(col_axis).any():
        j = int(np.flatnonzero(np.isnan(col_axis))[0]) + 2
        raise InputError(f"{where}: header column {j} is blank; every column needs an axis value")
    body: list[list[float]] = []
    row_axis: list[float] = []
    for r, cells in enumerate(table[1:], start=2):
        cells = [c.strip() for c in cells]
        while len(cells) > width and cells[-1] == "":
            cells.pop()
        if len(cells) != width:
            raise InputError(f"{where}: row {r} has {len(cells)} cells but the header has {width} (ragged grid); "
                             "keep blank cells as empty fields")
        first = _cell(cells[0], where=where, row=r, col=1, decimal=decimal)
        if math.isnan(first):
            raise InputError(f"{where}: row {r}: the first cell (axis value) is blank")
        row_axis.append(first)
        body.append([_cell(c, where=where, row=r, col=j, decimal=decimal) for j, c in enumerate(cells[1:], start=2)])
    values = np.array(body)
    row_vals, row_order = _monotonic_axis(np.array(row_axis), where=where, what="row axis")
    col_vals, col_order = _monotonic_axis(col_axis, where=where, what="header axis")
    values = values[np.ix_(row_order, col_order)]

    notes: list[str] = []
    warnings: list[str] = []
    corner = header[0]
    label_rows, label_unit = _parse_corner(corner)
    advisor = corner.strip().lower() == "speed_rad_s"
    if rows is None:
        rows = label_rows
        if rows is None:
            rows = _guess_rows(row_vals, col_vals, where=where, corner=corner)
            notes.append(f"corner label '{corner}' names no axis; rows taken as {rows} (negative values are torque)")
        else:
            notes.append(f"corner label '{corner}': {rows} down the rows")
    elif label_rows is not None and label_rows != rows:
        warnings.append(f"{where}: corner label '{corner}' suggests {label_rows} down the rows, but `rows` {rows} was given; using `rows`")
    if rows == "speed":
        speed_axis_raw, torque_axis, grid = row_vals, col_vals, values.T  # grid as [torque, speed]
    else:
        speed_axis_raw, torque_axis, grid = col_vals, row_vals, values
    unit = speed_unit or label_unit
    speed_axis, s_notes, s_warn = speed_to_rpm(speed_axis_raw, unit, where=where, what="speed axis")
    notes += s_notes
    warnings += s_warn
    locate = _grid_locator(rows, row_vals.size, col_vals.size, row_order, col_order)
    eta, note = efficiency_to_pct(grid.ravel(), efficiency_unit, where=where, locate=locate, blank=blank)
    if note:
        notes.append(note)
    ss, tt = np.meshgrid(speed_axis, torque_axis)
    return EfficiencyMap(ss.ravel(), tt.ravel(), eta, where, "grid-advisor" if advisor else "grid", notes, warnings)


def _grid_locator(rows: str, n_rows: int, n_cols: int, row_order: np.ndarray, col_order: np.ndarray):
    """Flat index of the [torque, speed] grid -> 'row R column C' of the file."""
    def locate(i: int) -> str:
        a, b = divmod(i, n_cols if rows == "torque" else n_rows)
        r_sorted, c_sorted = (a, b) if rows == "torque" else (b, a)
        return f"row {int(row_order[r_sorted]) + 2} column {int(col_order[c_sorted]) + 2}"
    return locate


def _guess_rows(row_vals: np.ndarray, col_vals: np.ndarray, *, where: str, corner: str) -> str:
    row_neg, col_neg = bool((row_vals < 0).any()), bool((col_vals < 0).any())
    if row_neg != col_neg:
        return "torque" if row_neg else "speed"
    raise InputError(f"{where}: cannot tell which axis is speed: the corner cell '{corner}' names neither "
                     "(write e.g. 'torque_nm\\speed_rpm' there) ; give `rows` speed|torque")


def read_mat(
    path: str | os.PathLike,
    names: tuple[str, str, str] = ADVISOR_MAT_VARS,
    *,
    speed_unit: str = "rad_s",
    efficiency_unit: str = "auto",
    blank: tuple[float, ...] = (),
) -> EfficiencyMap:
    """Read a MATLAB ``.mat`` map in the NREL ADVISOR convention.

    Parameters
    ----------
    names
        Variable names of the speed vector, the torque vector and the efficiency matrix
        (indexed [speed, torque]; the transpose is accepted and noted).
    """
    from scipy.io import loadmat

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: file not found")
    try:
        data = loadmat(str(p))
    except NotImplementedError:
        raise InputError(f"{p}: MATLAB v7.3 (HDF5) files are not read; save it with -v7 in MATLAB/Octave") from None
    except Exception as exc:  # scipy's parser raises many types (IndexError, MatReadError...) on junk
        raise InputError(f"{p}: not a readable MATLAB .mat file ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    found = sorted(k for k in data if not k.startswith("__"))
    missing = [n for n in names if n not in data]
    if missing:
        raise InputError(f"{p}: variable(s) {', '.join(missing)} not in the file; variables found: {', '.join(found)} "
                         "(name them with `mat_vars` SPEED,TORQUE,EFFICIENCY)")
    speed = np.asarray(data[names[0]], dtype=float).ravel()
    torque = np.asarray(data[names[1]], dtype=float).ravel()
    eff = np.asarray(data[names[2]], dtype=float)
    notes = [f"MAT variables {names[0]} (speed), {names[1]} (torque), {names[2]} (efficiency)"]
    if eff.shape == (speed.size, torque.size):
        grid = eff.T
    elif eff.shape == (torque.size, speed.size):
        grid = eff
        notes.append(f"{names[2]} is indexed [torque, speed] (transposed from the ADVISOR convention)")
    else:
        raise InputError(f"{p}: {names[2]} has shape {eff.shape}; expected ({speed.size}, {torque.size}) "
                         f"for {speed.size} speeds x {torque.size} torques")
    speed_sorted, so = _monotonic_axis(speed, where=str(p), what=names[0])
    torque_sorted, to = _monotonic_axis(torque, where=str(p), what=names[1])
    grid = grid[np.ix_(to, so)]
    speed_rpm, s_notes, warnings = speed_to_rpm(speed_sorted, speed_unit, where=str(p), what=names[0])
    eta, note = efficiency_to_pct(grid.ravel(), efficiency_unit, where=f"{p}: {names[2]}",
                                  locate=lambda i: f"torque {torque_sorted[i // speed.size]:g} speed {speed_sorted[i % speed.size]:g}",
                                  blank=blank)
    notes += [n for n in [*s_notes, note] if n]
    ss, tt = np.meshgrid(speed_rpm, torque_sorted)
    return EfficiencyMap(ss.ravel(), tt.ravel(), eta, str(p), "mat", notes, warnings)


def map_from_samples(frame: pd.DataFrame, *, source: str = "", fmt: str = "image") -> EfficiencyMap:
    """An :class:`EfficiencyMap` from a tidy frame (``speed_rpm``, ``torque_nm``, ``efficiency_pct``
    and optionally ``censored``), e.g. the samples extracted from a picture."""
    for col in ("speed_rpm", "torque_nm", "efficiency_pct"):
        if col not in frame.columns:
            raise InputError(f"{source or 'samples'}: missing column '{col}'")
    eta = frame["efficiency_pct"].to_numpy(dtype=float)
    pct, _ = efficiency_to_pct(eta, "pct", where=source or "samples")
    censored = frame["censored"].to_numpy() if "censored" in frame.columns else None
    return EfficiencyMap(frame["speed_rpm"].to_numpy(dtype=float), frame["torque_nm"].to_numpy(dtype=float),
                         pct, source, fmt, censored=censored)


ENVELOPE_SPEED = {"speed_rpm": 1.0, "speed_rad_s": RPM_PER_RAD_S}
ENVELOPE_MAX = ("torque_max_nm", "max_trq_Nm", "max_torque_nm")
ENVELOPE_MIN = ("torque_min_nm", "max_gen_trq_Nm", "min_torque_nm")


def apply_envelope(emap: EfficiencyMap, path: str | os.PathLike, factor: float = 1.0) -> EfficiencyMap:
    """Mark points above a torque-speed envelope as infeasible (NaN).

    Parameters
    ----------
    path
        CSV with ``speed_rpm`` or ``speed_rad_s`` and ``torque_max_nm`` (or ADVISOR's
        ``max_trq_Nm``), optionally ``torque_min_nm`` (``max_gen_trq_Nm``) for the generating side;
        linear in speed between rows, held beyond the ends.
    factor
        Multiplier of the envelope (ADVISOR's overtorque factor turns continuous into peak torque).
    """
    if not factor > 0:
        raise InputError(f"`envelope_factor` {factor:g}: must be > 0")
    frame = read_table(path, min_rows=2)
    s_name = pick_column(frame, list(ENVELOPE_SPEED), what="envelope speed")
    speed = numeric_column(frame, s_name) * ENVELOPE_SPEED[s_name]
    order = np.argsort(speed)
    if np.any(np.diff(speed[order]) <= 0):
        raise InputError(f"{path}: column '{s_name}' has repeated speeds")
    t_max = numeric_column(frame, pick_column(frame, list(ENVELOPE_MAX), what="maximum torque"))[order] * factor
    upper = np.interp(emap.speed_rpm, speed[order], t_max)
    lower = np.full_like(upper, -np.inf)
    min_name = next((n for n in ENVELOPE_MIN if n in frame.columns), None)
    if min_name is not None:
        lower = np.interp(emap.speed_rpm, speed[order], numeric_column(frame, min_name)[order] * factor)
    outside = emap.feasible & ((emap.torque_nm > upper + 1e-9) | (emap.torque_nm < lower - 1e-9))
    eta = np.where(outside, np.nan, emap.efficiency_pct)
    note = f"envelope {Path(path).name} (x{factor:g}): {int(outside.sum())} points above the torque limit made infeasible"
    return EfficiencyMap(emap.speed_rpm, emap.torque_nm, eta, emap.source, emap.format, [*emap.notes, note],
                         list(emap.warnings))


def map_from_image(path: str | os.PathLike, image_options) -> tuple[EfficiencyMap, object]:
    """Samples read from an efficiency-map picture (:mod:`ecobench.data.map_image`) as a map.

    Returns the map (with the samples' ``censored`` flags and the extraction's warnings) and the
    extraction itself (for its ``summary()``, ``checks``, ``check_fit()`` and ``overlay_png()``).
    """
    from ecobench.data.map_image import extract_map_samples

    extraction = extract_map_samples(path, image_options)
    emap = map_from_samples(extraction.samples, source=str(path), fmt="image")
    emap.warnings.extend(getattr(extraction, "warnings", []))
    c = extraction.censoring()
    parts = [f"{c['n_low']} at or below {c['low_bound_pct']:g} %" if c["n_low"] else "",
             f"{c['n_high']} at or above {c['high_bound_pct']:g} %" if c["n_high"] else ""]
    if any(parts):
        emap.notes.append(f"censored samples (the picture shows only that they are beyond): "
                          f"{' and '.join(p for p in parts if p)}")
    return emap, extraction


# ---------------------------------------------------------------------------------------------
# writers and operating points


def tidy_csv_text(emap: EfficiencyMap, *, feasible_only: bool = True) -> str:
    """The map as tidy CSV text (``speed_rpm,torque_nm,efficiency_pct``)."""
    frame = emap.samples() if feasible_only else pd.DataFrame(
        {"speed_rpm": emap.speed_rpm, "torque_nm": emap.torque_nm, "efficiency_pct": emap.efficiency_pct})
    return frame.to_csv(index=False, float_format="%.6g")


def write_tidy_csv(emap: EfficiencyMap, path: str | os.PathLike, *, feasible_only: bool = True) -> Path:
    """Write the map's points as a tidy CSV, atomically."""
    return atomic_write_text(path, tidy_csv_text(emap, feasible_only=feasible_only))


def grid_csv_text(emap: EfficiencyMap, *, rows: str = "torque", speed_unit: str = "rpm") -> str:
    """The map as a wide grid CSV with a corner label (blank cells infeasible)."""
    grid = emap.grid_pct()
    if grid is None:
        raise InputError(f"{emap.source}: the points are not a full grid; write them as a tidy CSV")
    speed = emap.speed_axis_rpm / RPM_PER_RAD_S if speed_unit == "rad_s" else emap.speed_axis_rpm
    s_label = "speed_rad_s" if speed_unit == "rad_s" else "speed_rpm"
    if rows == "torque":
        corner, row_axis, col_axis, body = f"torque_nm\\{s_label}", emap.torque_axis_nm, speed, grid
    else:
        corner, row_axis, col_axis, body = f"{s_label}\\torque_nm", speed, emap.torque_axis_nm, grid.T
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([corner, *(f"{v:.6g}" for v in col_axis)])
    for axis_value, line in zip(row_axis, body):
        writer.writerow([f"{axis_value:.6g}", *("" if not np.isfinite(v) else f"{v:.6g}" for v in line)])
    return out.getvalue()


def write_grid_csv(emap: EfficiencyMap, path: str | os.PathLike, *, rows: str = "torque", speed_unit: str = "rpm") -> Path:
    """Write the map as a wide grid CSV, atomically."""
    return atomic_write_text(path, grid_csv_text(emap, rows=rows, speed_unit=speed_unit))


TRACE_SPEED = {"speed_rpm": 1.0, "motor_speed_rpm": 1.0, "speed_rad_s": RPM_PER_RAD_S}
TRACE_SPEED_LINEAR = {"speed_mps": 1.0, "speed_kmh": 1 / 3.6}
TRACE_TORQUE = ("torque_nm", "motor_torque_nm", "wheel_torque_nm", "torque_wheel_nm")


def load_operating_points(path: str | os.PathLike, wheel_radius_m: float | None = None,
                          gear_ratio: float = 1.0) -> pd.DataFrame:
    """Operating points (``speed_rpm``, ``torque_nm``) from a trace CSV, e.g. a trip's output.

    Speed from ``speed_rpm``/``motor_speed_rpm``/``speed_rad_s`` (motor quantities, taken as
    they are), or from a road speed (``speed_mps``/``speed_kmh``) through ``wheel_radius_m`` and
    ``gear_ratio`` (1: hub motor, motor = wheel); then the torque column is the wheel torque and
    is divided by ``gear_ratio``. Torque from ``torque_nm`` (or ``motor_torque_nm``,
    ``wheel_torque_nm``).
    """
    if not gear_ratio > 0:
        raise InputError(f"`gear_ratio` {gear_ratio:g}: must be > 0")
    frame = read_table(path, min_rows=1)
    t_name = pick_column(frame, list(TRACE_TORQUE), what="torque")
    torque = numeric_column(frame, t_name)
    names = [c for c in (*TRACE_SPEED, *TRACE_SPEED_LINEAR) if c in frame.columns]
    if not names:
        pick_column(frame, [*TRACE_SPEED, *TRACE_SPEED_LINEAR], what="speed")
    name = names[0]
    if name in TRACE_SPEED:
        speed_rpm = numeric_column(frame, name) * TRACE_SPEED[name]
    else:
        if wheel_radius_m is None:
            raise InputError(f"{path}: column '{name}' is a road speed; converting it to motor rpm needs a "
                             "[vehicle] table with wheel_radius_m (`params`)")
        speed_rpm = numeric_column(frame, name) * TRACE_SPEED_LINEAR[name] / wheel_radius_m * RPM_PER_RAD_S * gear_ratio
        torque = torque / gear_ratio
    return pd.DataFrame({"speed_rpm": speed_rpm, "torque_nm": torque})
