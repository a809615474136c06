"""Recipes: a TOML list of ecobench steps that builds one parameter set and an output folder.

A recipe chains the commands a user would type (``calibrate-throttle``, ``fit-torque-limit``,
``fit-efficiency``, ``fit-thermal``, ``fit-tyre ...``, ``run-trip``, ``sweep-beta2``,
``optimize-trip``...). Each step runs the real command in-process with ``--json``; its JSON result
is kept as ``<out>/steps/<name>.json``. A failing step stops the recipe (earlier outputs are kept)
and the run exits with that step's code. The format::

    [recipe]
    name = "quick"
    description = "..."
    preset = "test-bench"            # optional: start the parameter set from a preset
    params = "quick.params.toml"     # parameter-set file name inside the output folder

    [[steps]]
    name = "throttle"                # unique; defaults to the command
    command = "calibrate-throttle"   # may contain a space for sub-commands ("fit-tyre pacejka")
    args = ["{datasets}/bench/throttle_sweep.csv"]
    options = { max-rms = 0.5, plot = "{out}/throttle.png" }
    params = true                    # pass --params (default: when the command takes it)

    [[compare]]                      # rows of the report's thesis-versus-ecobench table
    label = "throttle slope (V per m/s)"
    thesis = 0.10834
    value = "throttle.values.volts_per_mps"   # step name, then keys into its JSON
    note = "eq. 5.1 line"

Placeholders in args and option values: ``{datasets}`` (bundled data), ``{recipe_dir}``, ``{out}``,
``{params}``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ecobench.data.cycles import dataset_path
from ecobench.data.files import atomic_write_text, file_sha256
from ecobench.errors import EXIT_BAD_INPUT, InputError


INPUT_SUFFIXES = (".csv", ".png", ".jpg", ".jpeg", ".mat", ".tir", ".toml")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RecipeInfo(_Strict):
    name: str
    description: str = ""
    preset: str | None = None
    params: str = "params.toml"


class Step(_Strict):
    command: str
    name: str = ""
    args: list[str] = Field(default_factory=list)
    options: dict[str, Any] = Field(default_factory=dict)
    params: bool | None = None
    description: str = ""

    @model_validator(mode="after")
    def _name(self) -> Step:
        if not self.name:
            self.name = self.command.replace(" ", "-")
        return self


class Compare(_Strict):
    label: str
    thesis: float | str
    value: str
    note: str = ""
    unit: str = ""


class Recipe(_Strict):
    recipe: RecipeInfo
    steps: list[Step] = Field(min_length=1)
    compare: list[Compare] = Field(default_factory=list)

    @model_validator(mode="after")
    def _unique(self) -> Recipe:
        names = [s.name for s in self.steps]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"step names must be unique; repeated: {', '.join(sorted(dup))}")
        return self


@dataclass
class StepOutcome:
    name: str
    command: str
    argv: list[str]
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
    steps: list[StepOutcome] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return next((s.exit_code for s in self.steps if s.exit_code != 0), 0)

    @property
    def failed_step(self) -> str | None:
        return next((s.name for s in self.steps if s.exit_code != 0), None)

    def summary(self) -> dict:
        return {
            "recipe": self.recipe.recipe.name, "recipe_file": str(self.path), "out_dir": str(self.out_dir),
            "params_file": str(self.params_path), "exit_code": self.exit_code, "failed_step": self.failed_step,
            "steps": [{"name": s.name, "command": s.command, "exit_code": s.exit_code, "seconds": round(s.seconds, 3),
                       "error": s.error, "argv": s.argv} for s in self.steps],
            "compare": compare_rows(self),
        }


def load_recipe(path: str | os.PathLike) -> Recipe:
    """Read and validate a recipe file (errors name the key path)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: recipe not found")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML ({exc})") from None
    try:
        return Recipe.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        raise InputError(f"{p}: {loc}: {'unknown key' if err['type'] == 'extra_forbidden' else err['msg']}") from None


def _click_root():
    from typer.main import get_command

    from ecobench.cli.app import app

    return get_command(app)


def _resolve_command(root, command: str):
    node = root
    for word in command.split():
        sub = getattr(node, "commands", {}).get(word)
        if sub is None:
            known = ", ".join(sorted(getattr(node, "commands", {})))
            raise InputError(f"unknown command '{command}'; known: {known}")
        node = sub
    return node


def _expand(value: Any, mapping: dict[str, str]) -> Any:
    if isinstance(value, str):
        for key, rep in mapping.items():
            value = value.replace("{" + key + "}", rep)
    return value


