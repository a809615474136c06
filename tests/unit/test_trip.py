"""Closed-loop trip (docs/method.md §8): protocol, determinism, energy loop, bad input.

Most tests drive with :class:`SpeedController`, a feed-forward speed follower that lives here
only (it slows down as beta2 rises, so the energy loop has a lever); one test runs the NMPC.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from ecobench.data.cycles import load_cycle
from ecobench.errors import InputError
from ecobench.jsonable import jsonable
from ecobench.models.vehicle import wheel_torque_for_nm
from ecobench.params.presets import load_preset
from ecobench.sim.trip import SUMMARY_COLUMNS, TRACE_COLUMNS, TripConfig, check_reference_feasible, run_trip, without_timing


class SpeedController:
    """Test-only stand-in for the NMPC: torque to reach the (beta2-lowered) next reference speed."""

    horizon_steps = 10
    sample_time_s = 1.0

    def __init__(self, params, slowdown: float = 0.06) -> None:
        self.vh = params.vehicle
        self.slowdown = slowdown

    def make_step(self, state, speed_ref, beta2, grade_pct=0.0):
        v = float(state[1])
        target = float(speed_ref[0]) / (1.0 + self.slowdown * beta2)
        grade = float(np.atleast_1d(grade_pct)[0])
        torque = float(wheel_torque_for_nm(v, target - v, grade, self.vh))
        torque = min(max(torque, self.vh.torque_min_nm), self.vh.torque_max_nm)
        return SimpleNamespace(torque_nm=torque, solve_time_s=0.0, success=True, fallback=False)


@pytest.fixture
def pset():
    return load_preset("forest-litio")


def trip(pset, **kw):
    cfg = TripConfig(**({"initial_soc": 0.05, "distance_km": 10.0} | kw))
    return run_trip(pset, cfg, controller_factory=SpeedController)


def test_trip_runs_until_the_energy_runs_out(pset):
    r = trip(pset, beta2=0.0, distance_km=11.0, run_to_empty=True)
    s = r.summary()
    assert list(r.trace.columns) == TRACE_COLUMNS
    assert not s["autonomy_extrapolated"]
    assert r.trace["soc"].iloc[-1] <= pset.battery.soc_min + 1e-9
    assert s["obtained_km"] <= r.trace["distance_m"].iloc[-1] / 1000 + 1e-9
    assert s["obtained_km"] > r.trace["distance_m"].iloc[-2] / 1000
    assert s["distance_error_pct"] == pytest.approx(100 * (s["obtained_km"] - 11.0) / 11.0)
    assert s["completed"] == (abs(s["distance_error_pct"]) <= 1.5)
    assert abs(s["energy"]["balance_error_pct"]) < 0.1
    assert s["energy"]["regen_battery_wh"] < s["energy"]["regen_wheel_wh"]
    json.dumps(jsonable(s), allow_nan=False)


def test_a_trip_asking_too_much_is_short_with_the_shortfall(pset):
    s = trip(pset, beta2=0.0, distance_km=20.0).summary()
    assert s["outcome"] == "short" and not s["completed"]
    assert s["shortfall_km"] == pytest.approx(20.0 - s["obtained_km"])
    assert s["shortfall_km"] > 5


def test_a_surplus_is_stopped_early_and_extrapolated(pset):
    s = trip(pset, beta2=0.0, distance_km=3.0).summary()
    assert s["outcome"] == "surplus" and s["autonomy_extrapolated"]
    assert s["obtained_km"] > 3.0 * 1.03
    assert any("extrapolated" in n for n in s["notes"])


def test_the_same_seed_gives_an_identical_trace(pset):
    a = trip(pset, beta2=1.0, seed=5).trace
    b = trip(pset, beta2=1.0, seed=5).trace
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    c = trip(pset, beta2=1.0, seed=6).trace
    assert not np.array_equal(a["torque_nm"].to_numpy()[:500], c["torque_nm"].to_numpy()[:500])


def test_noise_is_bounded_as_specified(pset):
    r = trip(pset, beta2=0.0, seed=3)
    tr = r.trace
    sensor = tr["speed_measured_mps"] - tr["speed_mps"].shift(1, fill_value=0.0)
    assert sensor.abs().max() <= 0.05 * pset.vehicle.speed_max_mps + 1e-9
    assert sensor.abs().max() > 0.2


@pytest.mark.slow
def test_energy_loop_lands_the_trip_on_the_required_distance(pset):
    """SoC 30 % (~13 energy-loop updates): the loop trades speed for energy to end within 1.5 %."""
    lo = trip(pset, beta2=0.0, initial_soc=0.3, distance_km=40.0, run_to_empty=True).summary()["obtained_km"]
    hi = trip(pset, beta2=5.0, initial_soc=0.3, distance_km=40.0, run_to_empty=True).summary()["obtained_km"]
    assert hi > lo * 1.2
    s = trip(pset, initial_soc=0.3, distance_km=lo + 0.4 * (hi - lo)).summary()
    assert s["beta2_mode"] == "energy loop"
    assert len(s["energy_loop_history"]) >= 10
    assert abs(s["distance_error_pct"]) <= 1.5, s["distance_error_pct"]
    assert 0.5 < s["beta2_mean"] < 4.5
    assert {"wltc-class-1:urban", "wltc-class-1:rural"} <= set(s["xi_curves"])   # one curve per road ahead
    assert all(np.all(np.diff(c["xi_ws_per_m"]) <= 0) for c in s["xi_curves"].values())
    factors = [f for c in s["xi_curve_calibration"] for f in c["factor"].values()]
    assert factors and all(0.5 < f < 2 for f in factors)


def test_driven_cycle_and_style_estimates(pset):
    s = trip(pset, driven_cycle="wltc-class-2:urban", initial_soc=0.05).summary()
    assert s["driven_cycle"] == "wltc-class-2:urban"
    assert sum(s["style_counts"].values()) == len(s["style_estimates"]) > 5
    assert {e["style"] for e in s["style_estimates"]} <= {"relaxed", "normal", "dynamic"}


def _profiles_used(summary: dict) -> set[str]:
    return {h["profile"] for h in summary["energy_loop_history"]}


@pytest.mark.slow
def test_style_profile_taken_only_when_it_explains_the_energy_better(pset, tmp_path):
    """A half-speed WLTC (a scaled test bench) reads as 'relaxed' in every window; the relaxed
    profile's full-size curves predict far more energy than is drawn, so the trip keeps its own
    cycle. A rider expected on that slow cycle who drives the full-size one ('normal' windows)
    does get the normal profile's curves: they explain the energy drawn."""
    wltc = load_cycle("wltc-class-1")
    slow = tmp_path / "wltc-half.csv"
    pd.DataFrame({"time_s": wltc.time_s, "speed_mps": 0.5 * wltc.speed_mps}).to_csv(slow, index=False)
    bench = trip(pset, cycle=str(slow), initial_soc=0.08, distance_km=30.0).summary()
    assert bench["style_counts"].get("relaxed", 0) > 0.8 * sum(bench["style_counts"].values())
    assert _profiles_used(bench) == {str(slow)}
    rider = trip(pset, cycle=str(slow), driven_cycle="wltc-class-1", initial_soc=0.08, distance_km=20.0).summary()
    assert any(p.startswith("wltc-class-1") for p in _profiles_used(rider)), _profiles_used(rider)


