"""Monte Carlo trip trials: seeding, backends, streaming/resume, parameter draws, statistics.

The engine is tested against a cheap, picklable stand-in for ``run_trip`` (``fake_trip``) that
returns a summary shaped like ``TripResult.summary()`` and depends on every drawn input.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from ecobench.data.files import file_sha256
from ecobench.errors import InputError
from ecobench.jsonable import jsonable
from ecobench.params.presets import load_preset
from ecobench.params.schema import Thermal
from ecobench.sim import executors
from ecobench.sim.executors import map_seeded, seed_sequence
from ecobench.sim.results_journal import EXACT_FLOATS
from ecobench.sim.trials import (TrialSpec, draw_trial, perturb_params, run_trip_trials, wilson_interval,
                                  trip_row)

EFF_KEYS = ("b0_pct", "b1_per_rpm2", "b2_per_nm2", "speed_center_rpm", "torque_center_nm")
STDERR = {"b0_pct": 0.6, "b1_per_rpm2": 1.5e-5, "b2_per_nm2": 1.2e-4, "speed_center_rpm": 6.0, "torque_center_nm": 3.0}
CORR = [[1.0, 0.5, 0.3, 0.0, 0.0],
        [0.5, 1.0, 0.0, 0.0, 0.0],
        [0.3, 0.0, 1.0, 0.0, -0.4],
        [0.0, 0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, -0.4, 0.0, 1.0]]


@dataclasses.dataclass
class FakeConfig:
    cycle: str = "wltc-class-1"
    driven_cycle: str | None = None
    distance_km: float = 20.0
    seed: int = 0
    ambient_c: float | None = None
    tolerance_pct: float = 1.5
    start_offset_s: float = 0.0


CYCLE_BIAS_PCT = {"wltc-class-1": 0.0, "wltc-class-2": -3.0}
CALLS = {"n": 0, "interrupt_at": None}


def fake_trip(params, config: FakeConfig) -> dict:
    """Distance error depends on the noise seed, driven cycle, temperature, phase and b0."""
    CALLS["n"] += 1
    if CALLS["interrupt_at"] is not None and CALLS["n"] >= CALLS["interrupt_at"]:
        raise KeyboardInterrupt
    rng = np.random.default_rng(config.seed)
    error = (rng.normal(0.4, 0.8) + CYCLE_BIAS_PCT.get(config.driven_cycle or config.cycle, 0.0)
             + 5.0 * (params.efficiency.b0_pct - 95.79) + 0.05 * (config.ambient_c - 25.0)
             + 0.001 * config.start_offset_s)
    return {"required_km": config.distance_km, "obtained_km": config.distance_km * (1 + error / 100),
            "distance_error_pct": error, "completed": abs(error) <= config.tolerance_pct, "final_soc": 0.0,
            "outcome": "completed",
            "nmpc": {"failures": int(error < -3), "fallbacks": 0, "solve_time_median_s": 0.4e-3,
                     "solve_time_p99_s": 2e-3, "solve_time_max_s": float(rng.uniform(3e-3, 9e-3))}}


def broken_trip(params, config: FakeConfig) -> dict:
    if config.seed % 3 == 0:
        raise FloatingPointError("solver diverged")
    return fake_trip(params, config)


def bad_input_trip(params, config: FakeConfig) -> dict:
    raise InputError("unknown cycle 'x'")


def square(index: int, ss: np.random.SeedSequence) -> tuple[int, float]:
    return index, float(np.random.default_rng(ss).normal())


@pytest.fixture
def params():
    p = load_preset("forest-litio")
    eff = p.efficiency.model_dump()
    eff.update({f"{k}_stderr": v for k, v in STDERR.items()}, correlation=CORR)
    return p.model_copy(update={"efficiency": type(p.efficiency).model_validate(eff)})


@pytest.fixture(autouse=True)
def _reset_calls():
    CALLS.update(n=0, interrupt_at=None)
    yield
    CALLS.update(n=0, interrupt_at=None)


def run(params, trials=12, seed=5, **kw):
    kw.setdefault("workers", 1)
    return run_trip_trials(params, FakeConfig(), trials=trials, seed=seed, trip_fn=fake_trip, **kw)


# ------------------------------------------------------------------ seeding and backends


def test_seed_sequence_is_the_spawned_child():
    children = np.random.SeedSequence(42).spawn(5)
    for i, child in enumerate(children):
        assert np.array_equal(seed_sequence(42, i).generate_state(4), child.generate_state(4))


def test_map_seeded_same_results_any_order_and_worker_count():
    one = map_seeded(square, 6, seed=3, workers=1)
    two = map_seeded(square, 6, seed=3, workers=2)
    subset = map_seeded(square, 6, seed=3, indices=[5, 1], workers=1)
    assert one == two
    assert list(one) == list(range(6))
    assert subset == {1: one[1], 5: one[5]}
    assert map_seeded(square, 6, seed=4, workers=1) != one


def test_trials_identical_for_1_and_2_workers_and_dask(params):
    distributed = pytest.importorskip("distributed")
    local1 = run(params, trials=8, workers=1)
    local2 = run(params, trials=8, workers=2)
    pd.testing.assert_frame_equal(local1.deterministic_table(), local2.deterministic_table())
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        dask_run = run_trip_trials(params, FakeConfig(), trials=8, seed=5, trip_fn=fake_trip,
                                   scheduler=cluster.scheduler_address)
    pd.testing.assert_frame_equal(local1.deterministic_table(), dask_run.deterministic_table())
    assert dask_run.summary()["backend"] == "dask"
    assert local2.summary()["workers"] == 2


class _Counted:
    """An endless index stream that counts how many indices were taken from it."""

    def __init__(self) -> None:
        self.taken = 0

    def __iter__(self):
        while True:
            self.taken += 1
            yield self.taken - 1


@pytest.mark.parametrize("backend", ["pool", "dask"])
def test_indices_are_taken_as_the_results_are_consumed(backend):
    """A run of any size is never listed up front: the executor holds a bounded number in flight."""
    stream = _Counted()
    if backend == "pool":
        results = executors.iter_seeded(square, stream, seed=3, workers=2)
        bound = 2 * executors.IN_FLIGHT_PER_WORKER + 5
        taken = [next(results) for _ in range(5)]
        results.close()
    else:
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
            results = executors.iter_seeded(square, stream, seed=3, scheduler=cluster.scheduler_address)
            taken = [next(results) for _ in range(5)]
            results.close()
        bound = 2 * executors.IN_FLIGHT_PER_WORKER + 5
    assert len({i for i, _ in taken}) == 5
    assert stream.taken <= bound


def test_each_trial_draws_its_own_inputs(params):
    spec = TrialSpec(driven_cycles={"wltc-class-1": 0.75, "wltc-class-2": 0.25}, ambient_c_range=(10.0, 30.0),
                     phase_max_s=100.0)
    res = run_trip_trials(params, FakeConfig(), trials=400, seed=11, workers=1, spec=spec, trip_fn=fake_trip)
    t = res.table
    assert t["trial"].tolist() == list(range(400))
    assert t["trip_seed"].nunique() == 400
    share = (t["driven_cycle"] == "wltc-class-1").mean()
    assert abs(share - 0.75) < 4 * math.sqrt(0.75 * 0.25 / 400)
    assert t["ambient_c"].between(10.0, 30.0).all() and t["ambient_c"].std() > 4.0
    assert t["phase_s"].between(0.0, 100.0).all() and t["phase_s"].std() > 20.0
    assert t["param.efficiency.b0_pct"].std() == pytest.approx(STDERR["b0_pct"], rel=0.2)
    # the rider on the hungrier cycle falls short more often
    by_cycle = t.groupby("driven_cycle")["distance_error_pct"].mean()
    assert by_cycle["wltc-class-2"] < by_cycle["wltc-class-1"] - 2.0
    groups = res.summary()["by_driven_cycle"]
    assert sum(g["trials"] for g in groups.values()) == 400
    assert groups["wltc-class-2"]["completion_probability"] < groups["wltc-class-1"]["completion_probability"]
    k = int(t.loc[t["driven_cycle"] == "wltc-class-1", "completed"].sum())
    assert groups["wltc-class-1"]["completed"] == k


# ------------------------------------------------------------------ parameter uncertainty


def test_perturbed_parameters_follow_stored_uncertainty(params):
    rng = np.random.default_rng(1)
    draws = [perturb_params(params, rng)[1] for _ in range(2000)]
    x = np.array([[d[f"efficiency.{k}"] for k in EFF_KEYS] for d in draws])
    nominal = np.array([getattr(params.efficiency, k) for k in EFF_KEYS])
    sd = np.array([STDERR[k] for k in EFF_KEYS])
    assert np.all(np.abs(x.mean(axis=0) - nominal) < 4 * sd / math.sqrt(len(x)) + 1e-12)
    np.testing.assert_allclose(x.std(axis=0), sd, rtol=0.08)
    np.testing.assert_allclose(np.corrcoef(x.T), np.array(CORR), atol=0.06)


def test_draws_truncated_to_physical_ranges_and_fixed_sections_kept(params):
    eff = params.efficiency.model_dump()
    eff.update(b0_pct=99.5, b0_pct_stderr=2.0, b1_per_rpm2_stderr=3 * params.efficiency.b1_per_rpm2, correlation=None)
    wide = params.model_copy(update={"efficiency": type(params.efficiency).model_validate(eff)})
    rng = np.random.default_rng(2)
    sets = [perturb_params(wide, rng)[0] for _ in range(300)]
    b0 = np.array([s.efficiency.b0_pct for s in sets])
    b1 = np.array([s.efficiency.b1_per_rpm2 for s in sets])
    assert b0.max() <= 100.0 and b1.min() >= 0.0
    assert b0.std() > 0.3 and b1.std() > 0.0
    for s in sets[:5]:
        assert s.vehicle == wide.vehicle and s.battery == wide.battery and s.thermal == wide.thermal


def test_parameter_set_without_uncertainty_is_held_fixed():
    p = load_preset("forest-litio")
    drawn_set, drawn = perturb_params(p, np.random.default_rng(0))
    assert drawn == {} and drawn_set == p


def test_thermal_stage_uncertainty_is_drawn():
    p = load_preset("forest-litio")
    net = Thermal(stages=[{"resistance_k_per_w": 0.5, "capacitance_j_per_k": 200.0},
                          {"resistance_k_per_w": 1.5, "capacitance_j_per_k": 2000.0}],
                  stage_stderr=[{"resistance_k_per_w": 0.05}, {"capacitance_j_per_k": 100.0}])
    p2 = p.model_copy(update={"thermal": {"battery": net}})
    sets_draws = [perturb_params(p2, np.random.default_rng(i)) for i in range(200)]
    r1 = np.array([d["thermal.battery.stages1.resistance_k_per_w"] for _, d in sets_draws])
    c2 = np.array([d["thermal.battery.stages2.capacitance_j_per_k"] for _, d in sets_draws])
    assert r1.std() == pytest.approx(0.05, rel=0.2) and c2.std() == pytest.approx(100.0, rel=0.2)
    assert all(s.thermal["battery"].stages[1].resistance_k_per_w == 1.5 for s, _ in sets_draws)
    with pytest.raises(InputError, match="unknown parameter section"):
        perturb_params(p2, np.random.default_rng(3), ("efficency",))


# ------------------------------------------------------------------ streaming and resume


def test_results_stream_to_csv_with_seed_and_index(params, tmp_path):
    out = tmp_path / "trials.csv"
    res = run(params, trials=10, results_path=out)
    lines = out.read_text().splitlines()
    assert len(lines) == 11
    header = lines[0].split(",")
    assert header[:3] == ["trial", "run_seed", "run_key"] and "trip_seed" in header
    back = pd.read_csv(out, **EXACT_FLOATS)   # the journal writes repr(float): exact both ways
    assert back["distance_error_pct"].tolist() == res.table["distance_error_pct"].tolist()
    assert set(back["run_seed"]) == {5}


def test_resume_runs_only_missing_trials(params, tmp_path):
    out = tmp_path / "trials.csv"
    run(params, trials=10, results_path=out)
    CALLS["n"] = 0
    ticks = []
    resumed = run(params, trials=15, results_path=out, resume=True, progress=ticks.append)
    assert CALLS["n"] == 5 and resumed.resumed == 10
    assert sum(ticks) == 15
    fresh = run(params, trials=15)
    pd.testing.assert_frame_equal(resumed.deterministic_table(), fresh.deterministic_table())
    assert len(out.read_text().splitlines()) == 16
    CALLS["n"] = 0
    again = run(params, trials=15, results_path=out, resume=True)
    assert CALLS["n"] == 0 and len(again.table) == 15


def test_interrupted_run_resumes_without_redoing_or_losing(params, tmp_path):
    out = tmp_path / "trials.csv"
    CALLS["interrupt_at"] = 7
    with pytest.raises(KeyboardInterrupt):
        run(params, trials=12, results_path=out)
    assert len(out.read_text().splitlines()) == 1 + 6       # six trials finished and were kept
    CALLS.update(n=0, interrupt_at=None)
    resumed = run(params, trials=12, results_path=out, resume=True)
    assert CALLS["n"] == 6
    pd.testing.assert_frame_equal(resumed.deterministic_table(), run(params, trials=12).deterministic_table())


def test_half_written_last_line_is_dropped_and_rerun(params, tmp_path):
    out = tmp_path / "trials.csv"
    run(params, trials=6, results_path=out)
    data = out.read_bytes()
    out.write_bytes(data[: data.rfind(b"\n", 0, len(data) - 1) + 25])   # crash in the middle of row 6
    CALLS["n"] = 0
    resumed = run(params, trials=6, results_path=out, resume=True)
    assert CALLS["n"] == 1
    text = out.read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 7
    assert all(len(line.split(",")) == len(text.splitlines()[0].split(",")) for line in text.splitlines())
    pd.testing.assert_frame_equal(resumed.deterministic_table(), run(params, trials=6).deterministic_table())


def test_parquet_output_and_resume(params, tmp_path):
    out = tmp_path / "trials.parquet"
    run(params, trials=5, results_path=out)
    assert out.exists() and not (tmp_path / "trials.parquet.partial.csv").exists()
    assert len(pd.read_parquet(out)) == 5
    resumed = run(params, trials=8, results_path=out, resume=True)
    assert len(pd.read_parquet(out)) == 8 and resumed.resumed == 5
    pd.testing.assert_frame_equal(resumed.deterministic_table(), run(params, trials=8).deterministic_table(),
                                  check_dtype=False)


def test_existing_or_foreign_results_refused_and_untouched(params, tmp_path):
    out = tmp_path / "trials.csv"
    run(params, trials=4, results_path=out)
    before = file_sha256(out)
    with pytest.raises(InputError, match="`resume`"):
        run(params, trials=4, results_path=out)
    with pytest.raises(InputError, match="another run"):
        run(params, trials=4, seed=6, results_path=out, resume=True)
    assert file_sha256(out) == before
    junk = tmp_path / "junk.csv"
    junk.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="not an ecobench results file"):
        run(params, trials=4, results_path=junk, resume=True)


def test_results_of_other_code_are_not_resumed(params, tmp_path, monkeypatch):
    """The run key includes the code: resuming after an edit of the closed loop is refused, not mixed."""
    from ecobench.sim import trials

    out = tmp_path / "trials.csv"
    run(params, trials=3, results_path=out)
    before = file_sha256(out)
    monkeypatch.setattr(trials, "source_fingerprint", lambda: "edited")
    with pytest.raises(InputError, match="another run"):
        run(params, trials=4, results_path=out, resume=True)
    assert file_sha256(out) == before


@pytest.mark.parametrize("kwargs,match", [
    ({"trials": 0}, "trials"), ({"seed": -1}, "seed"), ({"workers": 0}, "workers"),
    ({"workers": 2, "scheduler": "tcp://localhost:1"}, "either"), ({"resume": True}, "results_out"),
])
def test_bad_arguments(params, kwargs, match):
    kw = {"trials": 3, "seed": 1, "workers": 1, **kwargs}
    with pytest.raises(InputError, match=match):
        run_trip_trials(params, FakeConfig(), trip_fn=fake_trip, **kw)


def test_bad_results_paths(params, tmp_path):
    with pytest.raises(InputError, match=".csv or .parquet"):
        run(params, results_path=tmp_path / "x.txt")
    with pytest.raises(InputError, match="folder"):
        run(params, results_path=tmp_path / "missing" / "x.csv")


def test_dask_missing_or_unreachable(params, monkeypatch):
    with pytest.raises(InputError, match="tcp://"):
        executors.dask_client("localhost:8786")
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)
    with pytest.raises(InputError, match=r"ecobench-twowheeler\[dask\]"):
        run_trip_trials(params, FakeConfig(), trials=2, seed=1, scheduler="tcp://127.0.0.1:1", trip_fn=fake_trip)


# ------------------------------------------------------------------ failures and statistics


def test_failed_trial_is_recorded_and_bad_input_stops(params):
    res = run_trip_trials(params, FakeConfig(), trials=12, seed=2, workers=1, trip_fn=broken_trip)
    failed = res.table[res.table["failure"] != ""]
    assert len(failed) >= 1 and failed["failure"].str.contains("solver diverged").all()
    assert not failed["completed"].any()
    assert res.summary()["failed_trials"] == len(failed)
    with pytest.raises(InputError, match="unknown cycle"):
        run_trip_trials(params, FakeConfig(), trials=3, seed=2, workers=1, trip_fn=bad_input_trip)


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(98, 100)
    assert (lo, hi) == (pytest.approx(0.9300, abs=1e-4), pytest.approx(0.9945, abs=1e-4))
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(784, 1000)
    assert lo < 0.784 < hi and hi - lo < 0.06


def test_summary_statistics_and_json(params):
    res = run(params, trials=60, seed=9)
    s = res.summary()
    t = res.table
    err = t["distance_error_pct"].to_numpy()
    assert s["trials"] == 60 and s["completed"] == int(t["completed"].sum())
    assert s["completion_probability"] == pytest.approx(t["completed"].mean())
    assert s["completion_wilson95"] == list(wilson_interval(s["completed"], 60))
    d = s["distance_error_pct"]
    assert d["mean"] == pytest.approx(err.mean()) and d["worst"] == pytest.approx(err.min())
    assert d["p5"] <= d["p50"] <= d["p95"]
    assert s["energy_left_share"] == pytest.approx((err > 0).mean())
    assert s["thesis_completion"] == {"style_estimated_correctly": 0.98, "style_estimate_wrong_no_fallback": 0.784}
    assert s["solve_time_s"]["median"] == pytest.approx(0.4e-3)
    assert s["solve_time_s"]["max"] <= 9e-3
    json.dumps(jsonable(s), allow_nan=False)
    assert "Wilson" in res.report()
    assert any("[efficiency]" in n for n in s["notes"])
    # the short share is a first-class figure beside completion (the thesis's side of energy left)
    short = int(((~t["completed"]) & (err < 0)).sum())
    assert 0 < short < 60 and s["short"] == short and s["short_share"] == pytest.approx(short / 60)
    assert s["short_wilson95"] == list(wilson_interval(short, 60))
    assert s["surplus"] == int(((~t["completed"]) & (err > 0)).sum())
    assert f"short {short} = {100 * short / 60:.1f}% (Wilson 95%" in res.report()
    for name, g in s["by_driven_cycle"].items():
        rows = t[t["driven_cycle"] == name]
        assert g["short"] == int(((~rows["completed"]) & (rows["distance_error_pct"] < 0)).sum())


def test_trip_row_from_summary_shape():
    row = trip_row({"required_km": 20.0, "obtained_km": 19.5, "distance_error_pct": -2.5, "completed": False,
                    "nmpc": {"failures": 2, "fallbacks": 3, "solve_time_median_s": 5e-4}}, FakeConfig())
    assert row["reached"] is False and row["energy_left"] is False and row["nmpc_failures"] == 2
    assert row["solve_time_median_s"] == pytest.approx(5e-4) and math.isnan(row["solve_time_max_s"])
    legacy = trip_row({"required_km": 1.0, "obtained_km": 1.0, "timing": {"solve_time_max_ms": 2.0}}, FakeConfig())
    assert legacy["solve_time_max_s"] == pytest.approx(2e-3)
    derived = trip_row({"required_km": 10.0, "obtained_km": 10.1}, FakeConfig())
    assert derived["distance_error_pct"] == pytest.approx(1.0) and derived["completed"] and derived["energy_left"]


def test_trial_spec_validation():
    with pytest.raises(InputError):
        TrialSpec(ambient_c_range=(30.0, 10.0))
    with pytest.raises(InputError):
        TrialSpec(driven_cycles={"wltc-class-1": 0.0})


def test_estimator_phase_drawn_into_the_real_trip_config(params):
    """The real TripConfig has ``start_offset_s``: each trial's phase is drawn from its own seed."""
    from ecobench.sim.trip import TripConfig

    spec = TrialSpec(phase_max_s=300.0)
    draws = [draw_trial(params, TripConfig(), spec, seed_sequence(9, i)) for i in range(40)]
    phases = np.array([config.start_offset_s for _, config, _ in draws])
    assert all(config.start_offset_s == record["phase_s"] for _, config, record in draws)
    assert ((phases >= 0.0) & (phases <= 300.0)).all() and phases.std() > 50.0 and len(set(phases)) == 40
    again = draw_trial(params, TripConfig(), spec, seed_sequence(9, 7))[1]
    assert again == draws[7][1]                     # same seed and index: same draw
    assert TripConfig().start_offset_s == 0.0       # the nominal config is left alone
    fixed = draw_trial(params, TripConfig(), TrialSpec(phase_max_s=0.0), seed_sequence(9, 0))[1]
    assert fixed.start_offset_s == 0.0


