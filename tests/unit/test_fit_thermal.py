"""Foster-network identification: recover known networks, order selection, errors, bad logs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ecobench.data.thermal_log import load_thermal_log
from ecobench.errors import InputError
from ecobench.fit.result import FailedEstimate
from ecobench.fit.thermal import (
    datasheet_check,
    fit_foster,
    fit_thermal_log,
    network_of,
    thermal_section,
    validate_network,
)
from ecobench.models.thermal import ThermalNetwork, simulate_foster
from ecobench.params.io import with_section
from ecobench.params.schema import ParameterSet
from ecobench.synth.thermal import BATTERY_TRUTH, INVERTER_TRUTH, training_log, validation_log

NOISE_K = 0.1


def _fit(frame: pd.DataFrame, **kw):
    return fit_foster(frame.time_s.to_numpy(), frame.power_w.to_numpy(), frame.temperature_c.to_numpy(),
                      frame.ambient_c.to_numpy(), **kw)


def _write(tmp_path, frame: pd.DataFrame, name: str = "log.csv"):
    path = tmp_path / name
    frame.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("truth", [INVERTER_TRUTH, BATTERY_TRUTH], ids=["inverter", "battery"])
@pytest.mark.parametrize("irregular", [False, True], ids=["regular", "irregular"])
def test_recovers_three_stage_network(seed, truth, irregular, tmp_path):
    """The issue's figures: total R within 2 %, validation RMS within twice the noise."""
    train = training_log(truth, seed=seed, irregular=irregular)
    res = _fit(train, stages=3)
    assert res, getattr(res, "reason", "")
    r, tau = network_of(res)
    r_true, tau_true = np.array(truth["resistances_k_per_w"]), np.array(truth["taus_s"])
    assert abs(r.sum() / r_true.sum() - 1) < 0.02
    np.testing.assert_allclose(tau, tau_true, rtol=0.15)
    np.testing.assert_allclose(r, r_true, rtol=0.15)
    assert res.quality["rms_error_k"] < 1.2 * NOISE_K
    val = load_thermal_log(_write(tmp_path, validation_log(truth, seed=seed + 1, irregular=irregular)))
    check = validate_network(r, tau, val)
    assert check["rms_error_k"] < 2 * NOISE_K
    # the total resistance's standard error is honest: truth within 5 sigma
    err = res.stderr["total_resistance_k_per_w"]
    assert err is not None and abs(r.sum() - r_true.sum()) < 5 * err + 1e-4


@pytest.mark.parametrize("fit_seed", [1, 2, 3])
def test_total_resistance_over_seeds(fit_seed):
    res = _fit(training_log(INVERTER_TRUTH, seed=fit_seed, n_samples=5000), stages=3)
    assert abs(res.values["total_resistance_k_per_w"] / 0.85 - 1) < 0.02


def test_stages_are_positive_ordered_distinct_and_consistent(seed):
    res = _fit(training_log(INVERTER_TRUTH, seed=seed), stages=3)
    r, tau = network_of(res)
    assert (r > 0).all() and (tau > 0).all()
    assert (tau[1:] / tau[:-1] >= 1.2 - 1e-9).all()
    for k in range(3):
        assert res.values[f"c{k + 1}_j_per_k"] == pytest.approx(res.values[f"tau{k + 1}_s"] / res.values[f"r{k + 1}_k_per_w"])
    assert res.values["total_resistance_k_per_w"] == pytest.approx(r.sum())
    assert sum(s["resistance_k_per_w"] for s in res.extra["cauer"]) == pytest.approx(r.sum(), rel=1e-9)
    z = res.extra["zth"]["zth_k_per_w"]
    assert (np.diff(z) > 0).all() and z[-1] <= r.sum() + 1e-12


def test_auto_order_picks_three_for_three_stage_truth(seed):
    res = _fit(training_log(INVERTER_TRUTH, seed=seed, n_samples=5000), stages="auto")
    assert res.quality["stages"] == 3
    table = {row["stages"]: row["bic"] for row in res.extra["order_selection"]}
    assert table[3] < table[2] < table[1]


def test_auto_order_picks_one_for_one_stage_truth(seed):
    truth = {"resistances_k_per_w": [0.5], "taus_s": [200.0], "dt_s": 2.0, "n_samples": 2000, "power_w": 30.0}
    res = _fit(training_log(truth, seed=seed), stages="auto", criterion="bic")
    assert res.quality["stages"] == 1
    assert res.values["tau1_s"] == pytest.approx(200.0, rel=0.03)


def test_bootstrap_is_seeded_and_brackets_the_estimate(seed):
    frame = training_log(INVERTER_TRUTH, seed=seed, n_samples=3000)
    a = _fit(frame, stages=3, bootstrap=8, seed=5).extra["bootstrap"]
    b = _fit(frame, stages=3, bootstrap=8, seed=5).extra["bootstrap"]
    c = _fit(frame, stages=3, bootstrap=8, seed=6).extra["bootstrap"]
    assert a == b and a != c
    lo, hi = a["intervals_95"]["total_resistance_k_per_w"]
    assert lo < hi and abs((lo + hi) / 2 - 0.85) < 0.02


