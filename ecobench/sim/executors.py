"""Seeded parallel executors: one engine for Monte Carlo trials, beta2 sweeps, sensitivity studies.

>>> from ecobench.sim.executors import map_seeded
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

The results of a long run stream to a file through :class:`ecobench.sim.results_journal.ResultsJournal`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from itertools import islice
from multiprocessing import get_context
from typing import Any

import numpy as np

from ecobench.errors import InputError
from ecobench.interrupts import ignore_in_worker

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


def _serial(fn, indices: Iterable[int], seed: int) -> Iterator[tuple[int, Any]]:
    for i in indices:
        yield i, _call(fn, i, seed)


def _spawn_pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=ignore_in_worker)


def _no_op() -> None:
    return None


class LocalPool:
    """One spawn process pool for several sweeps of a run (a Monte Carlo run's xi-table jobs, then
    its trials): the workers start, and import, once.

    :meth:`start` starts every worker at once without waiting for them, so their imports overlap
    whatever the parent does next (compiling the NMPC). Used as a context manager it shuts the
    pool down on the way out, and terminates the workers at once when an exception (a signal)
    passes through. A sweep on it that stops early terminates the workers too: the pool is then
    spent.
    """

    def __init__(self, workers: int) -> None:
        self.workers = resolve_workers(workers)
        self.executor = _spawn_pool(self.workers)

    def start(self, warm: Callable[[], Any] | None = None) -> None:
        """Start the workers now; each runs ``warm`` (module level, e.g. its imports) first."""
        for _ in range(self.workers):
            self.executor.submit(warm or _no_op)

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.executor.shutdown(wait=True)
        else:
            stop_pool(self.executor)


def _pool(fn, indices: Iterable[int], seed: int, workers: int,
          shared: LocalPool | None = None) -> Iterator[tuple[int, Any]]:
    """Items on a spawn process pool (its own, or ``shared``), at most ``workers *
    IN_FLIGHT_PER_WORKER`` in flight.

    If the consumer stops early (an exception, a signal, ``close()``), the workers are terminated
    at once rather than left to finish the trips in flight: nothing is left running. A pool of its
    own is shut down when the items are done; a shared one is left to its owner.
    """
    pending = iter(indices)
    limit = workers * IN_FLIGHT_PER_WORKER
    pool = shared.executor if shared is not None else _spawn_pool(workers)
    running: dict = {}
    finished = False
    try:
        while True:
            for i in pending:
                running[pool.submit(_call, fn, i, seed)] = i
                if len(running) >= limit:
                    break
            if not running:
                finished = True
                return
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                yield running.pop(future), future.result()
    finally:
        if not finished:
            stop_pool(pool)
        elif shared is None:
            pool.shutdown(wait=True)


def stop_pool(pool: ProcessPoolExecutor, grace_s: float = 2.0) -> None:
    """Terminate a pool's workers now (SIGTERM, then SIGKILL after ``grace_s``) and shut it down.

    The pool's shutdown runs a management thread of its own that also reaps workers; a worker it
    has not finished with is killed again until it is gone (at most ``2 * grace_s`` more)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(grace_s)
    deadline = time.monotonic() + 2 * grace_s
    while time.monotonic() < deadline:
        alive = [process for process in processes if process.is_alive()]
        if not alive:
            return
        for process in alive:
            process.kill()
            process.join(0.05)


def dask_client(scheduler: Any):
    """A ``dask.distributed.Client`` for an address (or the client given); ``InputError`` if unusable."""
    try:
        from distributed import Client
    except ImportError as exc:
        from ecobench import DISTRIBUTION

        raise InputError(f"a Dask `scheduler` needs dask.distributed, an optional dependency: "
                         f"pip install '{DISTRIBUTION}[dask]'") from exc
    if isinstance(scheduler, Client):
        return scheduler, False
    address = str(scheduler)
    if "://" not in address:
        raise InputError(f"scheduler address '{address}' should look like tcp://host:8786")
    try:
        return Client(address, timeout="10s", set_as_default=False), True
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc


def _dask(fn, indices: Iterable[int], seed: int, scheduler: Any) -> Iterator[tuple[int, Any]]:
    """Items on a Dask cluster, at most ``threads * IN_FLIGHT_PER_WORKER`` submitted at a time (the
    cluster's threads when the client connects; a lazy index range of any size is never listed)."""
    client, owned = dask_client(scheduler)
    from distributed import as_completed

    pending = iter(indices)
    threads = sum((client.nthreads() or {}).values())
    limit = max(threads, 1) * IN_FLIGHT_PER_WORKER
    futures: dict = {}
    queue = as_completed(loop=client.loop)

    def submit(count: int) -> None:
        for i in islice(pending, count):
            future = client.submit(_call, fn, i, seed, pure=False)
            futures[future] = i
            queue.add(future)

    try:
        submit(limit)
        for future in queue:
            index = futures.pop(future)
            submit(1)
            yield index, future.result()
    finally:
        for future in futures:
            future.cancel()
        if owned:
            client.close()


def iter_seeded(fn: Callable[[int, np.random.SeedSequence], Any], indices: Iterable[int], seed: int, *,
                workers: int | None = None, scheduler: Any = None,
                pool: LocalPool | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(index, seed_sequence(seed, index)))`` as items finish (any order).

    ``indices`` is read lazily (a ``range`` of any length or a generator is never listed): only
    the items in flight are held. Close the iterator (or let an exception pass through it) to stop
    early; a local pool's workers are then terminated. ``pool``: run the items on that
    :class:`LocalPool` (at most ``workers`` of its processes busy) instead of starting one.
    """
    seed = check_seed(seed)
    if scheduler is not None:
        if workers is not None:
            raise InputError("give either workers (local processes) or a scheduler (Dask cluster), not both")
        return _dask(fn, _as_ints(indices), seed, scheduler)
    workers = resolve_workers(workers)
    size = _known_size(indices)
    if workers == 1 or (size is not None and size <= 1):
        return _serial(fn, _as_ints(indices), seed)
    if pool is not None:
        workers = min(workers, pool.workers)
    return _pool(fn, _as_ints(indices), seed, workers if size is None else min(workers, size), pool)


def _known_size(indices: Iterable[int]) -> int | None:
    """The number of indices when it is known without reading them (a range, a list...)."""
    try:
        return len(indices)      # type: ignore[arg-type]
    except (TypeError, OverflowError):   # a generator; a range longer than sys.maxsize
        return None


def _as_ints(indices: Iterable[int]) -> Iterator[int]:
    for i in indices:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0:
            raise InputError(f"item index must be a non-negative integer, got {i!r}")
        yield int(i)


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
