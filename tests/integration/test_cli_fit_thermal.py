"""``ecobench fit-thermal``: parameter set, JSON = library summary, checks, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import strip_envelope

from ecobench.data.files import file_sha256
from ecobench.fit.thermal import fit_thermal_log
from ecobench.data.thermal_log import load_thermal_log
from ecobench.params.io import load_params, save_params
from ecobench.params.presets import load_preset
from ecobench.synth.thermal import INVERTER_TRUTH, training_log, validation_log

N = 3000


@pytest.fixture
def logs(tmp_path, seed):
    train, val = tmp_path / "train.csv", tmp_path / "val.csv"
    training_log(INVERTER_TRUTH, seed=seed, n_samples=N).to_csv(train, index=False)
    validation_log(INVERTER_TRUTH, seed=seed + 1, n_samples=N).to_csv(val, index=False)
    return train, val


def test_writes_thermal_table_and_json_equals_library(cli, logs, tmp_path):
    train, val = logs
    params = tmp_path / "bench.params.toml"
    out = cli.json("fit-thermal", train, "--component", "inverter", "--params", params, "--validate", val)
    lib = fit_thermal_log(load_thermal_log(train), validation=load_thermal_log(val), stages="3")["junction"].summary()
    assert out.pop("params_file") == str(params)
    assert json.loads(json.dumps(lib)) == strip_envelope(out)
    section = load_params(params).thermal["inverter"]
    assert len(section.stages) == 3
    assert section.total_resistance_k_per_w == pytest.approx(0.85, rel=0.02)
    assert section.provenance.input_sha256 == file_sha256(train)
    assert out["quality"]["validation_rms_error_k"] < 0.2
    assert len(section.cauer) == 3


def test_keeps_other_tables(cli, logs, tmp_path):
    train, _ = logs
    params = tmp_path / "p.toml"
    save_params(load_preset("forest-litio"), params)
    before = load_params(params)
    code, _, err = cli("fit-thermal", train, "-c", "inverter", "-p", params, "--quiet")
    assert code == 0, err
    after = load_params(params)
    assert after.vehicle == before.vehicle and after.battery == before.battery
    assert "inverter" in after.thermal


def test_auto_order_bootstrap_and_plot(cli, logs, tmp_path):
    train, _ = logs
    plot = tmp_path / "thermal.png"
    out = cli.json("fit-thermal", train, "--stages", "auto", "--bootstrap", "4", "--seed", "3", "--plot", plot)
    assert out["quality"]["stages"] == 3
    assert out["bootstrap"]["n"] == 4 and "total_resistance_k_per_w" in out["bootstrap"]["intervals_95"]
    assert plot.stat().st_size > 10_000 and out["plot_file"] == str(plot)


def test_datasheet_check_reports_margin_and_fails_above_limit(cli, logs):
    train, _ = logs
    out = cli.json("fit-thermal", train, "--constant-power", "40", "--limit-c", "80")
    check = out["datasheet_check"]
    assert check["steady_c"] == pytest.approx(25 + 40 * 0.85, abs=0.7)
    assert check["steady_margin_k"] == pytest.approx(80 - check["steady_c"])
    code, _, err = cli("fit-thermal", train, "--constant-power", "80", "--limit-c", "80")
    assert code == 1 and "above --limit-c 80" in err
    code, _, err = cli("fit-thermal", train, "--constant-power", "80")
    assert code == 2 and "--limit-c" in err


def test_several_nodes_write_one_table_each(cli, tmp_path, seed):
    frame = training_log(INVERTER_TRUTH, seed=seed, n_samples=N)
    from ecobench.models.thermal import simulate_foster

    frame["temperature_case_c"] = simulate_foster(frame.time_s, frame.power_w, [0.45], [3000.0], 25.0) + 0.0
    frame = frame.rename(columns={"temperature_c": "temperature_drain_c"})
    path, params = tmp_path / "nodes.csv", tmp_path / "p.toml"
    frame.to_csv(path, index=False)
    out = cli.json("fit-thermal", path, "-c", "inverter", "-p", params, "--stages", "auto", "--max-stages", "3")
    assert set(out["nodes"]) == {"drain", "case"}
    thermal = load_params(params).thermal
    assert set(thermal) == {"inverter_drain", "inverter_case"}
    assert thermal["inverter_case"].node == "case"


# ---------------------------------------------------------------------------------------------
# bad input: exit 2, one line, existing parameter set untouched
# ---------------------------------------------------------------------------------------------

def _bad(frame, case: str):
    if case == "falling":
        frame["temperature_c"] = 25.0 - (frame.temperature_c - 25.0)
    elif case == "negative_power":
        frame.loc[10, "power_w"] = -1.0
    elif case == "backwards":
        frame.loc[100, "time_s"] = frame.loc[90, "time_s"]
    elif case == "nan_gap":
        frame.loc[500:520, "temperature_c"] = np.nan
    return frame


@pytest.mark.parametrize("case, message", [
    ("falling", "wrong column"),
    ("negative_power", "negative power"),
    ("backwards", "time_s"),
    ("nan_gap", "NaN"),
])
def test_bad_logs_exit_2_and_leave_params_untouched(cli, tmp_path, seed, case, message):
    params = tmp_path / "p.toml"
    good = tmp_path / "good.csv"
    training_log(INVERTER_TRUTH, seed=seed, n_samples=N).to_csv(good, index=False)
    assert cli("fit-thermal", good, "-c", "inverter", "-p", params, "--quiet")[0] == 0
    digest = file_sha256(params)
    bad = tmp_path / "bad.csv"
    _bad(training_log(INVERTER_TRUTH, seed=seed, n_samples=N), case).to_csv(bad, index=False)
    code, out, err = cli("fit-thermal", bad, "-c", "inverter", "-p", params)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert file_sha256(params) == digest


def test_log_too_short_for_requested_time_constant(cli, logs, tmp_path):
    train, _ = logs
    params = tmp_path / "p.toml"
    code, _, err = cli("fit-thermal", train, "-c", "inverter", "-p", params, "--tau-max-s", "20000")
    assert code == 2 and "shorter than the slowest requested time constant 20000 s" in err
    assert len(err.strip().splitlines()) == 1 and not params.exists()


@pytest.mark.parametrize("args, message", [
    (["--params", "PLACEHOLDER"], "--component"),
    (["--stages", "zero"], "--stages"),
    (["--criterion", "r2"], "criterion"),
    (["--resistance-ohm", "0.1"], None),
])
def test_bad_options(cli, logs, tmp_path, args, message):
    train, _ = logs
    args = [str(tmp_path / "p.toml") if a == "PLACEHOLDER" else a for a in args]
    code, _, err = cli("fit-thermal", train, *args, "--quiet")
    if message is None:  # a power_w column: --resistance-ohm is simply not needed
        assert code == 0, err
    else:
        assert code == 2 and message in err


def test_current_column_needs_resistance(cli, tmp_path, seed):
    frame = training_log(INVERTER_TRUTH, seed=seed, n_samples=N)
    frame = frame.assign(current_a=np.sqrt(frame.power_w / 0.02)).drop(columns="power_w")
    path = tmp_path / "current.csv"
    frame.to_csv(path, index=False)
    code, _, err = cli("fit-thermal", path)
    assert code == 2 and "--resistance-ohm" in err
    out = cli.json("fit-thermal", path, "--resistance-ohm", "0.02")
    assert out["values"]["total_resistance_k_per_w"] == pytest.approx(0.85, rel=0.02)


def test_tab_separated_logger_file_with_its_own_names(cli, tmp_path, seed):
    frame = training_log(INVERTER_TRUTH, seed=seed)
    ref = tmp_path / "ref.csv"
    frame.to_csv(ref, index=False)
    path = tmp_path / "logger.tsv"
    rows = [f"{t:.3f}\t{p:.3f}\t{x:.4f}\t{a:.2f}".replace(".", ",")
            for t, p, x, a in zip(frame.time_s, frame.power_w, frame.temperature_c, frame.ambient_c)]
    path.write_text("Zeit [s]\tP [W]\tT_igbt\tT_amb\n" + "\n".join(rows) + "\n")
    cols = ("--column", "time_s=Zeit [s]", "--column", "power_w=P [W]", "--column", "temperature_c=T_igbt",
            "--column", "ambient_c=T_amb")
    a = cli.json("fit-thermal", path, *cols, "--stages", "3")
    b = cli.json("fit-thermal", ref, "--stages", "3")
    assert a["values"]["total_resistance_k_per_w"] == pytest.approx(b["values"]["total_resistance_k_per_w"], rel=1e-4)


def test_failed_check_exits_1_and_writes_nothing(cli, tmp_path):
    truth = {"resistances_k_per_w": [0.5], "taus_s": [200.0], "dt_s": 2.0, "n_samples": 2000, "power_w": 30.0}
    path = tmp_path / "log.csv"
    training_log(truth, seed=1).to_csv(path, index=False)
    params = tmp_path / "p.toml"
    code, _, err = cli("fit-thermal", path, "--stages", "4", "-c", "inverter", "--params", params)
    assert code == 1 and not params.exists()
    assert err.startswith("error: check resistance_4_nonzero failed") and err.count("\n") == 1
