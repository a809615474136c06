"""Options and behaviour shared by every command: the only place, with the command modules, that
knows option names.

* ``--json`` prints the command's result as one JSON document on stdout (the library's dict);
  otherwise a readable rich view. ``--quiet`` prints nothing but errors. ``--debug`` shows full
  tracebacks.
* Errors: :func:`cli_errors` turns an :class:`~ecobench.errors.EcobenchError` into one line on
  stderr and its exit code (1 check failed, 2 bad input); anything else is an internal error
  (exit 3) with a hint to rerun with ``--debug``. The library names an input between backticks
  (`` `wheel_radius_m` ``); the line shows the command's flag for it (``--wheel-radius-m``).
* :func:`finish` prints a step's outcome and exits 1 naming the first failed check.
* :func:`progress` gives a rich progress bar that is off with ``--quiet`` or when stdout is not a
  terminal (CI logs stay clean).
"""

from __future__ import annotations

import json
import re
import shlex
import signal
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from ecobench import interrupts
from ecobench.errors import EXIT_BAD_INPUT, EXIT_CHECK_FAILED, EXIT_INTERNAL, EcobenchError
from ecobench.interrupts import handle_signals
from ecobench.jsonable import jsonable

JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as one JSON document on stdout.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")]
DebugOpt = Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.")]
ParamsOpt = Annotated[Path, typer.Option("--params", "-p", help="Parameter-set TOML file to update (created if missing).")]
ColumnOpt = Annotated[list[str] | None, typer.Option("--column", help="KEY=NAME: read the column ecobench calls KEY from the file's column NAME (repeatable).")]
PolePairsOpt = Annotated[int | None, typer.Option("--pole-pairs", help="Motor pole pairs, to turn an erpm column (electrical rpm) into a speed.")]
PlotOpt = Annotated[Path | None, typer.Option("--plot", help="Write a figure (PNG) to this file.")]

stdout = Console(soft_wrap=True)
stderr = Console(stderr=True, soft_wrap=True, highlight=False)


@contextmanager
def cli_errors(debug: bool = False) -> Iterator[None]:
    """Map exceptions to one stderr line and an exit code (see module docstring).

    SIGINT and SIGTERM stop the command through its clean-up (workers terminated, files closed,
    temporary files removed) and exit 130 / 143; a result computed while a signal arrived is
    discarded (a solver may have swallowed the signal), never reported.
    """
    with handle_signals(), _quiet_numeric_warnings():
        try:
            yield
            interrupts.check()
        except typer.Exit as exc:
            if getattr(exc, "exit_code", 0) == 0 and interrupts.requested() is not None:
                _interrupted(None)
            raise
        except KeyboardInterrupt as exc:
            _interrupted(exc)
        except EcobenchError as exc:
            if debug:
                raise
            stderr.print(f"error: {translate(str(exc))}", markup=False)
            raise typer.Exit(exc.exit_code) from None
        except (OverflowError, FloatingPointError) as exc:
            if debug:
                raise
            stderr.print(f"error: a number in the inputs is too large to compute with ({exc}); check the ranges given",
                         markup=False)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except RecursionError:
            if debug:
                raise
            stderr.print("error: an input is nested too deeply to read (a damaged or hostile file?)", markup=False)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except Exception as exc:  # a bug: say so, keep the traceback behind --debug
            if debug:
                raise
            first = str(exc).splitlines()[0] if str(exc) else ""
            stderr.print(f"internal error: {type(exc).__name__}: {first} (rerun with --debug and report it)", markup=False)
            raise typer.Exit(EXIT_INTERNAL) from None


def _interrupted(exc: BaseException | None) -> None:
    code = interrupts.exit_code(exc)
    stderr.print(f"interrupted ({signal.Signals(code - 128).name}): stopped, nothing reported", markup=False)
    raise typer.Exit(code) from None


@contextmanager
def _quiet_numeric_warnings() -> Iterator[None]:
    """numpy / lmfit RuntimeWarnings (overflow, invalid value) are not the tool's words: a command
    checks its inputs and its fits' results itself and says what is wrong in its own message."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with np.errstate(all="ignore"):
            yield


def emit(result: dict[str, Any], *, as_json: bool, quiet: bool, render: Callable[[Console], None]) -> None:
    """Print a command's result: JSON, a rich view, or nothing."""
    if as_json:
        sys.stdout.write(json.dumps(jsonable(result), indent=2, allow_nan=False) + "\n")
    elif not quiet:
        render(stdout)