def test_unknown_driven_cycle_stops_before_any_trial(params):
    spec = TrialSpec(driven_cycles={"wltc-class-1": 1.0, "no-such-cycle": 1.0})
    with pytest.raises(InputError, match="no-such-cycle"):
        run_trip_trials(params, FakeConfig(), trials=2, seed=1, workers=1, spec=spec)
    assert CALLS["n"] == 0


def test_histogram_plot(params, tmp_path):
    res = run(params, trials=30)
    path = res.plot(tmp_path / "trials.png")
    assert path.stat().st_size > 5000


@pytest.mark.slow
def test_bound_to_the_real_run_trip(tmp_path):
    """Two real closed-loop trips on a short cycle through the default trip function."""
    from ecobench.sim.trip import TripConfig

    t = np.arange(0.0, 201.0)
    pd.DataFrame({"time_s": t, "speed_mps": 8.0 * np.sin(np.pi * t / 200.0) ** 2}).to_csv(tmp_path / "c.csv", index=False)
    config = TripConfig(cycle=str(tmp_path / "c.csv"), distance_km=2.0, initial_soc=0.02)
    res = run_trip_trials(load_preset("forest-litio"), config, trials=2, seed=1, workers=1,
                          results_path=tmp_path / "r.csv")
    t = res.table
    assert len(t) == 2 and (t["failure"] == "").all(), t["failure"].tolist()
    assert t["trip_seed"].nunique() == 2 and t["distance_error_pct"].nunique() == 2
    assert np.isfinite(t["obtained_km"]).all() and (t["solve_time_median_s"] > 0).all()
    assert t["ambient_c"].between(20.0, 30.0).all()
    assert set(t["outcome"]) <= {"completed", "short", "surplus"}
    assert any("held fixed" in n for n in res.summary()["notes"])
    # the real trip on two spawned worker processes: the same table as in this process
    pooled = run_trip_trials(load_preset("forest-litio"), config, trials=2, seed=1, workers=2)
    pd.testing.assert_frame_equal(res.deterministic_table().drop(columns="results_path", errors="ignore"),
                                  pooled.deterministic_table())
