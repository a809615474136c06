"""``ecobench datasets``: the bundled drive cycles and routes."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table

from ecobench.cli.common import DebugOpt, JsonOpt, QuietOpt, cli_errors, finish

app = typer.Typer(help="List the bundled datasets (real public drive cycles, routes, bench logs).", no_args_is_help=True)


@app.command("list", help="List every bundled dataset (cycles, routes, bench logs, motor maps, map pictures, tyre files) with its kind (real or synthetic), source and licence.\n\nExample: ecobench datasets list --json")
def list_(
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.datasets import list_datasets

        outcome = list_datasets()
        rows = outcome.result

        def render(console):
            table = Table(title="Bundled datasets")
            for col in ("name", "type", "kind", "km", "description"):
                table.add_column(col)
            for r in rows:
                table.add_row(r["name"], r["type"], r["kind"], str(r.get("distance_km", "")), r["description"])
            console.print(table)
            for name, s in outcome.summary["stand_ins"].items():
                console.print(f"{name}: not public -> stand-in '{s['stand_in']}' ({s['reason']})", markup=False)

        finish(outcome, as_json=json_out, quiet=quiet, render=render)


@app.command("path", help="Print where a bundled dataset is on this machine (name from 'ecobench datasets list', or its path there).\n\nExample: ecobench datasets path bench/throttle_sweep")
def path(
    name: Annotated[str, typer.Argument(help="Dataset name or its path in the datasets folder.")],
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.datasets import PathInputs, dataset_file

        outcome = dataset_file(PathInputs(name=name))
        finish(outcome, as_json=json_out, quiet=quiet, render=lambda c: c.print(outcome.result, markup=False, highlight=False))
