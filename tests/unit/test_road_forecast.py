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


# -- the SoC walk and the pieces (SoC tables, ecobench/sim/xi_table.py) -----------------------------

from scipy.integrate import quad  # noqa: E402

from ecobench.control.energy_account import PackCharge  # noqa: E402
from ecobench.control.road_forecast import XiSocTable  # noqa: E402

OCV_SOC, OCV_V = [0.0, 0.5, 1.0], [60.0, 72.0, 84.0]


def soc_table(xi_full=40.0, xi_empty=60.0, speed=10.0) -> XiSocTable:
    """xi linear in SoC from ``xi_empty`` at 0 to ``xi_full`` at 1 (two beta2 values, the second 20 % cheaper)."""
    socs = np.array([0.0, 1.0])
    xi = np.array([[xi_empty, xi_full], [0.8 * xi_empty, 0.8 * xi_full]])
    return XiSocTable(np.array([0.0, 2.0]), socs, xi * speed, np.full((2, 2), speed))


def test_the_walk_follows_the_soc_down_as_the_energy_is_spent():
    """Known truth: the distance the usable energy covers is integral 3600 Q OCV(s) / xi(s) ds."""
    charge = PackCharge(OCV_SOC, OCV_V, capacity_ah=45.0)
    fc = RoadForecast({"rural": soc_table()}, [("rural", 100.0)], charge=charge)
    ocv = lambda s: np.interp(s, OCV_SOC, OCV_V)  # noqa: E731
    for soc0 in (1.0, 0.4):
        usable = charge.energy_ws(soc0, 0.0)
        for j, k in enumerate((1.0, 0.8)):
            truth, _ = quad(lambda s: 3600 * 45.0 * ocv(s) / (k * (60.0 - 20.0 * s)), 0.0, soc0, points=[0.5])
            assert fc.distance_on(0.0, usable, soc=soc0)[j] == pytest.approx(truth, rel=1e-4)
    # without the SoC (or the charge) the table is read at one SoC: the middle of its range
    flat = fc.distance_on(0.0, charge.energy_ws(1.0, 0.0))
    assert flat[0] == pytest.approx(charge.energy_ws(1.0, 0.0) / 50.0)


def test_the_curve_ahead_and_the_distance_on_agree():
    charge = PackCharge(OCV_SOC, OCV_V, capacity_ah=2.0)
    fc = RoadForecast({"rural": soc_table()}, [("rural", 100.0)], charge=charge)
    usable = charge.energy_ws(0.6, 0.0)
    d = fc.distance_on(30.0, usable, soc=0.6)
    curve = fc.curve_ahead(30.0, float(d[0]), soc=0.6)
    assert curve.xi_at(0.0) * d[0] == pytest.approx(usable, rel=1e-9)
    # a longer trip from the same SoC reaches lower SoC, where each metre costs more
    assert fc.curve_ahead(30.0, 0.5 * d[0], soc=0.6).xi_at(0.0) < curve.xi_at(0.0)


def test_pieces_forecast_the_part_of_the_cycle_driven():
    """A cheap first piece and a dear second one: a trip that ends inside the first costs its xi."""
    cheap, dear = soc_table(20.0, 20.0), soc_table(60.0, 60.0)
    fc = RoadForecast({"rural@0": cheap, "rural@1": dear}, [("rural@0", 50.0), ("rural@1", 50.0)])
    assert fc.roads == ["rural"]
    assert fc.curve_ahead(0.0, 400.0).xi_at(0.0) == pytest.approx(20.0)             # 40 s of the first piece
    assert fc.curve_ahead(0.0, 1000.0).xi_at(0.0) == pytest.approx(40.0)            # one pass: the average
    assert fc.curves["rural"].xi_at(0.0) == pytest.approx(40.0)                      # the road's table
    assert fc.curve_ahead(0.0, 400.0, {"rural": 1.5}).xi_at(0.0) == pytest.approx(30.0)  # a road's factor
    # energy over cycle time: 30 s of the first piece and 20 s of the second, at 10 m/s
    assert fc.energy_over(20.0, 70.0, 0.0) == pytest.approx(30 * 10 * 20.0 + 20 * 10 * 60.0)
    assert fc.energy_over(20.0, 270.0, 0.0) == pytest.approx(2 * 1000 * 40.0 + 30 * 10 * 20.0 + 20 * 10 * 60.0)


def test_a_piece_may_stand_still_or_regenerate():
    stop = XiSocTable(np.array([0.0]), np.array([0.0]), np.array([[-50.0]]), np.array([[0.0]]))
    go = XiSocTable(np.array([0.0]), np.array([0.0]), np.array([[500.0]]), np.array([[10.0]]))
    fc = RoadForecast({"urban@0": go, "urban@1": stop}, [("urban@0", 10.0), ("urban@1", 10.0)])
    # 100 m cost 5000 Ws, then 10 s standing still give 500 Ws back: a pass is 4500 Ws for 100 m;
    # 1000 m end in the tenth pass's first piece, after nine stops
    assert fc.curve_ahead(0.0, 1000.0).xi_at(0.0) == pytest.approx((10 * 5000.0 - 9 * 500.0) / 1000.0)
    # 9000 Ws: one pass (4500 Ws), then 4500 Ws buy 90 m of the next
    assert fc.distance_on(0.0, 9000.0)[0] == pytest.approx(190.0)
    # the last metres in a braking piece need nothing: the curve stays positive (any beta2 meets it)
    brake = XiSocTable(np.array([0.0]), np.array([0.0]), np.array([[-500.0]]), np.array([[5.0]]))
    fc = RoadForecast({"urban@0": go, "urban@1": brake}, [("urban@0", 10.0), ("urban@1", 10.0)])
    assert fc.curve_ahead(12.0, 5.0).xi_at(0.0) == pytest.approx(1e-3)
    with pytest.raises(InputError, match="speed must be finite"):
        XiSocTable(np.array([0.0]), np.array([0.0]), np.array([[1.0]]), np.array([[-1.0]]))
