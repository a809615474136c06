"""``ecobench params``: show, validate and create parameter sets."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from ecobench.cli.common import DebugOpt, JsonOpt, QuietOpt, cli_errors, finish

app = typer.Typer(help="Show, validate and create parameter-set files (TOML).", no_args_is_help=True)


def _flatten(data: dict, prefix: str = "") -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else key
        if key in ("sources", "provenance"):
            continue
        if isinstance(value, dict):
            rows += _flatten(value, path)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for i, item in enumerate(value):
                rows += _flatten(item, f"{path}[{i}]")
        elif isinstance(value, list) and len(value) > 6:
            rows.append((path, f"[{len(value)} values: {value[0]:g} .. {value[-1]:g}]" if isinstance(value[0], (int, float)) else f"[{len(value)} rows]"))
        else:
            rows.append((path, f"{value:.6g}" if isinstance(value, float) else str(value)))
    return rows


@app.command("show", help="Print a parameter set as a readable table, one block per section.\n\nExamples:\n\n  ecobench params preset test-bench -o bench.params.toml\n\n  ecobench params show bench.params.toml")
def show(
    file: Annotated[Path, typer.Argument(help="Parameter-set TOML file.")],
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.params import ShowInputs, show as show_step

        outcome = show_step(ShowInputs(file=file))
        data = outcome.summary

        def render(console):
            for section, body in data.items():
                if not isinstance(body, dict):
                    continue
                table = Table(title=escape(f"[{section}]"), title_justify="left", show_header=False)
                table.add_column("key", style="bold")
                table.add_column("value")
                table.add_column("source", style="dim")
                sources = body.get("sources", {})
                for key, value in _flatten(body):
                    table.add_row(escape(key), escape(value), escape(sources.get(key.split(".")[0].split("[")[0], "")))
                console.print(table)
                prov = body.get("provenance")
                if prov:
                    console.print(
                        f"  provenance: {prov['command']} | {prov.get('input_file')} sha256 {str(prov.get('input_sha256'))[:12]}"
                        f" | ecobench {prov['ecobench_version']} | {prov['created_utc']}", style="dim", markup=False)

        finish(outcome, as_json=json_out, quiet=quiet, render=render)


@app.command("validate", help="Check a parameter set against the schema: exit 0 when valid, 2 with the key's path when not.\n\nExamples:\n\n  ecobench params preset test-bench -o bench.params.toml\n\n  ecobench params validate bench.params.toml")
def validate(
    file: Annotated[Path, typer.Argument(help="Parameter-set TOML file.")],
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.params import ShowInputs, validate as validate_step

        outcome = validate_step(ShowInputs(file=file))
        sections = outcome.summary["sections"]
        finish(outcome, as_json=json_out, quiet=quiet,
               render=lambda c: c.print(f"{file}: valid ({', '.join(sections) or 'no sections'})", markup=False))


@app.command("preset", help="Write a shipped preset to a file (refuses to overwrite without --force).\n\nExamples:\n\n  ecobench params preset test-bench -o bench.params.toml\n\n  ecobench params preset --list")
def preset(
    name: Annotated[str | None, typer.Argument(help="Preset name (see --list).")] = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="File to write.")] = None,
    force: Annotated[bool, typer.Option(help="Overwrite an existing file.")] = False,
    list_: Annotated[bool, typer.Option("--list", help="List the presets.")] = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.steps.params import PresetInputs, preset as preset_step

        outcome = preset_step(PresetInputs(name=name, output=output, force=force, list_only=list_))
        if "presets" in outcome.summary:
            rows = outcome.summary["presets"]
            finish(outcome, as_json=json_out, quiet=quiet,
                   render=lambda c: [c.print(f"{n:14s} {s}", markup=False) for n, s in rows.items()])
            return
        finish(outcome, as_json=json_out, quiet=quiet, render=lambda c: c.print(f"wrote preset {name} to {output}", markup=False))
