"""Reading numeric CSV tables with errors a user can act on.

Every command that takes a CSV goes through :func:`read_table` and :func:`pick_column`, so a
missing file, a wrong delimiter, a misspelt column, a text cell or a NaN is reported the same way
everywhere: one line naming the file, the column (and row) and what was expected.
"""

from __future__ import annotations

import difflib
import io
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ecobench.errors import InputError


def read_table(path: str | os.PathLike, *, min_rows: int = 1) -> pd.DataFrame:
    """Read a comma-separated table with a header row.

    Parameters
    ----------
    path
        CSV file. A UTF-8 byte-order mark and surrounding whitespace in names are tolerated.
    min_rows
        Fewest data rows accepted.

    Returns
    -------
    pandas.DataFrame
        Column names stripped of whitespace; values as read (see :func:`numeric_column`).

    Raises
    ------
    InputError
        Missing, unreadable or empty file; a delimiter other than a comma; fewer rows than
        ``min_rows``.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: file not found")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected a CSV file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file (expected a CSV table)") from None
    if not text.strip():
        raise InputError(f"{p}: file is empty (expected a CSV table with a header row)")
    header = text.lstrip().splitlines()[0]
    if "," not in header:
        for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "pipes")):
            if sep in header:
                raise InputError(f"{p}: columns are separated by {name}; ecobench reads comma-separated files")
    try:
        frame = pd.read_csv(io.StringIO(text), skipinitialspace=True, comment="#")
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"{p}: not a readable CSV table ({str(exc).splitlines()[0]})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    if len(frame) < min_rows:
        raise InputError(f"{p}: {len(frame)} data rows, need at least {min_rows}")
    frame.attrs["path"] = str(p)
    return frame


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
