"""The xi(beta2) estimate of the energy loop: noisy open-loop passes, their seeds, the anchoring."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ecobench.params.presets import load_preset
from ecobench.data.cycles import load_profile
from ecobench.sim import xi_curves
from ecobench.sim.open_loop import open_loop_run
from test_trip import SpeedController


@pytest.fixture
def pset():
    return load_preset("forest-litio")


@pytest.fixture
def hop(tmp_path):
    """A 200 s cycle: up to 9 m/s, cruise, stop."""
    t = np.arange(0.0, 201.0)
    v = np.clip(np.minimum(t, 200.0 - t) * 0.3, 0.0, 9.0)
    path = tmp_path / "hop.csv"
    pd.DataFrame({"time_s": t, "speed_mps": v}).to_csv(path, index=False)
    return str(path)


def with_noise_s(pset, seconds: float):
    return pset.model_copy(update={"controller": pset.controller.model_copy(update={"xi_estimate_noise_s": seconds})})


def test_estimate_seeds_cover_the_noisy_driving_asked_for(pset, hop):
    cycle = load_profile(hop)
    seeds = xi_curves.estimate_seeds(with_noise_s(pset, 1000.0), cycle)
    assert len(seeds) == 5 == len(set(seeds))                 # 1000 s of a 200 s cycle
    assert min(seeds) >= 1 << 40                              # far from the seeds trips use
    assert xi_curves.estimate_seeds(pset, cycle, noise=False) == (None,)
    assert xi_curves.estimate_seeds(with_noise_s(pset, 0.0), cycle) == (None,)


def test_a_noisy_pass_is_seeded(pset, hop):
    run = lambda seed: open_loop_run(pset, hop, 1.0, controller_factory=SpeedController, noise_seed=seed)  # noqa: E731
    a, b, c = run(7), run(7), run(8)
    clean = open_loop_run(pset, hop, 1.0, controller_factory=SpeedController)
    assert a.energy_ws == b.energy_ws and a.distance_m == b.distance_m
    assert a.energy_ws != c.energy_ws and a.energy_ws != clean.energy_ws


def test_noisy_curve_is_anchored_at_the_noise_free_beta2_min(pset, hop):
    grid = (0.0, 2.0, 5.0)
    p = with_noise_s(pset, 1000.0)
    clean = xi_curves.xi_curve(p, hop, grid, controller_factory=SpeedController, noise=False)
    noisy = xi_curves.xi_curve(p, hop, grid, controller_factory=SpeedController)
    assert noisy.xi_ws_per_m[0] == clean.xi_ws_per_m[0]
    assert not np.array_equal(noisy.xi_ws_per_m[1:], clean.xi_ws_per_m[1:])
    # the ratio to the first point is the noisy passes' own (common random numbers)
    seeds = xi_curves.estimate_seeds(p, load_profile(hop))
    runs = {b: [open_loop_run(p, hop, b, initial_soc=0.6, controller_factory=SpeedController, noise_seed=s)
                for s in seeds] for b in (0.0, 5.0)}
    xi = {b: sum(r.energy_ws for r in rs) / sum(r.distance_m for r in rs) for b, rs in runs.items()}
    assert noisy.xi_ws_per_m[2] == pytest.approx(clean.xi_ws_per_m[0] * xi[5.0] / xi[0.0], rel=1e-12)
    assert noisy.speed_mps is not None and np.all(noisy.speed_mps > 0)


def test_a_grid_without_beta2_min_is_anchored_there_too(pset, hop):
    """A fixed-beta2 trip asks for a one-point curve; its level still comes from beta2_min."""
    p = with_noise_s(pset, 600.0)
    full = xi_curves.xi_curve(p, hop, (0.0, 2.0), controller_factory=SpeedController)
    single = xi_curves.xi_curve(p, hop, (2.0,), controller_factory=SpeedController)
    assert single.xi_ws_per_m[0] == pytest.approx(full.xi_ws_per_m[1], rel=1e-12)


# -- the SoC table (ecobench/sim/xi_table.py) ------------------------------------------------------

from ecobench.sim import xi_table  # noqa: E402
from ecobench.sim.open_loop import reference_period  # noqa: E402


def test_a_held_soc_pass_does_not_move_the_soc(pset):
    from ecobench.sim.plant import Plant

    plant = Plant(xi_table.held_soc_params(pset), initial_soc=0.05)
    for _ in range(300):
        plant.make_step(150.0, 1.0)
    assert plant.state.soc == pytest.approx(0.05, abs=1e-6) and plant.state.energy_drawn_ws > 1e5
    assert plant.limited_s > 0     # the pack's power limit of a 5 % SoC is still there


def test_a_held_temperature_pass_does_not_heat(pset):
    from ecobench.sim.plant import Plant

    plant = Plant(xi_table.held_soc_params(xi_table.held_temperature_params(pset, (31.0, 57.0))), initial_soc=0.3)
    for _ in range(300):
        plant.make_step(200.0, 1.0)
    assert plant.state.temperatures_c == {"battery": 31.0, "inverter": 57.0}
    heated = Plant(pset, initial_soc=0.3)
    for _ in range(300):
        heated.make_step(200.0, 1.0)
    assert heated.state.temperatures_c["battery"] > 26.0     # the preset's networks do heat


def test_pieces_partition_the_cycle_by_road():
    from ecobench.data.cycles import load_cycle

    cycle = load_cycle("wltc-class-1")
    pieces = xi_table.cycle_pieces(cycle, 1.0)
    assert pieces[0].start == 0 and pieces[-1].end == len(reference_period(cycle, 1.0))
    assert all(a.end == b.start for a, b in zip(pieces, pieces[1:]))
    assert max(p.end - p.start for p in pieces) <= xi_table.PIECE_S
    roads = cycle.road_at(np.array([p.start for p in pieces], dtype=float))
    assert [p.road for p in pieces] == list(roads)
    assert [p.road for p in pieces if p.start in (0, 589, 1022)] == ["urban", "rural", "urban"]


def test_piece_sums_add_up_to_the_pass(pset, hop):
    grid, socs = (0.0, 2.0), (0.05, 0.3)
    tables = xi_table.cycle_tables(pset, hop, grid, socs, controller_factory=SpeedController, noise=False)
    whole = tables.road_table("urban")
    held = xi_table.held_soc_params(pset)
    for j, b in enumerate(grid):
        for i, soc in enumerate(socs):
            run = open_loop_run(held, hop, b, initial_soc=soc, controller_factory=SpeedController)
            assert whole.power_w[j, i] * 200.0 == pytest.approx(run.energy_ws, rel=1e-12)
            assert whole.speed_mps[j, i] * 200.0 == pytest.approx(run.distance_m, rel=1e-12)
            assert sum(t.power_w[j, i] for t in tables.tables.values()) * 50.0 == pytest.approx(run.energy_ws, rel=1e-12)
    # a low SoC costs more per metre (the pack's losses go as 1 / OCV^2)
    assert whole.power_w[0, 0] > whole.power_w[0, 1]


def test_soc_points_reach_the_trip_start(pset):
    assert xi_table.soc_points(pset, 1.0)[-1] == 1.0
    assert xi_table.soc_points(pset, 0.085) == (0.01, 0.0167, 0.0333, 0.05, 0.075, 0.1)
    assert xi_table.soc_points(pset, 0.5) == (0.01, 0.0167, 0.0333, 0.05, 0.075, 0.1, 0.2, 0.3, 0.4, 0.5)
    assert xi_table.soc_points(pset, 0.01) == (0.01,)


def test_the_energy_account_goes_only_with_the_one_curve_estimate():
    from ecobench.errors import InputError
    from ecobench.sim.trip import TripConfig, check_config

    with pytest.raises(InputError, match="energy_account goes with xi_table=False"):
        check_config(TripConfig(energy_account=True))
    check_config(TripConfig(energy_account=True, xi_table=False))


# -- the temperatures: corners of the table and the walk's networks ---------------------------------

@pytest.fixture
def cruise(tmp_path):
    """A 300 s cycle: up to 25 m/s in 50 s, cruise, stop (a highway stretch that heats the pack)."""
    t = np.arange(0.0, 301.0)
    v = np.clip(np.minimum(t, 300.0 - t) * 0.5, 0.0, 25.0)
    path = tmp_path / "cruise.csv"
    pd.DataFrame({"time_s": t, "speed_mps": v}).to_csv(path, index=False)
    return str(path)


def test_pack_heat_steps_as_the_thermal_network(pset):
    """Known truth: the walk's Foster stepping is the plant's network (ecobench/models/thermal.py)."""
    from ecobench.models.thermal import ThermalNetwork

    heat = xi_table.pack_heat(pset, (25.0, 25.0))
    state = heat.start((25.0, 25.0))
    nets = [ThermalNetwork.from_section(pset.thermal[name]) for name in ("battery", "inverter")]
    rng = np.random.default_rng(3)
    for _ in range(20):
        pb, pi, dt = rng.uniform(0, 3000), rng.uniform(0, 200), rng.uniform(1, 120)
        state = heat.step(state, pb, pi, dt)
        expected = (nets[0].step(pb, dt), nets[1].step(pi, dt))
        assert heat.temperatures(state) == pytest.approx(expected, rel=1e-12)
    assert heat.weights(heat.start((25.0, 25.0))) == (0, 0.0, 0.0)
    assert heat.weights(heat.start((37.5, 100.0))) == pytest.approx((1, 0.5, 1.0))   # corners 25 / 35 / 40 C
    assert heat.weights(heat.start((60.0, 120.0))) == pytest.approx((1, 1.0, 1.0))


def test_the_corners_mix_to_the_pass_held_between_them(pset, cruise):
    """Known truth: a pass held at (35 C, 60 C), against the table's corners mixed linearly in the
    resistance there."""
    from ecobench.control.road_forecast import RoadForecast, road_segments

    temps = (25.0, 25.0)
    tables = xi_table.cycle_tables(pset, cruise, (0.0,), (0.2,), controller_factory=SpeedController, noise=False,
                                   temps_c=temps)
    fc = RoadForecast({"urban": tables.road_table("urban")}, road_segments(["urban"] * 300, 1.0),
                      heat=xi_table.pack_heat(pset, temps))
    between = xi_table.held_soc_params(xi_table.held_temperature_params(pset, (35.0, 60.0)))
    run = open_loop_run(between, cruise, 0.0, initial_soc=0.2, controller_factory=SpeedController)
    assert fc.energy_over(0.0, 300.0, 0.0, soc=0.2, temps_c=(35.0, 60.0)) == pytest.approx(run.energy_ws, rel=0.003)
    # per metre: near the pack's power limit the warmer pack also drives further
    mixed = fc.energy_ws({"urban": run.distance_m}, 0.0, soc=0.2, temps_c=(35.0, 60.0))["urban"]
    base = fc.energy_ws({"urban": run.distance_m}, 0.0, soc=0.2)["urban"]
    assert mixed == pytest.approx(run.energy_ws, rel=0.003)
    assert abs(base / run.energy_ws - 1) > 0.03         # the temperatures do matter here


def test_estimate_follows_the_temperatures_to_the_noise_free_closed_loop(pset, cruise):
    """Known truth: the expected autonomy at a fixed beta2 is the distance the noise-free closed loop
    covers before the energy runs out, with the pack warming on the way (the test's speed follower
    standing in for the NMPC)."""
    from dataclasses import replace

    from ecobench.sim.trip import TripConfig, run_trip

    config = TripConfig(cycle=cruise, initial_soc=0.3, noise=False, beta2_grid=(0.0,), beta2=0.0,
                        run_to_empty=True, distance_km=100.0)
    trip = run_trip(pset, config, controller_factory=SpeedController)
    s = trip.summary()
    assert s["temperatures_c"]["battery_max"] > 35.0
    assert s["expected_autonomy_km"] == pytest.approx(s["obtained_km"], rel=0.005)
    cold = run_trip(pset, replace(config, distance_km=1.0, max_time_s=2.0), controller_factory=SpeedController)
    assert cold.summary()["expected_autonomy_km"] == s["expected_autonomy_km"]


@pytest.mark.slow
def test_estimate_is_the_noise_free_closed_loop_distance_with_the_nmpc(pset):
    """Known truth with the NMPC: HWFET from 30 % SoC, the trip of the issue that was 20 % short
    with one curve made at one SoC; the estimate at beta2 0 and 5 against the noise-free closed
    loop at that beta2 run until the energy runs out, within 1 % (beta2 = 0 measured -0.31 % with
    the battery's top corner at 40 C, -1.15 % with it at 45 C; benchmarks/RESULTS.md "The estimate
    against the noise-free closed loop")."""
    from dataclasses import replace

    from ecobench.sim.trip import TripConfig, estimated_distance_km, run_trip

    config = TripConfig(cycle="hwfet", initial_soc=0.3, noise=False, beta2_grid=(0.0, 5.0))
    for beta2, rel in ((0.0, 0.01), (5.0, 0.01)):
        estimate = estimated_distance_km(pset, config, beta2)
        trip = run_trip(pset, replace(config, beta2=beta2, run_to_empty=True, distance_km=2 * estimate,
                                      estimate_autonomy=False)).summary()
        assert estimate == pytest.approx(trip["obtained_km"], rel=rel), (beta2, estimate, trip["obtained_km"])


# -- one set of corners for a run of trips, built once ------------------------------------------------

def test_one_corner_set_serves_every_start_of_the_span():
    """Starts on both sides of a knot (the 25 C one) take one corner set, whose battery knots reach
    each start's rise and whose base knots are at or below every start."""
    span = ((20.0, 20.0), (30.0, 30.0))
    starts = [(t, t) for t in np.linspace(20.0, 30.0, 21)]
    sets = {xi_table.heat_corners(t, span) for t in starts}
    assert len(sets) == 1
    corners = sets.pop()
    battery = [c[0] for c in corners[:-1]]
    assert battery[0] <= 20.0 and battery[-1] >= 30.0 + xi_table.BATTERY_RISE_K
    assert all(c[1] <= 20.0 for c in corners[:-1]) and corners[-1][1] > 90.0 - 1e-9
    # without the span, the two sides of 25 C need other sets (and a start above 25.5 C one more knot)
    assert len({xi_table.heat_corners(t) for t in starts}) == 3
    # a start outside the span still gets corners around itself
    assert xi_table.heat_corners((41.0, 41.0), span)[-2][0] >= 61.0


def test_a_battery_corner_above_its_tables_is_the_top_corner_again(pset, cruise):
    """Known truth: the battery's temperature tables end at 40 C, so passes held at 40, 45 and 55 C
    are the same pass, and the table's corners end with one at 40 C."""
    runs = [open_loop_run(xi_table.held_soc_params(xi_table.held_temperature_params(pset, (t, 25.0))), cruise, 0.0,
                          initial_soc=0.05, controller_factory=SpeedController) for t in (40.0, 45.0, 55.0, 35.0)]
    assert len({(r.energy_ws, r.distance_m) for r in runs[:3]}) == 1
    assert runs[3].energy_ws != runs[0].energy_ws            # below the tables' end the temperature matters
    assert xi_table.pack_heat(pset, (27.0, 27.0)).battery_corners_c == (25.0, 35.0, 40.0)
    assert xi_table.pack_heat(pset, (41.0, 41.0)).battery_corners_c == (35.0, 40.0)
    assert xi_table.heat_corners((27.0, 27.0)) == ((25.0, 25.0), (35.0, 25.0), (45.0, 25.0), (55.0, 25.0), (25.0, 100.0))
    # a parameter set without battery temperature tables: one battery corner
    flat = pset.model_copy(update={"battery": pset.battery.model_copy(update={"resistance_factor_table": None,
                                                                              "capacity_factor_table": None})})
    assert xi_table.pack_heat(flat, (27.0, 27.0)).battery_corners_c == (25.0,)


def test_start_span_of_an_ambient_range(pset):
    lo, hi = xi_table.start_span(pset, (20.0, 30.0))
    assert lo == xi_table.start_temperatures(pset, 20.0) and hi == xi_table.start_temperatures(pset, 30.0)
    assert xi_table.current_span() is None
    with xi_table.corner_span((lo, hi)):
        assert xi_table.current_span() == (lo, hi)
        with xi_table.corner_span(None):
            assert xi_table.current_span() is None
    assert xi_table.current_span() is None


def test_estimate_with_the_run_corners_is_the_noise_free_closed_loop(pset, cruise):
    """Known truth as above, the trip starting at 28 C with the corners of a 23-33 C run of trips
    (the inverter's base knot 15 C below its start, its correction mixed from there). Measured
    +0.73 % (+0.53 % with the trip's own corners, near the pack's power limit all along), held to
    the estimate's 1 % (benchmarks/RESULTS.md "The estimate against the noise-free closed loop")."""
    from ecobench.sim.trip import TripConfig, run_trip

    config = TripConfig(cycle=cruise, initial_soc=0.3, noise=False, beta2_grid=(0.0,), beta2=0.0,
                        run_to_empty=True, distance_km=100.0, ambient_c=28.0)
    span = xi_table.start_span(pset, (23.0, 33.0))
    with xi_table.corner_span(span):
        s = run_trip(pset, config, controller_factory=SpeedController).summary()
    own = run_trip(pset, config, controller_factory=SpeedController).summary()
    assert s["obtained_km"] == own["obtained_km"]          # the corners change the estimate only
    assert s["expected_autonomy_km"] != own["expected_autonomy_km"]
    assert s["expected_autonomy_km"] == pytest.approx(s["obtained_km"], rel=0.01)


def test_table_jobs_leave_the_trip_nothing_to_compute(pset, hop, tmp_path, monkeypatch):
    """The jobs of a trip's tables, built one by one, are every pass and curve the trip then reads:
    its tables are made without one open-loop run."""
    from ecobench.sim import xi_curves as xc
    from ecobench.sim.trip import TripConfig, estimated_distance_km

    monkeypatch.setattr(xc, "cache_dir", lambda: tmp_path / "xi")
    monkeypatch.setattr(xi_table, "cache_dir", lambda: tmp_path / "xi")
    p = with_noise_s(pset, 200.0)
    config = TripConfig(cycle=hop, initial_soc=0.02, beta2_grid=(0.0, 2.0), ambient_c=27.0)
    span = xi_table.start_span(p, (22.0, 32.0))
    args = xi_table.trip_tables_args(p, config, p.battery.soc_min, 1.0, None, span)
    jobs = xi_table.table_jobs(p, hop, **args)
    corners = xi_table.heat_corners(args["temps_c"], span, xi_table.battery_table_top(p))
    assert len(corners) == 5            # battery 15 / 25 / 35 / 40 C (the tables end at 40 C), the inverter hot
    assert sum(j.kind == "pass" for j in jobs) == len(corners) * 2 * len(args["socs"])
    assert {j.noise for j in jobs if j.kind == "curve"} == {True, False}
    for job in jobs:
        xi_table.build_table_job(p, job)
    assert xi_table.table_jobs(p, hop, **args) == []           # all on disk now
    xi_table.clear_cache()
    xc.clear_cache()

    def no_run(*a, **k):
        raise AssertionError("an open-loop run after the jobs")

    monkeypatch.setattr(xi_table, "open_loop_run", no_run)
    monkeypatch.setattr(xc, "open_loop_run", no_run)
    with xi_table.corner_span(span):
        assert estimated_distance_km(p, config, 2.0) > 0


@pytest.mark.slow
def test_estimate_of_a_trip_warming_the_cells_past_the_tables_end(pset):
    """Known truth with the NMPC at a high SoC: WLTC class 3a from 60 % SoC at beta2 = 2, the cells
    warming past 40 C, where the battery's temperature tables end. Measured -0.39 % with the top
    corner at 40 C, -1.01 % with it at 45 C (benchmarks/RESULTS.md "The estimate against the
    noise-free closed loop", SoC 0.6 and 1.0)."""
    from dataclasses import replace

    from ecobench.sim.trip import TripConfig, estimated_distance_km, run_trip

    config = TripConfig(cycle="wltc-class-3a", initial_soc=0.6, noise=False, beta2_grid=(2.0,))
    estimate = estimated_distance_km(pset, config, 2.0)
    trip = run_trip(pset, replace(config, beta2=2.0, run_to_empty=True, distance_km=2 * estimate,
                                  estimate_autonomy=False)).summary()
    assert trip["temperatures_c"]["battery_max"] > 40.0
    assert estimate == pytest.approx(trip["obtained_km"], rel=0.01), (estimate, trip["obtained_km"])