def test_route_shorter_than_the_trip_is_repeated_and_said(pset, tmp_path):
    route = tmp_path / "hill.csv"
    route.write_text("distance_m,grade_pct\n0,0\n500,3\n1000,-3\n1500,0\n")
    s = trip(pset, beta2=0.0, route=str(route)).summary()
    assert any("repeated" in n for n in s["notes"])
    assert s["route"] == "hill"


def test_nmpc_tracks_a_feasible_cycle_with_beta2_zero(pset):
    cfg = TripConfig(initial_soc=0.5, distance_km=50.0, beta2=0.0, noise=False, max_time_s=400.0,
                     estimate_autonomy=False)
    r = run_trip(pset, cfg)
    tr = r.trace
    rms = float(np.sqrt(np.mean((tr["speed_mps"] - tr["speed_ref_mps"]) ** 2)))
    assert rms < 0.3, rms
    assert r.summary()["nmpc"]["steps"] == len(tr)
    assert without_timing(r.summary())["nmpc"].keys() == {"steps", "failures", "fallbacks"}


# -- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize(("change", "message"), [
    ({"initial_soc": 0.0}, "must be in \\(0, 1\\]"),
    ({"initial_soc": 1.5}, "must be in \\(0, 1\\]"),
    ({"distance_km": 0.0}, "must be > 0"),
    ({"distance_km": -3.0}, "must be > 0"),
    ({"beta2": -1.0}, "beta2"),
    ({"cycle": "wltc-class-9"}, "known cycles: .*wltc-class-1"),
    ({"route": "nowhere-road"}, "known routes"),
])
def test_bad_settings_are_refused(pset, change, message):
    with pytest.raises(InputError, match=message):
        trip(pset, **change)


