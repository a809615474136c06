"""Options and behaviour shared by every command.

* ``--json`` prints the command's result as one JSON document on stdout (the library's dict);
  otherwise a readable rich view. ``--quiet`` prints nothing but errors. ``--debug`` shows full
  tracebacks.
* Errors: :func:`cli_errors` turns an :class:`~ecobench.errors.EcobenchError` into one line on
  stderr and its exit code (1 check failed, 2 bad input); anything else is an internal error
  (exit 3) with a hint to rerun with ``--debug``.
* :func:`progress` gives a rich progress bar that is off with ``--quiet`` or when stdout is not a
  terminal (CI logs stay clean).
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from ecobench.errors import EXIT_INTERNAL, EcobenchError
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
    """Map exceptions to one stderr line and an exit code (see module docstring)."""
    try:
        yield
    except typer.Exit:
        raise
    except EcobenchError as exc:
        if debug:
            raise
        stderr.print(f"error: {flag_names(str(exc))}", markup=False)
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt:
        stderr.print("interrupted", markup=False)
        raise typer.Exit(130) from None
    except Exception as exc:  # a bug: say so, keep the traceback behind --debug
        if debug:
            raise
        first = str(exc).splitlines()[0] if str(exc) else ""
        stderr.print(f"internal error: {type(exc).__name__}: {first} (rerun with --debug and report it)", markup=False)
        raise typer.Exit(EXIT_INTERNAL) from None


def flag_names(message: str) -> str:
    """A library message with its inputs named in backticks (```wheel_radius_m```) as options (``--wheel-radius-m``)."""
    return re.sub(r"`([a-z][a-z0-9_]*)`", lambda m: "--" + m.group(1).replace("_", "-"), message)


def raise_for_checks(result: Any) -> None:
    """Exit 1 with one stderr line when a fit's self-check failed (before anything is written).

    The line is ``error: check NAME failed (value V, limit L): message``.
    """
    from ecobench.checks import failure_line
    from ecobench.errors import CheckFailed

    failed = getattr(result, "failed_check", None)
    if failed is not None:
        raise CheckFailed(failure_line(failed))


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


def require_writable(path: Path | None, what: str) -> None:
    """Refuse an output path whose folder does not exist, before any work is done."""
    if path is not None and not path.resolve().parent.is_dir():
        from ecobench.errors import InputError

        raise InputError(f"{path}: folder for the {what} does not exist")