def step_argv(step: Step, click_cmd, mapping: dict[str, str], params_path: Path) -> list[str]:
    """The command line of a step (without the leading ``ecobench``)."""
    opts = {o: p for p in click_cmd.params for o in getattr(p, "opts", [])}
    argv = step.command.split() + [_expand(a, mapping) for a in step.args]
    for key, value in step.options.items():
        flag = "--" + key.replace("_", "-")
        if flag not in opts:
            known = sorted(o for o in opts if o.startswith("--"))
            raise InputError(f"step '{step.name}': {step.command} has no option {flag}; options: {', '.join(known)}")
        if value is True:
            argv.append(flag)
        elif value is False:
            continue
        elif isinstance(value, list):
            argv += [flag, *(str(_expand(v, mapping)) for v in value)]
        else:
            argv += [flag, str(_expand(value, mapping))]
    takes_params = "--params" in opts
    if step.params is True and not takes_params:
        raise InputError(f"step '{step.name}': {step.command} does not take --params")
    if (step.params is None and takes_params) or step.params:
        argv += ["--params", str(params_path)]
    if "--json" in opts:
        argv.append("--json")
    return argv


def check_recipe(path: str | os.PathLike, out_dir: str | os.PathLike = "out") -> Recipe:
    """Validate a recipe without running it: schema, commands, options, and existing input files."""
    recipe = load_recipe(path)
    root = _click_root()
    mapping = _mapping(Path(path), Path(out_dir), Path(out_dir) / recipe.recipe.params)
    for step in recipe.steps:
        cmd = _resolve_command(root, step.command)
        step_argv(step, cmd, mapping, Path(mapping["params"]))
        for raw in step.args:  # inputs made by earlier steps ({out}, {params}) cannot be checked yet
            arg = _expand(raw, mapping)
            if "{out}" not in raw and "{params}" not in raw and Path(arg).suffix.lower() in INPUT_SUFFIXES \
                    and not Path(arg).exists():
                raise InputError(f"step '{step.name}': input file {arg} not found")
    if recipe.recipe.preset:
        from ecobench.params.presets import load_preset

        load_preset(recipe.recipe.preset)
    steps = {s.name for s in recipe.steps}
    for row in recipe.compare:
        if row.value.split(".")[0] not in steps:
            raise InputError(f"compare '{row.label}': value '{row.value}' names no step ({', '.join(sorted(steps))})")
    return recipe


def _mapping(path: Path, out_dir: Path, params_path: Path) -> dict[str, str]:
    return {"datasets": str(dataset_path("")).rstrip("/"), "recipe_dir": str(path.resolve().parent),
            "out": str(out_dir), "params": str(params_path)}


def run_recipe(path: str | os.PathLike, out_dir: str | os.PathLike | None = None, *, on_step=None) -> RecipeRun:
    """Run every step of a recipe in order, stopping at the first failure.

    Parameters
    ----------
    out_dir
        Output folder (default ``out/<recipe name>``); created if missing.
    on_step
        Called with each :class:`StepOutcome` as it finishes (progress display).
    """
    recipe = check_recipe(path, out_dir or "out")
    out = Path(out_dir) if out_dir else Path("out") / recipe.recipe.name
    (out / "steps").mkdir(parents=True, exist_ok=True)
    params_path = out / recipe.recipe.params
    if recipe.recipe.preset and not params_path.exists():
        from ecobench.params import load_preset, save_params

        save_params(load_preset(recipe.recipe.preset), params_path)
    run = RecipeRun(recipe, Path(path), out, params_path)
    root = _click_root()
    mapping = _mapping(Path(path), out, params_path)
    for step in recipe.steps:
        outcome = _run_step(root, step, mapping, params_path)
        run.steps.append(outcome)
        if outcome.result is not None:
            atomic_write_text(out / "steps" / f"{step.name}.json", json.dumps(outcome.result, indent=2) + "\n")
        if on_step:
            on_step(outcome)
        if outcome.exit_code != 0:
            break
    write_report(run)
    return run


