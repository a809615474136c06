"""``ecobench recipe check`` and ``recipe run``: the shipped recipes, bad recipes, quick.toml end to end,
and a recipe that stops at a failing step.

The bench and thesis-simulation recipes take minutes: they are only checked here, never run.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RECIPES = REPO / "recipes"
SHIPPED = ["quick.toml", "bench.toml", "thesis-simulation.toml", "tyre-sensitivity.toml", "thermal-effect.toml"]

THROTTLE_STEP = """
[[steps]]
name = "throttle"
command = "calibrate-throttle"
inputs = { data = "{datasets}/bench/throttle_sweep.csv", max_rms = 0.5 }
"""


def _write(tmp_path: Path, body: str, name: str = "r.toml") -> Path:
    path = tmp_path / name
    path.write_text('[recipe]\nname = "t"\npreset = "test-bench"\n' + body, encoding="utf-8")
    return path


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_recipes_pass_check(cli, name):
    code, out, err = cli("recipe", "check", RECIPES / name, "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["valid"] is True and len(result["steps"]) >= 2


def test_bench_recipe_covers_the_pipeline_and_the_table_5_6_grid(cli):
    steps = json.loads(cli("recipe", "check", RECIPES / "bench.toml", "--json")[1])["steps"]
    for needed in ("throttle", "torque-limit", "efficiency", "efficiency-picture", "thermal-inverter", "thermal-battery", "sweep"):
        assert needed in steps
    trips = [s for s in steps if s.startswith("trip-")]
    assert sorted(trips) == sorted(f"trip-soc{soc}-{region}" for soc in (100, 50, 20) for region in ("max", "middle", "min"))


BAD = {
    "unknown command": ('[[steps]]\ncommand = "fit-everything"\n', "unknown command 'fit-everything'"),
    "unknown input": ('[[steps]]\ncommand = "calibrate-throttle"\n'
                      'inputs = { data = "{datasets}/bench/throttle_sweep.csv", max_rmss = 0.5 }\n', "unknown input 'max_rmss'"),
    "missing input file": ('[[steps]]\ncommand = "calibrate-throttle"\ninputs = { data = "{datasets}/bench/no_such_sweep.csv" }\n',
                           "no_such_sweep.csv not found"),
    "a flag name, not an input name": ('[[steps]]\ncommand = "calibrate-throttle"\n'
                                       'inputs = { data = "{datasets}/bench/throttle_sweep.csv", max-rms = 0.5 }\n',
                                       "unknown input 'max-rms'"),
    "duplicate step names": (THROTTLE_STEP + THROTTLE_STEP, "repeated: throttle"),
    "unknown key": ('[[steps]]\ncommand = "calibrate-throttle"\nargs = []\n', "unknown key"),
    "compare names no step": (THROTTLE_STEP + '[[compare]]\nlabel = "x"\nthesis = 1\nvalue = "nope.values.x"\n', "names no step"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_recipes_are_refused_with_exit_2_and_one_line(cli, tmp_path, case):
    body, message = BAD[case]
    path = _write(tmp_path, body)
    for verb in ("check", "run"):
        args = ["recipe", verb, path] + (["--out", tmp_path / "out"] if verb == "run" else [])
        code, out, err = cli(*args)
        assert code == 2, (case, verb, out, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (case, verb, err)
    assert not (tmp_path / "out" / "steps").exists()  # refused before anything ran


def test_missing_recipe_file_is_refused(cli, tmp_path):
    code, _, err = cli("recipe", "check", tmp_path / "none.toml")
    assert code == 2 and "recipe not found" in err and len(err.strip().splitlines()) == 1


def test_quick_recipe_runs_end_to_end(cli, tmp_path):
    out = tmp_path / "quick"
    code, stdout, err = cli("recipe", "run", RECIPES / "quick.toml", "--out", out, "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["exit_code"] == 0 and summary["failed_step"] is None
    assert [s["name"] for s in summary["steps"]] == ["throttle", "validate"]
    step = json.loads((out / "steps" / "throttle.json").read_text())
    assert step["values"]["volts_per_mps"] == pytest.approx(1 / 9.23, rel=0.02)
    assert (out / "quick.params.toml").is_file() and (out / "throttle.png").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "Thesis versus ecobench" in report and "0.1083" in report and "calibrate-throttle" in report
    assert "sha256" in report  # the input hashes
    html = (out / "report.html").read_text()
    assert "<table" in html and "data:image/png;base64," in html
    rows = {r["label"]: r for r in summary["compare"]}
    assert rows["throttle slope"]["ecobench"] == pytest.approx(step["values"]["volts_per_mps"])


def test_failing_second_step_stops_the_recipe_and_keeps_the_first(cli, tmp_path):
    body = THROTTLE_STEP.replace("max_rms = 0.5 }", 'max_rms = 0.5, plot = "{out}/throttle.png" }') + """
[[steps]]
name = "too-strict"
command = "fit-torque-limit"
inputs = { log = "{datasets}/bench/rotor_blocking.csv", torque_max_nm = 98, lines = "0" }

[[steps]]
name = "never"
command = "params validate"
inputs = { file = "{params}" }
"""
    path = _write(tmp_path, body)
    out = tmp_path / "out"
    code, stdout, err = cli("recipe", "run", path, "--out", out)
    assert code != 0
    assert "too-strict" in err.strip().splitlines()[-1]
    assert (out / "steps" / "throttle.json").is_file() and (out / "throttle.png").is_file()
    assert not (out / "steps" / "never.json").exists()
    assert "[throttle]" in (out / "params.toml").read_text()  # the first step's table was written
    report = (out / "report.md").read_text()
    assert "Stopped at step `too-strict`" in report and "| never |" not in report


def test_failing_check_step_exits_1_and_names_the_step(cli, tmp_path):
    body = THROTTLE_STEP.replace("max_rms = 0.5", "max_rms = 0.001")
    path = _write(tmp_path, body)
    code, _, err = cli("recipe", "run", path, "--out", tmp_path / "out")
    assert code == 1
    assert "throttle" in err.strip().splitlines()[-1]
