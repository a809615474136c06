"""``ecobench recipe``: run or check a recipe (a chain of ecobench steps)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ecobench.cli.common import DebugOpt, JsonOpt, QuietOpt, cli_errors, emit, finish, info, translate
from ecobench.errors import EcobenchError
from ecobench.recipe import check_recipe, run_recipe

app = typer.Typer(help="Run or check recipes: the pipeline from bench logs to a verdict.", no_args_is_help=True)


@app.command("run", help="Run every step of a recipe into one parameter set and an output folder; writes report.md and report.html.\n\nA failing step stops the recipe (earlier outputs are kept) and its exit code is returned.\n\nExamples:\n\n  ecobench recipe run quick --out out/quick\n\n  ecobench recipe run tyre-sensitivity --json")
def run(
    file: Annotated[Path, typer.Argument(help="Recipe TOML file, or the name of a shipped recipe (ecobench recipe list).")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output folder (default out/<recipe name>).")] = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        def on_step(step):
            status = "ok" if step.exit_code == 0 else f"FAILED (exit {step.exit_code}): {step.error}"
            info(f"  {step.name:<24} {step.seconds:7.2f} s  {status}", quiet or json_out)

        result = run_recipe(file, out, on_step=on_step)
        summary = result.summary()

        def render(console):
            console.print(f"recipe {summary['recipe']}: {len(result.steps)} step(s), report in {result.out_dir / 'report.md'}", markup=False)
            for row in summary["compare"]:
                console.print(f"  {row['label']}: thesis {row['thesis']}, ecobench {row['ecobench']}", markup=False)

        emit(summary, as_json=json_out, quiet=quiet, render=render)
        if result.failed_step:
            failure = EcobenchError(f"recipe stopped at step '{result.failed_step}': {translate(result.steps[-1].error)}")
            failure.exit_code = result.exit_code
            raise failure


@app.command("check", help="Validate a recipe without running it: schema, commands, options, input files.\n\nExample: ecobench recipe check bench")
def check(
    file: Annotated[Path, typer.Argument(help="Recipe TOML file, or the name of a shipped recipe (ecobench recipe list).")],
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        recipe = check_recipe(file)
        emit({"recipe": recipe.recipe.name, "valid": True, "steps": [s.name for s in recipe.steps]},
             as_json=json_out, quiet=quiet,
             render=lambda c: c.print(f"{file}: valid, {len(recipe.steps)} step(s)", markup=False))


@app.command("list", help="List the recipes shipped with ecobench (run one by name: ecobench recipe run quick).\n\nExample: ecobench recipe list")
def list_(
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        from ecobench.recipe import list_recipes

        outcome = list_recipes()
        finish(outcome, as_json=json_out, quiet=quiet,
               render=lambda c: [c.print(f"{r['name']:20s} {r['steps']:3d} steps  {r['description']}", markup=False)
                                 for r in outcome.result])
