"""The ``ecobench`` command: registers one module per command."""

from __future__ import annotations

import inspect
from typing import Annotated

import typer
from rich.markup import escape

from ecobench import __version__
from ecobench.cli import calibrate_throttle, datasets, params, recipe
from ecobench.cli import fit_tyre
from ecobench.cli import optimize_trip
from ecobench.cli import sweep_beta2
from ecobench.cli import fit_torque_limit
from ecobench.cli import fit_thermal
from ecobench.cli import fit_efficiency
from ecobench.cli import run_trip

app = typer.Typer(
    name="ecobench",
    help="Electric two-wheeler test-bench toolkit: fit a parameter set from bench data, then run "
    "closed-loop NMPC eco-driving trials on it.\n\nExit codes: 0 ok, 1 a check failed, 2 bad input, 3 internal error.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"ecobench {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")] = False,
) -> None:
    """ecobench command line."""


app.command("calibrate-throttle", help=calibrate_throttle.HELP)(calibrate_throttle.command)
app.command("fit-thermal", help=fit_thermal.HELP)(fit_thermal.command)
app.command("fit-torque-limit", help=fit_torque_limit.HELP)(fit_torque_limit.command)
app.command("fit-efficiency", help=fit_efficiency.HELP)(fit_efficiency.command)
app.command("optimize-trip", help=optimize_trip.HELP)(optimize_trip.command)
app.command("sweep-beta2", help=sweep_beta2.HELP)(sweep_beta2.command)
app.command("run-trip", help=run_trip.HELP)(run_trip.command)
app.add_typer(params.app, name="params")
app.add_typer(fit_tyre.app, name="fit-tyre")
app.add_typer(datasets.app, name="datasets")
app.add_typer(recipe.app, name="recipe")


def _unwrap(text: str | None) -> str | None:
    """Help prose as paragraphs: the lines of a paragraph joined (the terminal wraps them), while
    example and code lines (indented by two spaces) keep their own lines."""
    if not text:
        return text
    paragraphs = []
    for block in inspect.cleandoc(text).split("\n\n"):
        lines = block.split("\n")
        if any(line.startswith("  ") for line in lines):
            paragraphs.append(block)
        else:
            paragraphs.append(" ".join(line.strip() for line in lines))
    return "\n\n".join(paragraphs)


def _plain(text: str | None) -> str | None:
    """Help text shown as written: rich markup characters escaped (``[thermal.NAME]`` stays)."""
    if not text:
        return text
    return escape(text.replace("\\[", "["))


def _tidy_help(typer_app: typer.Typer) -> None:
    """Unwrap and escape the help of every command of ``typer_app`` (option texts escape their own
    brackets: typer evaluates their annotations afresh each time it builds the command)."""
    for info in typer_app.registered_commands:
        info.help = _plain(_unwrap(info.help))
    for group in typer_app.registered_groups:
        group.typer_instance.info.help = _plain(_unwrap(group.typer_instance.info.help))
        _tidy_help(group.typer_instance)


_tidy_help(app)


def main() -> None:
    """Console-script entry point."""
    app()
