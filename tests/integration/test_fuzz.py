"""Hostile input on every command: garbage files, bad numbers, impossible output targets.

Whatever hypothesis draws, a command exits 0, 1 or 2 (never 3, never a traceback); a command that
fails leaves every pre-existing file byte-identical and writes nothing; a command that succeeds
writes only the outputs it was given. Commands run in-process (typer's runner) in a fresh folder.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecobench.cli.app import app
from typer.testing import CliRunner

REPO = Path(__file__).resolve().parents[2]
#: several minutes on 2 cores: with the long end-to-end checks
pytestmark = pytest.mark.slow

FUZZ = settings(max_examples=4, deadline=None, derandomize=True, database=None,
                suppress_health_check=list(HealthCheck))

#: garbage CSV bodies: empty, binary, one column, NaN/inf cells, huge numbers, unicode headers, ';'
GARBAGE = {
    "empty": b"",
    "binary": bytes(range(256)) * 3,
    "nul": b"time_s,speed_kmh\n0,\x00\n1,2\n",
    "one_column": b"time_s\n0\n1\n2\n3\n",
    "nan_inf": b"time_s,speed_kmh,torque_nm,temperature_c,power_w,voltage_v\n0,nan,inf,-inf,nan,inf\n1,nan,inf,-inf,nan,inf\n2,1,2,3,4,5\n",
    "huge": b"time_s,speed_kmh,torque_nm,temperature_c,power_w,voltage_v\n0,1e308,1e308,1e308,1e308,1e308\n1,-1e308,1e308,1e308,1e308,1e308\n2,1e308,1e308,1e308,1e308,1e308\n",
    "unicode_header": "t\u00e9mps_s,\u901f\u5ea6,\U0001f600\n0,1,2\n1,2,3\n".encode(),
    "semicolons": b"time_s;speed_kmh;torque_nm\n0;1,5;2\n1;2,5;3\n",
    "zeros": b"time_s,speed_kmh,torque_nm,temperature_c,power_w,voltage_v,speed_rpm,efficiency_pct\n"
             + b"".join(b"%d,0,0,0,0,0,0,0\n" % i for i in range(30)),
    "deep_toml": b"a = " + b"[" * 3000 + b"]" * 3000 + b"\n",
    "markup": b'[meta]\nname = "[/bold] [red]x"\n',
}
BAD_NUMBERS = ["nan", "inf", "-inf", "-1", "1e308", "-1e308", "0", "1e-300"]


def _snapshot(folder: Path) -> dict[str, str]:
    out = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file() and not path.is_symlink():
            out[str(path.relative_to(folder))] = hashlib.sha256(path.read_bytes()).hexdigest()
        elif path.is_dir():
            out[str(path.relative_to(folder)) + "/"] = ""
    return out


class Bench:
    """A fresh folder with a garbage input, a pre-existing file and odd output targets."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        (folder / "existing.toml").write_text("# a file that must not change\n")
        (folder / "a_folder").mkdir()
        readonly = folder / "readonly.csv"
        readonly.write_text("keep me\n")
        readonly.chmod(0o444)
        self.targets = {"folder": "a_folder", "device": os.devnull, "missing_folder": "no/such/out.csv",
                        "unknown_suffix": "out.xyz", "readonly": "readonly.csv", "existing": "existing.toml"}

    def garbage(self, kind: str, name: str) -> str:
        (self.folder / name).write_bytes(GARBAGE[kind])
        return name


#: a Python warning printed as such (``file.py:12: RuntimeWarning: ...``): the tool speaks in its own words
PYTHON_WARNING = re.compile(r"\b\w+Warning: ")


