"""Top-level CLI conventions: version, help, presets, datasets, params show."""

from __future__ import annotations

import pytest

from ecobench import __version__
from ecobench.params import load_params


def test_version(cli):
    code, out, _ = cli("--version")
    assert code == 0 and out.strip() == f"ecobench {__version__}"


@pytest.mark.parametrize("command", [["calibrate-throttle"], ["params", "preset"], ["datasets", "list"]])
def test_help_has_examples(cli, command):
    code, out, _ = cli(*command, "--help")
    assert code == 0 and "Example" in out


def test_preset_write_refuses_overwrite(cli, tmp_path):
    path = tmp_path / "p.toml"
    assert cli("params", "preset", "forest-litio", "-o", path)[0] == 0
    assert load_params(path).vehicle.mass_kg == 150.0
    code, _, err = cli("params", "preset", "forest-litio", "-o", path)
    assert code == 2 and "--force" in err
    assert cli("params", "preset", "test-bench", "-o", path, "--force")[0] == 0
    code, _, err = cli("params", "preset", "nope", "-o", tmp_path / "x.toml")
    assert code == 2 and "known presets" in err


def test_params_show_lists_sections_and_sources(cli, tmp_path):
    path = tmp_path / "p.toml"
    cli("params", "preset", "test-bench", "-o", path)
    code, out, _ = cli("params", "show", path)
    assert code == 0 and "[torque_limit]" in out and "Table 5.2" in out
    data = cli.json("params", "show", path)
    assert data["efficiency"]["b0_pct"] == 92.6


def test_datasets_list_json(cli):
    data = cli.json("datasets", "list")
    names = {d["name"]: d for d in data["datasets"]}
    for name in ("wltc-class-1", "wltc-class-2", "wltc-class-3b", "wmtc", "udds", "vail-to-golden", "throttle_sweep"):
        assert name in names
    assert names["wltc-class-1"]["kind"] == "real" and names["throttle_sweep"]["kind"] == "synthetic"
    assert data["stand_ins"]["nrel-class-3"]["stand_in"] == "manhattan"
