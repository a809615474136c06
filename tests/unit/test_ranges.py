"""The one range grammar (ecobench.ranges): intervals, grids, lists, named grids, weighted names."""

import pytest

from ecobench.errors import InputError
from ecobench.ranges import grid_values, parse_grid, parse_interval, parse_named_grid, parse_values, parse_weighted


def test_interval():
    assert parse_interval("15:35") == (15.0, 35.0)
    assert parse_interval(" -10:-2 ") == (-10.0, -2.0)
    for bad, msg in (("15", "LOW:HIGH"), ("a:b", "LOW:HIGH"), ("35:15", "above HIGH"), ("1:2:3", "LOW:HIGH"),
                     ("nan:3", "finite"), ("", "LOW:HIGH")):
        with pytest.raises(InputError, match=msg):
            parse_interval(bad, "ambient range")


def test_grid_includes_both_ends_and_refuses_huge_grids():
    assert parse_values("0:2:0.5") == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert parse_values("0:1:0.3") == [0.0, 0.3, 0.6, 0.9]
    assert parse_values("2,0, 1,1") == [0.0, 1.0, 2.0]
    assert grid_values(*parse_grid("5000:90000:100")).size == 851
    for bad, msg in (("0:1e12:1e-6", "at most"), ("0:2:0", "STEP 0"), ("2:0:1", "below START"), ("0:inf:1", "finite"),
                     ("a,b", "comma list"), ("", "no value"), ("1,nan", "finite")):
        with pytest.raises(InputError, match=msg):
            parse_values(bad, "beta2")
    with pytest.raises(InputError, match="at most 10"):
        parse_values("0:100:1", "beta2", max_values=10)


def test_named_grid():
    assert parse_named_grid("CR2=0:100:50", names=("cr2",)) == ("cr2", (0.0, 100.0, 50.0))
    for bad in ("cx1=1:2:1", "=1:2:1", "cf1"):
        with pytest.raises(InputError, match="NAME"):
            parse_named_grid(bad, names=("cf1",))


def test_weighted_names_may_contain_colons():
    assert parse_weighted("wltc-class-1:0.8, wltc-class-2:0.2") == {"wltc-class-1": 0.8, "wltc-class-2": 0.2}
    assert parse_weighted("wltc-class-1:urban") == {"wltc-class-1:urban": 1.0}
    assert parse_weighted("wltc-class-1:urban:3") == {"wltc-class-1:urban": 3.0}
    for bad in ("", "a:-1", "a:inf", ","):
        with pytest.raises(InputError):
            parse_weighted(bad)
