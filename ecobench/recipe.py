"""Recipes: a TOML list of ecobench steps that builds one parameter set and an output folder.

A recipe chains the commands a user would type (``calibrate-throttle``, ``fit-torque-limit``,
``fit-efficiency``, ``fit-thermal``, ``fit-tyre pacejka`` / ``sensitivity``, ``run-trip``,
``sweep-beta2``, ``optimize-trip``, ``params validate`` / ``preset``...). Each step calls the
library step of that command (:mod:`ecobench.steps`) with the step's ``inputs``; its JSON document
is kept as ``<out>/steps/<name>.json``. A failing step stops the recipe (earlier outputs are kept)
and the run exits with that step's code. The format::

    [recipe]
    name = "quick"                   # letters, digits, '-' and '_'
    description = "..."
    preset = "test-bench"            # optional: start the parameter set from a preset
    params = "quick.params.toml"     # parameter-set file name inside the output folder

    [[steps]]
    name = "throttle"                # unique; defaults to the command
    command = "calibrate-throttle"   # a command name, e.g. "fit-tyre pacejka"
    inputs = { data = "{datasets}/bench/throttle_sweep.csv", max_rms = 0.5, plot = "{out}/throttle.png" }
    params = true                    # pass the recipe's parameter set (default: when the step takes one)

    [[compare]]                      # rows of the report's thesis-versus-ecobench table
    label = "throttle slope (V per m/s)"
    thesis = 0.10834
    value = "throttle.values.volts_per_mps"   # step name, then keys into its JSON
    note = "eq. 5.1 line"

Input names are the step's (``ecobench.steps.calibrate_throttle.ThrottleInputs``...). Placeholders
in input values: ``{datasets}`` (bundled data), ``{recipe_dir}``, ``{out}``, ``{params}``.

Every file a recipe writes stays inside its output folder: the parameter-set name and the step
names are plain names, and every output input of a step (a plot, a trace, a preset's file...) must
resolve inside the output folder; ``check_recipe`` refuses anything else before a step runs.
"""

from __future__ import annotations

import dataclasses
import os
import re
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ecobench.data.cycles import dataset_path
from ecobench.errors import EXIT_INTERNAL, EcobenchError, InputError

#: suffixes of the files a step reads (hashed into the report's inputs table)
INPUT_SUFFIXES = (".csv", ".png", ".jpg", ".jpeg", ".mat", ".tir", ".toml")
#: a recipe, step or parameter-set name: no separators, no dots at the start
PLAIN_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
#: the most steps one recipe may hold
MAX_STEPS = 500


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _plain(value: str, what: str) -> str:
    if not PLAIN_NAME.match(value) or ".." in value:
        raise ValueError(f"{what} '{value}' must be a plain name (letters, digits, '-', '_', '.'; no folders)")
    return value


class RecipeInfo(_Strict):
    name: str
    description: str = ""
    preset: str | None = None
    params: str = "params.toml"

    @model_validator(mode="after")
    def _names(self) -> RecipeInfo:
        _plain(self.name, "recipe name")
        _plain(self.params, "parameter-set file name")
        if not self.params.endswith(".toml"):
            raise ValueError(f"parameter-set file name '{self.params}' must end with .toml")
        return self


class Step(_Strict):
    command: str
    name: str = ""
    inputs: dict[str, Any] = Field(default_factory=dict)
    params: bool | None = None
    description: str = ""

    @model_validator(mode="after")
    def _name(self) -> Step:
        if not self.name:
            self.name = self.command.replace(" ", "-")
        _plain(self.name, "step name")
        return self


class Compare(_Strict):
    label: str
    thesis: float | str
    value: str
    note: str = ""
    unit: str = ""


class Recipe(_Strict):
    recipe: RecipeInfo
    steps: list[Step] = Field(min_length=1, max_length=MAX_STEPS)
    compare: list[Compare] = Field(default_factory=list)

    @model_validator(mode="after")
    def _unique(self) -> Recipe:
        names = [s.name for s in self.steps]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"step names must be unique; repeated: {', '.join(sorted(dup))}")
        return self