def test_reference_above_the_top_speed_is_refused():
    bench = load_preset("test-bench")
    from ecobench.data.cycles import load_cycle

    with pytest.raises(InputError, match=r"at t = \d+ s, above the vehicle's top speed"):
        check_reference_feasible(bench, load_cycle("wltc-class-1"))


def test_reference_above_the_torque_limit_is_refused(pset, tmp_path):
    cycle = tmp_path / "launch.csv"
    cycle.write_text("time_s,speed_mps\n0,0\n1,0\n2,4\n3,8\n4,8\n")
    with pytest.raises(InputError, match=r"needs \d+\.\d Nm at t = 1 s .* torque limit allows 280\.0 Nm"):
        trip(pset, cycle=str(cycle))


# -- Table 4.10 grid (NMPC, energy loop, noise): slow ------------------------------------------

#: the thesis's grid (Table 4.10, docs/method.md §8): initial SoC x beta2 region (max 5, middle 2, min 0)
TABLE_4_10_SOC = (1.00, 0.50, 0.20)
TABLE_4_10_BETA2 = (5.0, 2.0, 0.0)
#: the max row asks for 90 % of the estimator's best autonomy, as the thesis does (160 of 177 km)
TABLE_4_10_MAX_FRACTION = 0.9


@pytest.mark.slow
def test_table_4_10_grid(pset):
    """Required distance = the estimator's autonomy for each beta2 region (the trip's own estimate,
    ``estimated_distance_km``; the max row 90 % of it); every trip asks for at most 90 % of the
    autonomy at the largest beta2 and ends within 1.5 % of it. Asking for more is reported short.

    The nine trips (47-343 km) run under the docs/method.md §8 disturbances, one seed each (seed set 0 of
    ``benchmarks/bench_energy_loop.py``). Over its six seed sets all 54 trips ended within 1.5 %
    (worst -1.47 %); the 20 % SoC row alone over 24 seed sets, 67 of 72 (benchmarks/RESULTS.md, energy loop): the criterion holds for the grid, not for every noise realisation.
    """
    from ecobench.sim.trip import estimated_distance_km

    rows = []
    for i, soc in enumerate(TABLE_4_10_SOC):
        best_km = estimated_distance_km(pset, TripConfig(initial_soc=soc), pset.controller.beta2_max)
        for j, b in enumerate(TABLE_4_10_BETA2):
            fraction = TABLE_4_10_MAX_FRACTION if j == 0 else 1.0
            required_km = estimated_distance_km(pset, TripConfig(initial_soc=soc), b, fraction)
            s = run_trip(pset, TripConfig(initial_soc=soc, distance_km=required_km, seed=10 * i + j)).summary()
            rows.append((soc, b, required_km, best_km, s["obtained_km"], s["distance_error_pct"], s["outcome"]))
    table = "\n".join(f"SoC {r[0]:.0%} beta2 {r[1]:g}: required {r[2]:.2f} km (best {r[3]:.2f}), obtained {r[4]:.2f} km, "
                      f"{r[5]:+.2f} % {r[6]}" for r in rows)
    print("\n" + table)
    # the criterion needs a controller whose largest beta2 buys > 11 % of range over beta2 = 0
    # (the thesis's buys ~20-30 %); otherwise the grid's rows would ask for the same distance
    assert all(r[2] <= 0.9 * r[3] * (1 + 1e-9) for r in rows), table
    assert all(r[3] > 1.25 * r[2] for r in rows if r[1] == 0.0), table
    for r in rows:
        assert abs(r[5]) <= 1.5, table
    # a trip asking for 15 % more than the best the controller can do is reported short
    soc = TABLE_4_10_SOC[-1]
    best_km = estimated_distance_km(pset, TripConfig(initial_soc=soc), pset.controller.beta2_max)
    s = run_trip(pset, TripConfig(initial_soc=soc, distance_km=1.15 * best_km, seed=99)).summary()
    assert not s["completed"] and s["outcome"] == "short"
    assert s["shortfall_km"] == pytest.approx(1.15 * best_km - s["obtained_km"])
    assert s["shortfall_km"] > 0.05 * best_km


