"""``ecobench fit-efficiency`` on tables: outputs, JSON = library summary, checks, and every bad
input exits 2 (1 for a fit that does not converge) with one line and outputs untouched."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import strip_envelope
from scipy.io import savemat

from ecobench.data.cycles import load_cycle
from ecobench.data.efficiency_map import RPM_PER_RAD_S, load_efficiency_map, load_operating_points, map_from_samples, write_grid_csv
from ecobench.data.files import file_sha256
from ecobench.fit.efficiency import FitOptions, fit_efficiency_map
from ecobench.models.operating_points import cycle_operating_points
from ecobench.params.io import load_params, save_params
from ecobench.params.presets import load_preset
from ecobench.synth.efficiency_map import loss_model_map, paraboloid_map


@pytest.fixture
def grid_file(tmp_path, seed):
    path = tmp_path / "fea_map.csv"
    write_grid_csv(map_from_samples(loss_model_map(seed, noise_pct=0.5), source="x"), path, rows="torque")
    return path


@pytest.fixture
def params(tmp_path):
    path = tmp_path / "bench.params.toml"
    save_params(load_preset("forest-litio"), path)
    return path


def test_writes_efficiency_and_keeps_other_tables(cli, tmp_path, grid_file, params):
    plot, samples = tmp_path / "eff.png", tmp_path / "samples.csv"
    code, out, err = cli("fit-efficiency", grid_file, "--params", params, "--cycle", "wltc-class-1",
                         "--plot", plot, "--samples-out", samples, "--floor-pct", "10")
    assert code == 0, err
    assert "Error (surface - map" in out and "cycle" in out
    pset = load_params(params)
    assert pset.vehicle is not None and pset.battery is not None  # other tables kept
    eff = pset.efficiency
    assert eff.provenance.input_sha256 == file_sha256(grid_file)
    assert eff.provenance.input_file == "fea_map.csv"
    for name in ("b0_pct", "b1_per_rpm2", "b2_per_nm2", "speed_center_rpm", "torque_center_nm"):
        assert getattr(eff, f"{name}_stderr") > 0
    assert np.allclose(np.diag(eff.correlation), 1.0)
    assert eff.floor_pct == 10.0 and eff.region == "motoring" and eff.method == "nonlinear"
    assert 5.0 < eff.rms_error_pct < 12.0 and eff.cycle_rms_error_pct > 0 and eff.cycle_name == "wltc-class-1"
    assert plot.stat().st_size > 20_000
    frame = pd.read_csv(samples)
    assert list(frame.columns) == ["speed_rpm", "torque_nm", "efficiency_pct"]
    assert len(frame) == eff.n_points


def test_json_equals_the_library_summary(cli, tmp_path, grid_file, params):
    trace = tmp_path / "trip.csv"
    pd.DataFrame({"speed_mps": [3.0, 8.0, 12.0], "torque_nm": [60.0, 30.0, -10.0]}).to_csv(trace, index=False)
    doc = cli.json("fit-efficiency", grid_file, "--params", params, "--cycle", "nycc", "--operating-points", trace,
                   "--method", "centroid")
    veh = load_preset("forest-litio").vehicle
    emap = load_efficiency_map(grid_file)
    expected = fit_efficiency_map(
        emap, FitOptions(method="centroid"),
        cycle_points=cycle_operating_points(load_cycle("nycc"), veh), cycle_name="nycc",
        trace_points=load_operating_points(trace, veh.wheel_radius_m), trace_name=str(trace),
    ).summary()
    assert doc.pop("params_file") == str(params)
    assert strip_envelope(doc) == json.loads(json.dumps(expected))
    analysis = doc["error_analysis"]
    assert set(analysis) == {"map", "cycle", "operating_points"}
    assert analysis["operating_points"]["n_total"] == 3 and analysis["operating_points"]["n_in_region"] == 2


def test_max_rms_exits_1_after_reporting(cli, grid_file):
    code, out, err = cli("fit-efficiency", grid_file, "--max-rms", "1.0", "--json")
    assert code == 1
    assert "above --max-rms 1" in err and json.loads(out)["quality"]["rms_error_pct"] > 1.0
    doc = json.loads(out)
    failed = [c for c in doc["checks"] if not c["passed"]]
    assert doc["passed"] is False and [c["name"] for c in failed] == ["rms_error_pct"]
    code, _, err = cli("fit-efficiency", grid_file, "--max-rms", "50", "-q")
    assert code == 0, err


def test_exact_paraboloid_table_via_the_cli(cli, tmp_path, seed):
    path = tmp_path / "tidy.csv"
    frame = paraboloid_map(seed, noise_pct=0.3)
    frame["speed_rad_s"] = frame.pop("speed_rpm") / RPM_PER_RAD_S
    frame.to_csv(path, index=False)
    doc = cli.json("fit-efficiency", path)
    assert doc["values"]["speed_center_rpm"] == pytest.approx(157.65, abs=8)
    assert doc["values"]["b2_per_nm2"] == pytest.approx(0.0013, rel=0.02)


def test_region_options(cli, tmp_path, seed):
    path = tmp_path / "both.csv"
    write_grid_csv(map_from_samples(loss_model_map(seed, torque_min_nm=-185.0), source="x"), path, rows="speed")
    mot = cli.json("fit-efficiency", path)
    gen = cli.json("fit-efficiency", path, "--region", "generating", "--min-efficiency", "50")
    assert mot["region"] == "motoring" and gen["region"] == "generating"
    assert gen["quality"]["n_fitted"] < gen["quality"]["n_in_region"]
    assert gen["values"]["b0_pct"] != mot["values"]["b0_pct"]


def test_mat_file(cli, tmp_path, seed):
    emap = map_from_samples(loss_model_map(seed), source="x")
    path = tmp_path / "MC_TEST.mat"
    savemat(path, {"mc_map_spd": emap.speed_axis_rpm / RPM_PER_RAD_S, "mc_map_trq": emap.torque_axis_nm,
                   "mc_eff_map": emap.grid_pct().T / 100.0})
    doc = cli.json("fit-efficiency", path)
    assert doc["map"]["format"] == "mat" and doc["quality"]["n_fitted"] == emap.n_feasible


def test_advisor_map(cli, shared_data, tmp_path, params):
    path = shared_data / "motor_maps_advisor" / "MC_PM8_eff_map.csv"
    doc = cli.json("fit-efficiency", path, "--params", params, "--cycle", "wmtc")
    assert doc["map"]["format"] == "grid-advisor"
    assert any("placeholders" in n for n in doc["map"]["notes"])
    assert 80 < doc["values"]["b0_pct"] <= 100 and doc["quality"]["rms_error_pct"] < 10


def test_rpm_claim_that_looks_like_rad_s_is_a_warning(cli, tmp_path, seed):
    path = tmp_path / "suspicious.csv"
    text = "torque_nm\\speed_rpm," + ",".join(f"{v:.6g}" for v in np.arange(1, 9) * 500 / RPM_PER_RAD_S) + "\n"
    for t in (10, 20, 30, 40):
        text += f"{t}," + ",".join(f"{90 - 0.002 * (t - 25) ** 2 - 0.02 * (k - 4) ** 2:.3f}" for k in range(8)) + "\n"
    path.write_text(text)
    doc = cli.json("fit-efficiency", path)
    assert any("look like rad/s" in w for w in doc["warnings"])


# ---------------------------------------------------------------------------------------------
# bad input: exit 2 (or 1 for non-convergence), one line, outputs untouched


def _refused(cli, tmp_path, data, *args, code=2, words=()):
    params = tmp_path / "keep.params.toml"
    save_params(load_preset("test-bench"), params)
    samples = tmp_path / "samples.csv"
    samples.write_text("keep me\n")
    before = file_sha256(params), file_sha256(samples)
    got, out, err = cli("fit-efficiency", data, "--params", params, "--samples-out", samples, *args)
    assert got == code, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error:")
    for w in words:
        assert w in err
    assert (file_sha256(params), file_sha256(samples)) == before
    return err


GRID = "torque_nm\\speed_rpm,100,200,300,400\n10,80,81,82,80\n20,84,85,86,84\n30,83,86,85,82\n"


@pytest.mark.parametrize("text, words", [
    ("torque_nm\\speed_rpm,100,200,300,400\n10,80,81,82,80\n20,84,85\n30,83,86,85,82\n", ("ragged", "row 3")),
    ("torque_nm\\speed_rpm,100,300,200,400\n10,80,81,82,80\n20,84,85,86,84\n30,83,86,85,82\n", ("out of order",)),
    ("torque_nm\\speed_rpm,100,200,300,400\n10,80,81,82,80\n30,84,85,86,84\n20,83,86,85,82\n", ("out of order",)),
    (GRID.replace("86,84", "101,84"), ("above 100",)),
    (GRID.replace("81,82", "-5,82"), ("negative",)),
    ("torque_nm\\speed_rpm,100,200,300,400\n10,,,,\n20,nan,,,\n30,,,,\n", ("blank or NaN",)),
    ("torque_nm\\speed_rpm,100,200,300,400\n10,80,,,\n20,,85,,\n30,,,85,\n", ("need at least 5",)),
    ("torque_nm\\speed_rpm,100,200\n10,80,81\n20,84,85\n30,83,86\n", ("distinct speed",)),
    ("speed_rpm,torque_nm,efficiency_pct\n100,10,0.8\n200,20,0.9\n300,30,0.85\n", ("look like fractions",)),
    (",100,200,300,400\n10,80,81,82,80\n20,84,85,86,84\n30,83,86,85,82\n", ("--rows",)),
])
def test_bad_maps_exit_2(cli, tmp_path, text, words):
    data = tmp_path / "bad.csv"
    data.write_text(text)
    _refused(cli, tmp_path, data, words=words)


def test_bad_options_exit_2(cli, tmp_path, grid_file):
    _refused(cli, tmp_path, grid_file, "--method", "magic", words=("--method",))
    _refused(cli, tmp_path, grid_file, "--region", "sideways", words=("--region",))
    _refused(cli, tmp_path, grid_file, "--speed-window", "500", "100", words=("--speed-window",))
    _refused(cli, tmp_path, grid_file, "--speed-range", "0", "800", words=("for pictures",))
    _refused(cli, tmp_path, grid_file, "--overlay", tmp_path / "o.png", words=("for pictures",))
    _refused(cli, tmp_path, grid_file, "--cycle", "no-such-cycle", words=("unknown cycle",))
    _refused(cli, tmp_path, grid_file, "--plot", tmp_path / "nowhere" / "p.png", words=("folder",))
    _refused(cli, tmp_path, grid_file, "--route", "vail-to-golden", words=("--cycle",))


def test_cycle_needs_a_vehicle(cli, tmp_path, grid_file):
    code, _, err = cli("fit-efficiency", grid_file, "--cycle", "wmtc")
    assert code == 2 and "[vehicle]" in err


def test_invalid_parameter_set_is_refused_untouched(cli, tmp_path, grid_file):
    params = tmp_path / "broken.params.toml"
    params.write_text("[efficiency]\nb0_pct = 'high'\n")
    before = file_sha256(params)
    code, _, err = cli("fit-efficiency", grid_file, "--params", params)
    assert code == 2 and "efficiency" in err
    assert file_sha256(params) == before


def test_no_convergence_exits_1_untouched(cli, tmp_path):
    n, t = np.meshgrid(np.linspace(100, 800, 15), np.linspace(5, 100, 12))
    frame = pd.DataFrame({"speed_rpm": n.ravel(), "torque_nm": t.ravel(),
                          "efficiency_pct": (50 + 40 * (n / 800) ** 2 + 10 * np.sqrt(t / 100)).ravel()})
    data = tmp_path / "convex.csv"
    frame.to_csv(data, index=False)
    err = _refused(cli, tmp_path, data, "--max-evaluations", "3", code=1)
    assert "no convergence" in err


def test_missing_file_and_unreadable_mat(cli, tmp_path):
    _refused(cli, tmp_path, tmp_path / "missing.csv", words=("not found",))
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"\x00\x01junk" * 10)
    _refused(cli, tmp_path, junk, words=("MATLAB",))


def test_envelope_option(cli, shared_data):
    folder = shared_data / "motor_maps_advisor"
    plain = cli.json("fit-efficiency", folder / "MC_PM15_LYNX_eff_map.csv")
    cut = cli.json("fit-efficiency", folder / "MC_PM15_LYNX_eff_map.csv",
                   "--envelope", folder / "MC_PM15_LYNX_max_torque.csv", "--envelope-factor", "3")
    assert cut["quality"]["n_fitted"] == plain["quality"]["n_fitted"] - 3
    code, _, err = cli("fit-efficiency", folder / "MC_PM15_LYNX_eff_map.csv", "--envelope", folder / "summary.csv")
    assert code == 2 and "envelope speed" in err


def test_blank_value_option(cli, tmp_path, seed):
    emap = map_from_samples(loss_model_map(seed), source="x")
    path = tmp_path / "zeros.csv"
    path.write_text(grid_csv_zero_filled(emap))
    # the zeros read as efficiencies pull the paraboloid onto its 100 % bound: no estimate
    code, _, err = cli("fit-efficiency", path)
    assert code == 1 and err.startswith("error: check b0_pct_below_100 failed")
    blank = cli.json("fit-efficiency", path, "--blank-value", "0")
    assert blank["quality"]["n_fitted"] == emap.n_feasible < emap.speed_rpm.size


def grid_csv_zero_filled(emap) -> str:
    from ecobench.data.efficiency_map import grid_csv_text

    lines = grid_csv_text(emap).splitlines()
    return "\n".join([lines[0]] + [",".join(c if c else "0" for c in ln.split(",")) for ln in lines[1:]]) + "\n"


def test_gear_ratio_brings_a_car_motor_map_onto_the_cycle(cli, shared_data, params):
    path = shared_data / "motor_maps_advisor" / "MC_PM8_eff_map.csv"
    hub = cli.json("fit-efficiency", path, "--params", params, "--cycle", "wmtc")
    geared = cli.json("fit-efficiency", path, "--params", params, "--cycle", "wmtc", "--gear-ratio", "8")
    assert hub["error_analysis"]["cycle"]["n_points"] == 0 and any("no cycle point" in w for w in hub["warnings"])
    assert geared["error_analysis"]["cycle"]["n_points"] > 500


# --- other loggers' tables, stdin, failed checks ---------------------------------------------------

def _hand_table(sep=",", decimal="."):
    """A tidy table written by hand (not by the project's map generator): a single-peaked island."""
    import numpy as np

    n, t = np.meshgrid(np.linspace(50, 450, 17), np.linspace(5, 95, 10))
    eta = 92 - 1e-4 * (n - 260) ** 2 - 2e-3 * (t - 45) ** 2
    rows = [sep.join(f"{x:.4f}".replace(".", decimal) for x in row) for row in zip(n.ravel(), t.ravel(), eta.ravel())]
    return f"n [rpm]{sep}M [Nm]{sep}eta [%]\n" + "\n".join(rows) + "\n"


COLS = ("--column", "speed_rpm=n [rpm]", "--column", "torque_nm=M [Nm]", "--column", "efficiency_pct=eta [%]")


def test_semicolon_decimal_comma_table_with_column_mapping(cli, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text(_hand_table(";", ","))
    b.write_text(_hand_table())
    ra = cli.json("fit-efficiency", a, *COLS)
    rb = cli.json("fit-efficiency", b, *COLS)
    assert ra["values"] == pytest.approx(rb["values"], rel=1e-9)
    assert ra["values"]["speed_center_rpm"] == pytest.approx(260, abs=1)


def test_table_from_stdin(cli):
    result = cli.runner.invoke(cli.app, ["fit-efficiency", "-", "--format", "tidy", *COLS, "--json"], input=_hand_table("\t"),
                               catch_exceptions=False)
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["values"]["torque_center_nm"] == pytest.approx(45, abs=1)


def test_failed_check_exits_1_and_writes_nothing(cli, tmp_path):
    import numpy as np

    n, t = np.meshgrid(np.linspace(50, 450, 17), np.linspace(5, 95, 10))
    path = tmp_path / "flat.csv"
    rows = [f"{a},{b},{90 - 3e-3 * (b - 50) ** 2:.4f}" for a, b in zip(n.ravel(), t.ravel())]
    path.write_text("speed_rpm,torque_nm,efficiency_pct\n" + "\n".join(rows) + "\n")
    params = tmp_path / "p.toml"
    code, _, err = cli("fit-efficiency", path, "--params", params)
    assert code == 1 and not params.exists()
    assert err.startswith("error: check b1_per_rpm2_off_bound failed") and err.count("\n") == 1
