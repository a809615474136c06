"""Reading and writing .tir files: real Chrono files, round trips, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecobench.data.files import file_sha256
from ecobench.data.tir import (
    dumps_tir, force_slip_from_tir, pac2002_fy, read_tir, read_tir_lateral, simple_coefficients, write_tir,
)
from ecobench.errors import InputError
from ecobench.data.force_slip import ForceSlip
from ecobench.fit.magic_formula import fit_pacejka
from ecobench.models.tyre import magic_formula_fy

SHIPPED = Path(__file__).resolve().parents[2] / "datasets" / "tyres" / "mf_185_80R14.tir"
REAL = ["mf_185_80R14.tir", "335_65R22_5_G275MSA_40psi.tir", "335_65R22_5_G275MSA_70psi.tir", "Generic_Pac02Tire.tir", "Polaris_Pac02Tire.tir"]


@pytest.mark.parametrize("name", REAL)
def test_real_chrono_files_read(shared_data, name):
    path = shared_data / "tyres_chrono" / name
    tir = read_tir(path)
    assert "LATERAL_COEFFICIENTS" in tir.sections and tir.get("UNITS", "FORCE") == "newton"
    lat = read_tir_lateral(path)
    assert lat.coeffs["PKY1"] < 0  # ISO-W sign of these files
    fz0 = lat.nominal_load_n
    # slope at the shifted origin (a = 0) is |K| = |PKY1 Fz0' sin(2 atan(Fz/(PKY2 Fz0')))| in ecobench's sign
    shy = (lat.coeffs["PHY1"]) * lat.scaling["LHY"]
    h = 1e-6
    slope = (pac2002_fy(shy + h, fz0, 0.0, lat) - pac2002_fy(shy - h, fz0, 0.0, lat)) / (2 * h)
    k = abs(lat.coeffs["PKY1"] * fz0 * np.sin(2 * np.arctan(1 / lat.coeffs["PKY2"])) * lat.scaling["LKY"])
    assert float(slope) == pytest.approx(k, rel=1e-4)
    sc = simple_coefficients(lat)
    assert sc["c"] == pytest.approx(1.5, abs=0.5) and sc["mu"] == pytest.approx(0.9, abs=0.4) and sc["b"] > 0
    assert sc["b"] * sc["c"] * sc["mu"] * fz0 == pytest.approx(k, rel=1e-9)


def test_shipped_file_is_the_shared_one(shared_data):
    assert file_sha256(SHIPPED) == file_sha256(shared_data / "tyres_chrono" / "mf_185_80R14.tir")
    folder = SHIPPED.parent
    assert (folder / "PROVENANCE.md").is_file() and (folder / "LICENSE-CHRONO-BSD3.txt").is_file()


def test_fit_of_real_tyre_at_nominal_load_recovers_its_stiffness():
    lat = read_tir_lateral(SHIPPED)
    table = force_slip_from_tir(lat, [lat.nominal_load_n], (0.0,))
    res = fit_pacejka(ForceSlip(*(table[c].to_numpy() for c in ("slip_angle_rad", "camber_rad", "fz_n", "fy_n"))), lat.nominal_load_n)
    sc = simple_coefficients(lat)
    assert res.values["cornering_stiffness_n_per_rad"] == pytest.approx(sc["b"] * sc["c"] * sc["mu"] * lat.nominal_load_n, rel=0.01)
    assert res.values["mu"] == pytest.approx(sc["mu"], rel=0.03)
    assert res.quality["rms_error_fraction_of_d"] < 0.03  # the file's shifts (ply steer) are not in the simple model


def test_real_camber_thrust_leans_the_right_way():
    """A car tyre leaning towards +y pushes towards +y in ecobench's convention."""
    assert simple_coefficients(read_tir_lateral(SHIPPED))["camber_per_n"] > 0