@pytest.mark.slow
def test_open_loop_xi_never_rises_with_beta2(pset):
    """Raising beta2 never raises xi in open loop (Fig. 4.10, Table 5.5), and it buys energy."""
    from ecobench.sim.open_loop import open_loop_run
    from ecobench.sim.xi_curves import default_beta2_grid

    grid = default_beta2_grid(pset)
    xi = [open_loop_run(pset, "wltc-class-1:urban", b, initial_soc=0.5).xi_ws_per_m for b in grid]
    text = ", ".join(f"beta2 {b:g}: {x:.2f} Ws/m" for b, x in zip(grid, xi))
    assert all(later <= earlier * 1.005 for earlier, later in zip(xi, xi[1:])), text
    assert xi[-1] < 0.95 * xi[0], text


@pytest.mark.slow
def test_controller_and_estimate_use_the_model_parameters(pset):
    """The plant runs the truth; the controller and xi(beta2) see the nominal model."""
    heavy = pset.model_copy(update={"vehicle": pset.vehicle.model_copy(update={"mass_kg": 250.0})})
    seen = []

    def factory(p):
        seen.append(p.vehicle.mass_kg)
        return SpeedController(p)

    cfg = TripConfig(initial_soc=0.05, distance_km=10.0)
    truth = run_trip(heavy, cfg, controller_factory=factory, model_params=pset).summary()
    assert set(seen) == {150.0}
    nominal = run_trip(pset, cfg, controller_factory=SpeedController).summary()
    assert truth["xi_curves"] == nominal["xi_curves"] and "wltc-class-1:rural" in truth["xi_curves"]
    assert truth["xi_ws_per_m"] > nominal["xi_ws_per_m"]


@pytest.mark.slow
def test_xi_curve_cache_on_disk_is_bit_identical(pset, tmp_path, monkeypatch):
    """A curve read back from the disk cache equals the computed one exactly; a damaged file is recomputed."""
    from ecobench.sim import xi_curves

    monkeypatch.setenv("ECOBENCH_CACHE_DIR", str(tmp_path / "cache"))
    cycle = tmp_path / "hop.csv"
    t = np.arange(0.0, 121.0)
    v = np.clip(np.minimum(t, 120.0 - t) * 0.4, 0.0, 9.0)
    pd.DataFrame({"time_s": t, "speed_mps": v}).to_csv(cycle, index=False)
    grid = (0.0, 2.0)
    xi_curves.clear_cache()
    first = xi_curves.xi_curve(pset, str(cycle), grid, initial_soc=0.5)
    files = list((tmp_path / "cache" / "xi").glob("*.json"))
    assert len(files) == 1
    xi_curves.clear_cache()
    again = xi_curves.xi_curve(pset, str(cycle), grid, initial_soc=0.5)
    assert again.xi_ws_per_m.tobytes() == first.xi_ws_per_m.tobytes()
    files[0].write_text("{not json")
    xi_curves.clear_cache()
    fixed = xi_curves.xi_curve(pset, str(cycle), grid, initial_soc=0.5)
    assert fixed.xi_ws_per_m.tobytes() == first.xi_ws_per_m.tobytes()
    monkeypatch.setenv("ECOBENCH_XI_CACHE", "0")
    assert xi_curves.cache_dir() is None