def _run(bench: Bench, args: list[str], outputs: tuple[str, ...] = (), blame: str | tuple[str, ...] = ()) -> int:
    """Run a command in the bench folder and check the contracts; ``blame``: the input(s) at fault,
    one of which a refusal (exit 2) must name."""
    before = _snapshot(bench.folder)
    cwd = os.getcwd()
    os.chdir(bench.folder)
    try:
        result = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    finally:
        os.chdir(cwd)
    code, err = result.exit_code, result.stderr
    assert code in (0, 1, 2), (args, code, err[-500:])
    assert "Traceback" not in err and "Traceback" not in result.stdout, (args, err[-500:])
    assert not PYTHON_WARNING.search(err), (args, err[-500:])
    if code == 2 and blame:
        names = (blame,) if isinstance(blame, str) else blame
        assert any(name in err for name in names), (args, f"the message names none of {names}", err[-300:])
    after = _snapshot(bench.folder)
    if code != 0:
        assert after == before, (args, code, err[-300:])
        assert err.strip(), (args, "a failure must say why")
    else:
        changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
        assert changed <= set(outputs), (args, changed)
    return code


def _in_fresh_folder(test):
    def wrapper(*args, **kwargs):
        with tempfile.TemporaryDirectory() as folder:
            try:
                return test(Bench(Path(folder)), *args, **kwargs)
            finally:
                (Path(folder) / "readonly.csv").chmod(0o644)
    return wrapper


#: what a command needs beside its file and --params, so that the value under test is what it refuses
NEEDS = {"fit-torque-limit": ["--torque-max-nm", "98"], "fit-thermal": ["--component", "inverter"]}

FILE_COMMANDS = [
    ["calibrate-throttle"], ["fit-efficiency"], ["fit-torque-limit"], ["fit-thermal"],
    ["fit-tyre", "pacejka"], ["fit-tyre", "sensitivity"],
]


@pytest.mark.parametrize("command", FILE_COMMANDS, ids=lambda c: "-".join(c))
@FUZZ
@given(kind=st.sampled_from(sorted(GARBAGE)), suffix=st.sampled_from([".csv", ".tir", ".png", ""]))
def test_garbage_input_file(command, kind, suffix):
    @_in_fresh_folder
    def body(bench):
        name = bench.garbage(kind, "garbage_input" + suffix)
        # what a command needs beside the file, so that the file is what it refuses
        needs = NEEDS.get(command[0], [])
        code = _run(bench, [*command, name, *needs, "--params", "existing.toml", "-q"], blame=(name, "existing.toml"))
        assert code != 0, f"{command} accepted garbage {kind}"
    body()


@FUZZ
@given(kind=st.sampled_from(sorted(GARBAGE)))
def test_garbage_parameter_set_and_recipe(kind):
    @_in_fresh_folder
    def body(bench):
        name = bench.garbage(kind, "garbage.toml")
        for args in (["params", "show", name], ["params", "validate", name], ["recipe", "check", name],
                     ["recipe", "run", name, "--out", "run_out"], ["run-trip", "--params", name, "--trials", "1"],
                     ["optimize-trip", "--params", name], ["sweep-beta2", "--params", name]):
            code = _run(bench, args, outputs=("run_out/",), blame=name)
            # an empty TOML, or one of nothing but a [meta] name, is a valid (empty) parameter set
            assert code != 0 or (kind in ("markup", "empty") and args[0] == "params"), (args, kind)
    body()


@FUZZ
@given(kind=st.sampled_from(["empty", "binary", "one_column", "nan_inf", "huge", "unicode_header", "semicolons",
                             "zeros", "nul"]))
def test_garbage_cycle_and_results_file(kind):
    @_in_fresh_folder
    def body(bench):
        name = bench.garbage(kind, "cycle.csv")
        quick = ["--distance-km", "0.5", "--beta2", "0", "--no-noise"]
        readable = kind == "semicolons"   # a ';' logger file with decimal commas is a cycle ecobench reads
        for args in (["run-trip", "--cycle", name, *quick], ["optimize-trip", "--cycle", name],
                     ["sweep-beta2", "--cycles", name, "--beta2", "0"]):
            code = _run(bench, args, outputs=(), blame=name)
            assert code != 0 or readable, (args, kind)
        results = bench.garbage(kind, "results.csv")
        code = _run(bench, ["run-trip", *quick, "--trials", "2", "--results-out", results, "--resume"],
                    outputs=("results.csv",) if kind == "empty" else (), blame=results)
        assert code != 0 or kind == "empty"   # an empty results file is a run not started yet
    body()


