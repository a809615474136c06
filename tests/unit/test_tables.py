"""Delimited logs from other loggers: separators, decimal commas, column mappings, stdin, erpm.

The files are written by hand here, the way other bench loggers write them (not through the
project's generators).
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from ecobench.data.force_slip import load_force_slip
from ecobench.data.rotor_blocking import load_rotor_blocking_log, load_steady_points
from ecobench.data.tables import parse_column_options, read_table, sniff_format, speed_column
from ecobench.data.thermal_log import load_thermal_log
from ecobench.data.throttle_points import load_throttle_points
from ecobench.errors import InputError


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("text, sep, dec", [
    ("a;b\n1,5;2,25\n3,0;4\n", ";", ","),
    ("a\tb\n1,5\t2\n", "\t", ","),
    ("a|b\n1.5|2\n", "|", "."),
    ("a,b\n1.5,2\n3,4\n", ",", "."),
    # a comma file with a semicolon inside one cell is still a comma file
    ("a,b\n1,x;y\n2,z\n", ",", "."),
    ("a;b\n1;2\n", ";", "."),
    # every line has one ';' and one ',': the comma is a decimal mark only if it always sits in a number
    ("a;b\n1,5;2\n3,5;4\n", ";", ","),
    ("a,b;c\n1,5;2\n3,5;4\n", ",", "."),
])
def test_sniff_format(text, sep, dec):
    assert sniff_format(text) == (sep, dec)


def test_semicolon_decimal_comma_reads_numbers(tmp_path):
    path = write(tmp_path, "log.csv", "voltage_v;speed_kmh\n1,5;0\n2,0;10,8\n2,5;21,6\n3,0;32,4\n")
    frame = read_table(path)
    assert frame["voltage_v"].tolist() == [1.5, 2.0, 2.5, 3.0]
    pts = load_throttle_points(path)
    np.testing.assert_allclose(pts.speed_mps, [0, 3, 6, 9])


def test_comma_file_never_read_with_decimal_comma(tmp_path):
    path = write(tmp_path, "log.csv", "voltage_v,speed_mps\n1,0\n2,5\n3,10\n")
    pts = load_throttle_points(path)
    np.testing.assert_array_equal(pts.voltage_v, [1, 2, 3])
    np.testing.assert_array_equal(pts.speed_mps, [0, 5, 10])


def test_mixed_decimal_marks_refused(tmp_path):
    path = write(tmp_path, "log.csv", "voltage_v;speed_mps\n1,5;0\n2.0;5\n")
    with pytest.raises(InputError, match="mix decimal commas"):
        read_table(path)


def test_column_mapping_renames_and_names_missing(tmp_path):
    path = write(tmp_path, "log.csv", "U_throttle\tv (km/h)\n1,0\t0\n2,0\t36\n3,0\t72\n")
    pts = load_throttle_points(path, columns={"voltage_v": "U_throttle", "speed_kmh": "v (km/h)"})
    np.testing.assert_allclose(pts.speed_mps, [0, 10, 20])
    with pytest.raises(InputError, match=r"column 'U_thrott' \(given for `voltage_v`\) not found; did you mean 'U_throttle'"):
        load_throttle_points(path, columns={"voltage_v": "U_thrott"})


def test_column_mapping_wins_over_a_canonical_column(tmp_path):
    path = write(tmp_path, "log.csv", "voltage_v,u_filtered,speed_mps\n9,1,0\n9,2,5\n9,3,10\n")
    pts = load_throttle_points(path, columns={"voltage_v": "u_filtered"})
    np.testing.assert_array_equal(pts.voltage_v, [1, 2, 3])


def test_parse_column_options_refuses_bad_items():
    with pytest.raises(InputError, match="expected KEY=NAME"):
        parse_column_options(["voltage_v"])


def test_stdin(monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO("voltage_v;speed_mps\n1;0\n2;2,5\n3;5\n"))
    pts = load_throttle_points("-")
    np.testing.assert_allclose(pts.speed_mps, [0, 2.5, 5])
    # a second reader in the same process sees the same text (stdin is read once)
    assert len(read_table("-")) == 3


def test_erpm_needs_pole_pairs_and_radius(tmp_path):
    path = write(tmp_path, "ride.csv", "voltage_v,erpm\n1,0\n2,2300\n3,4600\n")
    with pytest.raises(InputError, match="`pole_pairs`"):
        load_throttle_points(path, 0.25)
    with pytest.raises(InputError, match="`wheel_radius_m`"):
        load_throttle_points(path, pole_pairs=23)
    pts = load_throttle_points(path, 0.25, pole_pairs=23)
    # 2300 erpm / 23 pole pairs = 100 rpm of the hub (wheel); * 2 pi / 60 * 0.25 m
    np.testing.assert_allclose(pts.speed_mps[1], 100 * 2 * np.pi / 60 * 0.25)


def test_erpm_refuses_fractional_pole_pairs(tmp_path):
    frame = read_table(write(tmp_path, "r.csv", "erpm\n100\n"))
    with pytest.raises(InputError, match="whole number"):
        speed_column(frame, wheel_radius_m=0.3, pole_pairs=2.5)


def test_rotor_blocking_and_steady_points_take_mappings(tmp_path):
    rows = "\n".join(f"{t};{20 - t * 0.1:.2f}".replace(".", ",") + f";{t * 0.5:.1f}".replace(".", ",") for t in range(10))
    path = write(tmp_path, "rb.csv", "Zeit;v_ms;M_Nm\n" + rows + "\n")
    log = load_rotor_blocking_log(path, columns={"time_s": "Zeit", "speed_mps": "v_ms", "torque_nm": "M_Nm"})
    assert log.speed_mps[1] == pytest.approx(19.9) and log.torque_nm[3] == pytest.approx(1.5)
    pts = load_steady_points(write(tmp_path, "p.csv", "v|T\n10|5\n8|10\n"), columns={"speed_mps": "v", "torque_nm": "T"})
    np.testing.assert_array_equal(pts.torque_nm, [5, 10])


def test_thermal_and_force_slip_take_mappings(tmp_path):
    t = np.arange(0, 200, 1.0)
    temp = 25 + 10 * (1 - np.exp(-t / 50))
    text = "t;P;Tj;Ta\n" + "\n".join(f"{a:g};50;{b:.4f};25".replace(".", ",") for a, b in zip(t, temp)) + "\n"
    log = load_thermal_log(write(tmp_path, "th.csv", text),
                           columns={"time_s": "t", "power_w": "P", "temperature_c": "Tj", "ambient_c": "Ta"})
    assert log.temperatures["junction"][-1] == pytest.approx(temp[-1], abs=1e-4)
    fs = "alpha\tFz\tFy\n" + "\n".join(f"{a:.3f}\t1000\t{-2e4 * a:.1f}".replace(".", ",") for a in np.linspace(-0.05, 0.05, 7)) + "\n"
    d = load_force_slip(write(tmp_path, "fs.tsv", fs), columns={"slip_angle_rad": "alpha", "fz_n": "Fz", "fy_n": "Fy"})
    assert d.fy_n[0] == pytest.approx(1000.0)
