"""Stopping on SIGINT / SIGTERM: an interruption is never taken for a result.

:func:`handle_signals` (used by the command line) turns SIGINT and SIGTERM into an
:class:`Interrupted` exception raised in the main thread, so ``finally`` blocks run: worker
processes are terminated, the results file is flushed and closed, temporary files are removed.
It also records the signal, because a native solver may swallow the exception (CasADi reports a
solver error, IPOPT a warning, and the Python error is cleared): code that runs such a solver calls
:func:`check` after it, which raises again if a signal arrived meanwhile.

>>> from ecobench.interrupts import check, requested
>>> requested() is None
True
>>> check()   # nothing pending: returns
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["Interrupted", "handle_signals", "check", "requested", "exit_code"]

#: the signal that stopped this process's work (None: none did)
_pending: int | None = None


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal (``signum``); not an error of the inputs."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def requested() -> int | None:
    """The signal received since :func:`handle_signals` started, or ``None``."""
    return _pending


def check() -> None:
    """Raise :class:`Interrupted` if a signal arrived (after a call that may have swallowed it)."""
    if _pending is not None:
        raise Interrupted(_pending)


def exit_code(exc: BaseException | None = None) -> int:
    """The shell's convention: 128 + the signal number (130 SIGINT, 143 SIGTERM)."""
    signum = getattr(exc, "signum", None) or _pending or signal.SIGINT
    return 128 + int(signum)


def _handler(signum: int, frame: object) -> None:
    global _pending
    first = _pending is None
    _pending = int(signum)
    if first:          # a second signal during the clean-up only records itself: the clean-up is short
        raise Interrupted(signum)


@contextmanager
def handle_signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` inside the block (main thread only)."""
    global _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _pending = None
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in saved:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, previous in saved.items():
            signal.signal(s, previous)
        _pending = None


def ignore_in_worker() -> None:
    """In a worker process: SIGINT (a terminal's Ctrl-C reaches the whole process group) is left to
    the parent, which stops the workers itself; SIGTERM keeps its default (end at once)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
