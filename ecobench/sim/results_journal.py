"""An append-only results file for long runs: one row per finished item, resumable.

:class:`ResultsJournal` streams one row per finished item to a CSV file (flushed per row, so a
crash loses at most the row being written) and reads it back for ``resume``; Parquet output is
written from the journal when the run completes.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from ecobench.data.files import atomic_write
from ecobench.errors import InputError

#: pandas < 3 parses floats to about 1e-16 unless asked for round-trip precision; pandas 3 is exact
EXACT_FLOATS = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}
#: columns every journal row carries ahead of the item's own values
INDEX_COLUMNS = ("trial", "run_seed", "run_key")


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "True" if value else "False"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))          # shortest exact representation: round-trips
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


class ResultsJournal:
    """An append-only CSV of one row per finished item, readable for ``resume``.

    Parameters
    ----------
    path
        ``.csv`` (the journal is the file itself) or ``.parquet`` (rows stream to
        ``<path>.partial.csv``; the Parquet file is written atomically by :meth:`finish` and the
        journal removed).
    run_key
        Identifies the run (seed, inputs); rows of another run are refused on resume.
    resume
        Continue an existing file. Without it an existing file is refused (never overwritten).

    Notes
    -----
    This is the one output that is not written atomically, by design: it must survive a crash. A
    half-written last line (the process died mid-write) is dropped on resume, so that item reruns.
    """

    def __init__(self, path: str | os.PathLike, run_key: str, *, resume: bool = False) -> None:
        self.path = Path(path)
        self.run_key = run_key
        suffix = self.path.suffix.lower()
        if suffix not in (".csv", ".parquet"):
            raise InputError(f"{self.path}: results file must end in .csv or .parquet")
        self.parquet = suffix == ".parquet"
        self.journal = self.path.with_name(self.path.name + ".partial.csv") if self.parquet else self.path
        if not self.path.resolve().parent.is_dir():
            raise InputError(f"{self.path}: folder for the results file does not exist")
        existing = [p for p in {self.path, self.journal} if p.exists()]
        if existing and not resume:
            raise InputError(f"{existing[0]} exists; pass `resume` to continue that run, or choose another file")
        self._keep_bytes: int | None = None
        self.previous = self._read_previous()
        self.columns: list[str] | None = list(self.previous.columns) if len(self.previous.columns) else None
        self._handle = None
        self._since_sync = 0

    # -- reading
    def _read_previous(self) -> pd.DataFrame:
        frames = []
        if self.parquet and self.path.exists():
            try:
                frames.append(pd.read_parquet(self.path))
            except Exception as exc:  # pyarrow raises several types for a damaged file
                raise InputError(f"{self.path}: cannot read the Parquet results file ({exc})") from exc
        if self.journal.exists():
            frames.append(self._read_journal())
        frames = [f for f in frames if len(f.columns)]
        if not frames:
            return pd.DataFrame()
        table = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
        if len(table) and "run_key" not in table.columns:
            raise InputError(f"{self.path}: not an ecobench results file (no run_key column)")
        if len(table):
            table["run_key"] = table["run_key"].astype(str)
            other = table.loc[table["run_key"] != self.run_key, "run_key"]
            if len(other):
                raise InputError(f"{self.path} holds trials of another run (run_key {other.iloc[0]}, this run is "
                                 f"{self.run_key}: different seed, parameters or settings); use another file")
        return table.drop_duplicates("trial", keep="first").sort_values("trial", kind="stable").reset_index(drop=True)

    def _read_journal(self) -> pd.DataFrame:
        if self.journal.is_dir():
            raise InputError(f"{self.journal}: is a folder, expected a results file")
        try:
            data = self.journal.read_bytes()
        except OSError as exc:
            raise InputError(f"{self.journal}: cannot read the results file ({exc.strerror})") from None
        keep = data.rfind(b"\n") + 1          # drop a half-written last line
        if keep != len(data):
            self._keep_bytes = keep
        try:
            text = data[:keep].decode("utf-8")
        except UnicodeDecodeError:
            raise InputError(f"{self.journal}: not an ecobench results file (not text)") from None
        if "\0" in text:
            raise InputError(f"{self.journal}: not an ecobench results file (binary data)")
        if not text.strip():
            return pd.DataFrame()
        try:
            # pandas reads the shortest-repr floats we write back exactly
            table = pd.read_csv(io.StringIO(text), keep_default_na=False, na_values=["nan"], **EXACT_FLOATS)
        except (pd.errors.ParserError, ValueError) as exc:
            raise InputError(f"{self.journal}: results file is damaged beyond its last line ({exc})") from exc
        if "trial" not in table.columns:
            raise InputError(f"{self.journal}: not an ecobench results file (no 'trial' column)")
        return table

    def done_indices(self) -> set[int]:
        return set() if self.previous.empty else {int(i) for i in self.previous["trial"]}

    # -- writing
    def _open(self, first_row: dict) -> None:
        if self._keep_bytes is not None:
            with open(self.journal, "r+b") as handle:
                handle.truncate(self._keep_bytes)
            self._keep_bytes = None
        new_file = not self.journal.exists() or self.journal.stat().st_size == 0
        if self.columns is None or new_file and self.previous.empty:
            self.columns = list(first_row)
        self._handle = open(self.journal, "a", newline="", encoding="utf-8")
        if new_file:
            self._write_line(self.columns)

    def _write_line(self, cells: Sequence[Any]) -> None:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow([_cell(c) for c in cells])
        self._handle.write(buffer.getvalue())   # one write per line: a crash cuts at most this line
        self._handle.flush()

    def append(self, row: dict) -> None:
        """Write one finished item's row (flushed at once, fsync'ed every few rows)."""
        if self._handle is None:
            self._open(row)
        missing = [c for c in row if c not in self.columns]
        if missing:
            raise InputError(f"{self.journal}: row has columns {missing} the file does not (another version's file?)")
        self._write_line([row.get(c) for c in self.columns])
        self._since_sync += 1
        if self._since_sync >= 20:
            os.fsync(self._handle.fileno())
            self._since_sync = 0

    def close(self) -> None:
        if self._handle is not None:
            self._handle.flush()
            os.fsync(self._handle.fileno())
            self._handle.close()
            self._handle = None

    def finish(self, table: pd.DataFrame) -> None:
        """Close the journal; for Parquet write the whole table atomically and drop the journal."""
        self.close()
        if self.parquet:
            atomic_write(self.path, lambda tmp: table.to_parquet(tmp, index=False))
            self.journal.unlink(missing_ok=True)

    def __enter__(self) -> ResultsJournal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
