"""The parameter-set schema refuses what is not a value: wrong types, inf/nan, implausible ranges,
unknown schema versions; each refusal is one line naming the key and the reason."""

from __future__ import annotations

import re

import numpy as np
import pytest

from ecobench.errors import InputError
from ecobench.params.io import load_params, parse_params
from ecobench.params.presets import load_preset
from ecobench.params.schema import SCHEMA_VERSIONS, Controller, ParameterSet, TorqueLimit


@pytest.fixture
def preset_text(cli, tmp_path) -> str:
    path = tmp_path / "good.toml"
    assert cli("params", "preset", "test-bench", "-o", path)[0] == 0
    return path.read_text()


def _first(pattern: str, replacement: str, text: str) -> str:
    out, n = re.subn(pattern, replacement, text, count=1, flags=re.M)
    assert n == 1, pattern
    return out


BAD = [
    # (key line to replace, replacement, key path in the message, words of the reason)
    (r"^mass_kg = .*$", "mass_kg = true", "vehicle.mass_kg", "expected a number, got bool"),
    (r"^mass_kg = .*$", 'mass_kg = "150"', "vehicle.mass_kg", "expected a number, got str"),
    (r"^mass_kg = .*$", "mass_kg = inf", "vehicle.mass_kg", "finite"),
    (r"^speed_center_rpm = .*$", "speed_center_rpm = nan", "efficiency.speed_center_rpm", "finite"),
    (r"^sample_time_s = 1\.0$", "sample_time_s = 1e-9", "controller.sample_time_s", "outside 0.01 to 60 s"),
    (r"^sample_time_s = 1\.0$", "sample_time_s = 1e6", "controller.sample_time_s", "outside 0.01 to 60 s"),
    (r"^horizon_steps = .*$", "horizon_steps = 10.5", "controller.horizon_steps", "whole number"),
    (r"^horizon_steps = .*$", "horizon_steps = true", "controller.horizon_steps", "whole number"),
    (r"^schema_version = .*$", "schema_version = 99", "meta.schema_version", "reads 1"),
]


@pytest.mark.parametrize(("pattern", "replacement", "key", "reason"), BAD)
def test_bad_value_is_refused_naming_key_and_reason(cli, tmp_path, preset_text, pattern, replacement, key, reason):
    path = tmp_path / "bad.toml"
    path.write_text(_first(pattern, replacement, preset_text))
    code, out, err = cli("params", "validate", path)
    assert code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and reason in lines[0], err
    assert "Value error" not in err and "Traceback" not in err


def test_torque_limit_inf_refused(cli, tmp_path, preset_text):
    text = re.sub(r"(\[torque_limit\][^\[]*?)^torque_max_nm = .*?$", r"\1torque_max_nm = inf", preset_text,
                  count=1, flags=re.S | re.M)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, _, err = cli("params", "validate", path)
    assert code == 2 and "torque_limit.torque_max_nm" in err and "finite" in err, err


def test_ints_still_accepted_for_real_keys_and_numpy_numbers_from_fits():
    assert Controller(sample_time_s=1).sample_time_s == 1.0
    limit = TorqueLimit(torque_max_nm=np.float64(98.0), speed_max_mps=np.int64(20))
    assert limit.speed_max_mps == 20.0 and type(limit.speed_max_mps) is float


def test_fit_result_with_inf_cannot_be_written():
    """A fit that produced inf cannot put it in a parameter set (the write validates the table)."""
    with pytest.raises(ValueError, match="finite"):
        TorqueLimit(torque_max_nm=float("inf"), speed_max_mps=20.0)
    data = load_preset("test-bench").model_dump(mode="python")
    data["vehicle"]["torque_max_nm"] = float("inf")
    with pytest.raises(InputError, match=r"vehicle\.torque_max_nm: expected a finite number"):
        parse_params(data)


def test_deeply_nested_toml_and_folder_are_input_errors(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(InputError, match="nested too deeply"):
        load_params(deep)
    with pytest.raises(InputError, match="is a folder"):
        load_params(tmp_path)


def test_presets_pass_the_strict_schema():
    for name in ("test-bench", "forest-litio"):
        ParameterSet.model_validate(load_preset(name).model_dump(mode="json", exclude_none=True))
    assert SCHEMA_VERSIONS == (1,)