def info(message: str, quiet: bool = False) -> None:
    """A status line on stderr (keeps stdout clean for ``--json``)."""
    if not quiet:
        stderr.print(message, markup=False)


def kv_table(title: str, rows: list[tuple[str, Any]]) -> Table:
    """A two-column table of name / value."""
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("name", style="bold")
    table.add_column("value")
    for name, value in rows:
        table.add_row(name, f"{value:.6g}" if isinstance(value, float) else str(value))
    return table


def progress_enabled(quiet: bool) -> bool:
    return not quiet and sys.stdout.isatty() and sys.stderr.isatty()


@contextmanager
def progress(description: str, total: float | None, quiet: bool, unit: str = "") -> Iterator[Callable[[float], None]]:
    """A progress bar on stderr; yields ``advance(amount)``. Silent when not a terminal."""
    bar = Progress(
        TextColumn("[progress.description]{task.description}"), BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.1f} " + unit), TimeRemainingColumn(),
        console=stderr, disable=not progress_enabled(quiet), transient=True,
    )
    with bar:
        task = bar.add_task(description, total=total)
        yield lambda amount: bar.advance(task, amount)


def _click_context():
    """The running click context (typer >= 0.25 runs on its own vendored click), or ``None``."""
    for module in ("typer._click.globals", "click.globals"):
        try:
            ctx = __import__(module, fromlist=["get_current_context"]).get_current_context(silent=True)
        except ImportError:
            continue
        if ctx is not None:
            return ctx
    return None


def flag_names() -> dict[str, str]:
    """Input name -> the running command's flag (or argument metavar) for it."""
    ctx = _click_context()
    if ctx is None or ctx.command is None:
        return {}
    names = {}
    for param in ctx.command.params:
        opts = [o for o in getattr(param, "opts", []) if o.startswith("--")]
        for opt in opts:   # the input a flag feeds may be named after the flag or after the parameter
            names.setdefault(opt[2:].replace("-", "_"), opt)
        if opts:
            names[param.name] = opts[0]
        elif getattr(param, "param_type_name", "") == "argument":
            names[param.name] = (param.metavar or param.name).upper()
    return names


_NAME = re.compile(r"`([A-Za-z_][A-Za-z0-9_]*)`")


def translate(message: str) -> str:
    """A library message with each `` `input` `` shown as the running command's flag for it."""
    names = flag_names()
    return _NAME.sub(lambda m: names.get(m.group(1), m.group(1)), message)


def current_command_line() -> str:
    """The running command line, rebuilt from the click context (also in-process, e.g. under a
    test runner), else from ``sys.argv``: what a written table's provenance records."""
    ctx = _click_context()
    if ctx is None or ctx.command is None:
        return shlex.join(["ecobench", *sys.argv[1:]])
    words = ctx.command_path.split()
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if value is None or value == param.default or value is False or value == ():
            continue
        flag = param.opts[0] if getattr(param, "param_type_name", "") == "option" else None
        values = value if isinstance(value, (list, tuple)) else [value]
        if flag is None:
            words += [str(v) for v in values]
        elif value is True:
            words.append(flag)
        else:
            words += [flag, *(str(v) for v in values)]
    return shlex.join(words)


def step_context(quiet: bool):
    """The context a command runs its step in: its command line, and a progress bar on a terminal."""
    from ecobench.steps.base import StepContext

    return StepContext(command_line=current_command_line(),
                       progress=lambda description, total, unit: progress(description, total, quiet, unit))


def finish(outcome, *, as_json: bool, quiet: bool, render: Callable[[Console], None]) -> None:
    """Print a step's outcome (its JSON document or the rich view) and exit 1 when a check failed."""
    emit(outcome.to_json(), as_json=as_json, quiet=quiet, render=render)
    if not outcome.passed:
        stderr.print(f"error: {translate(outcome.failure_message())}", markup=False)
        raise typer.Exit(EXIT_CHECK_FAILED)


def render_checks(console: Console, outcome) -> None:
    """The failed checks and the files written, under a command's own view."""
    for check in outcome.checks:
        if not check.passed:
            console.print(f"check {check.name}: FAILED ({translate(check.message)})", markup=False, highlight=False)
    for role, path in outcome.files.items():
        console.print(f"wrote {path}" + (f" ({', '.join(f'[{s}]' for s in outcome.sections)})" if role == "params" else ""),
                      markup=False, highlight=False)