def _run_step(root, step: Step, mapping: dict[str, str], params_path: Path) -> StepOutcome:
    argv = step_argv(step, _resolve_command(root, step.command), mapping, params_path)
    stdout, stderr = io.StringIO(), io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = root.main(args=argv, prog_name="ecobench", standalone_mode=False)
        except SystemExit as exc:  # click usage errors in non-standalone mode
            code = exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
        except Exception as exc:  # click.UsageError and friends
            stderr.write(f"error: {exc}\n")
            code = getattr(exc, "exit_code", EXIT_BAD_INPUT)
    seconds = time.perf_counter() - start
    code = int(code or 0)
    result = None
    text = stdout.getvalue().strip()
    if text:
        try:
            result = json.loads(text)
        except json.JSONDecodeError:
            result = {"stdout": text}
    error = stderr.getvalue().strip().splitlines()[-1] if stderr.getvalue().strip() else ""
    return StepOutcome(step.name, step.command, ["ecobench", *argv], code, seconds, result, error if code else "")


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


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "—" if value is None else str(value)


def write_report(run: RecipeRun) -> Path:
    """Write ``report.md`` and ``report.html`` (plots inline) into the output folder."""
    from ecobench import __version__

    r = run.recipe.recipe
    lines = [f"# {r.name}", "", r.description, "",
             f"ecobench {__version__}; recipe `{run.path}` (sha256 `{file_sha256(run.path)[:16]}`); "
             f"parameter set `{run.params_path.name}`.", ""]
    rows = compare_rows(run)
    if rows:
        lines += ["## Thesis versus ecobench", "", "| quantity | thesis | ecobench | difference | why |", "|---|---|---|---|---|"]
        for row in rows:
            diff = "—" if row["difference_pct"] is None else f"{row['difference_pct']:+.1f} %"
            unit = f" ({row['unit']})" if row["unit"] else ""
            lines.append(f"| {row['label']}{unit} | {_fmt(row['thesis'])} | {_fmt(row['ecobench'])} | {diff} | {row['note']} |")
        lines.append("")
    lines += ["## Steps", "", "| step | command | exit | time (s) |", "|---|---|---|---|"]
    for s in run.steps:
        lines.append(f"| {s.name} | `{' '.join(s.argv)}` | {s.exit_code} | {s.seconds:.2f} |")
    if run.failed_step:
        failed = run.steps[-1]
        lines += ["", f"**Stopped at step `{failed.name}` (exit {failed.exit_code}):** {failed.error}"]
    inputs = _input_hashes(run)
    if inputs:
        lines += ["", "## Inputs", "", "| file | sha256 |", "|---|---|"]
        lines += [f"| {name} | `{digest}` |" for name, digest in inputs]
    pictures = _pictures(run)
    if pictures:
        lines += ["", "## Figures", ""] + [f"![{p.stem}]({os.path.relpath(p, run.out_dir)})" for p in pictures]
    text = "\n".join(lines) + "\n"
    atomic_write_text(run.out_dir / "report.md", text)
    atomic_write_text(run.out_dir / "report.html", _html(text, pictures, run.out_dir))
    return run.out_dir / "report.md"


def _input_hashes(run: RecipeRun) -> list[tuple[str, str]]:
    seen = []
    for s in run.steps:
        for arg in s.argv[1:]:
            p = Path(arg)
            if p.suffix.lower() in INPUT_SUFFIXES and p.is_file() \
                    and not str(p).startswith(str(run.out_dir)) and arg not in [name for name, _ in seen]:
                seen.append((arg, file_sha256(p)))
    return seen


def _pictures(run: RecipeRun) -> list[Path]:
    found = []
    for s in run.steps:
        for arg in s.argv:
            p = Path(arg)
            if p.suffix.lower() == ".png" and str(p).startswith(str(run.out_dir)) and p.is_file() and p not in found:
                found.append(p)
    return found


def _html(markdown: str, pictures: list[Path], out_dir: Path) -> str:
    import base64
    import html

    body = []
    for line in markdown.splitlines():
        if line.startswith("!["):
            continue
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
        elif line.startswith("|") and not set(line) <= set("|-"):
            cells = [html.escape(c.strip()) for c in line.strip("|").split("|")]
            body.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    for p in pictures:
        data = base64.b64encode(p.read_bytes()).decode()
        body.append(f'<figure><img alt="{html.escape(p.stem)}" src="data:image/png;base64,{data}" style="max-width:100%">'
                    f"<figcaption>{html.escape(p.name)}</figcaption></figure>")
    # group consecutive rows into tables
    out, in_table = [], False
    for item in body:
        if item.startswith("<tr>") and not in_table:
            out.append("<table border='1' cellspacing='0' cellpadding='4'>")
            in_table = True
        if not item.startswith("<tr>") and in_table:
            out.append("</table>")
            in_table = False
        out.append(item)
    if in_table:
        out.append("</table>")
    return "<!doctype html><html><head><meta charset='utf-8'><title>ecobench report</title></head><body>" + "\n".join(out) + "</body></html>\n"
