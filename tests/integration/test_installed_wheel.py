"""ecobench as another team's CI gets it: the wheel built from this tree, installed into a fresh
virtual environment outside the repository the way docs/ci/ says (the package index replaced by
the local wheel), then the example pipelines' commands, a shipped recipe by name and the dataset
commands run there, in an empty folder."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from ecobench import DISTRIBUTION, __version__

REPO = Path(__file__).resolve().parents[2]
PIPELINE = REPO / "docs" / "ci" / "github-actions.yml"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The ``ecobench`` command of a fresh environment holding only the built wheel (its
    dependencies seen through this environment's site-packages)."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", "build",
                                                                 "dist", "out", ".cache*"))
    dist = root / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist),
                    str(source)], check=True, capture_output=True, timeout=600)
    env = root / "env"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True, capture_output=True, timeout=300)
    python = env / "bin" / "python"
    # the requirement exactly as the pipelines write it, the index replaced by the local wheel
    requirement = f"{DISTRIBUTION}=={__version__}"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--find-links", str(dist),
                    requirement], check=True, capture_output=True, timeout=600)
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return env / "bin" / "ecobench"


def _run(ecobench: Path, line: str, folder: Path) -> subprocess.CompletedProcess:
    words = shlex.split(line)
    target = None
    if ">" in words:
        at = words.index(">")
        words, target = words[:at], words[at + 1]
    done = subprocess.run([str(ecobench), *words[1:]], cwd=folder, capture_output=True, text=True, timeout=900)
    if target is not None:
        (folder / target).write_text(done.stdout)
    return done


def test_the_installed_package_is_the_wheel_not_the_tree(installed, tmp_path):
    done = subprocess.run([str(installed.parent / "python"), "-c", "import ecobench; print(ecobench.__file__, ecobench.__version__)"],
                          cwd=tmp_path, capture_output=True, text=True, check=True)
    path, version = done.stdout.split()
    assert str(REPO) not in path and version == __version__


def test_pipeline_commands_run_from_the_wheel_in_an_empty_folder(installed, tmp_path):
    bench = Path(_run(installed, "ecobench datasets path bench/throttle_sweep", tmp_path).stdout.strip()).parent
    assert str(REPO) not in str(bench)
    shutil.copytree(bench, tmp_path / "bench-logs")
    (tmp_path / "artefacts").mkdir()
    lines = [raw.strip()[2:].strip() if raw.strip().startswith("- ") else raw.strip()
             for raw in PIPELINE.read_text().splitlines()]
    lines = [line for line in lines if line.startswith("ecobench ")]
    assert len(lines) >= 8
    for line in lines:
        done = _run(installed, line, tmp_path)
        assert done.returncode == 0, (line, done.stderr)
    assert (tmp_path / "bench.params.toml").is_file() and (tmp_path / "artefacts" / "trip.png").is_file()


def test_shipped_recipe_by_name_and_datasets(installed, tmp_path):
    done = _run(installed, "ecobench recipe list", tmp_path)
    assert done.returncode == 0 and "quick" in done.stdout
    done = _run(installed, "ecobench recipe run quick --out q", tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "q" / "report.html").is_file()
    listing = _run(installed, "ecobench datasets list --json", tmp_path)
    assert listing.returncode == 0 and "bench/throttle_sweep.csv" in listing.stdout and "motor_maps/" in listing.stdout


#: prints every command's help examples as JSON lines ``[command, example]``, in the order the help gives them
_EXAMPLES = r"""
import json, typer
from ecobench.cli.app import app

def walk(command, path):
    if hasattr(command, "commands"):
        for name, sub in command.commands.items():
            yield from walk(sub, path + [name])
    else:
        yield " ".join(path), command.help or ""

for name, text in walk(typer.main.get_command(app), []):
    for line in text.splitlines():
        line = line.strip().removeprefix("Example: ")
        if line.startswith("ecobench "):
            print(json.dumps([name, line]))
"""


def test_every_help_example_runs_from_the_wheel_in_an_empty_folder(installed, tmp_path):
    """Each command's examples, read from the installed package, run in order in a folder of their
    own that starts empty: what they need comes from ``ecobench datasets path`` or an earlier example
    of the same help."""
    import json
    import os

    python = installed.parent / "python"
    listed = subprocess.run([str(python), "-c", _EXAMPLES], cwd=tmp_path, capture_output=True, text=True, check=True)
    examples = [json.loads(row) for row in listed.stdout.splitlines()]
    commands = {name for name, _ in examples}
    assert {"calibrate-throttle", "fit-efficiency", "fit-thermal", "fit-torque-limit", "fit-tyre pacejka",
            "run-trip", "recipe run", "params preset"} <= commands
    env = dict(os.environ, PATH=f"{installed.parent}{os.pathsep}{os.environ['PATH']}")
    failed = []
    for name in sorted(commands):
        folder = tmp_path / name.replace(" ", "-")
        folder.mkdir()
        for command, line in examples:
            if command != name:
                continue
            done = subprocess.run(["bash", "-c", line], cwd=folder, env=env, capture_output=True, text=True, timeout=900)
            if done.returncode != 0:
                failed.append((line, done.returncode, done.stderr.strip()[-300:]))
    assert not failed, failed
