"""Lookup tables (Table 3.4): interpolation, held margin, refusal beyond it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecobench.errors import InputError
from ecobench.models.lookup import battery_capacity_factor, battery_resistance_factor, lookup, rds_on_ohm
from ecobench.params.presets import load_preset
from ecobench.params.schema import LookupTable

TABLE = LookupTable(x=[0.0, 10.0, 20.0], y=[1.0, 3.0, 2.0], y_name="demo", extrapolation_margin=5.0)


def test_interpolates_linearly():
    assert lookup(TABLE, 0.0) == 1.0
    assert lookup(TABLE, 5.0) == pytest.approx(2.0)
    assert lookup(TABLE, 15.0) == pytest.approx(2.5)
    np.testing.assert_allclose(lookup(TABLE, [10.0, 20.0]), [3.0, 2.0])


def test_holds_end_values_within_margin():
    assert lookup(TABLE, -5.0) == 1.0
    assert lookup(TABLE, 25.0) == 2.0


@pytest.mark.parametrize("value", [-5.01, 25.5, float("nan")])
def test_refuses_beyond_margin_naming_table_and_value(value):
    with pytest.raises(InputError) as err:
        lookup(TABLE, value)
    msg = str(err.value)
    assert "demo" in msg and "\n" not in msg
    if value == value:
        assert f"{value:g}" in msg


def test_refuses_one_bad_point_in_an_array():
    with pytest.raises(InputError, match="40"):
        lookup(TABLE, np.array([1.0, 40.0]), name="battery.r")


def test_dict_tables_work():
    assert lookup({"x": [0, 1], "y": [0, 10]}, 0.25) == pytest.approx(2.5)


def test_preset_table_3_4_values():
    pset = load_preset("forest-litio")
    assert rds_on_ohm(pset.inverter, 25.0) == pytest.approx(0.010)
    assert rds_on_ohm(pset.inverter, 100.0) == pytest.approx(0.0165)
    assert battery_resistance_factor(pset.battery, 25.0) == pytest.approx(1.0)
    assert battery_resistance_factor(pset.battery, -15.0) == pytest.approx(7.33)
    assert battery_capacity_factor(pset.battery, 0.0) == pytest.approx(0.82)
    # R_ds_on rises with temperature over the whole table (MOSFET physics)
    temps = np.linspace(-15, 100, 60)
    assert (np.diff(rds_on_ohm(pset.inverter, temps)) >= 0).all()
    # the preset holds the table's end value up to its margin (a hot MOSFET never stops a trip)...
    assert rds_on_ohm(pset.inverter, 130.0) == pytest.approx(rds_on_ohm(pset.inverter, 100.0))
    # ...and refuses a temperature far outside it
    margin = pset.inverter.rds_on_table.extrapolation_margin
    with pytest.raises(InputError, match="rds_on_table"):
        rds_on_ohm(pset.inverter, 100.0 + margin + 1.0)


def test_without_a_table_the_constant_is_used():
    inverter = {"rds_on_ohm": 0.02}
    assert rds_on_ohm(inverter, 90.0) == 0.02
    np.testing.assert_allclose(battery_resistance_factor({}, [0.0, 50.0]), [1.0, 1.0])
    assert battery_capacity_factor({}, -30.0) == 1.0


@settings(max_examples=60, deadline=None)
@given(st.floats(min_value=-5.0, max_value=25.0))
def test_stays_between_neighbours(x):
    y = lookup(TABLE, x)
    assert min(TABLE.y) <= y <= max(TABLE.y)


def test_one_value_is_read_as_numpy_reads_it():
    """The scalar path (the plant's every step) gives np.interp's bits: knots, ends, margins, random points."""
    from ecobench.models.lookup import interp_like_numpy

    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(2, 9))
        xs = np.cumsum(rng.uniform(0.1, 30.0, n)) - 40.0
        ys = rng.normal(0.0, 5.0, n) * 10.0 ** rng.integers(-4, 3)
        if rng.random() < 0.2:
            ys[1] = ys[0]   # a flat stretch
        table = LookupTable(x=xs.tolist(), y=ys.tolist(), extrapolation_margin=5.0)
        points = np.concatenate([xs, rng.uniform(xs[0] - 5.0, xs[-1] + 5.0, 20), [xs[0] - 5.0, xs[-1] + 5.0]])
        for x in points.tolist():
            want = float(np.interp(np.asarray(x), xs, ys))
            assert interp_like_numpy(x, xs.tolist(), ys.tolist()) == want
            assert lookup(table, x) == want and type(lookup(table, x)) is float
            assert lookup(table.model_dump(), np.float64(x)) == want
    with pytest.raises(InputError, match="outside its range"):
        lookup(TABLE.model_dump(), 25.5)


def test_a_table_model_changed_after_a_read_is_read_anew():
    table = LookupTable(x=[0.0, 10.0], y=[1.0, 2.0])
    assert lookup(table, 5.0) == 1.5
    table.y = [1.0, 4.0]
    assert lookup(table, 5.0) == 2.5
    table.y[1] = 6.0   # in place, past the model's validation
    assert lookup(table, 5.0) == 3.5
    table.extrapolation_margin = 0.0
    with pytest.raises(InputError, match="outside its range"):
        lookup(table, 11.0)
