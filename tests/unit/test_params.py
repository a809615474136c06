"""Parameter-set schema, TOML round trips, atomic updates, presets."""

from __future__ import annotations

import hashlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecobench.errors import InputError
from ecobench.params import ParameterSet, load_params, load_preset, preset_names, save_params, update_section
from ecobench.params.io import dumps_params, make_provenance, parse_params


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("name", ["forest-litio", "test-bench"])
def test_presets_round_trip_and_cite_every_number(tmp_path, name):
    pset = load_preset(name)
    path = tmp_path / "p.toml"
    save_params(pset, path)
    again = load_params(path)
    assert again == pset
    # every numeric key of the physical sections has a cited source
    for section in ("vehicle", "battery", "inverter", "efficiency", "controller"):
        body = getattr(pset, section)
        numeric = [k for k, v in body.model_dump(exclude={"sources", "provenance"}).items()
                   if isinstance(v, (int, float)) and k not in ("temperature_c", "soc_min", "wind_speed_mps", "wind_angle_rad",
                                                                  "beta1", "beta2", "beta2_min", "energy_loop_gain",
                                                                  "torque_rate_weight", "torque_effort_weight", "devices")]
        missing = [k for k in numeric if k not in body.sources]
        assert not missing, f"{name}.{section}: no source for {missing}"


def test_forest_litio_values_match_thesis_tables():
    p = load_preset("forest-litio")
    assert (p.vehicle.mass_kg, p.vehicle.frontal_area_m2, p.vehicle.wheel_radius_m) == (150.0, 0.94, 0.58)
    assert (p.vehicle.torque_min_nm, p.vehicle.torque_max_nm, p.vehicle.speed_max_mps) == (-220.0, 280.0, 30.0)
    assert p.battery.voltage_nominal_v * p.battery.capacity_ah * 3600 == pytest.approx(11.664e6)
    assert (p.efficiency.b0_pct, p.efficiency.speed_center_rpm, p.efficiency.torque_center_nm) == (95.79, 157.65, 73.2)


def test_unknown_preset_lists_known():
    with pytest.raises(InputError, match="known presets: " + ", ".join(preset_names())):
        load_preset("nope")


def test_unknown_key_is_refused_with_its_path():
    data = load_preset("test-bench").model_dump(mode="json", exclude_none=True)
    data["vehicle"]["mass_lb"] = 3
    with pytest.raises(InputError, match=r"vehicle\.mass_lb: unknown key"):
        parse_params(data)


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        ("vehicle", "mass_kg", -1.0, r"vehicle\.mass_kg"),
        ("throttle", "dead_band_v", 3.0, r"throttle.*dead_band_v .* must be below saturation_v"),
        ("efficiency", "b0_pct", 120.0, r"efficiency\.b0_pct"),
        ("vehicle", "wheel_radius_m", "big", r"vehicle\.wheel_radius_m"),
    ],
)
def test_out_of_range_values_are_refused(section, key, value, message):
    data = load_preset("test-bench").model_dump(mode="json", exclude_none=True)
    data[section][key] = value
    with pytest.raises(InputError, match=message):
        parse_params(data)


def test_not_toml_is_refused_and_file_unchanged(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[vehicle\nmass_kg = ")
    before = _sha(path)
    with pytest.raises(InputError, match="not valid TOML"):
        update_section(path, "throttle", {"volts_per_mps": 0.1, "offset_v": 1.3, "dead_band_v": 1.35, "saturation_v": 2.6})
    assert _sha(path) == before


def test_update_section_keeps_other_tables(tmp_path):
    path = tmp_path / "p.toml"
    save_params(load_preset("test-bench"), path)
    section = {"volts_per_mps": 0.2, "offset_v": 1.0, "dead_band_v": 1.1, "saturation_v": 3.0,
               "provenance": make_provenance("ecobench test", None, {"rms_error_mps": 0.1})}
    updated = update_section(path, "throttle", section)
    assert updated.throttle.volts_per_mps == 0.2
    assert load_params(path).efficiency == load_preset("test-bench").efficiency
    assert load_params(path).throttle.provenance.quality["rms_error_mps"] == 0.1


def test_invalid_new_section_leaves_file_unchanged(tmp_path):
    path = tmp_path / "p.toml"
    save_params(load_preset("test-bench"), path)
    before = _sha(path)
    with pytest.raises(InputError, match="dead_band_v"):
        update_section(path, "throttle", {"volts_per_mps": 0.2, "offset_v": 1.0, "dead_band_v": 3.1, "saturation_v": 3.0})
    assert _sha(path) == before


def test_empty_parameter_set_writes_and_reads(tmp_path):
    path = tmp_path / "empty.toml"
    save_params(ParameterSet(), path)
    assert load_params(path) == ParameterSet()
    with pytest.raises(InputError, match=r"lacks table\(s\) \[vehicle\], \[battery\]"):
        load_params(path).require("vehicle", "battery")


finite = st.floats(min_value=1e-3, max_value=1e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(mass=finite, radius=st.floats(0.05, 2.0), cd=st.floats(0.01, 2.0), tmax=finite, vmax=st.floats(0.5, 100))
def test_vehicle_round_trip_is_exact(tmp_path_factory, mass, radius, cd, tmax, vmax):
    data = load_preset("forest-litio").model_dump(mode="json", exclude_none=True)
    data["vehicle"].update(mass_kg=mass, wheel_radius_m=radius, drag_coefficient=cd, torque_max_nm=tmax, speed_max_mps=vmax)
    pset = parse_params(data)
    text = dumps_params(pset)
    path = tmp_path_factory.mktemp("rt") / "p.toml"
    path.write_text(text)
    assert load_params(path) == pset
