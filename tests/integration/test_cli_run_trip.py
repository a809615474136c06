"""``ecobench run-trip`` end to end: JSON = library summary, outputs, checks, every bad-input case."""

from __future__ import annotations

import hashlib

import pandas as pd
import pytest
from conftest import strip_envelope

from ecobench.jsonable import jsonable
from ecobench.params import load_preset, save_params
from ecobench.sim.trip import TRACE_COLUMNS, TripConfig, run_trip, without_timing

#: a short trip: 2 % SoC (~4.5 km), fixed beta2, so the NMPC runs a few hundred steps
SHORT = ("--soc", "0.02", "--distance-km", "4.4", "--beta2", "0", "--seed", "3")


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ECOBENCH_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture
def params_file(tmp_path):
    path = tmp_path / "bike.params.toml"
    save_params(load_preset("forest-litio"), path)
    return path


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_json_equals_the_library_summary_and_files_are_written(cli, params_file, tmp_path):
    trace, plot = tmp_path / "trip.csv", tmp_path / "trip.png"
    out = cli.json("run-trip", "--params", params_file, *SHORT, "--trace-out", trace, "--plot", plot)
    lib = run_trip(load_preset("forest-litio"), TripConfig(initial_soc=0.02, distance_km=4.4, beta2=0.0, seed=3))
    expected = jsonable(without_timing(lib.summary()))
    got = without_timing(strip_envelope(out, "checks", "trace_file", "plot_file"))
    assert got == expected
    assert out["trace_file"] == str(trace) and out["plot_file"] == str(plot)
    frame = pd.read_csv(trace)
    assert list(frame.columns) == TRACE_COLUMNS
    assert len(frame) == out["nmpc"]["steps"]
    pd.testing.assert_series_equal(frame["distance_m"], lib.trace["distance_m"], check_exact=False, rtol=1e-12)
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_readable_summary_and_check_error(cli, params_file):
    code, out, err = cli("run-trip", "--params", params_file, *SHORT, "--check-error-pct", "50")
    assert code == 0, err
    for words in ("obtained autonomy", "distance error", "motor losses", "inverter losses", "battery losses",
                  "solve time median"):
        assert words in out
    code, out, err = cli("run-trip", "--params", params_file, "--soc", "0.02", "--distance-km", "2", "--beta2", "0",
                         "--check-error-pct", "1.5", "--quiet")
    assert code == 1
    assert out == ""
    assert "outside --check-error-pct 1.5" in err and len(err.strip().splitlines()) == 1


def test_route_shorter_than_the_trip_is_repeated_and_stated(cli, params_file, tmp_path):
    route = tmp_path / "short.csv"
    route.write_text("distance_m,elevation_m\n0,100\n400,104\n800,100\n")
    out = cli.json("run-trip", "--params", params_file, *SHORT, "--route", route)
    assert out["route"] == "short"
    assert any("repeated end to end" in n for n in out["notes"])


def _bad(cli, *args):
    code, out, err = cli("run-trip", *args)
    assert code == 2, (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_parameter_set_missing_plant_tables(cli, tmp_path):
    path = tmp_path / "partial.params.toml"
    pset = load_preset("forest-litio")
    save_params(pset.model_copy(update={"inverter": None, "efficiency": None}), path)
    line = _bad(cli, "--params", path)
    assert "[efficiency], [inverter]" in line


@pytest.mark.parametrize(("args", "message"), [
    (("--soc", "0"), "must be in (0, 1]"),
    (("--soc", "1.01"), "must be in (0, 1]"),
    (("--distance-km", "0"), "must be > 0"),
    (("--distance-km", "-5"), "must be > 0"),
    (("--cycle", "wltc-class-7"), "known cycles: "),
    (("--driven-cycle", "nope"), "known cycles: "),
    (("--route", "nowhere"), "known routes: "),
    (("--grade-pct", "55"), "within +-40 %"),
    (("--workers", "2"), "go with --trials"),
    (("--check-error-pct", "0"), "must be > 0"),
    (("--trials", "3", "--trace-out", "t.csv"), "are for one trip"),
])
def test_bad_options(cli, params_file, args, message):
    line = _bad(cli, "--params", params_file, *args)
    assert message in line
    assert args[0] in line, f"the message names no {args[0]}: {line}"


@pytest.mark.parametrize("args", [("--ambient-c", "100"), ("--ambient-c", "-60"),
                                  ("--trials", "2", "--ambient-range-c", "10:90")])
def test_an_ambient_the_temperature_tables_cannot_answer_is_refused_by_its_name(cli, params_file, args):
    line = _bad(cli, "--params", params_file, *args)
    assert line.startswith(f"error: {args[-2]} ") and "outside its range" in line


def test_unknown_cycle_lists_the_known_ones(cli, params_file):
    line = _bad(cli, "--params", params_file, "--cycle", "wltc-clas-1")
    assert "did you mean 'wltc-class-1'" in line and "nedc" in line


def test_infeasible_reference_is_refused_with_time_and_speed(cli, tmp_path):
    bench = tmp_path / "bench.params.toml"
    save_params(load_preset("test-bench"), bench)
    line = _bad(cli, "--params", bench, "--cycle", "wltc-class-1")
    assert "infeasible reference" in line and "at t = " in line and "m/s" in line


def test_bad_input_leaves_existing_outputs_untouched(cli, params_file, tmp_path):
    trace, plot = tmp_path / "old.csv", tmp_path / "old.png"
    trace.write_text("keep me\n")
    plot.write_bytes(b"old figure")
    before = (_sha(trace), _sha(plot))
    _bad(cli, "--params", params_file, "--soc", "2", "--trace-out", trace, "--plot", plot)
    assert (_sha(trace), _sha(plot)) == before


def test_missing_output_folder_is_refused_before_running(cli, params_file, tmp_path):
    assert "does not exist" in _bad(cli, "--params", params_file, "--trace-out", tmp_path / "no" / "t.csv")


@pytest.mark.slow
def test_trials_run_through_the_trials_engine(cli, params_file, tmp_path):
    out = cli.json("run-trip", "--params", params_file, *SHORT, "--trials", "2", "--workers", "1",
                   "--results-out", tmp_path / "trials.csv")
    assert out["trials"] == 2
    assert (tmp_path / "trials.csv").exists()


def test_a_cycle_above_the_top_speed_is_capped_unless_strict_reference(cli, params_file):
    # WMTC reaches 125 km/h; the Forest-Litio tops out at 30 m/s (108 km/h)
    args = ("--params", params_file, "--cycle", "wmtc", "--soc", "0.02", "--distance-km", "4", "--beta2", "0",
            "--no-noise")
    out = cli.json("run-trip", *args)
    assert out["reference_capped_s"] > 0 and any("capped" in n for n in out["notes"])
    code, _, err = cli("run-trip", *args, "--strict-reference")
    assert code == 2 and "above the vehicle's top speed" in err and "infeasible reference" in err
