"""The example CI pipelines in docs/ci/: every ``ecobench`` line they contain runs on the bundled data.

The pipelines read bench logs from ``bench-logs/`` and write ``artefacts/`` and ``bench.params.toml``
in the job's working folder; here ``bench-logs/`` is mapped onto ``datasets/bench/`` and the rest onto
a temporary folder. Each line runs in-process (the ``cli`` fixture) in file order; the documented
exit codes are asserted: 0 for the lines as written, 1 for a tightened threshold, 2 for a missing log.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from ecobench import DISTRIBUTION, __version__

REPO = Path(__file__).resolve().parents[2]
CI_FILES = [REPO / "docs" / "ci" / "github-actions.yml", REPO / "docs" / "ci" / "gitlab-ci.yml"]
BENCH = REPO / "datasets" / "bench"


def ecobench_lines(path: Path) -> list[str]:
    """The ``ecobench ...`` command lines of a pipeline file, in order (YAML list dashes removed)."""
    lines = []
    for raw in path.read_text(encoding="utf-8").splitlines():
        text = raw.strip()
        if text.startswith("#"):
            continue
        text = text[2:].strip() if text.startswith("- ") else text
        if text.startswith("ecobench "):
            lines.append(text)
    return lines


def localise(line: str, work: Path) -> tuple[list[str], Path | None]:
    """Argument list (without ``ecobench``) with the pipeline's paths mapped, and the ``>`` target."""
    words = shlex.split(line)[1:]
    target = None
    if ">" in words:
        at = words.index(">")
        words, target = words[:at], words[at + 1]
    mapped = []
    for word in words:
        if word.startswith("bench-logs/"):
            word = str(BENCH / word.removeprefix("bench-logs/"))
        elif word.startswith("artefacts/") or word == "bench.params.toml":
            word = str(work / word)
        mapped.append(word)
    return mapped, (work / target if target else None)


def run_line(cli, line: str, work: Path) -> tuple[int, str, str]:
    args, target = localise(line, work)
    code, out, err = cli(*args)
    if target is not None:
        target.write_text(out, encoding="utf-8")
    return code, out, err


def test_both_pipelines_run_the_same_ecobench_commands():
    github, gitlab = (ecobench_lines(p) for p in CI_FILES)
    assert len(github) >= 8 and github == gitlab
    joined = "\n".join(github)
    for needed in ("--max-rms", "--check-error-pct", "--json", "--plot", "params validate"):
        assert needed in joined


def test_pipelines_install_ecobench_and_keep_artefacts():
    for path in CI_FILES:
        text = path.read_text(encoding="utf-8")
        assert f'pip install "{DISTRIBUTION}=={__version__}"' in text   # this project's name, pinned
        assert "artefacts/" in text and ("if: always()" in text or "when: always" in text)
        assert "://" not in text  # no host named: the package comes from the installer's default index


def test_bench_log_paths_exist_in_the_bundled_data():
    for line in ecobench_lines(CI_FILES[0]):
        for word in shlex.split(line):
            if word.startswith("bench-logs/"):
                assert (BENCH / word.removeprefix("bench-logs/")).is_file(), word


@pytest.mark.slow
def test_every_pipeline_command_runs_with_its_documented_exit_code(cli, tmp_path):
    (tmp_path / "artefacts").mkdir()
    lines = ecobench_lines(CI_FILES[0])
    for line in lines:
        code, out, err = run_line(cli, line, tmp_path)
        assert code == 0, f"{line}\n{err}"
    for name in ("throttle", "torque_limit", "efficiency", "thermal_inverter", "thermal_battery", "trip"):
        result = json.loads((tmp_path / "artefacts" / f"{name}.json").read_text())
        assert result.get("success", True) is True, name
        assert (tmp_path / "artefacts" / f"{name}.png").stat().st_size > 0
    trip = json.loads((tmp_path / "artefacts" / "trip.json").read_text())
    assert abs(trip["distance_error_pct"]) <= 1.5

    # exit 1: the same refit with a threshold the map cannot meet
    efficiency = next(line for line in lines if line.startswith("ecobench fit-efficiency"))
    code, _, err = run_line(cli, efficiency.replace("--max-rms 10", "--max-rms 0.5"), tmp_path)
    assert code == 1, err

    # exit 2: a bench log that is not there, one line naming it
    throttle = next(line for line in lines if line.startswith("ecobench calibrate-throttle"))
    code, _, err = run_line(cli, throttle.replace("throttle_sweep.csv", "no_such_sweep.csv"), tmp_path)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "no_such_sweep.csv" in err
