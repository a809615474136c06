"""The energy supervisor (docs/method.md §8) on stand-in trips: no plant, states made up."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from ecobench.control.energy_account import EnergyAccount
from ecobench.control.energy_loop import XiCurve
from ecobench.control.energy_supervisor import EnergySupervisor, SupervisorSettings
from ecobench.control.road_forecast import road_segments
from ecobench.control.style_estimator import StyleEstimator
from ecobench.params.schema import Controller


@dataclass
class State:
    """The plant state fields the supervisor reads."""

    time_s: float
    distance_m: float
    energy_drawn_ws: float
    soc: float
    energy_by_component_ws: dict = field(default_factory=lambda: {"battery": 0.0})
    temperatures_c: dict = field(default_factory=lambda: {"battery": 25.0, "inverter": 25.0})


def _supervisor(required_m: float, xi_curve_ws_per_m: float, controller: Controller | None = None) -> EnergySupervisor:
    beta2 = np.array([0.0, 1.0, 2.0, 5.0])
    curve = XiCurve(beta2, xi_curve_ws_per_m * np.array([1.0, 0.9, 0.85, 0.8]), profile="wltc-class-1",
                    speed_mps=np.array([10.0, 9.5, 9.0, 8.0]))
    settings = SupervisorSettings(profile="wltc-class-1", required_m=required_m, initial_soc=0.5,
                                  sample_time_s=1.0, road_forecast=True)
    account = EnergyAccount([0.0, 1.0], [40.0, 50.0], soc_ref=0.5, soc_min=0.0)
    roads = ["urban"] * 1000
    return EnergySupervisor(settings, style=StyleEstimator(window_s=100.0, road="urban"), driven_road=roads,
                            segments=road_segments(roads, 1.0), curve_source=lambda profile, grid=None, required=False: curve,
                            controller=controller or Controller(), account=account,
                            remaining_energy_ws=lambda: 50.0 * required_m, soc_min=0.0)


def test_an_update_before_the_first_style_window_takes_the_road_fallback_without_a_profile():
    """A 1.5 km trip: the loop's second update comes before the first 100 s style window ends, and
    the energy drawn is far from the curve's (the road fallback applies) while the style estimator
    has no profile yet; the supervisor goes on with the trip's profile."""
    sup = _supervisor(required_m=1500.0, xi_curve_ws_per_m=50.0)
    beta2 = []
    for t in range(0, 90):
        d = 10.0 * t
        beta2.append(sup.make_step(State(float(t), d, 90.0 * d, 0.5 - 1e-5 * t)))
    times = [h["time_s"] for h in sup.loop.history]
    assert len(times) >= 2 and times[1] < 100.0      # an update before the first window
    assert sup.style.road_fallback and sup.style.profile is None
    assert sup.profile == "wltc-class-1"
    assert all(np.isfinite(beta2))


@dataclass(frozen=True)
class Window:
    """A style window's estimate, as the supervisor reads it."""

    profile: str


def _style_swapping_trip(in_phase: bool) -> EnergySupervisor:
    """1 km at 90 Ws/m on a road whose curve says 50: every style window points to Manhattan, whose
    curve says 90 (it explains the finished stretches exactly)."""
    beta2 = np.array([0.0, 1.0, 2.0, 5.0])
    curves = {name: XiCurve(beta2, xi * np.array([1.0, 0.9, 0.85, 0.8]), profile=name,
                            speed_mps=np.array([10.0, 9.5, 9.0, 8.0]))
              for name, xi in (("wltc-class-1:urban", 50.0), ("manhattan:urban", 90.0))}
    sup = _supervisor(required_m=20_000.0, xi_curve_ws_per_m=50.0)
    sup.curve_source = lambda profile, grid=None, required=False: curves[profile]
    sup.forecast.in_phase = in_phase
    for t in range(0, 1200):
        d = 10.0 * t
        if t % 100 == 99:
            sup.observe_window(Window("manhattan:urban"))
        sup.make_step(State(float(t), d, 90.0 * d, 0.5 - 1e-6 * t))
    return sup


def test_style_windows_swap_a_road_curve_forecast_but_not_one_on_the_driven_cycles_pieces():
    """The style estimate takes another profile when its curves explain the energy measured better
    (docs/method.md §8), unless the forecast walks the driven cycle's own pieces (in phase)."""
    assert _style_swapping_trip(in_phase=False).profile == "manhattan:urban"
    assert _style_swapping_trip(in_phase=True).profile == "wltc-class-1"


def test_the_loop_plans_for_the_reserve_beyond_the_required_distance():
    """``energy_loop_reserve_pct``: the loop's required xi is the energy left over the required
    distance and the reserve (docs/method.md §8 "Reserve")."""
    first = {}
    for reserve in (0.0, 2.0):
        sup = _supervisor(required_m=10_000.0, xi_curve_ws_per_m=50.0,
                          controller=Controller(energy_loop_reserve_pct=reserve))
        sup.make_step(State(0.0, 0.0, 0.0, 0.5))
        first[reserve] = sup.loop.history[0]["xi_required"]
    assert first[0.0] == 50.0
    assert first[2.0] == pytest.approx(50.0 / 1.02, rel=1e-12)
