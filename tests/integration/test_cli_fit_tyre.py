"""``ecobench fit-tyre pacejka`` and ``fit-tyre sensitivity`` end to end, with the bad-input cases."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ecobench.fit.magic_formula import fit_pacejka

from ecobench.data.force_slip import load_force_slip

from ecobench.data.reference_run import load_reference

from ecobench.fit.tyre_sensitivity import sensitivity_sweep
from ecobench.models.lateral import LateralVehicle
from ecobench.params import load_params, load_preset, save_params
from ecobench.params.presets.lateral_study import A_PRIORI
from ecobench.synth.tyre import force_slip_data

DATASETS = Path(__file__).resolve().parents[2] / "datasets"
RANGES = ["--range", "cf1=5000:90000:5000", "--range", "cr1=5000:90000:5000", "--range", "cf2=0:5000:250", "--range", "cr2=0:5000:250"]
GRID = {"cf1": (5000.0, 90000.0, 5000.0), "cr1": (5000.0, 90000.0, 5000.0), "cf2": (0.0, 5000.0, 250.0), "cr2": (0.0, 5000.0, 250.0)}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def params(tmp_path) -> Path:
    path = tmp_path / "lateral.params.toml"
    save_params(load_preset("lateral-study"), path)
    return path


@pytest.fixture
def reference(tmp_path) -> Path:
    frame = pd.read_csv(DATASETS / "tyre" / "reference_variable.csv")
    path = tmp_path / "ref.csv"
    frame[frame.time_s <= 20.0].to_csv(path, index=False)
    return path


def test_pacejka_writes_tyre_table_and_json_equals_library(cli, params, tmp_path):
    data = DATASETS / "tyre" / "force_slip_front.csv"
    before = load_params(params)
    out = cli.json("fit-tyre", "pacejka", data, "--axle", "front", "--params", params, "--tir-out", tmp_path / "f.tir")
    front_load = LateralVehicle.from_params(before).static_loads_n()[0]
    expected = fit_pacejka(load_force_slip(data), front_load).summary()
    assert {k: out[k] for k in expected} == expected
    assert out["params_file"] == str(params) and Path(out["tir_file"]).is_file()
    after = load_params(params)
    assert after.vehicle == before.vehicle and after.lateral == before.lateral
    t = after.tyre
    assert t.front_cornering_n_per_rad == pytest.approx(37700, rel=0.02)
    assert t.rear_cornering_n_per_rad == before.tyre.rear_cornering_n_per_rad  # other axle kept
    assert t.pacejka_front.axle == "front" and t.pacejka == t.pacejka_front
    assert t.provenance.input_sha256 == _sha(data) and "fit-tyre pacejka" in t.provenance.command
    code, text, _ = cli("params", "validate", params)
    assert code == 0 and "valid" in text


def test_pacejka_reads_a_tir_file_and_plots(cli, tmp_path):
    out = cli.json("fit-tyre", "pacejka", DATASETS / "tyres" / "mf_185_80R14.tir", "--plot", tmp_path / "p.png")
    assert out["values"]["nominal_load_n"] == 3800.0
    assert (tmp_path / "p.png").stat().st_size > 1000
    assert out["values"]["c"] == pytest.approx(1.5, abs=0.3)


def test_pacejka_rms_check_exits_1(cli, tmp_path):
    code, _, err = cli("fit-tyre", "pacejka", DATASETS / "tyre" / "force_slip_rear.csv", "--axle", "rear", "--max-rms-fraction", "0.001")
    assert code == 1 and "above --max-rms-fraction" in err


def test_sensitivity_json_equals_library_and_update(cli, params, reference, tmp_path):
    out = cli.json("fit-tyre", "sensitivity", reference, "--params", params, *RANGES, "--update", "--plot", tmp_path / "s.png")
    pset = load_preset("lateral-study")
    expected = sensitivity_sweep(LateralVehicle.from_params(pset), load_reference(reference), A_PRIORI, GRID).summary()
    assert {k: out[k] for k in expected} == expected
    assert out["quality"]["yaw_error_reduction_pct"] > 0
    assert [row["coefficient"] for row in out["table"]] == ["cf1", "cr1", "cf2", "cr2"]
    tyre = load_params(params).tyre
    assert tyre.front_cornering_n_per_rad == out["values"]["cf1"] and tyre.rear_camber_n_per_rad == out["values"]["cr2"]
    assert "fit-tyre sensitivity" in tyre.provenance.command
    assert (tmp_path / "s.png").stat().st_size > 1000


def test_sensitivity_default_preset_and_table_view(cli, reference):
    code, out, err = cli("fit-tyre", "sensitivity", reference, "--sweep", "cf1", "--range", "cf1=10000:50000:10000")
    assert code == 0, err
    assert "Table 3.10" in out and "horizon" in out and "preset lateral-study" in err


def test_sensitivity_yaw_check_exits_1(cli, reference):
    code, _, err = cli("fit-tyre", "sensitivity", reference, "--sweep", "cf1", "--range", "cf1=10000:20000:10000", "--max-yaw-error-pct", "1e-6")
    assert code == 1 and "above --max-yaw-error-pct" in err


def _one_line_exit_2(cli, args, expect: str, watched: Path | None = None):
    before = _sha(watched) if watched is not None else None
    code, _, err = cli(*args)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and expect in err, err
    if watched is not None:
        assert _sha(watched) == before


def test_bad_slip_in_degrees(cli, tmp_path, seed, params):
    pts = force_slip_data(seed)
    pts.assign(slip_angle_rad=np.degrees(pts.slip_angle_rad)).to_csv(tmp_path / "deg.csv", index=False)
    _one_line_exit_2(cli, ("fit-tyre", "pacejka", tmp_path / "deg.csv", "--params", params), "looks like degrees", params)


@pytest.mark.parametrize("load", [0.0, -100.0])
def test_bad_load(cli, tmp_path, seed, params, load):
    pts = force_slip_data(seed)
    pts.loc[7, "fz_n"] = load
    pts.to_csv(tmp_path / "fz.csv", index=False)
    _one_line_exit_2(cli, ("fit-tyre", "pacejka", tmp_path / "fz.csv", "--params", params), "expected > 0", params)


def test_bad_reference_time(cli, tmp_path, reference, params):
    frame = pd.read_csv(reference)
    frame.loc[5, "time_s"] = 0.0
    frame.to_csv(tmp_path / "t.csv", index=False)
    _one_line_exit_2(cli, ("fit-tyre", "sensitivity", tmp_path / "t.csv", "--params", params, "--update"), "time_s", params)


def test_bad_reference_zero_speed(cli, tmp_path, reference, params):
    frame = pd.read_csv(reference)
    frame.loc[9, "vx_mps"] = 0.0
    frame.to_csv(tmp_path / "v.csv", index=False)
    _one_line_exit_2(cli, ("fit-tyre", "sensitivity", tmp_path / "v.csv", "--params", params, "--update"), "divides by the speed", params)


@pytest.mark.parametrize("spec", ["cf1=90000:5000:100", "cr2=100:100:10", "cf2=0:100:-5"])
def test_bad_ranges(cli, reference, params, spec):
    _one_line_exit_2(cli, ("fit-tyre", "sensitivity", reference, "--params", params, "--range", spec, "--update"), "--range", params)


@pytest.mark.parametrize("args,expect", [
    (("--axle", "middle"), "--axle middle"), (("--nominal-load-n", "-3"), "must be > 0"),
])
def test_bad_pacejka_options(cli, args, expect):
    _one_line_exit_2(cli, ("fit-tyre", "pacejka", DATASETS / "tyre" / "force_slip_front.csv", *args), expect)


@pytest.mark.parametrize("args,expect", [
    (("--weights", "vx=1,yaw=x"), "not a number"), (("--sweep", "cf9"), "--sweep"), (("--update",), "--update needs --params"),
    (("--passes", "0"), "--passes"),
])
def test_bad_sensitivity_options(cli, reference, args, expect):
    _one_line_exit_2(cli, ("fit-tyre", "sensitivity", reference, *args), expect)


def test_invalid_params_file_left_untouched(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[tyre]\nfront_cornering_n_per_rad = -1\n")
    _one_line_exit_2(cli, ("fit-tyre", "pacejka", DATASETS / "tyre" / "force_slip_front.csv", "--params", bad), "bad.toml", bad)


def test_help(cli):
    code, out, _ = cli("fit-tyre", "--help")
    assert code == 0 and "pacejka" in out and "sensitivity" in out


def test_sensitivity_several_references(cli, reference, tmp_path):
    frame = pd.read_csv(DATASETS / "tyre" / "reference_15mps.csv")
    second = tmp_path / "ref15.csv"
    frame[frame.time_s <= 10.0].to_csv(second, index=False)
    out = cli.json("fit-tyre", "sensitivity", reference, second, "--sweep", "cf1", "--range", "cf1=10000:50000:10000")
    assert out["quality"]["n_references"] == 2 and len(out["per_reference"]) == 2


# --- sign conventions, other loggers' files, failed checks ---------------------------------------

FRONT = Path(__file__).resolve().parents[2] / "datasets" / "tyre" / "force_slip_front.csv"


def _iso_logger_file(tmp_path):
    """The shipped front-tyre data as an ISO-sign rig would log it: ';' with decimal commas,
    its own column names, slip in degrees, the force opposite to the slip angle."""
    d = pd.read_csv(FRONT)
    path = tmp_path / "rig.csv"
    rows = [f"{np.degrees(a):.6f};{np.degrees(g):.6f};{fz:.3f};{-fy:.6f}".replace(".", ",")
            for a, g, fz, fy in zip(d.slip_angle_rad, d.camber_rad, d.fz_n, d.fy_n)]
    path.write_text("alpha_deg;gamma_deg;Fz;Fy\n" + "\n".join(rows) + "\n")
    return path


COLUMNS = ("--column", "slip_angle_deg=alpha_deg", "--column", "camber_deg=gamma_deg", "--column", "fz_n=Fz", "--column", "fy_n=Fy")


def test_iso_logger_file_gives_the_sae_stiffness(cli, tmp_path):
    sae = cli.json("fit-tyre", "pacejka", FRONT, "--nominal-load-n", "1359.3")
    iso = cli.json("fit-tyre", "pacejka", _iso_logger_file(tmp_path), *COLUMNS, "--nominal-load-n", "1359.3")
    assert iso["convention"] == "iso" and sae["convention"] == "sae"
    ratio = iso["values"]["cornering_stiffness_n_per_rad"] / sae["values"]["cornering_stiffness_n_per_rad"]
    assert abs(ratio - 1) < 0.005


def test_wrong_convention_exits_1_and_writes_nothing(cli, tmp_path):
    params = tmp_path / "p.toml"
    code, out, err = cli("fit-tyre", "pacejka", _iso_logger_file(tmp_path), *COLUMNS, "--convention", "sae", "--params", params)
    assert code == 1 and not params.exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: check sign_convention failed")
    assert "pass --convention iso or auto" in lines[0]