@dataclass
class StepRun:
    """One step of a recipe run: what it was given and how it ended."""

    name: str
    command: str
    inputs: dict[str, Any]
    exit_code: int
    seconds: float
    result: dict | None
    error: str = ""


@dataclass
class RecipeRun:
    recipe: Recipe
    path: Path
    out_dir: Path
    params_path: Path
    steps: list[StepRun] = field(default_factory=list)
    interrupted: bool = False

    @property
    def exit_code(self) -> int:
        if self.interrupted:
            return 130
        return next((s.exit_code for s in self.steps if s.exit_code != 0), 0)

    @property
    def failed_step(self) -> str | None:
        return next((s.name for s in self.steps if s.exit_code != 0), None)

    @property
    def passed(self) -> bool:
        return self.exit_code == 0

    def compare_rows(self) -> list[dict]:
        """The thesis-versus-ecobench rows with the measured values filled in."""
        return compare_rows(self)

    def expand(self, value: Any) -> Any:
        """An input value with the placeholders of this run replaced."""
        return _expand(value, _mapping(self.path, self.out_dir, self.params_path))

    def summary(self) -> dict:
        from ecobench import __version__

        return {
            "ecobench_version": __version__, "passed": self.passed,
            "checks": [{"name": f"step.{s.name}", "value": s.exit_code, "limit": 0, "passed": s.exit_code == 0,
                        "kind": "step", "message": s.error} for s in self.steps],
            "recipe": self.recipe.recipe.name, "recipe_file": str(self.path), "out_dir": str(self.out_dir),
            "params_file": str(self.params_path), "exit_code": self.exit_code, "failed_step": self.failed_step,
            "interrupted": self.interrupted,
            "steps": [{"name": s.name, "command": s.command, "exit_code": s.exit_code, "seconds": round(s.seconds, 3),
                       "error": s.error, "inputs": s.inputs} for s in self.steps],
            "compare": compare_rows(self),
        }


# --------------------------------------------------------------------------------------------
# reading and checking


def recipes_root() -> Path:
    """The shipped recipes: ``recipes/`` beside the package in a source tree, else the installed
    ``ecobench.recipes``."""
    source_tree = Path(__file__).resolve().parents[1] / "recipes"
    if (source_tree / "quick.toml").is_file():
        return source_tree
    from importlib import resources

    return Path(str(resources.files("ecobench.recipes")))


def shipped_recipes() -> dict[str, Path]:
    """Name -> file of every shipped recipe."""
    return {p.stem: p for p in sorted(recipes_root().glob("*.toml"))}