def test_current_with_resistance_gives_power(tmp_path, seed):
    frame = training_log(INVERTER_TRUTH, seed=seed, n_samples=3000)
    frame = frame.assign(current_a=np.sqrt(frame.power_w / 0.01)).drop(columns="power_w")
    log = load_thermal_log(_write(tmp_path, frame), resistance_ohm=0.01)
    res = fit_thermal_log(log, stages=3)["junction"]
    assert abs(res.values["total_resistance_k_per_w"] / 0.85 - 1) < 0.02
    with pytest.raises(InputError, match="resistance_ohm"):
        load_thermal_log(tmp_path / "log.csv")


def test_several_node_columns_fit_one_network_each(tmp_path, seed):
    frame = training_log(INVERTER_TRUTH, seed=seed, n_samples=3000)
    case = simulate_foster(frame.time_s, frame.power_w, [0.45], [3000.0], 25.0)
    frame = frame.rename(columns={"temperature_c": "temperature_drain_c"}).assign(temperature_case_c=case)
    log = load_thermal_log(_write(tmp_path, frame), ambient_c=25.0)
    results = fit_thermal_log(log, stages="auto", max_stages=3)
    assert set(results) == {"drain", "case"}
    assert results["case"].values["total_resistance_k_per_w"] == pytest.approx(0.45, rel=0.02)


def test_section_round_trip_drives_the_plant_network(seed):
    frame = training_log(INVERTER_TRUTH, seed=seed, n_samples=3000)
    res = _fit(frame, stages=3)
    section = thermal_section(res, ambient_c=25.0, limit_c=80.0)
    pset = with_section(ParameterSet(), "thermal.inverter", section)
    net = ThermalNetwork.from_section(pset.thermal["inverter"])
    t, p = frame.time_s.to_numpy(), frame.power_w.to_numpy()
    stepped = [net.step(p[k], t[k + 1] - t[k]) for k in range(200)]
    r, tau = network_of(res)
    np.testing.assert_allclose(stepped, simulate_foster(t[:201], p[:201], r, tau, 25.0)[1:], atol=1e-9)
    assert pset.thermal["inverter"].total_resistance_k_per_w == pytest.approx(r.sum())
    assert len(pset.thermal["inverter"].stage_stderr) == 3


def test_datasheet_check():
    r, tau = np.array([0.2, 0.3]), np.array([10.0, 1000.0])
    ok = datasheet_check(r, tau, 100.0, 80.0, 25.0, 1e5)
    assert ok["steady_c"] == pytest.approx(75.0) and ok["steady_margin_k"] == pytest.approx(5.0)
    assert ok["within_limit"] and ok["time_to_limit_s"] is None
    hot = datasheet_check(r, tau, 100.0, 60.0, 25.0, 60.0)
    assert hot["peak_c"] < hot["steady_c"]
    assert hot["peak_margin_k"] > 0 and hot["within_limit"]  # 60 s are not enough to get there
    over = datasheet_check(r, tau, 100.0, 60.0, 25.0, 1e5)
    assert not over["within_limit"]
    expected = 25 + 100 * (0.2 * (1 - np.exp(-over["time_to_limit_s"] / 10)) + 0.3 * (1 - np.exp(-over["time_to_limit_s"] / 1000)))
    assert expected == pytest.approx(60.0, abs=0.05)


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------

def _small(seed):
    return training_log(INVERTER_TRUTH, seed=seed, n_samples=2000)


def test_refuses_negative_power(tmp_path, seed):
    frame = _small(seed)
    frame.loc[100, "power_w"] = -3.0
    with pytest.raises(InputError, match="row 102: negative power"):
        load_thermal_log(_write(tmp_path, frame))


def test_refuses_time_running_backwards(tmp_path, seed):
    frame = _small(seed)
    frame.loc[50, "time_s"] = frame.loc[48, "time_s"]
    with pytest.raises(InputError, match="time_s.*decreasing"):
        load_thermal_log(_write(tmp_path, frame))


def test_refuses_nan_gaps(tmp_path, seed):
    frame = _small(seed)
    frame.loc[300:310, "temperature_c"] = np.nan
    with pytest.raises(InputError, match="temperature_c.*row 302.*NaN"):
        load_thermal_log(_write(tmp_path, frame))


def test_refuses_a_falling_temperature_while_heated(tmp_path, seed):
    frame = _small(seed)
    frame["temperature_c"] = 50.0 - (frame.temperature_c - 25.0) * 0.5  # e.g. a coolant return column
    frame.loc[0, "temperature_c"] = 25.0
    with pytest.raises(InputError, match="wrong column"):
        load_thermal_log(_write(tmp_path, frame))


def test_refuses_a_falling_temperature_that_starts_at_ambient(tmp_path, seed):
    frame = _small(seed)
    frame["temperature_c"] = 25.0 - (frame.temperature_c - 25.0)
    with pytest.raises(InputError, match="falls by .* while the power is on"):
        load_thermal_log(_write(tmp_path, frame))


