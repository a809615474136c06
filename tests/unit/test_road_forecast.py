"""Road forecast of the energy loop: segments, xi over the road ahead, per-road factors, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.control.energy_loop import XiCurve
from ecobench.control.road_forecast import RoadForecast, road_segments
from ecobench.errors import InputError

GRID = np.array([0.0, 1.0, 2.0])


def curves() -> dict[str, XiCurve]:
    return {"urban": XiCurve(GRID, np.array([40.0, 35.0, 30.0]), speed_mps=np.array([5.0, 4.5, 4.0])),
            "rural": XiCurve(GRID, np.array([80.0, 70.0, 60.0]), speed_mps=np.array([10.0, 9.0, 8.0]))}


def forecast() -> RoadForecast:
    # one period: 100 s urban, 50 s rural, 100 s urban
    return RoadForecast(curves(), road_segments(["urban"] * 100 + ["rural"] * 50 + ["urban"] * 100, 1.0))


def test_segments_are_run_lengths():
    assert road_segments(["urban", "urban", "rural", "urban"], 2.0) == [("urban", 4.0), ("rural", 2.0), ("urban", 2.0)]
    with pytest.raises(InputError, match="at least one step"):
        road_segments([], 1.0)


def test_xi_ahead_walks_the_road_categories():
    fc = forecast()
    # inside the first urban segment: 200 m ahead stays urban at every beta2
    np.testing.assert_allclose(fc.curve_ahead(10.0, 200.0).xi_ws_per_m, [40.0, 35.0, 30.0])
    # from t = 90 s at beta2 = 0: 10 s urban (50 m at 40) then 500 m rural (at 80) covers 550 m
    assert fc.curve_ahead(90.0, 550.0).xi_at(0.0) == pytest.approx((50 * 40 + 500 * 80) / 550)
    # at beta2 = 2 the same 550 m take 10 s urban (40 m) + 50 s rural (400 m) + 27.5 s urban (110 m)
    assert fc.curve_ahead(90.0, 550.0).xi_at(2.0) == pytest.approx((40 * 30 + 400 * 60 + 110 * 30) / 550)
    # starting in the rural segment costs more per metre than starting in the urban one
    assert fc.curve_ahead(110.0, 300.0).xi_at(1.0) > fc.curve_ahead(10.0, 300.0).xi_at(1.0)


def test_a_long_trip_tends_to_the_pass_average():
    fc = forecast()
    pass_m = 200 * 5.0 + 50 * 10.0
    pass_xi = (200 * 5.0 * 40 + 50 * 10.0 * 80) / pass_m
    for start in (0.0, 120.0, 240.0):
        assert fc.curve_ahead(start, 1000 * pass_m).xi_at(0.0) == pytest.approx(pass_xi, rel=1e-3)
    # exactly whole passes from the period start give the average exactly
    assert fc.curve_ahead(0.0, 3 * pass_m).xi_at(0.0) == pytest.approx(pass_xi)


def test_forecast_stays_within_the_road_curves_and_is_monotone():
    fc = forecast()
    for start in np.linspace(0.0, 249.0, 9):
        for dist in (10.0, 700.0, 5_000.0):
            c = fc.curve_ahead(start, dist)
            lo = np.minimum(curves()["urban"].xi_ws_per_m, curves()["rural"].xi_ws_per_m)
            hi = np.maximum(curves()["urban"].xi_ws_per_m, curves()["rural"].xi_ws_per_m)
            assert np.all(c.xi_ws_per_m >= lo - 1e-9) and np.all(c.xi_ws_per_m <= hi + 1e-9)
            assert np.all(np.diff(c.xi_ws_per_m) <= 1e-12)


def test_per_road_factors_scale_only_their_road():
    fc = forecast()
    base = fc.curve_ahead(10.0, 200.0).xi_at(1.0)
    assert fc.curve_ahead(10.0, 200.0, {"urban": 1.1, "rural": 5.0}).xi_at(1.0) == pytest.approx(1.1 * base)
    assert fc.curve_ahead(10.0, 200.0, 2.0).xi_at(1.0) == pytest.approx(2.0 * base)
    assert fc.energy_ws({"urban": 100.0, "rural": 10.0}, 2.0) == pytest.approx({"urban": 3000.0, "rural": 600.0})


def test_no_distance_left_gives_the_present_segment():
    fc = forecast()
    np.testing.assert_allclose(fc.curve_ahead(120.0, 0.0).xi_ws_per_m, [80.0, 70.0, 60.0])


def test_grids_are_intersected():
    short = {"urban": curves()["urban"],
             "rural": XiCurve(GRID[:2], np.array([80.0, 70.0]), speed_mps=np.array([10.0, 9.0]))}
    fc = RoadForecast(short, [("urban", 10.0), ("rural", 10.0)])
    assert fc.beta2.tolist() == [0.0, 1.0]


@pytest.mark.parametrize(("make", "message"), [
    (lambda: RoadForecast({"urban": curves()["urban"]}, [("urban", 10.0), ("rural", 5.0)]), "no xi curve for road category rural"),
    (lambda: RoadForecast({"urban": XiCurve(GRID, np.array([3.0, 2.0, 1.0]))}, [("urban", 10.0)]), "mean speeds"),
    (lambda: RoadForecast(curves(), [("urban", 0.0)]), "positive durations"),
    (lambda: RoadForecast({"urban": curves()["urban"],
                           "rural": XiCurve(np.array([3.0]), np.array([1.0]), speed_mps=np.array([1.0]))},
                          [("urban", 1.0)]), "share no beta2"),
    (lambda: XiCurve(GRID, np.array([3.0, 2.0, 1.0]), speed_mps=np.array([1.0, -1.0, 1.0])), "speed_mps"),
])
def test_bad_forecasts_are_refused(make, message):
    with pytest.raises(InputError, match=message):
        make()