@pytest.mark.slow
def test_calibration_compares_whole_road_stretches_with_the_curves(pset):
    """The curves are averages over whole parts of the cycle and an update falls anywhere in a
    part. Measured over whole road stretches, a noise-free trip's calibration factors move
    smoothly once every road has a finished stretch (cut at the updates, the costly start of
    WLTC class 1's rural part read as a 4-5 % overspend for one period, then vanished)."""
    s = trip(pset, initial_soc=0.2, distance_km=60.0, noise=False).summary()
    cal = s["xi_curve_calibration"]
    settled = [c["factor"] for c in cal if c["time_s"] >= 2000.0]   # a rural stretch has ended by then
    assert len(settled) >= 8
    jumps = [abs(b[r] - a[r]) for a, b in zip(settled, settled[1:]) for r in ("urban", "rural")]
    assert max(jumps) < 0.005, cal
    assert all(abs(f - 1.0) < 0.02 for c in settled for f in c.values()), cal

@pytest.mark.slow
def test_without_the_road_forecast_one_profile_curve_serves_every_road(pset):
    """``road_forecast=False`` is the thesis's loop: one xi(beta2) of the estimated profile."""
    s = trip(pset, initial_soc=0.1, distance_km=20.0, road_forecast=False).summary()
    assert set(s["xi_curves"]) == {"wltc-class-1"}
    assert s["beta2_mode"] == "energy loop" and s["energy_loop_history"]
    assert all(set(c["factor"]) == {"all"} for c in s["xi_curve_calibration"])
    with_forecast = trip(pset, initial_soc=0.1, distance_km=20.0).summary()
    assert {"wltc-class-1:urban", "wltc-class-1:rural"} <= set(with_forecast["xi_curves"])


def test_a_trip_that_heats_the_pack_past_its_tables_runs_on_with_a_warning():
    """Cells driven past the Table 3.4 range and margin keep the tables' end values (the trip is
    not stopped mid-way by a lookup) and the summary says how hot they got and which table ended."""
    from ecobench.params.schema import ParameterSet

    data = load_preset("forest-litio").model_dump()
    data["thermal"]["battery"] = {"ambient_c": 25.0, "stages": [{"resistance_k_per_w": 15.0, "capacitance_j_per_k": 20.0}]}
    result = run_trip(ParameterSet.model_validate(data),
                      TripConfig(cycle="wltc-class-1", beta2=0.0, estimate_autonomy=False, distance_km=6.0,
                                 initial_soc=0.9, noise=False))
    assert result.info["temperatures_c"]["battery_max"] > 65.0
    assert result.info["outcome"] == "surplus" and result.info["obtained_km"] > 6.0
    note = next(n for n in result.info["notes"] if "battery.resistance_factor_table" in n)
    assert "-15 to 40 C, margin 25 K" in note and "held" in note


@pytest.mark.parametrize("kw", [{"seed": 2}, {"beta2": 1.0, "seed": 4}, {"beta2": 0.0, "distance_km": 11.0, "run_to_empty": True},
                                {"beta2": 0.0, "distance_km": 3.0}])
def test_a_trip_without_its_trace_has_the_same_summary_to_the_bit(pset, kw):
    """What a Monte Carlo trial runs (``trace=False``): the summary is the full trip's, bit for bit."""
    cfg = TripConfig(**({"initial_soc": 0.05, "distance_km": 10.0} | kw))
    full = run_trip(pset, cfg, controller_factory=SpeedController)
    lean = run_trip(pset, cfg, controller_factory=SpeedController, trace=False)
    assert list(lean.trace.columns) == SUMMARY_COLUMNS and len(lean.trace) == len(full.trace)
    a, b = without_timing(full.summary()), without_timing(lean.summary())
    assert json.dumps(jsonable(a), sort_keys=True) == json.dumps(jsonable(b), sort_keys=True)
    pd.testing.assert_frame_equal(lean.trace, full.trace[SUMMARY_COLUMNS], check_exact=True)