def test_wrong_column_found_with_a_noisy_ambient_sensor(tmp_path, seed):
    frame = _small(seed)
    frame["ambient_c"] = 25.0 + np.random.default_rng(seed).normal(0.0, 0.1, len(frame))
    frame["temperature_c"] = 25.0 - (frame.temperature_c - 25.0)
    with pytest.raises(InputError, match="wrong column"):
        load_thermal_log(_write(tmp_path, frame))


def test_wrong_column_found_when_the_log_starts_hot(tmp_path, seed):
    frame = training_log(INVERTER_TRUTH, seed=seed, n_samples=5000).iloc[1500:]
    frame["temperature_c"] = 110.0 - frame.temperature_c
    with pytest.raises(InputError, match="bends down at the power steps up"):
        load_thermal_log(_write(tmp_path, frame))
    frame["temperature_c"] = 110.0 - frame.temperature_c  # the right column, starting hot, is accepted
    assert load_thermal_log(_write(tmp_path, frame)).time_s.size == len(frame)


def test_accepts_a_log_that_cools_after_the_power_drops(tmp_path, seed):
    log = load_thermal_log(_write(tmp_path, validation_log(INVERTER_TRUTH, seed=seed, n_samples=2000)))
    assert log.temperatures["junction"].size == 2000


def test_refuses_a_log_shorter_than_the_slowest_requested_time_constant(seed):
    frame = _small(seed)
    with pytest.raises(InputError, match="shorter than the slowest requested time constant 5000 s"):
        _fit(frame, stages=3, tau_max_s=5000.0)


def test_too_few_samples_is_a_failed_estimate(seed):
    frame = _small(seed).iloc[:40]
    res = _fit(frame, stages=3)
    assert isinstance(res, FailedEstimate) and not res and res.cause == "data"


def test_refuses_missing_ambient_and_bad_options(tmp_path, seed):
    path = _write(tmp_path, _small(seed).drop(columns="ambient_c"))
    with pytest.raises(InputError, match="ambient_c"):
        load_thermal_log(path)
    frame = _small(seed)
    with pytest.raises(InputError, match="stages"):
        _fit(frame, stages="many")
    with pytest.raises(InputError, match="criterion"):
        _fit(frame, criterion="r2")


def test_over_ordered_fit_warns_and_the_table_stays_valid(seed):
    truth = {"resistances_k_per_w": [0.5], "taus_s": [200.0], "dt_s": 2.0, "n_samples": 2000, "power_w": 30.0}
    res = _fit(training_log(truth, seed=seed, noise_k=0.0), stages=4)
    assert res.values["total_resistance_k_per_w"] == pytest.approx(0.5, rel=1e-3)
    section = thermal_section(res, ambient_c=25.0)
    stages = with_section(ParameterSet(), "thermal.x", section).thermal["x"].stages
    assert len(stages) in (1, 2, 3, 4)
    assert sum(s.resistance_k_per_w for s in stages) == pytest.approx(0.5, rel=1e-3)


# --- self-checks -------------------------------------------------------------------------------

def _failed(res):
    return {c.name for c in res.checks if not c.passed}


@pytest.mark.parametrize("truth", [INVERTER_TRUTH, BATTERY_TRUTH], ids=["inverter", "battery"])
def test_bench_logs_pass_every_check(truth, seed):
    res = _fit(training_log(truth, seed=seed))
    assert res.passed, res.failed_check


def test_log_too_short_for_the_slowest_stage_fails():
    truth = {"resistances_k_per_w": [0.2, 0.5], "taus_s": [20.0, 3000.0], "dt_s": 1.0, "n_samples": 1000, "power_w": 30.0}
    assert "tau_slowest_s_within_log" in _failed(_fit(training_log(truth, seed=1), stages=2))


def test_stage_faster_than_the_sampling_fails():
    truth = {"resistances_k_per_w": [0.3, 0.5], "taus_s": [0.2, 300.0], "dt_s": 2.0, "n_samples": 1500, "power_w": 30.0}
    assert "tau_fastest_s_within_sampling" in _failed(_fit(training_log(truth, seed=1), stages=2))


def test_over_ordered_fit_fails_zero_stage_and_covariance():
    truth = {"resistances_k_per_w": [0.5], "taus_s": [200.0], "dt_s": 2.0, "n_samples": 2000, "power_w": 30.0}
    failed = _failed(_fit(training_log(truth, seed=1), stages=4))
    assert {"resistance_4_nonzero", "covariance_nonsingular"} <= failed


def test_under_ordered_fit_fails_quality_and_runs():
    truth = {"resistances_k_per_w": [0.3, 0.5], "taus_s": [10.0, 500.0], "dt_s": 1.0, "n_samples": 4000, "power_w": 30.0}
    assert {"rms_vs_noise", "residual_runs"} <= _failed(_fit(training_log(truth, seed=1), stages=1))
