"""Every number option of every command refuses NaN and infinity up front, naming itself.

The options are found from the commands' own signatures (not listed by hand), so an option added
later is covered too. A NaN that got through would switch a check off or poison a fit.
"""

from __future__ import annotations

import typing
from pathlib import Path

import pytest
import typer

from ecobench.cli.app import app

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "datasets" / "bench"

#: what each command is given beside the option under test (its data file)
BASE = {
    ("calibrate-throttle",): [BENCH / "throttle_sweep.csv"],
    ("fit-thermal",): [BENCH / "inverter_temperature.csv", "--component", "inverter"],
    ("fit-torque-limit",): [BENCH / "rotor_blocking.csv"],
    ("fit-efficiency",): [BENCH / "efficiency_map_grid.csv"],
    ("fit-tyre", "pacejka"): [REPO / "datasets" / "tyre" / "force_slip_front.csv"],
    ("fit-tyre", "sensitivity"): [REPO / "datasets" / "tyre" / "reference_variable.csv"],
    ("optimize-trip",): [], ("sweep-beta2",): [], ("run-trip",): [],
}


def _commands(typer_app, prefix=()):
    for info in typer_app.registered_commands:
        yield prefix + (info.name,), info.callback
    for group in typer_app.registered_groups:
        yield from _commands(group.typer_instance, prefix + (group.name,))


def _float_options(callback) -> list[str]:
    flags = []
    for name, hint in typing.get_type_hints(callback, include_extras=True).items():
        if typing.get_origin(hint) is not typing.Annotated:
            continue
        base, *meta = typing.get_args(hint)
        info = next((m for m in meta if isinstance(m, typer.models.OptionInfo)), None)
        if info is None or float not in (typing.get_args(base) or (base,)):
            continue
        # in an Annotated option, typer reads a first positional "--name" (stored as default) as a declaration
        declared = [d for d in (info.default, *(info.param_decls or ())) if isinstance(d, str) and d.startswith("--")]
        flags.append(declared[0] if declared else "--" + name.replace("_", "-"))
    return flags


CASES = [(words, flag) for words, callback in _commands(app) for flag in _float_options(callback)]


def test_the_commands_have_number_options_to_check():
    assert {words for words, _ in CASES} == set(BASE)
    assert len(CASES) >= 40


@pytest.mark.parametrize(("words", "flag"), CASES, ids=[" ".join(w) + " " + f for w, f in CASES])
@pytest.mark.parametrize("value", ["nan", "inf"])
def test_non_finite_number_is_refused_by_name(cli, tmp_path, monkeypatch, words, flag, value):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("ECOBENCH_CACHE_DIR", str(tmp_path / "cache"))
    code, out, err = cli(*words, *BASE[words], flag, value, "--params", "out.params.toml")
    assert code == 2, (code, out[-300:], err[-300:])
    line = err.strip().splitlines()
    assert len(line) == 1 and flag in line[0], err
    assert not (tmp_path / "out.params.toml").exists()
