"""The package's shape (docs/method.md "Code map"): data flows one way, only ``cli/`` knows option
names, every command is a library step, caches follow the code."""

from __future__ import annotations

import ast
import re
import shutil
import sys
from pathlib import Path

import pytest

from ecobench.cache import fingerprint_of

PACKAGE = Path(__file__).resolve().parents[2] / "ecobench"


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(path: Path, known: set[str]) -> set[str]:
    """Every ecobench module ``path`` imports, at module level or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("ecobench"):
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                found.add(full if full in known else node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("ecobench"))
    return {m for m in found if m in known}


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {name: _imports(path, set(mods)) - {name} for name, path in mods.items()}


def test_nothing_outside_cli_imports_cli():
    offenders = [(m, t) for m, targets in _graph().items() if not m.startswith("ecobench.cli")
                 for t in targets if t.startswith("ecobench.cli")]
    assert offenders == []


def test_no_import_cycle():
    graph = _graph()
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert cycles == []


@pytest.mark.parametrize("lower,upper", [("ecobench.data", "ecobench.fit"), ("ecobench.data", "ecobench.steps"),
                                         ("ecobench.models", "ecobench.fit"), ("ecobench.report", "ecobench.recipe"),
                                         ("ecobench.fit", "ecobench.steps"), ("ecobench.sim", "ecobench.steps")])
def test_data_flows_one_way(lower, upper):
    offenders = [(m, t) for m, targets in _graph().items() if m.startswith(lower + ".") or m == lower
                 for t in targets if t == upper or t.startswith(upper + ".")]
    assert offenders == []


def test_no_option_name_outside_cli():
    flag = re.compile(r"(?<![\w`-])--[a-z][a-z0-9-]*[a-z0-9]")
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if "cli" in path.relative_to(PACKAGE).parts:
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            if flag.search(line):
                offenders.append(f"{path.relative_to(PACKAGE)}:{number}: {line.strip()}")
    assert offenders == []


def test_no_backend_switch_at_import():
    offenders = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if "matplotlib.use(" in p.read_text(encoding="utf-8")]
    assert offenders == []


def test_every_command_is_a_library_step():
    from typer.main import get_command

    from ecobench.cli.app import app
    from ecobench.steps import STEPS

    def leaves(group, prefix=""):
        for name, cmd in getattr(group, "commands", {}).items():
            if getattr(cmd, "commands", None):
                yield from leaves(cmd, f"{prefix}{name} ")
            else:
                yield f"{prefix}{name}"

    commands = set(leaves(get_command(app))) - {"recipe run", "recipe check", "recipe list"}   # recipes sit above the steps
    assert commands <= set(STEPS), commands - set(STEPS)


def test_editing_any_module_changes_the_cache_fingerprint(tmp_path):
    """The xi curves and the trials' run key are keyed by the whole package's source: editing a
    module the curves depend on (the disturbances, the cycles' loader, the schema...) makes a new key."""
    copy = tmp_path / "ecobench"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = fingerprint_of(copy, "v")
    for module in ("sim/disturbances.py", "data/cycles.py", "control/energy_loop.py", "params/schema.py"):
        path = copy / module
        original = path.read_bytes()
        path.write_bytes(original + b"\n# edited\n")
        assert fingerprint_of(copy, "v") != before, module
        path.write_bytes(original)
    assert fingerprint_of(copy, "v") == before
    assert fingerprint_of(copy, "other versions") != before