def test_write_read_round_trip_is_exact(tmp_path):
    path = write_tir(tmp_path / "t.tir", 19.4, 1.3, 1.1, 0.3, 0.44, 1359.3, comment="test")
    lat = read_tir_lateral(path)
    sc = simple_coefficients(lat)
    for k, v in {"b": 19.4, "c": 1.3, "mu": 1.1, "e": 0.3, "camber_per_n": 0.44}.items():
        assert sc[k] == pytest.approx(v, rel=1e-9)
    alpha = np.linspace(-0.3, 0.3, 61)
    for gamma in (-0.2, 0.0, 0.3):
        np.testing.assert_allclose(pac2002_fy(alpha, 1359.3, gamma, lat), magic_formula_fy(alpha, 1359.3, 19.4, 1.3, 1.1, 0.3, 0.44, gamma), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(b=st.floats(0.5, 60), c=st.floats(0.8, 2.2), mu=st.floats(0.3, 2.0), e=st.floats(-3, 0.99), k=st.floats(-2, 2), fz=st.floats(100, 50000))
def test_dumps_round_trip_property(b, c, mu, e, k, fz):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.tir"
        p.write_text(dumps_tir(b, c, mu, e, k, fz))
        sc = simple_coefficients(read_tir_lateral(p))
    assert (sc["b"], sc["c"], sc["mu"], sc["e"]) == pytest.approx((b, c, mu, e), rel=1e-8)
    assert sc["camber_per_n"] == pytest.approx(k, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("text,msg", [
    ("[UNITS]\nFORCE = 'newton'\n", "no \\[LATERAL_COEFFICIENTS\\]"),
    ("[UNITS]\nANGLE = 'degree'\n[LATERAL_COEFFICIENTS]\nPCY1 = 1\n", "ANGLE = 'degree'"),
    ("[VERTICAL]\nFNOMIN = 0\n[LATERAL_COEFFICIENTS]\nPCY1 = 1.3\nPDY1 = 1\nPKY1 = -10\n", "FNOMIN"),
    ("[VERTICAL]\nFNOMIN = 1000\n[LATERAL_COEFFICIENTS]\nPDY1 = 1\nPKY1 = -10\n", "PCY1 missing"),
    ("[VERTICAL]\nFNOMIN = 1000\n[LATERAL_COEFFICIENTS]\nPCY1 = abc\n", "neither a number"),
    ("PCY1 = 1.3\n", "before any \\[SECTION\\]"),
])
def test_bad_tir_files(tmp_path, text, msg):
    p = tmp_path / "bad.tir"
    p.write_text(text)
    with pytest.raises(InputError, match=msg):
        read_tir_lateral(p)
    with pytest.raises(InputError, match="not found"):
        read_tir(tmp_path / "missing.tir")


# --- formats -----------------------------------------------------------------------------------

REPO_TYRES = Path(__file__).resolve().parents[1] / "data" / "tyres"


@pytest.mark.parametrize("name, fmt", [("335_65R22_5_G275MSA_40psi.tir", "MF_05"), ("Generic_Pac02Tire.tir", "PAC2002"),
                                       ("Polaris_Pac02Tire.tir", "PAC2002")])
def test_pac2002_and_mf05_files_are_read(name, fmt):
    from ecobench.data.tir import check_format

    tir = read_tir(REPO_TYRES / name)
    assert check_format(tir) == fmt
    assert read_tir_lateral(REPO_TYRES / name).coeffs["PKY1"] < 0


def _with_model(tmp_path, lines: dict[str, str]) -> Path:
    """The Generic PAC2002 file with its [MODEL] keys replaced (an MF 6.x header made by hand)."""
    text = (REPO_TYRES / "Generic_Pac02Tire.tir").read_text(encoding="latin-1").splitlines()
    out = []
    for line in text:
        key = line.split("=", 1)[0].strip().upper()
        if key in lines:
            continue
        out.append(line)
        if line.strip().upper() == "[MODEL]":
            out += [f"{k:<24} = {v}" for k, v in lines.items()]
    path = tmp_path / "edited.tir"
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.parametrize("model, match", [
    ({"PROPERTY_FILE_FORMAT": "'MF_61'"}, r"PROPERTY_FILE_FORMAT 'MF_61' is MF 6.1, which ecobench does not read"),
    ({"PROPERTY_FILE_FORMAT": "'MF_62'", "FITTYP": "62"}, r"'MF_62' is MF 6.2"),
    ({"FITTYP": "61"}, r"FITTYP 61 is MF 6.1"),
    ({"PROPERTY_FILE_FORMAT": "'SWIFT'"}, r"PROPERTY_FILE_FORMAT 'SWIFT' is not a format ecobench reads"),
    ({"FITTYP": "7"}, r"FITTYP 7 is not a Magic Formula version ecobench reads"),
])
def test_other_formats_are_refused_by_name(tmp_path, model, match):
    path = _with_model(tmp_path, model)
    with pytest.raises(InputError, match=match) as err:
        read_tir_lateral(path)
    assert "\n" not in str(err.value)


def test_mf61_refused_on_the_command_line(cli, tmp_path):
    path = _with_model(tmp_path, {"PROPERTY_FILE_FORMAT": "'MF_61'", "FITTYP": "61"})
    code, _, err = cli("fit-tyre", "pacejka", path)
    assert code == 2 and err.count("\n") == 1 and "MF 6.1" in err
