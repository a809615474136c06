"""Energy loop: xi curve, asymmetric gain, smallest beta2, periods, clipping."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.control.energy_loop import UPDATES_AHEAD, EnergyLoop, XiCurve, required_xi
from ecobench.errors import InputError

BETA2 = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
XI = np.array([80.0, 60.0, 50.0, 45.0, 40.0])


def curve() -> XiCurve:
    return XiCurve(BETA2, XI, profile="wltc-class-1:urban")


def test_xi_at_interpolates_and_holds():
    c = curve()
    assert c.xi_at(0.5) == pytest.approx(70.0)
    assert c.xi_at(4.0) == pytest.approx(42.5)
    assert c.xi_at(-1.0) == 80.0 and c.xi_at(9.0) == 40.0
    assert not c.repaired


@pytest.mark.parametrize("req,expected", [(100.0, 0.0), (80.0, 0.0), (70.0, 0.5), (60.0, 1.0), (55.0, 1.5),
                                          (42.5, 4.0), (40.0, 5.0), (10.0, 5.0)])
def test_smallest_beta2_meeting(req, expected):
    b = curve().smallest_beta2_meeting(req)
    assert b == pytest.approx(expected)
    if 40.0 <= req <= 80.0:
        assert curve().xi_at(b) <= req + 1e-9
        assert curve().xi_at(b - 1e-3) > req or b == 0.0   # and nothing smaller meets it


def test_flat_segment_gives_its_smallest_end():
    c = XiCurve(np.array([0.0, 1.0, 2.0, 3.0]), np.array([60.0, 50.0, 50.0, 40.0]))
    assert c.smallest_beta2_meeting(50.0) == pytest.approx(1.0)


def test_requirement_at_a_grid_value_up_to_rounding_is_met_there():
    """A trip asking for exactly the beta2 = 0 autonomy starts at beta2 = 0, flat segment or not."""
    c = XiCurve(np.array([0.0, 0.5, 1.0]), np.array([50.0, 50.0, 45.0]))
    assert c.smallest_beta2_meeting(50.0 * (1 - 1e-12)) == 0.0
    assert c.smallest_beta2_meeting(50.0 * (1 - 1e-6)) > 0.5   # a real shortfall still moves it


def test_monotone_enforced_with_flag():
    raw = np.array([80.0, 60.0, 62.0, 45.0, 46.0])
    c = XiCurve(BETA2, raw)
    assert c.repaired and c.max_violation_ws_per_m == pytest.approx(2.0)
    np.testing.assert_allclose(c.xi_ws_per_m, [80, 60, 60, 45, 45])
    assert np.all(np.diff(c.xi_ws_per_m) <= 0)
    unsorted = XiCurve(BETA2[::-1], XI[::-1])
    np.testing.assert_allclose(unsorted.beta2, BETA2)
    assert not unsorted.repaired


@pytest.mark.parametrize("b,xi", [([], []), ([0, 1], [50.0]), ([0, 0], [50, 40]), ([0, 1], [50, np.nan]),
                                  ([0, 1], [50, -1])])
def test_bad_curves_refused(b, xi):
    with pytest.raises(InputError):
        XiCurve(np.array(b, dtype=float), np.array(xi, dtype=float))


def test_first_step_uses_requirement_and_holds_until_period():
    loop = EnergyLoop(curve(), period_s=1000.0)
    assert loop.make_step(0.0, 0.0, 0.0, 55.0 * 10_000, 10_000) == pytest.approx(1.5)
    # inside the period nothing changes even if the state says otherwise
    assert loop.make_step(999.0, 1e9, 10.0, 1.0, 10_000) == pytest.approx(1.5)
    assert len(loop.history) == 1
    loop.make_step(1000.0, 55.0 * 5_000, 5_000, 55.0 * 5_000, 5_000)
    assert len(loop.history) == 2 and loop.history[1]["time_s"] == 1000.0
    # a jump over several periods updates once and stays on the 1000 s grid
    loop.make_step(3500.0, 55.0 * 6_000, 6_000, 55.0 * 4_000, 4_000)
    loop.make_step(3999.0, 55.0 * 6_000, 6_000, 55.0 * 4_000, 4_000)
    assert len(loop.history) == 3
    loop.make_step(4000.0, 55.0 * 6_000, 6_000, 55.0 * 4_000, 4_000)
    assert [h["time_s"] for h in loop.history] == [0.0, 1000.0, 3500.0, 4000.0]


def test_asymmetric_gain():
    """Over-spending tightens the target with twice the gain; under-spending leaves it at the
    required xi (that requirement already gives the saved energy back to the rest of the trip)."""
    gain = 0.5
    over, under = EnergyLoop(curve(), gain=gain), EnergyLoop(curve(), gain=gain)
    req = 55.0
    over.make_step(0.0, 60.0 * 1000, 1000.0, req * 9000, 9000.0)    # measured 60 > required 55
    under.make_step(0.0, 50.0 * 1000, 1000.0, req * 9000, 9000.0)   # measured 50 < required 55
    h_over, h_under = over.history[0], under.history[0]
    assert over.gain_for(5.0) == pytest.approx(2 * over.gain_for(-5.0))
    assert h_over["correction"] == pytest.approx(2 * gain * 5.0)
    assert h_under["correction"] == 0.0
    assert h_over["xi_target"] == pytest.approx(req - 5.0)
    assert h_under["xi_target"] == pytest.approx(req)
    # overspending tightens (higher beta2); underspending never aims above the requirement
    neutral = EnergyLoop(curve()).make_step(0.0, 0.0, 0.0, req * 9000, 9000.0)
    assert over.beta2 > neutral == under.beta2
    assert over.beta2 == pytest.approx(curve().smallest_beta2_meeting(50.0))
    assert over.history[0]["xi_estimate"] == pytest.approx(curve().xi_at(over.beta2))


def test_clipping_and_trip_edges():
    loop = EnergyLoop(curve(), beta2_min=0.5, beta2_max=2.0)
    assert loop.make_step(0.0, 0.0, 0.0, 100.0 * 1000, 1000.0) == 0.5     # easy trip: floor
    hard = EnergyLoop(curve(), beta2_min=0.5, beta2_max=2.0)
    assert hard.make_step(0.0, 0.0, 0.0, 10.0 * 1000, 1000.0) == 2.0      # impossible: ceiling
    done = EnergyLoop(curve())
    assert done.make_step(0.0, 5e5, 1e4, 1e5, 0.0) == 0.0                 # distance covered
    empty = EnergyLoop(curve())
    assert empty.make_step(0.0, 5e5, 1e4, -5.0, 100.0) == 5.0             # no energy left
    assert required_xi(-5.0, 100.0) == 0.0 and required_xi(1.0, 0.0) == np.inf


def test_closed_loop_on_a_biased_plant_finishes_the_trip():
    """A plant 10% hungrier than the curve: the loop must still end within the energy budget."""
    c = curve()
    loop = EnergyLoop(c, period_s=1000.0, gain=1.0)
    energy0, dist_req, speed = 52.0 * 40_000, 40_000.0, 10.0
    e_used, d, t = 0.0, 0.0, 0.0
    while d < dist_req and e_used < energy0:
        beta2 = loop.make_step(t, e_used, d, energy0 - e_used, dist_req - d)
        e_used += 1.1 * c.xi_at(beta2) * speed
        d += speed
        t += 1.0
    assert d >= dist_req * 0.985
    assert loop.history[-1]["beta2"] > loop.history[0]["beta2"]


def test_set_curve_and_bad_arguments():
    loop = EnergyLoop(curve())
    other = XiCurve(BETA2, XI - 10.0, profile="manhattan:urban")
    loop.set_curve(other)
    loop.make_step(0.0, 0.0, 0.0, 50.0 * 1000, 1000.0)
    assert loop.history[0]["profile"] == "manhattan:urban" and loop.beta2 == pytest.approx(1.0)
    assert loop.expected_distance_m(50.0 * 1000) == pytest.approx(1000.0)
    for kwargs in [{"period_s": 0.0}, {"gain": -1.0}, {"beta2_min": 3.0, "beta2_max": 1.0}]:
        with pytest.raises(InputError):
            EnergyLoop(curve(), **kwargs)
    with pytest.raises(InputError, match="NaN"):
        loop.make_step(np.nan, 0.0, 0.0, 1.0, 1.0)


def test_period_refines_near_the_end_of_the_trip():
    """With min_period_s the loop updates sooner once fewer than UPDATES_AHEAD periods of driving remain."""
    loop = EnergyLoop(curve(), period_s=1000.0, min_period_s=100.0)
    speed = 10.0
    total_m = speed * 1000.0 * (UPDATES_AHEAD + 0.5)   # at t = 1000 fewer than UPDATES_AHEAD periods remain
    t = 0.0
    while t <= total_m / speed:
        d = speed * t
        loop.make_step(t, 50.0 * d, d, 50.0 * (total_m - d), total_m - d)
        t += 1.0
    times = [h["time_s"] for h in loop.history]
    left_s = total_m / speed - 1000.0   # at t = 1000: refine to the time left over UPDATES_AHEAD
    assert times[:2] == [0.0, 1000.0]
    assert times[2] == pytest.approx(1000.0 + left_s / UPDATES_AHEAD, abs=1.0)
    gaps = np.diff(times)
    assert gaps.min() >= 100.0 - 1.0 and (gaps[1:] < 1000.0).all()
    fixed = EnergyLoop(curve(), period_s=1000.0)  # default: the thesis's fixed period
    for t in range(0, 3001):
        d = speed * t
        fixed.make_step(float(t), 50.0 * d, d, 50.0 * (total_m - d), total_m - d)
    assert [h["time_s"] for h in fixed.history] == [0.0, 1000.0, 2000.0, 3000.0]


def test_a_trip_shorter_than_one_period_is_updated_from_its_start():
    """The first update knows no driven speed: the curve's speed at the chosen beta2 sets the time
    left, so an 850 s trip gets its next update after 850 s / UPDATES_AHEAD, not after 1000 s."""
    speeds = np.array([20.0, 18.0, 16.0, 15.0, 12.0])
    c = XiCurve(BETA2, XI, speed_mps=speeds)
    loop = EnergyLoop(c, period_s=1000.0, min_period_s=100.0)
    total_m = 17_000.0
    for t in range(0, 900):
        d = min(20.0 * t, total_m)
        loop.make_step(float(t), 80.0 * d, d, 80.0 * (total_m - d), total_m - d)
    times = [h["time_s"] for h in loop.history]
    assert times[0] == 0.0 and loop.history[0]["beta2"] == 0.0
    assert times[1] == pytest.approx(np.ceil(850.0 / UPDATES_AHEAD), abs=1.0)   # 17 km at 20 m/s: 850 s left
    assert len(times) >= 5 and np.diff(times).min() >= 100.0 - 1.0
    # a long trip keeps the thesis's period until its last UPDATES_AHEAD
    long = EnergyLoop(c, period_s=1000.0, min_period_s=100.0)
    for t in range(0, 5001, 10):
        d = 20.0 * t
        long.make_step(float(t), 80.0 * d, d, 80.0 * (400_000.0 - d), 400_000.0 - d)
    assert [h["time_s"] for h in long.history] == [0.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0]
    with pytest.raises(InputError, match="updates ahead"):
        EnergyLoop(c, updates_ahead=0.5)
