"""Reading efficiency maps: tidy, grid (both orientations), ADVISOR CSV and .mat; unit detection;
bad files refused with a line that names the place."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.io import savemat

from ecobench.data.efficiency_map import (
    RPM_PER_RAD_S,
    detect_format,
    grid_csv_text,
    load_efficiency_map,
    load_operating_points,
    looks_like_rad_s,
    map_from_samples,
    speed_to_rpm,
    write_grid_csv,
    write_tidy_csv,
)
from ecobench.errors import InputError
from ecobench.synth.efficiency_map import loss_model_map


@pytest.fixture
def emap(seed):
    return map_from_samples(loss_model_map(seed), source="synthetic")


def _same(a, b):
    sa = a.samples().sort_values(["speed_rpm", "torque_nm"]).reset_index(drop=True)
    sb = b.samples().sort_values(["speed_rpm", "torque_nm"]).reset_index(drop=True)
    assert len(sa) == len(sb)
    np.testing.assert_allclose(sa.to_numpy(), sb.to_numpy(), rtol=1e-5, atol=1e-4)


def test_grid_both_orientations_and_tidy_read_the_same(emap, tmp_path):
    write_tidy_csv(emap, tmp_path / "tidy.csv")
    write_grid_csv(emap, tmp_path / "t_down.csv", rows="torque")
    write_grid_csv(emap, tmp_path / "s_down.csv", rows="speed", speed_unit="rad_s")
    maps = {name: load_efficiency_map(tmp_path / f"{name}.csv") for name in ("tidy", "t_down", "s_down")}
    assert detect_format(tmp_path / "tidy.csv") == "tidy" and detect_format(tmp_path / "t_down.csv") == "grid"
    for other in ("t_down", "s_down"):
        _same(maps["tidy"], maps[other])
    assert any("speed down the rows" in n for n in maps["s_down"].notes)
    # blank grid cells are the infeasible points
    assert maps["t_down"].n_feasible == emap.n_feasible < maps["t_down"].speed_rpm.size


def test_rows_option_overrides_a_missing_corner_label(emap, tmp_path):
    text = grid_csv_text(emap, rows="speed").replace("speed_rpm\\torque_nm", "", 1)
    (tmp_path / "g.csv").write_text(text)
    with pytest.raises(InputError, match="`rows`"):
        load_efficiency_map(tmp_path / "g.csv")
    _same(load_efficiency_map(tmp_path / "g.csv", rows="speed"), emap)


def test_negative_axis_values_identify_the_torque_axis(tmp_path):
    (tmp_path / "g.csv").write_text(",100,200,300\n-20,80,81,82\n10,85,86,87\n20,84,88,86\n")
    m = load_efficiency_map(tmp_path / "g.csv", speed_unit="rpm")
    assert set(m.torque_nm) == {-20.0, 10.0, 20.0} and set(m.speed_rpm) == {100.0, 200.0, 300.0}
    assert any("rows taken as torque" in n for n in m.notes)


def test_decreasing_axes_are_sorted(tmp_path):
    (tmp_path / "g.csv").write_text("torque_nm\\speed_rpm,300,200,100\n30,70,71,72\n20,80,81,82\n10,85,86,87\n")
    m = load_efficiency_map(tmp_path / "g.csv")
    assert m.interpolate(np.array([100.0]), np.array([30.0]))[0] == pytest.approx(72.0)
    assert m.interpolate(np.array([300.0]), np.array([10.0]))[0] == pytest.approx(85.0)


@pytest.mark.parametrize("text, match", [
    ("torque_nm\\speed_rpm,100,200,300\n10,80,81,82\n20,84,85\n", "row 3 has 3 cells but the header has 4"),
    ("torque_nm\\speed_rpm,100,300,200\n10,80,81,82\n20,84,85,86\n", "header axis value 200 is out of order"),
    ("torque_nm\\speed_rpm,100,200,300\n10,80,81,82\n10,84,85,86\n", "row axis value 10 is repeated"),
    ("torque_nm\\speed_rpm,100,200,300\n10,80,81,82\n20,84,185,86\n", "row 3 column 3: efficiency 185 % is above 100"),
    ("torque_nm\\speed_rpm,100,200,300\n10,80,-1,82\n20,84,85,86\n", "row 2 column 3: efficiency -1 is negative"),
    ("torque_nm\\speed_rpm,100,200,300\n10,,,\n20,nan,NaN,\n", "every efficiency value is blank"),
    ("torque_nm\\speed_rpm,100,200,300\n10,80,abc,82\n20,84,85,86\n", "row 2 column 3: 'abc' is not a number"),
    ("torque_nm\\speed_rpm;100;200;300\n10;80;81\n20;84;85;86\n", "row 2 has 3 cells but the header has 4"),
])
def test_bad_grids_are_refused_with_the_place(tmp_path, text, match):
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(InputError, match=match):
        load_efficiency_map(tmp_path / "bad.csv", fmt="auto")


def test_trailing_empty_cells_are_tolerated(tmp_path):
    (tmp_path / "g.csv").write_text("torque_nm\\speed_rpm,100,200,\n10,80,81,\n20,84,,\n")
    m = load_efficiency_map(tmp_path / "g.csv")
    assert m.speed_rpm.size == 4 and m.n_feasible == 3


def test_efficiency_unit_detection_and_claims(tmp_path):
    frac = pd.DataFrame({"speed_rpm": [100, 200, 300], "torque_nm": [10, 20, 30], "efficiency": [0.8, 0.9, 0.85]})
    frac.to_csv(tmp_path / "f.csv", index=False)
    m = load_efficiency_map(tmp_path / "f.csv")
    np.testing.assert_allclose(m.efficiency_pct, [80, 90, 85])
    assert any("read as fractions" in n for n in m.notes)
    # claimed percent, values all <= 1: a unit mix-up that can be detected
    frac.rename(columns={"efficiency": "efficiency_pct"}).to_csv(tmp_path / "p.csv", index=False)
    with pytest.raises(InputError, match="look like fractions"):
        load_efficiency_map(tmp_path / "p.csv")
    np.testing.assert_allclose(load_efficiency_map(tmp_path / "p.csv", efficiency_unit="fraction").efficiency_pct, [80, 90, 85])
    pct = frac.assign(efficiency=[80.0, 90, 85])
    pct.to_csv(tmp_path / "q.csv", index=False)
    assert any("read as percent" in n for n in load_efficiency_map(tmp_path / "q.csv").notes)
    with pytest.raises(InputError, match="look like percent"):
        load_efficiency_map(tmp_path / "q.csv", efficiency_unit="fraction")


def test_tidy_bad_values_name_the_row(tmp_path):
    pd.DataFrame({"speed_rpm": [100, 200], "torque_nm": [10, 20], "efficiency_pct": [80, 101]}).to_csv(tmp_path / "a.csv", index=False)
    with pytest.raises(InputError, match="row 3: efficiency 101 % is above 100"):
        load_efficiency_map(tmp_path / "a.csv")
    pd.DataFrame({"velocity": [100, 200], "torque_nm": [10, 20], "efficiency_pct": [80, 90]}).to_csv(tmp_path / "b.csv", index=False)
    with pytest.raises(InputError, match="missing column"):
        load_efficiency_map(tmp_path / "b.csv", fmt="tidy")


def test_custom_column_names(tmp_path):
    pd.DataFrame({"n [rpm]": [100, 200, 300], "T": [10, 20, 30], "eta %": [80, 90, 85]}).to_csv(tmp_path / "c.csv", index=False)
    m = load_efficiency_map(tmp_path / "c.csv", speed_col="n [rpm]", torque_col="T", efficiency_col="eta %")
    np.testing.assert_allclose(m.speed_rpm, [100, 200, 300])
    np.testing.assert_allclose(m.efficiency_pct, [80, 90, 85])


def test_rad_s_speed_detection():
    axis = np.array([0.0, 52.3599, 104.72, 157.08, 209.44])
    assert looks_like_rad_s(axis)
    assert not looks_like_rad_s(np.array([0.0, 100, 200, 300]))
    rpm, notes, warnings = speed_to_rpm(axis, None, where="f")
    np.testing.assert_allclose(rpm, [0, 500, 1000, 1500, 2000], atol=0.01)
    assert "read as rad/s" in notes[0] and not warnings
    rpm, _, warnings = speed_to_rpm(axis, "rpm", where="f")
    np.testing.assert_allclose(rpm, axis)
    assert "look like rad/s" in warnings[0]


def test_stated_rpm_that_looks_like_rad_s_is_warned(tmp_path):
    pd.DataFrame({"speed_rpm": [52.3599, 104.72, 157.08], "torque_nm": [10, 20, 30], "efficiency_pct": [80, 90, 85]}).to_csv(tmp_path / "w.csv", index=False)
    m = load_efficiency_map(tmp_path / "w.csv")
    assert any("look like rad/s" in w for w in m.warnings)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(min_value=1.0, max_value=2000.0), min_size=1, max_size=8))
def test_speed_unit_round_trip(values):
    rad_s = np.array(values) / RPM_PER_RAD_S
    rpm, _, _ = speed_to_rpm(rad_s, "rad_s", where="x")
    np.testing.assert_allclose(rpm, values, rtol=1e-12)


def test_interpolation_on_the_grid(emap):
    i = int(np.flatnonzero(emap.feasible)[40])
    assert emap.interpolate(emap.speed_rpm[i:i + 1], emap.torque_nm[i:i + 1])[0] == pytest.approx(emap.efficiency_pct[i])
    assert math.isnan(emap.interpolate(np.array([790.0]), np.array([180.0]))[0])  # above the torque limit
    assert math.isnan(emap.interpolate(np.array([5000.0]), np.array([10.0]))[0])  # off the map


def test_mat_in_the_advisor_convention(emap, tmp_path):
    speed_rad_s = emap.speed_axis_rpm / RPM_PER_RAD_S
    grid = emap.grid_pct() / 100.0  # [torque, speed]
    savemat(tmp_path / "m.mat", {"mc_map_spd": speed_rad_s, "mc_map_trq": emap.torque_axis_nm, "mc_eff_map": np.nan_to_num(grid.T, nan=np.nan)})
    m = load_efficiency_map(tmp_path / "m.mat", drop_zero_axes=False)
    assert detect_format(tmp_path / "m.mat") == "mat"
    _same(m, emap)
    savemat(tmp_path / "t.mat", {"spd": speed_rad_s, "trq": emap.torque_axis_nm, "eff": grid})
    mt = load_efficiency_map(tmp_path / "t.mat", mat_vars=("spd", "trq", "eff"), drop_zero_axes=False)
    _same(mt, emap)
    assert any("transposed" in n for n in mt.notes)
    with pytest.raises(InputError, match="variables found: eff, spd, trq"):
        load_efficiency_map(tmp_path / "t.mat")
    savemat(tmp_path / "s.mat", {"mc_map_spd": speed_rad_s, "mc_map_trq": emap.torque_axis_nm, "mc_eff_map": np.ones((3, 3))})
    with pytest.raises(InputError, match="shape"):
        load_efficiency_map(tmp_path / "s.mat")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all")
    with pytest.raises(InputError, match="not a readable MATLAB"):
        load_efficiency_map(tmp_path / "junk.mat")


def test_advisor_csv_maps(shared_data):
    folder = shared_data / "motor_maps_advisor"
    pm8 = load_efficiency_map(folder / "MC_PM8_eff_map.csv")
    assert pm8.format == "grid-advisor"
    assert (pm8.speed_rpm > 0).all() and (pm8.torque_nm != 0).all()  # placeholders dropped
    assert pm8.speed_rpm.max() == pytest.approx(5000.0, abs=0.1)
    assert pm8.efficiency_pct.max() == pytest.approx(93.0)
    assert pm8.has_generating
    lynx = load_efficiency_map(folder / "MC_PM15_LYNX_eff_map.csv")
    assert lynx.efficiency_pct.max() == pytest.approx(92.055, abs=0.01)  # already percent
    assert any("read as percent" in n for n in lynx.notes)
    # the zero-speed row of 19 % placeholders is gone
    assert lynx.efficiency_pct.min() > 19.0


@pytest.mark.parametrize("name", sorted(["MC_AC25", "MC_PM8", "MC_PM15_LYNX", "MC_INSIGHT_draft", "MC_PM100_UQM", "MC_PRIUS_JPN"]))
def test_every_sampled_advisor_map_reads(shared_data, name):
    m = load_efficiency_map(shared_data / "motor_maps_advisor" / f"{name}_eff_map.csv")
    assert m.n_feasible > 20 and 50 < m.efficiency_pct.max() <= 100


def test_operating_points_trace(tmp_path):
    pd.DataFrame({"time_s": [0, 1], "speed_mps": [0.0, 5.8], "torque_nm": [0.0, 40.0]}).to_csv(tmp_path / "t.csv", index=False)
    with pytest.raises(InputError, match="wheel_radius_m"):
        load_operating_points(tmp_path / "t.csv")
    pts = load_operating_points(tmp_path / "t.csv", wheel_radius_m=0.58)
    assert pts.speed_rpm.iloc[1] == pytest.approx(10.0 * RPM_PER_RAD_S)
    pd.DataFrame({"speed_rad_s": [10.0], "motor_torque_nm": [4.0]}).to_csv(tmp_path / "r.csv", index=False)
    assert load_operating_points(tmp_path / "r.csv").speed_rpm.iloc[0] == pytest.approx(10 * RPM_PER_RAD_S)


def test_unknown_layout_is_refused(tmp_path):
    (tmp_path / "x.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(InputError, match="cannot tell the layout"):
        load_efficiency_map(tmp_path / "x.csv")
    with pytest.raises(InputError, match="not found"):
        load_efficiency_map(tmp_path / "missing.csv")


def test_shipped_advisor_maps_match_their_readme_and_source(shared_data):
    import hashlib
    import re
    from pathlib import Path

    folder = Path(__file__).resolve().parents[2] / "datasets" / "motor_maps"
    readme = (folder / "README.md").read_text()
    for name, source in (("advisor-pm8.csv", "MC_PM8_eff_map.csv"), ("advisor-pm15-lynx-grid.csv", "MC_PM15_LYNX_eff_map.csv")):
        digest = hashlib.sha256((folder / name).read_bytes()).hexdigest()
        assert digest in readme, name
        assert re.search(rf"{source}` \(sha256 {hashlib.sha256((shared_data / 'motor_maps_advisor' / source).read_bytes()).hexdigest()}", readme)
        shipped = load_efficiency_map(folder / name)
        original = load_efficiency_map(shared_data / "motor_maps_advisor" / source)
        _same(shipped, original)


@pytest.mark.parametrize("header, values, unit_note", [
    ("Speed [rpm],Torque [Nm],Efficiency [%]", (80, 85, 84, 70, 82, 83), None),
    ("n (1/min),T in Nm,eta", (0.80, 0.85, 0.84, 0.70, 0.82, 0.83), "read as fractions"),
])
def test_common_column_spellings_are_recognised(tmp_path, header, values, unit_note):
    rows = zip((100, 200, 300, 100, 300, 200), (10, 20, 30, 30, 10, 10), values)
    (tmp_path / "a.csv").write_text(header + "\n" + "".join(f"{a},{b},{c}\n" for a, b, c in rows))
    m = load_efficiency_map(tmp_path / "a.csv")
    assert m.format == "tidy" and m.speed_rpm.max() == 300.0
    assert m.efficiency_pct.max() == pytest.approx(85.0)
    assert sum("read as" in n for n in m.notes) >= 3
    if unit_note:
        assert any(unit_note in n for n in m.notes)


def test_percent_signs_in_grid_cells(tmp_path):
    (tmp_path / "g.csv").write_text("torque_nm\\speed_rpm,100,200\n10,80%,81 %\n20,84%,85%\n")
    assert load_efficiency_map(tmp_path / "g.csv").efficiency_pct.max() == 85.0


def test_spreadsheets_and_flat_maps_are_refused(tmp_path):
    (tmp_path / "m.xlsx").write_bytes(b"PK\x03\x04")
    with pytest.raises(InputError, match="save the sheet as CSV"):
        load_efficiency_map(tmp_path / "m.xlsx")
    line = map_from_samples(pd.DataFrame({"speed_rpm": [100.0, 200, 300, 400], "torque_nm": [10.0, 20, 30, 40],
                                          "efficiency_pct": [80.0, 85, 86, 84]}), source="line.csv")
    with pytest.raises(InputError, match="do not span an area"):
        line.interpolate(np.array([150.0]), np.array([15.0]))


def test_envelope_marks_points_above_the_torque_limit(emap, tmp_path):
    from ecobench.data.efficiency_map import apply_envelope

    full = map_from_samples(loss_model_map(1, torque_min_nm=-185.0), source="x")
    pd.DataFrame({"speed_rad_s": [0.0, 40.0, 90.0], "max_trq_Nm": [100.0, 100.0, 20.0],
                  "max_gen_trq_Nm": [-50.0, -50.0, -50.0]}).to_csv(tmp_path / "env.csv", index=False)
    cut = apply_envelope(full, tmp_path / "env.csv")
    kept = cut.feasible
    assert kept.sum() < full.n_feasible
    assert (cut.torque_nm[kept] <= 100.0 + 1e-9).all() and (cut.torque_nm[kept] >= -50.0 - 1e-9).all()
    assert "made infeasible" in cut.notes[-1]
    doubled = apply_envelope(full, tmp_path / "env.csv", factor=2.0)
    assert cut.n_feasible < doubled.n_feasible <= full.n_feasible
    with pytest.raises(InputError, match="envelope_factor"):
        apply_envelope(full, tmp_path / "env.csv", factor=0.0)


def test_advisor_map_points_to_its_torque_limit_file(shared_data):
    m = load_efficiency_map(shared_data / "motor_maps_advisor" / "MC_PM8_eff_map.csv")
    assert any("MC_PM8_max_torque.csv" in n and "`envelope`" in n for n in m.notes)


def test_shipped_synthetic_map_is_its_generator_output():
    import hashlib
    from pathlib import Path

    folder = Path(__file__).resolve().parents[2] / "datasets" / "motor_maps"
    regenerated = grid_csv_text(map_from_samples(loss_model_map(3, noise_pct=0.3), source="synthetic"), rows="torque")
    shipped = (folder / "synthetic-hub-3kw-grid.csv").read_text()
    assert shipped == regenerated
    assert hashlib.sha256(shipped.encode()).hexdigest() in (folder / "README.md").read_text()


def test_blank_values_mark_infeasible_cells(tmp_path):
    (tmp_path / "g.csv").write_text("torque_nm\\speed_rpm,100,200,300\n10,80,81,82\n20,84,85,-1\n30,83,-1,-1\n")
    with pytest.raises(InputError, match="negative"):
        load_efficiency_map(tmp_path / "g.csv")
    m = load_efficiency_map(tmp_path / "g.csv", blank_values=(-1.0,))
    assert m.n_feasible == 6 and any("read as infeasible" in n for n in m.notes)
    (tmp_path / "z.csv").write_text("torque_nm\\speed_rpm,100,200,300\n10,80,81,82\n20,84,85,0\n30,83,0,0\n")
    assert any("`blank_value` 0" in w for w in load_efficiency_map(tmp_path / "z.csv").warnings)
    zm = load_efficiency_map(tmp_path / "z.csv", blank_values=(0.0,))
    assert zm.n_feasible == 6 and not zm.warnings


@settings(max_examples=25, deadline=None)
@given(
    n_speed=st.integers(min_value=2, max_value=6),
    n_torque=st.integers(min_value=2, max_value=6),
    rows=st.sampled_from(["speed", "torque"]),
    unit=st.sampled_from(["rpm", "rad_s"]),
    data=st.data(),
)
def test_grid_write_read_round_trip(tmp_path_factory, n_speed, n_torque, rows, unit, data):
    speed = np.cumsum(data.draw(st.lists(st.integers(1, 500), min_size=n_speed, max_size=n_speed))).astype(float) * 10
    torque = np.cumsum(data.draw(st.lists(st.integers(1, 50), min_size=n_torque, max_size=n_torque))).astype(float) - 60
    cells = data.draw(st.lists(st.one_of(st.none(), st.floats(min_value=1.5, max_value=99.0)),
                               min_size=n_speed * n_torque, max_size=n_speed * n_torque))
    eta = np.array([np.nan if c is None else round(c, 3) for c in cells])
    eta[0] = 50.0  # at least one feasible cell, and percent
    ss, tt = np.meshgrid(speed, torque)
    original = map_from_samples(pd.DataFrame({"speed_rpm": ss.ravel(), "torque_nm": tt.ravel(), "efficiency_pct": eta}))
    path = tmp_path_factory.mktemp("rt") / "g.csv"
    path.write_text(grid_csv_text(original, rows=rows, speed_unit=unit))
    back = load_efficiency_map(path)
    np.testing.assert_allclose(back.speed_axis_rpm, original.speed_axis_rpm, rtol=1e-5)
    np.testing.assert_allclose(back.torque_axis_nm, original.torque_axis_nm, rtol=1e-6)
    np.testing.assert_allclose(back.grid_pct(), original.grid_pct(), rtol=1e-6)


def test_semicolon_grid_with_decimal_commas(tmp_path):
    # a spreadsheet export in a locale with decimal commas: ';' between cells, ',' in numbers
    (tmp_path / "g.csv").write_text("torque_nm\\speed_rpm;100;200,5\n10;80,5;81\n20;84;85,25\n")
    m = load_efficiency_map(tmp_path / "g.csv")
    assert sorted(set(m.speed_rpm.tolist())) == [100.0, 200.5]
    assert m.interpolate(np.array([200.5]), np.array([20.0]))[0] == pytest.approx(85.25)


def test_tab_separated_tidy_map(tmp_path):
    (tmp_path / "t.tsv").write_text("speed_rpm\ttorque_nm\tefficiency_pct\n100\t10\t80,5\n200\t10\t82\n100\t20\t84\n200\t20\t85\n")
    m = load_efficiency_map(tmp_path / "t.tsv", fmt="tidy")
    assert m.efficiency_pct[0] == pytest.approx(80.5)