def recipe_path(name_or_path: str | os.PathLike) -> Path:
    """A recipe file: the path given when it exists, else the shipped recipe of that name
    (``quick`` or ``quick.toml``)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    shipped = shipped_recipes()
    stem = p.name[:-5] if p.name.endswith(".toml") else p.name
    if p.parent == Path(".") and stem in shipped:
        return shipped[stem]
    raise InputError(f"{p}: recipe not found (a file, or a shipped recipe: {', '.join(shipped)})")


def list_recipes():
    """The shipped recipes with their descriptions, as a step outcome (``recipe list``)."""
    from ecobench.steps.base import StepOutcome

    rows = []
    for name, path in shipped_recipes().items():
        recipe = load_recipe(path)
        rows.append({"name": name, "description": recipe.recipe.description, "steps": len(recipe.steps), "file": path.name})
    return StepOutcome("recipe list", rows, {"recipes": rows})


def load_recipe(path: str | os.PathLike) -> Recipe:
    """Read and validate a recipe file or a shipped recipe by name (errors name the key path)."""
    p = recipe_path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file (expected a TOML recipe)") from None
    except RecursionError:
        raise InputError(f"{p}: nested too deeply to be a recipe") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML ({exc})") from None
    try:
        return Recipe.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"].removeprefix("Value error, ")
        raise InputError(f"{p}: {loc}: {msg}") from None


def _expand(value: Any, mapping: dict[str, str]) -> Any:
    if isinstance(value, str):
        for key, rep in mapping.items():
            value = value.replace("{" + key + "}", rep)
        return value
    if isinstance(value, list):
        return [_expand(v, mapping) for v in value]
    return value


def _mapping(path: Path, out_dir: Path, params_path: Path) -> dict[str, str]:
    return {"datasets": str(dataset_path("")).rstrip("/"), "recipe_dir": str(path.resolve().parent),
            "out": str(out_dir), "params": str(params_path)}


def _inside(path: Path, folder: Path) -> bool:
    real, root = Path(os.path.realpath(path)), Path(os.path.realpath(folder))
    return real == root or root in real.parents


def step_inputs(step: Step, mapping: dict[str, str], out_dir: Path, params_path: Path):
    """The step's inputs dataclass: placeholders expanded, the recipe's parameter set passed,
    every output inside the output folder (else :class:`InputError` naming the step and input)."""
    from ecobench.steps import STEPS
    from ecobench.steps.base import build_inputs, output_names

    if step.command not in STEPS:
        raise InputError(f"step '{step.name}': unknown command '{step.command}'; known: {', '.join(sorted(STEPS))}")
    cls, _ = STEPS[step.command]
    values = {k: _expand(v, mapping) for k, v in step.inputs.items()}
    takes_params = "params" in {f.name for f in dataclasses.fields(cls)}
    if step.params is True and not takes_params:
        raise InputError(f"step '{step.name}': {step.command} does not take the parameter set")
    if takes_params and step.params is not False and "params" not in values:
        values["params"] = str(params_path)
    inputs = build_inputs(cls, values, f"step '{step.name}' ({step.command})")
    outputs = output_names(cls) + (["params"] if takes_params else [])
    for name in outputs:
        target = getattr(inputs, name)
        if target is not None and not _inside(Path(target), out_dir):
            raise InputError(f"step '{step.name}': input '{name}' = {target} is outside the output folder {out_dir}; "
                             "a recipe writes only inside its output folder ({out}/...)")
    return inputs


def check_recipe(path: str | os.PathLike, out_dir: str | os.PathLike | None = None) -> Recipe:
    """Validate a recipe without running it: schema, commands, inputs, input files, output paths."""
    path = recipe_path(path)
    recipe = load_recipe(path)
    out = Path(out_dir) if out_dir is not None else Path("out") / recipe.recipe.name
    params_path = out / recipe.recipe.params
    mapping = _mapping(path, out, params_path)
    for step in recipe.steps:
        inputs = step_inputs(step, mapping, out, params_path)
        for name, raw in step.inputs.items():   # inputs made by earlier steps ({out}, {params}) cannot be checked yet
            for item in (raw if isinstance(raw, list) else [raw]):
                if not isinstance(item, str) or "{out}" in item or "{params}" in item:
                    continue
                arg = Path(_expand(item, mapping))
                if arg.suffix.lower() in INPUT_SUFFIXES and not arg.exists() and name not in _outputs(inputs):
                    raise InputError(f"step '{step.name}': input file {arg} not found")
    if recipe.recipe.preset:
        from ecobench.params.presets import load_preset

        load_preset(recipe.recipe.preset)
    steps = {s.name for s in recipe.steps}
    for row in recipe.compare:
        if row.value.split(".")[0] not in steps:
            raise InputError(f"compare '{row.label}': value '{row.value}' names no step ({', '.join(sorted(steps))})")
    return recipe


def _outputs(inputs) -> list[str]:
    from ecobench.steps.base import output_names

    return output_names(type(inputs))


# --------------------------------------------------------------------------------------------
# running


def run_recipe(path: str | os.PathLike, out_dir: str | os.PathLike | None = None, *, on_step=None) -> RecipeRun:
    """Run every step of a recipe in order, stopping at the first failure.

    Parameters
    ----------
    out_dir
        Output folder (default ``out/<recipe name>``); created if missing; an existing file there
        is refused.
    on_step
        Called with each :class:`StepRun` as it finishes (progress display).

    The report (``report.md`` and ``report.html``) is written when the run starts (saying it is
    running) and again, atomically, when it ends, whatever the end: finished, stopped at a failing
    step, or interrupted.
    """
    import json

    from ecobench.data.files import atomic_write_text
    from ecobench.report.recipe import write_report

    path = recipe_path(path)
    recipe = check_recipe(path, out_dir)
    out = Path(out_dir) if out_dir is not None else Path("out") / recipe.recipe.name
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; give another output folder")
    (out / "steps").mkdir(parents=True, exist_ok=True)
    params_path = out / recipe.recipe.params
    run = RecipeRun(recipe, Path(path), out, params_path)
    write_report(run, running=True)
    try:
        if recipe.recipe.preset and not params_path.exists():
            from ecobench.params import load_preset, save_params

            save_params(load_preset(recipe.recipe.preset), params_path)
        mapping = _mapping(Path(path), out, params_path)
        for step in recipe.steps:
            outcome = _run_step(step, mapping, out, params_path, recipe.recipe.name)
            run.steps.append(outcome)
            if outcome.result is not None:
                atomic_write_text(out / "steps" / f"{step.name}.json", json.dumps(outcome.result, indent=2) + "\n")
            if on_step:
                on_step(outcome)
            if outcome.exit_code != 0:
                break
    except KeyboardInterrupt:
        run.interrupted = True
        raise
    finally:
        write_report(run)
    return run


def _run_step(step: Step, mapping: dict[str, str], out_dir: Path, params_path: Path, recipe_name: str) -> StepRun:
    from ecobench.steps import STEPS
    from ecobench.steps.base import StepContext

    _, run = STEPS[step.command]
    start = time.perf_counter()
    shown = dict(step.inputs)   # as the recipe wrote them (placeholders kept), for the report
    try:
        inputs = step_inputs(step, mapping, out_dir, params_path)
        outcome = run(inputs, StepContext(command_line=f"ecobench recipe {recipe_name}, step {step.name} ({step.command})"))
    except EcobenchError as exc:
        return StepRun(step.name, step.command, shown, exc.exit_code, time.perf_counter() - start, None, str(exc))
    except Exception as exc:  # a bug in a step: the recipe stops there and says so
        first = str(exc).splitlines()[0] if str(exc) else ""
        return StepRun(step.name, step.command, shown, EXIT_INTERNAL, time.perf_counter() - start, None,
                       f"internal error: {type(exc).__name__}: {first}")
    return StepRun(step.name, step.command, shown, outcome.exit_code, time.perf_counter() - start, outcome.to_json(),
                   outcome.failure_message())


def _lookup(run: RecipeRun, dotted: str) -> Any:
    name, *keys = dotted.split(".")
    outcome = next((s for s in run.steps if s.name == name), None)
    value: Any = outcome.result if outcome else None
    for key in keys:
        if isinstance(value, dict):
            value = value.get(key)
        elif isinstance(value, list) and key.isdigit() and int(key) < len(value):
            value = value[int(key)]
        else:
            return None
    return value


def compare_rows(run: RecipeRun) -> list[dict]:
    """The thesis-versus-ecobench rows with the measured values filled in."""
    rows = []
    for row in run.recipe.compare:
        value = _lookup(run, row.value)
        diff = None
        if isinstance(value, (int, float)) and isinstance(row.thesis, (int, float)) and row.thesis != 0:
            diff = 100.0 * (value - row.thesis) / abs(row.thesis)
        rows.append({"label": row.label, "unit": row.unit, "thesis": row.thesis, "ecobench": value,
                     "difference_pct": diff, "note": row.note, "from": row.value})
    return rows

