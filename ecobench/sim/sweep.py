"""Seeded parallel sweeps: one engine for Monte Carlo trials, beta2 sweeps, sensitivity studies.

>>> from ecobench.sim.sweep import map_seeded
>>> out = map_seeded(_demo_draw, 4, seed=7, workers=1)
>>> sorted(out) == [0, 1, 2, 3]
True

:func:`map_seeded` runs ``fn(index, seed_sequence)`` for every index, where the seed sequence of
index ``i`` is ``numpy.random.SeedSequence(seed, spawn_key=(i,))`` (the ``i``-th child of
``SeedSequence(seed).spawn(...)``). It depends on the index only, never on which worker runs it or
in which order, so the results are the same for any number of workers and any backend:

* ``workers=1``: in this process, in order (easiest to debug);
* ``workers=W`` (default ``os.cpu_count()``): a ``ProcessPoolExecutor`` with the *spawn* start
  method (safe with CasADi and threads; ``fn`` must be importable, e.g. a module-level function or
  a ``functools.partial`` of one);
* ``scheduler="tcp://host:port"`` (or a ``dask.distributed.Client``): an existing Dask cluster.

:class:`ResultsJournal` streams one row per finished item to a CSV file (flushed per row, so a
crash loses at most the row being written) and reads it back for ``resume``; Parquet output is
written from the journal when the run completes.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ecobench.data.files import atomic_write
from ecobench.errors import InputError

#: columns every journal row carries ahead of the item's own values
INDEX_COLUMNS = ("trial", "run_seed", "run_key")
#: at most this many items are in flight per worker (bounded memory for huge sweeps)
IN_FLIGHT_PER_WORKER = 4


def seed_sequence(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of item ``index`` of a sweep seeded with ``seed``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(index),))


def check_seed(seed: int) -> int:
    """A sweep seed must be a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _call(fn: Callable[[int, np.random.SeedSequence], Any], index: int, seed: int) -> Any:
    """Runs in the worker: the seed sequence is rebuilt there from two integers."""
    return fn(index, seed_sequence(seed, index))


def _demo_draw(index: int, ss: np.random.SeedSequence) -> float:
    return float(np.random.default_rng(ss).random())


# ------------------------------------------------------------------ backends


def _serial(fn, indices: Sequence[int], seed: int) -> Iterator[tuple[int, Any]]:
    for i in indices:
        yield i, _call(fn, i, seed)


def _pool(fn, indices: Sequence[int], seed: int, workers: int) -> Iterator[tuple[int, Any]]:
    pending = iter(indices)
    limit = workers * IN_FLIGHT_PER_WORKER
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        running: dict = {}
        try:
            while True:
                for i in pending:
                    running[pool.submit(_call, fn, i, seed)] = i
                    if len(running) >= limit:
                        break
                if not running:
                    return
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    yield running.pop(future), future.result()
        finally:
            for future in running:
                future.cancel()


def dask_client(scheduler: Any):
    """A ``dask.distributed.Client`` for an address (or the client given); ``InputError`` if unusable."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise InputError("--scheduler needs dask.distributed, an optional dependency: "
                         "pip install 'ecobench[dask]'") from exc
    if isinstance(scheduler, Client):
        return scheduler, False
    address = str(scheduler)
    if "://" not in address:
        raise InputError(f"scheduler address '{address}' should look like tcp://host:8786")
    try:
        return Client(address, timeout="10s", set_as_default=False), True
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc


def _dask(fn, indices: Sequence[int], seed: int, scheduler: Any) -> Iterator[tuple[int, Any]]:
    client, owned = dask_client(scheduler)
    from distributed import as_completed

    futures = {}
    try:
        for i in indices:
            futures[client.submit(_call, fn, i, seed, pure=False)] = i
        for future in as_completed(list(futures), loop=client.loop):
            yield futures[future], future.result()
    finally:
        for future in futures:
            future.cancel()
        if owned:
            client.close()


def iter_seeded(fn: Callable[[int, np.random.SeedSequence], Any], indices: Iterable[int], seed: int, *,
                workers: int | None = None, scheduler: Any = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(index, seed_sequence(seed, index)))`` as items finish (any order)."""
    seed = check_seed(seed)
    indices = [int(i) for i in indices]
    if scheduler is not None:
        if workers is not None:
            raise InputError("give either workers (local processes) or a scheduler (Dask cluster), not both")
        return _dask(fn, indices, seed, scheduler)
    workers = resolve_workers(workers)
    if workers == 1 or len(indices) <= 1:
        return _serial(fn, indices, seed)
    return _pool(fn, indices, seed, min(workers, len(indices)))


def resolve_workers(workers: int | None) -> int:
    """``None`` -> the machine's cores; otherwise a positive integer."""
    if workers is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    return int(workers)


def map_seeded(fn: Callable[[int, np.random.SeedSequence], Any], n: int, seed: int, *,
               indices: Iterable[int] | None = None, workers: int | None = None, scheduler: Any = None,
               on_result: Callable[[int, Any], None] | None = None,
               progress: Callable[[float], None] | None = None) -> dict[int, Any]:
    """Run ``fn`` over ``n`` seeded items (or the given ``indices``) and collect the results.

    Parameters
    ----------
    fn
        ``fn(index, seed_sequence) -> result``; picklable for ``workers > 1`` or a scheduler.
    n, seed
        Number of items and the sweep's seed.
    indices
        Run only these indices (e.g. the ones missing from a results file).
    workers, scheduler
        Local process count (default: all cores) or a Dask scheduler address / client.
    on_result
        Called in this process as each item finishes (e.g. to stream it to a file).
    progress
        Called with 1 for every finished item.

    Returns
    -------
    dict
        index -> result, in index order.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise InputError(f"number of items must be a non-negative integer, got {n!r}")
    todo = range(int(n)) if indices is None else indices
    out: dict[int, Any] = {}
    for index, result in iter_seeded(fn, todo, seed, workers=workers, scheduler=scheduler):
        out[index] = result
        if on_result is not None:
            on_result(index, result)
        if progress is not None:
            progress(1.0)
    return dict(sorted(out.items()))


# ------------------------------------------------------------------ streaming results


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
            raise InputError(f"{existing[0]} exists; pass --resume to continue that run, or choose another file")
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
        data = self.journal.read_bytes()
        keep = data.rfind(b"\n") + 1          # drop a half-written last line
        if keep != len(data):
            self._keep_bytes = keep
        text = data[:keep].decode("utf-8")
        if not text.strip():
            return pd.DataFrame()
        try:
            # pandas reads the shortest-repr floats we write back exactly
            table = pd.read_csv(io.StringIO(text), keep_default_na=False, na_values=["nan"])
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


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% by default); ``(0, 1)`` for ``n = 0``."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return lo, hi
