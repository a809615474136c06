"""Reading numeric CSV tables with errors a user can act on.

Every command that takes a CSV goes through :func:`read_table` and :func:`pick_column`, so a
missing file, a wrong delimiter, a misspelt column, a text cell or a NaN is reported the same way
everywhere: one line naming the file, the column (and row) and what was expected.
"""

from __future__ import annotations

import difflib
import io
import os
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ecobench.errors import InputError


#: separators recognised, with their names for messages
SEPARATORS = {",": "commas", ";": "semicolons", "\t": "tabs", "|": "pipes"}
_QUOTED = re.compile(r'"[^"]*"')
_COMMA_NUMBER = re.compile(r"^[+-]?\d+,\d+(?:[eE][+-]?\d+)?$")
_POINT_NUMBER = re.compile(r"^[+-]?(?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?$")
#: the standard-input reader of this process, with its text (stdin can be read only once)
_STDIN: list = [None, ""]


def is_stdin(path: str | os.PathLike) -> bool:
    """Whether ``path`` names standard input (``-``)."""
    return str(path) == "-"


def read_text(path: str | os.PathLike, *, what: str = "a CSV table") -> str:
    """The text of a file, or of standard input for ``-`` (read once, kept for later readers).

    Raises
    ------
    InputError
        Missing file, a folder, a file that is not UTF-8 text.
    """
    if is_stdin(path):
        if _STDIN[0] is not sys.stdin:
            _STDIN[0], _STDIN[1] = sys.stdin, sys.stdin.read()
        text = _STDIN[1]
        return text[1:] if text.startswith("\ufeff") else text
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: file not found")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected {what}")
    try:
        return p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file (expected {what})") from None


