"""The ``ecobench`` command: registers one module per command."""

from __future__ import annotations

from typing import Annotated

import typer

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
    add_completion=False,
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


def main() -> None:
    """Console-script entry point."""
    app()
