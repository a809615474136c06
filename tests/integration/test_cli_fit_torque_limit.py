"""``ecobench fit-torque-limit``: outputs, JSON = library summary, and every bad input exits 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import strip_envelope

from ecobench.data.files import file_sha256
from ecobench.fit.torque_limit import fit_torque_limit_log
from ecobench.data.rotor_blocking import load_torque_limit_input
from ecobench.params.io import load_params, save_params
from ecobench.params.presets import load_preset
from ecobench.synth.torque_limit import rotor_blocking_log, steady_points


@pytest.fixture
def log_file(tmp_path, seed):
    path = tmp_path / "rotor_blocking.csv"
    rotor_blocking_log(seed).to_csv(path, index=False)
    return path


def test_writes_torque_limit_and_keeps_other_tables(cli, tmp_path, log_file):
    params = tmp_path / "bench.params.toml"
    save_params(load_preset("test-bench"), params)
    plot = tmp_path / "tl.png"
    code, out, err = cli("fit-torque-limit", log_file, "--params", params, "--plot", plot,
                         "--power-max-w", "1200", "--eta-bat", "0.95", "--eta-inv", "0.98", "--eta-mot", "0.85")
    assert code == 0, err
    assert "zero-torque speed" in out and "eq. 4.6 optimistic" in out
    pset = load_params(params)
    assert pset.throttle is not None and pset.vehicle is not None  # other tables kept
    section = pset.torque_limit
    assert section.provenance.input_sha256 == file_sha256(log_file)
    assert section.zero_torque_speed_mps == pytest.approx(14.0, rel=0.02)
    assert len(section.breakpoints_mps) == len(section.lines) - 1
    assert plot.stat().st_size > 10_000


def test_json_equals_the_library_summary(cli, log_file):
    doc = cli.json("fit-torque-limit", log_file, "--torque-max-nm", "98", "--lines", "4")
    expected = fit_torque_limit_log(load_torque_limit_input(log_file), torque_max_nm=98.0, n_lines=4).summary()
    assert strip_envelope(doc) == json.loads(json.dumps(expected))
    assert doc["quality"]["n_lines"] == 4 and doc["quality"]["n_lines_chosen_by"] == "given"


def test_brake_current_and_rpm_columns(cli, tmp_path, seed):
    frame = rotor_blocking_log(seed, brake_current=True)
    frame["speed_rpm"] = frame.pop("speed_mps") / 0.29 * 60 / (2 * np.pi)
    path = tmp_path / "current.csv"
    frame.to_csv(path, index=False)
    doc = cli.json("fit-torque-limit", path, "--torque-max-nm", "98", "--torque-per-amp", "2.5", "--friction-nm", "0.8",
                   "--wheel-radius-m", "0.29")
    assert doc["values"]["zero_torque_speed_mps"] == pytest.approx(14.0, rel=0.02)


def test_steady_points_file(cli, tmp_path, seed):
    path = tmp_path / "points.csv"
    steady_points(seed).to_csv(path, index=False)
    doc = cli.json("fit-torque-limit", path, "--torque-max-nm", "98")
    assert doc["input"] == "steady points"
    assert doc["values"]["zero_torque_speed_mps"] == pytest.approx(14.0, rel=0.02)


def test_safety_warning_is_printed(cli, tmp_path, seed):
    path = tmp_path / "low.csv"
    rotor_blocking_log(seed, min_speed_fraction=0.26).to_csv(path, index=False)
    code, out, err = cli("fit-torque-limit", path, "--torque-max-nm", "98")
    assert code == 0, err
    assert "below 30% of the maximum speed" in out


def _bad_cases(seed):
    good = rotor_blocking_log(seed)
    ramp_t = np.arange(0, 80, 0.1)
    ramp = good.iloc[: ramp_t.size].copy()
    ramp["time_s"] = ramp_t
    ramp["torque_nm"] = np.round(ramp_t * 0.6, 2)  # load never held
    ramp["speed_mps"] = np.round(13.5 - ramp_t * 0.1, 3)
    short = rotor_blocking_log(seed, n_steps=5)
    rising = good.assign(speed_mps=np.round(18.0 - good.speed_mps, 3))
    negative = good.assign(torque_nm=-good.torque_nm - 1.0)
    nan_gap = good.astype({"speed_mps": float}).copy()
    nan_gap.loc[500:520, "speed_mps"] = np.nan
    unsorted = good.copy()
    unsorted.loc[[100, 101], "time_s"] = unsorted.loc[[101, 100], "time_s"].to_numpy()
    return {
        "no steady segment": (ramp, [], "no steady segment"),
        "too few points": (short, ["--lines", "5"], "too few for 5 lines"),
        "speed rises with load": (rising, [], "speed rises with load"),
        "negative torque": (negative, [], "negative load torque"),
        "NaN gap": (nan_gap, [], "row 502"),
        "unsorted time": (unsorted, [], "time_s"),
        "current without brake model": (rotor_blocking_log(seed, brake_current=True, n_steps=5), [], "--torque-per-amp"),
    }


@pytest.mark.parametrize("case", ["no steady segment", "too few points", "speed rises with load", "negative torque",
                                  "NaN gap", "unsorted time", "current without brake model"])
def test_bad_input_exits_2_and_leaves_outputs_alone(cli, tmp_path, seed, case):
    frame, extra, message = _bad_cases(seed)[case]
    path = tmp_path / "bad.csv"
    frame.to_csv(path, index=False)
    params = tmp_path / "bench.params.toml"
    save_params(load_preset("test-bench"), params)
    plot = tmp_path / "old.png"
    plot.write_bytes(b"old figure")
    before = (file_sha256(params), file_sha256(plot))
    code, out, err = cli("fit-torque-limit", path, "--params", params, "--plot", plot, *extra)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], err
    assert (file_sha256(params), file_sha256(plot)) == before


@pytest.mark.parametrize("args, message", [
    (["--lines", "many"], "--lines 'many'"),
    (["--lines", "0"], "--lines 0"),
    (["--criterion", "hqc"], "--criterion"),
    (["--power-max-w", "1200"], "--eta-bat"),
    (["--eta-mot", "0.9"], "without --power-max-w"),
])
def test_bad_options_exit_2(cli, log_file, args, message):
    code, _, err = cli("fit-torque-limit", log_file, "--torque-max-nm", "98", *args)
    assert code == 2 and message in err


def test_torque_max_needed_without_params(cli, log_file):
    code, _, err = cli("fit-torque-limit", log_file)
    assert code == 2 and "--torque-max-nm" in err


def test_logger_file_with_erpm_semicolons_and_own_names(cli, tmp_path):
    frame = rotor_blocking_log(1)
    ref = tmp_path / "ref.csv"
    frame.to_csv(ref, index=False)
    # a hub-motor controller's log: electrical rpm, ';' and decimal commas, its own column names
    erpm = frame.speed_mps / 0.29 * 60 / (2 * np.pi) * 23
    path = tmp_path / "vesc.csv"
    rows = [f"{t:.3f};{e:.3f};{q:.4f}".replace(".", ",") for t, e, q in zip(frame.time_s, erpm, frame.torque_nm)]
    path.write_text("t_s;ERPM;load_Nm\n" + "\n".join(rows) + "\n")
    cols = ("--column", "time_s=t_s", "--column", "erpm=ERPM", "--column", "torque_nm=load_Nm")
    a = cli.json("fit-torque-limit", path, "--torque-max-nm", "98", "--wheel-radius-m", "0.29", "--pole-pairs", "23", *cols)
    b = cli.json("fit-torque-limit", ref, "--torque-max-nm", "98")
    assert a["values"]["zero_torque_speed_mps"] == pytest.approx(b["values"]["zero_torque_speed_mps"], rel=1e-3)
    code, _, err = cli("fit-torque-limit", path, "--torque-max-nm", "98", "--wheel-radius-m", "0.29", *cols)
    assert code == 2 and "--pole-pairs" in err


def test_failed_check_exits_1_and_writes_nothing(cli, tmp_path):
    # a strongly bent limit curve forced onto one line
    speed = np.linspace(1, 13, 24)
    path = tmp_path / "points.csv"
    path.write_text("speed_mps,torque_nm\n" + "\n".join(f"{v:.3f},{80 - 0.45 * v**2:.3f}" for v in speed) + "\n")
    params = tmp_path / "p.toml"
    code, _, err = cli("fit-torque-limit", path, "--torque-max-nm", "98", "--lines", "1", "--params", params)
    assert code == 1 and not params.exists()
    assert err.startswith("error: check rms_vs_noise failed") and err.count("\n") == 1