def sniff_format(text: str) -> tuple[str, str]:
    r"""The separator and decimal mark of a delimited table, from its first 50 data lines.

    The separator is the candidate (``,`` ``;`` tab ``|``) that occurs the same non-zero number
    of times on every line (quoted text ignored); a comma wins a tie unless every comma sits
    inside a number like ``1,5``, so a comma-separated file is never read another way. A decimal comma is only possible with another separator: it is
    taken when number cells look like ``1,5``; a file mixing ``1,5`` and ``1.5`` is refused.

    Example
    -------
    >>> sniff_format("time_s;speed_kmh\n0;1,5\n1;2,25\n")
    (';', ',')
    >>> sniff_format("time_s,speed_kmh\n0,1.5\n")
    (',', '.')
    """
    lines = [_QUOTED.sub("", ln) for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")][:50]
    if not lines:
        return ",", "."
    consistent = [s for s in SEPARATORS if all(ln.count(s) == lines[0].count(s) for ln in lines) and lines[0].count(s) > 0]
    others = [s for s in consistent if s != ","]
    if others and "," in consistent:
        # both fit: the other separator wins only when every comma sits inside a number (1,5)
        cells = [c.strip() for ln in lines for c in ln.split(others[0]) if "," in c]
        consistent = others if all(_COMMA_NUMBER.match(c) for c in cells) else [","]
    if not consistent or "," in consistent:
        sep = ","
        if not consistent:
            # an unambiguous other separator in the header (a ragged body is the reader's to report)
            header_others = [s for s in SEPARATORS if s != "," and s in lines[0]]
            if "," not in lines[0] and len(header_others) == 1:
                sep = header_others[0]
    else:
        sep = consistent[0]
    if sep == ",":
        return sep, "."
    cells = [c.strip() for ln in lines[1:] for c in ln.split(sep)]
    comma = any(_COMMA_NUMBER.match(c) for c in cells)
    if comma and any(_POINT_NUMBER.match(c) for c in cells):
        raise InputError("numbers mix decimal commas (1,5) and decimal points (1.5); use one decimal mark")
    return sep, ("," if comma else ".")


def read_table(path: str | os.PathLike, *, min_rows: int = 1, columns: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Read a delimited table with a header row (a file, or standard input for ``-``).

    Parameters
    ----------
    path
        CSV file, or ``-`` for standard input. The separator (``,`` ``;`` tab ``|``) and a
        decimal comma are detected (:func:`sniff_format`); a UTF-8 byte-order mark and
        surrounding whitespace in names are tolerated.
    min_rows
        Fewest data rows accepted.
    columns
        ``{KEY: NAME}``: the canonical column a loader wants -> the name it has in this file
        (another logger's naming); the column is renamed to ``KEY``.

    Returns
    -------
    pandas.DataFrame
        Column names stripped of whitespace; values as read (see :func:`numeric_column`).
        ``attrs``: ``path``, ``separator``, ``decimal``.

    Raises
    ------
    InputError
        Missing, unreadable or empty file; fewer rows than ``min_rows``; a mapped column absent.
    """
    where = "stdin" if is_stdin(path) else str(Path(path))
    text = read_text(path)
    if not text.strip():
        raise InputError(f"{where}: file is empty (expected a CSV table with a header row)")
    try:
        sep, decimal = sniff_format(text)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    try:
        frame = pd.read_csv(io.StringIO(text), sep=sep, decimal=decimal, skipinitialspace=True, comment="#")
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"{where}: not a readable CSV table ({str(exc).splitlines()[0]})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    frame.attrs.update(path=where, separator=sep, decimal=decimal)
    if columns:
        frame = rename_columns(frame, columns)
    if len(frame) < min_rows:
        raise InputError(f"{where}: {len(frame)} data rows, need at least {min_rows}")
    return frame


def rename_columns(frame: pd.DataFrame, columns: Mapping[str, str]) -> pd.DataFrame:
    """Rename the user's columns to the canonical keys of ``columns`` (``{KEY: NAME}``).

    Raises
    ------
    InputError
        A ``NAME`` that is not a column of the file (with the closest match), or two keys
        mapped to the same name.
    """
    names = list(columns.values())
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise InputError(f"{_where(frame)}: column '{dup}' is mapped to more than one key")
    for key, name in columns.items():
        if name not in frame.columns:
            close = difflib.get_close_matches(name, list(frame.columns), n=1, cutoff=0.6)
            hint = f"; did you mean '{close[0]}'?" if close else f"; columns found: {', '.join(map(str, frame.columns))}"
            raise InputError(f"{_where(frame)}: column '{name}' (given for `{key}`) not found{hint}")
    # the file may also hold a column already called KEY: the mapping says which one to read
    shadowed = [k for k in columns if k in frame.columns and k not in names]
    renamed = frame.drop(columns=shadowed).rename(columns={name: key for key, name in columns.items()})
    renamed.attrs = dict(frame.attrs)
    return renamed


def parse_column_options(items: Iterable[str] | None) -> dict[str, str]:
    """``["KEY=NAME", ...]`` (the CLI's repeated ``column``) as ``{KEY: NAME}``.

    >>> parse_column_options(["voltage_v=U_throttle", "speed_kmh = v (km/h)"])
    {'voltage_v': 'U_throttle', 'speed_kmh': 'v (km/h)'}
    """
    out: dict[str, str] = {}
    for item in items or ():
        key, sep, name = item.partition("=")
        if not sep or not key.strip() or not name.strip():
            raise InputError(f"column mapping '{item}': expected KEY=NAME (the column ecobench wants = the name in the file)")
        out[key.strip()] = name.strip()
    return out


def _where(frame: pd.DataFrame) -> str:
    return frame.attrs.get("path", "table")


def pick_column(frame: pd.DataFrame, names: Sequence[str], *, what: str | None = None) -> str:
    """Return the first of ``names`` that is a column of ``frame``.

    Raises
    ------
    InputError
        None is present; the message lists what was expected and, when a column name is close
        to one of them, suggests it ("did you mean ...?").
    """
    for name in names:
        if name in frame.columns:
            return name
    expected = " or ".join(f"'{n}'" for n in names)
    close: list[str] = []
    for name in names:
        close += difflib.get_close_matches(name, list(frame.columns), n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else f"; columns found: {', '.join(map(str, frame.columns))}"
    label = f" ({what})" if what else ""
    raise InputError(f"{_where(frame)}: missing column {expected}{label}{hint}")


def numeric_column(frame: pd.DataFrame, name: str, *, allow_nan: bool = False) -> np.ndarray:
    """Column ``name`` as float64, refusing text cells and (unless allowed) NaN or infinity."""
    raw = frame[name]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    bad_text = np.isnan(values) & raw.notna().to_numpy() & ~raw.astype(str).str.strip().str.lower().isin(["nan", "inf", "-inf"]).to_numpy()
    if bad_text.any():
        row = int(np.flatnonzero(bad_text)[0])
        raise InputError(f"{_where(frame)}: column '{name}' row {row + 2}: '{raw.iloc[row]}' is not a number")
    if not allow_nan:
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise InputError(f"{_where(frame)}: column '{name}' row {row + 2}: value is missing, NaN or infinite")
    return values


def unit_column(
    frame: pd.DataFrame,
    options: Mapping[str, float],
    *,
    what: str,
    allow_nan: bool = False,
) -> tuple[np.ndarray, str]:
    """Read a quantity given in one of several unit-suffixed columns, converted to SI.

    Parameters
    ----------
    options
        Column name -> factor that converts that column to the SI unit, e.g.
        ``{"speed_mps": 1.0, "speed_kmh": 1 / 3.6}``.
    what
        The quantity's name for messages.

    Returns
    -------
    values, column
        SI values and the name of the column that was used.
    """
    name = pick_column(frame, list(options), what=what)
    return numeric_column(frame, name, allow_nan=allow_nan) * options[name], name


def require_increasing(values: np.ndarray, *, where: str, column: str, strict: bool = True) -> None:
    """Refuse a column that is not sorted ascending (or has repeats when ``strict``)."""
    step = np.diff(values)
    bad = step <= 0 if strict else step < 0
    if bad.any():
        row = int(np.flatnonzero(bad)[0]) + 1
        kind = "repeated" if step[row - 1] == 0 else "decreasing"
        raise InputError(f"{where}: column '{column}' row {row + 2}: {kind} value {values[row]:g}; expected increasing values")


def columns_present(frame: pd.DataFrame, names: Iterable[str]) -> list[str]:
    """The subset of ``names`` present in ``frame`` (order kept)."""
    return [n for n in names if n in frame.columns]


#: a slip, camber, steering or roll angle above this in a ``_rad`` column is taken for degrees
MAX_PLAUSIBLE_RAD = 1.0


def angle_column(frame, base: str, *, what: str, required: bool = True) -> np.ndarray | None:
    """Angle column ``<base>_rad`` or ``<base>_deg`` in radians; a ``_rad`` value above
    :data:`MAX_PLAUSIBLE_RAD` is refused as degrees in disguise (``None`` when optional and absent)."""
    names = [f"{base}_rad", f"{base}_deg"]
    if not required and not any(n in frame.columns for n in names):
        return None
    col = pick_column(frame, names, what=what)
    values = numeric_column(frame, col)
    if col.endswith("_deg"):
        return np.radians(values)
    big = np.abs(values) > MAX_PLAUSIBLE_RAD
    if big.any():
        row = int(np.flatnonzero(big)[0])
        raise InputError(
            f"{frame.attrs.get('path', 'table')}: column '{col}' row {row + 2}: {values[row]:g} rad looks like degrees "
            f"(|angle| > {MAX_PLAUSIBLE_RAD:g} rad); rename the column to '{base}_deg' or convert to radians"
        )
    return values


#: wheel-speed columns the loaders accept (``erpm``: electrical rpm of a hub motor's controller)
SPEED_COLUMNS = ("speed_mps", "speed_kmh", "speed_rpm", "erpm")


def speed_column(
    frame: pd.DataFrame,
    *,
    wheel_radius_m: float | None = None,
    pole_pairs: int | None = None,
    what: str = "wheel speed",
) -> tuple[np.ndarray, str]:
    """Wheel speed in m/s from ``speed_mps``, ``speed_kmh``, ``speed_rpm`` or ``erpm``.

    ``erpm`` is the electrical speed a motor controller logs: divided by the pole pairs it is the
    motor's mechanical rpm, which for a hub motor is the wheel's; the wheel radius turns rpm
    into m/s.

    Raises
    ------
    InputError
        No speed column; ``speed_rpm`` or ``erpm`` without the wheel radius, ``erpm`` without
        the pole pairs; a pole-pair count or radius that is not positive.
    """
    where = _where(frame)
    col = pick_column(frame, list(SPEED_COLUMNS), what=what)
    speed = numeric_column(frame, col)
    if col == "speed_kmh":
        return speed / 3.6, col
    if col == "speed_mps":
        return speed, col
    if col == "erpm":
        if pole_pairs is None:
            raise InputError(f"{where}: column 'erpm' (electrical rpm) needs the motor's pole pairs `pole_pairs` to give a speed")
        if not pole_pairs >= 1 or int(pole_pairs) != pole_pairs:
            raise InputError(f"`pole_pairs` {pole_pairs:g}: expected a whole number >= 1")
        speed = speed / pole_pairs
    if wheel_radius_m is None:
        raise InputError(f"{where}: column '{col}' needs the wheel radius `wheel_radius_m` to convert to m/s")
    if not wheel_radius_m > 0:
        raise InputError(f"`wheel_radius_m` {wheel_radius_m:g}: must be > 0")
    return speed * 2 * np.pi / 60 * wheel_radius_m, col
