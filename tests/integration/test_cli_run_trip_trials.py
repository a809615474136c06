"""run-trip --trials: bad input exits 2 with one line; --json equals the library's summary."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import strip_envelope

from ecobench.data.files import file_sha256

TIMING = ("wall_s", "trials_per_s", "resumed_trials", "solve_time_s", "trial_cpu_s_total")


@pytest.fixture
def short_cycle(tmp_path):
    t = np.arange(0.0, 201.0)
    path = tmp_path / "short.csv"
    pd.DataFrame({"time_s": t, "speed_mps": 8.0 * np.sin(np.pi * t / 200.0) ** 2}).to_csv(path, index=False)
    return path


def _one_line_error(code, err, match):
    assert code == 2, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and match in lines[0], err


@pytest.mark.parametrize("args,match", [
    (["--trials", "0"], "--trials"),
    (["--trials", "2", "--workers", "0"], "workers"),
    (["--trials", "2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "either"),
    (["--trials", "2", "--resume"], "--results-out"),
    (["--trials", "2", "--scheduler", "localhost"], "tcp://"),
    (["--workers", "2"], "--trials"),
    (["--driven-cycles", "wltc-class-1:1"], "--trials"),
    (["--ambient-range-c", "15:35"], "--trials"),
    (["--trials", "2", "--driven-cycles", ""], "nothing given"),
    (["--trials", "2", "--driven-cycles", "wltc-class-1:-1"], "weight of"),
    (["--trials", "2", "--driven-cycles", "wltc-class-1:0,wltc-class-2:0"], "positive sum"),
    (["--trials", "2", "--driven-cycles", "no-such-cycle:1"], "unknown cycle 'no-such-cycle'"),
    (["--trials", "2", "--driven-cycles", "wltc-class-1:1", "--driven-cycle", "wltc-class-2"], "either"),
    (["--trials", "2", "--ambient-range-c", "35:15"], "above HIGH"),
    (["--trials", "2", "--ambient-range-c", "warm"], "LOW:HIGH"),
    (["--trials", "2", "--ambient-range-c", "15:35", "--ambient-c", "20"], "either"),
    (["--trials", "2", "--phase-max-s", "-1"], "phase"),
])
def test_bad_trial_options_exit_2(cli, args, match):
    code, _, err = cli("run-trip", *args)
    _one_line_error(code, err, match)


def test_bad_results_file_exit_2_and_untouched(cli, tmp_path):
    code, _, err = cli("run-trip", "--trials", "2", "--results-out", tmp_path / "r.txt")
    _one_line_error(code, err, "expected one of .csv, .parquet")
    existing = tmp_path / "r.csv"
    existing.write_text("trial,run_seed,run_key\n0,1,abc\n")
    before = file_sha256(existing)
    code, _, err = cli("run-trip", "--trials", "2", "--results-out", existing)
    _one_line_error(code, err, "--resume")
    code, _, err = cli("run-trip", "--trials", "2", "--results-out", existing, "--resume")
    _one_line_error(code, err, "another run")
    assert file_sha256(existing) == before


@pytest.mark.slow
def test_json_equals_library_summary(cli, short_cycle, tmp_path):
    from ecobench.params.presets import load_preset
    from ecobench.sim.trials import run_trip_trials
    from ecobench.sim.trip import TripConfig

    out = tmp_path / "trials.csv"
    data = cli.json("run-trip", "--cycle", short_cycle, "--distance-km", "2", "--soc", "0.02", "--trials", "2",
                    "--seed", "3", "--workers", "1", "--results-out", out, "--plot", tmp_path / "h.png")
    assert data["trials"] == 2 and len(pd.read_csv(out)) == 2 and (tmp_path / "h.png").stat().st_size > 0
    # the same inputs through the library, resumed from the CLI's file: no trial reruns
    config = TripConfig(cycle=str(short_cycle), distance_km=2.0, initial_soc=0.02, seed=3)
    lib = run_trip_trials(load_preset("forest-litio"), config, trials=2, seed=3, workers=1,
                          results_path=out, resume=True).summary()
    assert lib["resumed_trials"] == 2
    strip = lambda d: {k: v for k, v in d.items() if k not in TIMING + ("plot_file",)}  # noqa: E731
    assert strip(strip_envelope(data, "checks", "results_file")) == strip(lib)


def _fake_trip(params, config, nominal=None) -> dict:
    """Stands in for the real trip (fast): reports the drawn inputs back through the outcome."""
    return {"required_km": config.distance_km, "obtained_km": config.distance_km, "distance_error_pct": 0.0,
            "completed": True, "final_soc": 0.0, "outcome": "completed", "nmpc": {}}


def test_trial_draw_options_reach_every_trial(cli, tmp_path, monkeypatch):
    import ecobench.sim.trials as trials

    monkeypatch.setattr(trials, "_default_trip_fn", _fake_trip)
    out = tmp_path / "t.csv"
    data = cli.json("run-trip", "--trials", "60", "--seed", "4", "--workers", "1", "--distance-km", "20",
                    "--driven-cycles", "wltc-class-1:0.8,wltc-class-2:urban:0.2", "--ambient-range-c", "-5:0",
                    "--phase-max-s", "50", "--results-out", out)
    t = pd.read_csv(out)
    assert data["trials"] == 60 and len(t) == 60
    assert set(t["driven_cycle"]) == {"wltc-class-1", "wltc-class-2:urban"}
    assert 0.6 < (t["driven_cycle"] == "wltc-class-1").mean() < 0.95
    assert t["ambient_c"].between(-5.0, 0.0).all() and t["phase_s"].between(0.0, 50.0).all()
    assert t["phase_s"].nunique() == 60
