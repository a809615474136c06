"""``ecobench calibrate-throttle`` end to end, including every bad-input case."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from ecobench.fit.throttle import fit_throttle

from ecobench.data.throttle_points import load_throttle_points
from ecobench.params import load_params, load_preset, save_params
from ecobench.models.throttle import throttle_speed
from ecobench.synth.throttle import throttle_sweep


@pytest.fixture
def sweep(tmp_path, seed):
    path = tmp_path / "sweep.csv"
    throttle_sweep(seed=seed).to_csv(path, index=False)
    return path


@pytest.fixture
def existing_params(tmp_path):
    path = tmp_path / "bench.params.toml"
    save_params(load_preset("test-bench"), path)
    return path


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_writes_valid_parameter_set_and_json_equals_library(cli, sweep, tmp_path):
    params = tmp_path / "new.params.toml"
    out = cli.json("calibrate-throttle", sweep, "--params", params)
    expected = fit_throttle(*load_throttle_points(sweep)).summary()
    assert {k: out[k] for k in expected} == expected
    assert out["params_file"] == str(params)
    pset = load_params(params)
    assert pset.throttle.volts_per_mps == pytest.approx(1 / 9.23, rel=0.01)
    assert pset.throttle.provenance.input_sha256 == _sha(sweep)
    assert "calibrate-throttle" in pset.throttle.provenance.command
    code, text, _ = cli("params", "validate", params)
    assert code == 0 and "valid" in text


def test_updates_only_the_throttle_table(cli, sweep, existing_params):
    before = load_params(existing_params)
    code, _, err = cli("calibrate-throttle", sweep, "--params", existing_params, "--quiet")
    assert code == 0, err
    after = load_params(existing_params)
    assert after.efficiency == before.efficiency and after.torque_limit == before.torque_limit
    assert after.throttle != before.throttle and after.throttle.provenance is not None


def test_shipped_dataset_calibrates(cli, tmp_path):
    from ecobench.data.cycles import dataset_path

    params = tmp_path / "p.toml"
    out = cli.json("calibrate-throttle", dataset_path("bench/throttle_sweep.csv"), "--params", params, "--max-rms", "0.5")
    assert out["values"]["dead_band_v"] == pytest.approx(1.35, abs=0.05)


def test_max_rms_fails_with_exit_1(cli, sweep):
    code, _, err = cli("calibrate-throttle", sweep, "--max-rms", "0.001", "--quiet")
    assert code == 1 and "above --max-rms" in err


def test_plot_and_inverse(cli, sweep, tmp_path):
    params, plot = tmp_path / "p.toml", tmp_path / "t.png"
    assert cli("calibrate-throttle", sweep, "--params", params, "--plot", plot, "--quiet")[0] == 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = cli.json("calibrate-throttle", "--inverse", "7.5", "--params", params)
    assert out["voltage_v"] == pytest.approx(7.5 / 9.23 + 12.4 / 9.23, abs=0.02) and not out["clipped"]
    out = cli.json("calibrate-throttle", "--inverse", "40", "--params", params)
    assert out["clipped"] and out["voltage_v"] == load_params(params).throttle.saturation_v


def test_speed_rpm_needs_wheel_radius(cli, tmp_path):
    path = tmp_path / "rpm.csv"
    pts = throttle_sweep(seed=1)
    pts.assign(speed_rpm=pts.speed_mps / 0.3 * 60 / (2 * 3.141592653589793)).drop(columns="speed_mps").to_csv(path, index=False)
    code, _, err = cli("calibrate-throttle", path)
    assert code == 2 and "--wheel-radius-m" in err
    out = cli.json("calibrate-throttle", path, "--wheel-radius-m", "0.3")
    assert out["values"]["volts_per_mps"] == pytest.approx(1 / 9.23, rel=0.02)


BAD_FILES = {
    "empty": ("", "file is empty"),
    "misspelt": ("voltage_v,sped_mps\n1.0,0\n2.0,5\n", "did you mean 'sped_mps'"),
    "missing_voltage": ("volts,speed_mps\n1.0,0\n2.0,5\n", "missing column 'voltage_v'"),
    "text_cell": ("voltage_v,speed_mps\n1.5,1\n2.0,abc\n2.2,6\n", "row 3: 'abc' is not a number"),
    "nan": ("voltage_v,speed_mps\n1.5,1\n2.0,nan\n2.2,6\n", "row 3: value is missing, NaN or infinite"),
    "inf": ("voltage_v,speed_mps\n1.5,1\n2.0,inf\n2.2,6\n", "row 3: value is missing, NaN or infinite"),
    "too_few": ("voltage_v,speed_mps\n1.0,0\n1.5,1.5\n2.0,6\n", "need at least 3"),
    "dead_band_only": ("voltage_v,speed_mps\n0.5,0\n0.8,0\n1.0,0\n1.2,0\n", "dead band"),
    "duplicated": ("voltage_v,speed_mps\n1.5,1\n1.5,1.1\n2.0,6\n2.2,8\n", "row 3: repeated value 1.5"),
    "unsorted": ("voltage_v,speed_mps\n1.5,1\n2.0,6\n1.8,4\n2.2,8\n", "row 4: decreasing value 1.8"),
    "negative_speed": ("voltage_v,speed_mps\n1.5,-1\n2.0,6\n2.2,8\n", "negative speed"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_input_exits_2_with_one_line_and_keeps_params(cli, tmp_path, existing_params, case):
    text, message = BAD_FILES[case]
    path = tmp_path / f"{case}.csv"
    path.write_text(text)
    before = _sha(existing_params)
    code, out, err = cli("calibrate-throttle", path, "--params", existing_params)
    assert code == 2
    assert message in err and str(path) in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert _sha(existing_params) == before


def test_missing_file(cli, tmp_path):
    code, _, err = cli("calibrate-throttle", tmp_path / "nope.csv")
    assert code == 2 and "file not found" in err


@pytest.mark.parametrize(("content", "message"), [
    ("[throttle\n", "not valid TOML"),
    ("[vehicle]\nmass_kg = -3\n", "vehicle.mass_kg"),
    ("[throttle]\nvolts_per_mps = 0.1\noffset_v = 1.3\ndead_band_v = 3.0\nsaturation_v = 2.0\n", "must be below saturation_v"),
])
def test_invalid_parameter_set_is_refused_untouched(cli, sweep, tmp_path, content, message):
    params = tmp_path / "bad.params.toml"
    params.write_text(content)
    before = _sha(params)
    code, _, err = cli("calibrate-throttle", sweep, "--params", params)
    assert code == 2 and message in err
    assert _sha(params) == before
    code, _, err = cli("params", "validate", params)
    assert code == 2 and message in err


def test_debug_shows_traceback(cli, tmp_path):
    import pytest as _pytest

    from ecobench.errors import InputError

    with _pytest.raises(InputError):
        cli("calibrate-throttle", tmp_path / "nope.csv", "--debug")


# --- other loggers' files, self-checks ---------------------------------------------------------

def _sweep_text(sep=",", decimal="."):
    pts = throttle_sweep(seed=1)
    rows = [sep.join(f"{x:.4f}".replace(".", decimal) for x in row) for row in zip(pts.voltage_v, pts.speed_mps * 3.6)]
    return f"U_gas{sep}v_kmh\n" + "\n".join(rows) + "\n"


def test_semicolon_decimal_comma_with_column_mapping(cli, tmp_path):
    path = tmp_path / "logger.csv"
    path.write_text(_sweep_text(";", ","))
    ref = tmp_path / "ref.csv"
    ref.write_text(_sweep_text())
    args = ("--column", "voltage_v=U_gas", "--column", "speed_kmh=v_kmh")
    a = cli.json("calibrate-throttle", path, *args)
    b = cli.json("calibrate-throttle", ref, *args)
    assert a["values"] == pytest.approx(b["values"], rel=1e-9)
    assert a["values"]["volts_per_mps"] == pytest.approx(1 / 9.23, rel=0.02)


def test_stdin_dash(cli, tmp_path):
    result = cli.runner.invoke(cli.app, ["calibrate-throttle", "-", "--column", "voltage_v=U_gas", "--column", "speed_kmh=v_kmh",
                                         "--json"], input=_sweep_text("\t"), catch_exceptions=False)
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["values"]["volts_per_mps"] == pytest.approx(1 / 9.23, rel=0.02)


def test_erpm_needs_pole_pairs_by_option_name(cli, tmp_path):
    path = tmp_path / "ride.csv"
    pts = throttle_sweep(seed=1)
    erpm = pts.speed_mps / 0.3 * 60 / (2 * np.pi) * 23
    path.write_text("voltage_v,erpm\n" + "\n".join(f"{v},{e}" for v, e in zip(pts.voltage_v, erpm)) + "\n")
    code, _, err = cli("calibrate-throttle", path, "--wheel-radius-m", "0.3")
    assert code == 2 and "--pole-pairs" in err
    out = cli.json("calibrate-throttle", path, "--wheel-radius-m", "0.3", "--pole-pairs", "23")
    assert out["values"]["volts_per_mps"] == pytest.approx(1 / 9.23, rel=0.02)


def test_time_series_is_reduced_to_steady_points(cli, tmp_path):
    # a bench log: the voltage held in steps of 8 s, the speed settling with a 0.8 s lag, 10 Hz
    rng = np.random.default_rng(7)
    levels = np.round(np.arange(0.5, 4.01, 0.25), 2)
    t = np.arange(0, 8 * levels.size, 0.1)
    volts = levels[(t // 8).astype(int)]
    target = throttle_speed(volts, 0.108, 1.35, 1.35, 3.5)
    speed = np.empty_like(t)
    speed[0] = target[0]
    for i in range(1, t.size):
        speed[i] = speed[i - 1] + (target[i] - speed[i - 1]) * (1 - np.exp(-0.1 / 0.8))
    speed = np.clip(speed + rng.normal(0, 0.03, t.size), 0, None)
    path = tmp_path / "log.csv"
    path.write_text("time_s;voltage_v;speed_mps\n" + "\n".join(f"{a:.1f};{b:.2f};{c:.4f}".replace(".", ",")
                                                              for a, b, c in zip(t, volts, speed)) + "\n")
    out = cli.json("calibrate-throttle", path)
    assert out["values"]["volts_per_mps"] == pytest.approx(0.108, rel=0.02)
    assert out["values"]["dead_band_v"] == pytest.approx(1.35, abs=0.25)


def test_failed_check_exits_1_and_writes_nothing(cli, tmp_path):
    rng = np.random.default_rng(3)
    volts = np.round(np.arange(1.2, 4.21, 0.2), 2)
    speed = 5.5 + 0.5 * volts + rng.normal(0, 0.15, volts.size)
    path = tmp_path / "binned.csv"
    path.write_text("voltage_v,speed_mps\n" + "\n".join(f"{v},{s:.4f}" for v, s in zip(volts, speed)) + "\n")
    params = tmp_path / "p.toml"
    code, out, err = cli("calibrate-throttle", path, "--params", params)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: check dead_band_v_nonnegative failed (value -11")
    assert not params.exists()
