"""The executors read their indices lazily: a range of any length starts at once, and closing the
iterator early stops a local pool's workers."""

from __future__ import annotations

import itertools

from ecobench.sim.executors import LocalPool, _demo_draw, iter_seeded, map_seeded


def test_a_huge_range_is_never_listed():
    items = iter_seeded(_demo_draw, range(10**18), seed=1, workers=1)
    first = list(itertools.islice(items, 3))
    items.close()
    assert [i for i, _ in first] == [0, 1, 2]
    assert [v for _, v in first] == [map_seeded(_demo_draw, 3, seed=1, workers=1)[i] for i in range(3)]


def test_a_generator_of_indices_and_early_close_of_a_pool():
    items = iter_seeded(_demo_draw, (i for i in itertools.count()), seed=1, workers=2)
    got = dict(itertools.islice(items, 5))
    pool_frame = items.gi_frame
    assert pool_frame is not None
    pool = pool_frame.f_locals["pool"]
    processes = list(pool._processes.values())
    items.close()                      # the consumer stops: the workers are terminated
    assert processes and not any(p.is_alive() for p in processes), processes
    assert all(got[i] == map_seeded(_demo_draw, 1, seed=1, indices=[i], workers=1)[i] for i in got)


def _worker_pid(index, ss) -> int:
    import os

    return os.getpid()


def test_one_pool_for_two_sweeps_starts_its_workers_once():
    """A Monte Carlo run's table jobs and trials share one pool: the second sweep runs on the
    processes the first one used, with the same results as in this process."""
    import os

    with LocalPool(2) as pool:
        pool.start()
        first = dict(iter_seeded(_worker_pid, range(6), seed=1, pool=pool, workers=2))
        draws = dict(iter_seeded(_demo_draw, range(6), seed=3, pool=pool, workers=2))
        second = dict(iter_seeded(_worker_pid, range(6), seed=1, pool=pool, workers=2))
        processes = list(pool.executor._processes.values())
    assert len(processes) == 2 and not any(p.is_alive() for p in processes)   # shut down on the way out
    assert set(second.values()) <= {p.pid for p in processes} and set(first.values()) <= {p.pid for p in processes}
    assert os.getpid() not in set(first.values())
    assert draws == dict(map_seeded(_demo_draw, 6, seed=3, workers=1))


def test_an_exception_through_a_shared_pool_terminates_its_workers():
    try:
        with LocalPool(2) as pool:
            pool.start()
            items = iter_seeded(_demo_draw, itertools.count(), seed=1, pool=pool, workers=2)
            next(items)
            processes = list(pool.executor._processes.values())
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert processes and not any(p.is_alive() for p in processes), processes
