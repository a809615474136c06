"""The compiled road walk (``ecobench/control/road_walk.c``) against the numpy walk, bit for bit.

The forecasts are random (tables over beta2 x SoC x temperature corners, pieces that regenerate
or stand still, per-road factors), their inverter weight a real R_ds_on table
(:class:`InverterWeight` on the Forest-Litio preset's Table 3.4 lookup, and a made-up one whose
knots the walk crosses), and the walks end on distance or on energy.
"""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.control import road_walk
from ecobench.control.energy_account import PackCharge
from ecobench.control.road_forecast import CHUNK_S, InverterWeight, PackHeat, RoadForecast, XiSocTable
from ecobench.errors import InputError
from ecobench.models.lookup import ScalarTable
from ecobench.params.presets import load_preset
from ecobench.sim.xi_table import pack_heat

pytestmark = pytest.mark.skipif(road_walk.library() is None, reason="no C compiler: the numpy walk serves alone")

OCV_SOC, OCV_V = [0.0, 0.1, 0.5, 1.0], [55.0, 62.0, 72.0, 84.0]
RDS = ScalarTable({"x": [0.0, 40.0, 70.0, 100.0], "y": [0.010, 0.0118, 0.0131, 0.0152], "extrapolation_margin": 5.0},
                  "rds")


def _forecast(rng, weight: InverterWeight, pieces: int = 6, stages=((0.05, 0.1, 0.2), (30.0, 400.0, 3000.0))):
    grid = np.array([0.0, 0.5, 1.0, 2.0, 3.5, 5.0])
    socs = np.sort(rng.choice(np.linspace(0.01, 0.6, 40), size=int(rng.integers(1, 7)), replace=False))
    knots = (20.0, 30.0, 40.0)
    tables = {}
    for i in range(pieces):
        key = f"{'urban' if i % 2 else 'rural'}@{i}"
        speed = rng.uniform(0.0 if i == 3 else 2.0, 15.0, size=(len(knots) + 1, grid.size, socs.size))
        power = speed * rng.uniform(20.0, 120.0, size=speed.shape)
        if i == 4:   # a braking piece that gives energy back
            power = -power * 0.2
        heat = np.stack([power, speed, 0.05 * np.abs(power), 0.02 * np.abs(power)], axis=1)
        tables[key] = XiSocTable(grid, socs, power[0], speed[0], heat=heat)
    durations = rng.uniform(5.0, 2.5 * CHUNK_S, size=pieces)
    charge = PackCharge(OCV_SOC, OCV_V, capacity_ah=float(rng.uniform(1.0, 8.0)))
    heat = PackHeat(*stages, (0.3, 0.4), (5.0, 200.0), (25.0, 25.0), knots, weight)
    return RoadForecast(tables, [(k, float(d)) for k, d in zip(tables, durations)], charge=charge, heat=heat)


def _numpy_walk(fc, *args, **kwargs):
    saved, fc._native = fc._native, False
    try:
        return fc._walk(*args, **kwargs)
    finally:
        fc._native = saved


def _weights():
    preset = pack_heat(load_preset("forest-litio"), (25.0, 25.0))
    return [preset.weight_inverter, InverterWeight(RDS, RDS(25.0), RDS(90.0)), InverterWeight(None, 0.0, 0.0)]


@pytest.mark.parametrize("which", range(3))
@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_walk_is_the_numpy_walk(seed, which):
    rng = np.random.default_rng(100 + seed)
    fc = _forecast(rng, _weights()[which])
    calls = []
    real = road_walk.walk
    for _ in range(8):
        start = float(rng.uniform(0.0, 3 * fc.period_s))
        soc = float(rng.uniform(0.02, 0.7))
        temps = (float(rng.uniform(10.0, 50.0)), float(rng.uniform(20.0, 90.0)))
        factor = fc._scale({"urban": float(rng.uniform(0.8, 1.2))} if rng.random() < 0.5 else 1.0)
        kind = {"distance_m": float(rng.uniform(1.0, 30_000.0))} if rng.random() < 0.5 else \
            {"energy_ws": float(rng.uniform(1.0, 3e6))}
        road_walk.walk = lambda *a: calls.append(1) or real(*a)
        try:
            got = fc._walk(start, soc, factor, temps_c=temps, **kind)
        finally:
            road_walk.walk = real
        want = _numpy_walk(fc, start, soc, factor, temps_c=temps, **kind)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    assert len(calls) == 8 and fc._native is not False   # the C walk answered every walk


def test_a_battery_without_a_network():
    """The battery held at its start temperature, the inverter followed (the numpy walk then
    mixes one battery corner for all beta2 with an inverter weight per beta2)."""
    rng = np.random.default_rng(7)
    fc = _forecast(rng, _weights()[1], stages=((), ()))
    for start in (0.0, 37.5, 400.0):
        got = fc._walk(start, 0.5, {}, distance_m=9000.0, temps_c=(33.0, 60.0))
        want = _numpy_walk(fc, start, 0.5, {}, distance_m=9000.0, temps_c=(33.0, 60.0))
        np.testing.assert_array_equal(got[1], want[1])


def test_an_inverter_beyond_its_table_gets_the_lookups_own_error():
    """The C walk hands a walk whose inverter leaves the R_ds_on table to the numpy walk, which
    refuses it as the plant's lookup does."""
    rng = np.random.default_rng(3)
    fc = _forecast(rng, InverterWeight(RDS, RDS(25.0), RDS(90.0)), stages=((0.05,), (30.0,)))
    # the inverter starts at 104 C (within the 5 C margin) and its losses heat it past 105 C
    hot = RoadForecast(fc.tables, fc.segments, charge=fc.charge,
                       heat=PackHeat((0.05,), (30.0,), (5.0,), (50.0,), (25.0, 25.0), (20.0, 30.0, 40.0),
                                     InverterWeight(RDS, RDS(25.0), RDS(90.0))))
    with pytest.raises(InputError, match="rds"):
        hot._walk(0.0, 0.6, {}, distance_m=1e6, temps_c=(30.0, 104.0))
    assert hot._native is not False   # packed: the refusal came through the fallback


def test_without_a_compiler_the_numpy_walk_runs(monkeypatch):
    monkeypatch.setattr(road_walk, "_LIBRARY", [None])
    fc = _forecast(np.random.default_rng(5), _weights()[0])
    got = fc._walk(12.0, 0.4, {}, distance_m=5000.0, temps_c=(25.0, 40.0))
    assert fc._native is False
    monkeypatch.undo()
    fc2 = _forecast(np.random.default_rng(5), _weights()[0])
    np.testing.assert_array_equal(got[1], fc2._walk(12.0, 0.4, {}, distance_m=5000.0, temps_c=(25.0, 40.0))[1])


def test_a_forecast_that_walked_in_c_pickles_and_walks_again():
    import pickle

    fc = _forecast(np.random.default_rng(9), _weights()[0])
    first = fc._walk(3.0, 0.5, {}, distance_m=8000.0, temps_c=(28.0, 45.0))
    copy = pickle.loads(pickle.dumps(fc))
    assert copy._native is None
    np.testing.assert_array_equal(copy._walk(3.0, 0.5, {}, distance_m=8000.0, temps_c=(28.0, 45.0))[1], first[1])