NUMERIC = [
    ["run-trip", "--soc"], ["run-trip", "--distance-km"], ["run-trip", "--ambient-c"], ["run-trip", "--tolerance-pct"],
    ["run-trip", "--beta2"], ["run-trip", "--grade-pct"],
    ["optimize-trip", "--q1"], ["optimize-trip", "--soc"],
    ["calibrate-throttle", str(REPO / "datasets" / "bench" / "throttle_sweep.csv"), "--max-rms"],
    ["fit-thermal", str(REPO / "datasets" / "bench" / "inverter_temperature.csv"), "--tau-max-s"],
    ["fit-torque-limit", str(REPO / "datasets" / "bench" / "rotor_blocking.csv"), "--torque-max-nm"],
    ["fit-efficiency", str(REPO / "datasets" / "bench" / "efficiency_map_grid.csv"), "--max-rms"],
]


@pytest.mark.parametrize("option", NUMERIC, ids=lambda c: "".join(c[-1:]) + "-" + c[0])
@FUZZ
@given(value=st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308"]))
def test_bad_number(option, value):
    @_in_fresh_folder
    def body(bench):
        extra = ["--params", "out.toml", *NEEDS.get(option[0], [])] if option[0].startswith(("fit-", "calibrate")) else []
        if "--torque-max-nm" in option:
            extra = ["--params", "out.toml"]
        if option[0] == "run-trip":   # keep a trip that is accepted short
            extra += [a for a in ("--distance-km", "0.5", "--beta2", "0") if a not in option] + ["--no-noise"]
            if "--distance-km" in option:
                extra = extra[:0] + ["--beta2", "0", "--no-noise"]
            if "--beta2" in option:
                extra = ["--distance-km", "0.5", "--no-noise"]
        code = _run(bench, [*option, value, *extra, "-q"], outputs=("out.toml",), blame=option[-1])
        if value in ("nan", "inf", "-inf"):
            assert code != 0, (option, value)
    body()


TARGETS = [
    (["params", "preset", "test-bench", "-o"], ()),
    (["calibrate-throttle", str(REPO / "datasets" / "bench" / "throttle_sweep.csv"), "--params"], ()),
    (["fit-thermal", str(REPO / "datasets" / "bench" / "inverter_temperature.csv"), "--params"], ()),
    (["calibrate-throttle", str(REPO / "datasets" / "bench" / "throttle_sweep.csv"), "--plot"], ()),
    (["run-trip", "--distance-km", "0.5", "--beta2", "0", "--no-noise", "--trace-out"], ()),
    (["run-trip", "--distance-km", "0.5", "--beta2", "0", "--no-noise", "--trials", "1", "--results-out"], ()),
    (["recipe", "run", str(REPO / "recipes" / "quick.toml"), "--out"], ()),
]


@pytest.mark.parametrize(("command", "_"), TARGETS, ids=lambda c: c[0] if isinstance(c, list) else "")
@FUZZ
@given(target=st.sampled_from(["folder", "device", "missing_folder", "unknown_suffix", "readonly", "existing"]))
def test_bad_output_target(command, _, target):
    @_in_fresh_folder
    def body(bench):
        path = bench.targets[target]
        if target == "existing" and (command[0] == "params" or command[-1] == "--params"):
            return       # an existing, valid parameter set is what --params updates; preset refuses it without --force
        if command[0] == "recipe" and target in ("folder", "missing_folder", "unknown_suffix"):
            return       # a recipe's output folder may exist or be created (any name): not a bad target
        code = _run(bench, [*command, path, "-q"], blame=(path, command[-1]))
        assert code != 0, (command, target)
    body()


def test_datasets_with_hostile_names():
    @_in_fresh_folder
    def body(bench):
        assert _run(bench, ["datasets", "list"]) == 0
        for name in ("", "../../etc/passwd", "\x00", "[/bold]", "a" * 5000, "nope"):
            assert _run(bench, ["datasets", "path", name]) == 2
    body()


def test_unbounded_work_is_refused_at_once():
    @_in_fresh_folder
    def body(bench):
        assert _run(bench, ["run-trip", "--trials", "100000000000"]) == 2
        assert _run(bench, ["sweep-beta2", "--beta2", "0:1e12:1e-6"]) == 2
        assert _run(bench, ["run-trip", "--seed", "-1"]) == 2
    body()
