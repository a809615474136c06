"""The road forecast's walk over all beta2 at once against a walk of one beta2 at a time.

The reference below is the forecast's former scalar walk (one beta2, Python floats, the tables as
lists), kept here to check that the vectorised walk gives the same numbers bit for bit on random
tables: SoC followed or not, with and without the thermal networks (:class:`PackHeat`), pieces that
regenerate, per-road factors, walks ending on distance or on energy.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
import pytest

from ecobench.control.energy_account import PackCharge
from ecobench.control.energy_loop import XiCurve
from ecobench.control.road_forecast import (CHUNK_S, NO_HEAT, PASS_SOC_STEP, PackHeat, RoadForecast, XiSocTable, _locate,
                                           road_of)

OCV_SOC, OCV_V = [0.0, 0.1, 0.5, 1.0], [55.0, 62.0, 72.0, 84.0]


# -- the scalar reference ----------------------------------------------------------------------
def _interp(x, xs, ys):
    if len(xs) == 1 or x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    j = bisect_right(xs, x)
    w = (x - xs[j - 1]) / (xs[j] - xs[j - 1])
    return ys[j - 1] + w * (ys[j] - ys[j - 1])


def _mix(x, xs, corners, w):
    j, share, wi = w
    lo = _interp(x, xs, corners[j])
    if len(corners) == 1 or w == NO_HEAT:
        return lo
    value = lo if share == 0.0 else lo + share * (_interp(x, xs, corners[j + 1]) - lo)
    if wi != 0.0:
        value += wi * (_interp(x, xs, corners[-1]) - _interp(x, xs, corners[0]))
    return value


class ScalarWalk:
    def __init__(self, fc: RoadForecast) -> None:
        self.fc = fc
        self.rows = {k: [self._row(t, b) for b in fc.beta2] for k, t in fc.tables.items()}

    def _row(self, t, b):
        def at_b(q):
            return [float(np.interp(b, t.beta2, q[:, i])) for i in range(t.soc.size)]
        if self.fc.heat is None:
            zero = [0.0] * t.soc.size
            return t.soc.tolist(), [at_b(t.power_w)], [at_b(t.speed_mps)], [zero], [zero]
        return (t.soc.tolist(), *([at_b(t.heat[c, q]) for c in range(t.heat.shape[0])] for q in range(4)))

    def at(self, key, j, soc, factor, w=NO_HEAT):
        socs, p, v, _, _ = self.rows[key][j]
        return _mix(soc, socs, p, w) * factor.get(road_of(key), 1.0), _mix(soc, socs, v, w)

    def losses(self, key, j, soc, factor, w):
        socs, _, _, lb, li = self.rows[key][j]
        f = factor.get(road_of(key), 1.0)
        return _mix(soc, socs, lb, w) * f, _mix(soc, socs, li, w) * f

    def walk(self, j, start_s, soc, factor, distance_m=math.inf, energy_ws=math.inf, temps_c=None):
        fc = self.fc
        follow = soc is not None and fc.charge is not None
        hot = follow and temps_c is not None and fc.heat is not None
        state = fc.heat.start(temps_c) if hot else None
        w = NO_HEAT
        s = soc if follow else fc.soc_ref
        chunks = fc._chunks if follow else fc.segments
        i, into = _locate(chunks, float(start_s) % fc.period_s)
        covered = spent = 0.0
        while True:
            if i == 0 and into == 0.0 and not hot:
                n, pm, pws = self.passes(j, s, factor, follow, distance_m - covered, energy_ws - spent)
                if n > 0:
                    covered += n * pm
                    spent += n * pws
                    if follow:
                        s = float(fc.charge.soc_after(s, n * pws))
            key, dur = chunks[i]
            if hot:
                w = fc.heat.weights(state)
            p, v = self.at(key, j, s, factor, w)
            if follow:
                s_mid = float(fc.charge.soc_after(s, 0.5 * (dur - into) * p))
                p, v = self.at(key, j, s_mid, factor, w)
            dm, de = (dur - into) * v, (dur - into) * p
            f = min(1.0, (distance_m - covered) / dm if dm > 0 else math.inf,
                    (energy_ws - spent) / de if de > 0 else math.inf)
            covered += f * dm
            spent += f * de
            if hot:
                state = fc.heat.step(state, *self.losses(key, j, s_mid, factor, w), f * (dur - into))
            if follow:
                s = float(fc.charge.soc_after(s, f * de))
            if f < 1.0 or covered >= distance_m * (1 - 1e-12) or spent >= energy_ws * (1 - 1e-12):
                return covered, spent
            i, into = (i + 1) % len(chunks), 0.0

    def passes(self, j, soc, factor, follow, left_m, left_ws):
        def one(s):
            pm = pws = 0.0
            for key, dur in self.fc.segments:
                p, v = self.at(key, j, s, factor)
                pm += dur * v
                pws += dur * p
            return pm, pws
        pm, pws = one(soc)
        if pm <= 0 or pws <= 0:
            return 0, pm, pws
        if follow:
            if soc - float(self.fc.charge.soc_after(soc, pws)) > PASS_SOC_STEP:
                return 0, pm, pws
            pm, pws = one(float(self.fc.charge.soc_after(soc, 0.5 * pws)))
            n = 1 if pm < left_m and pws < left_ws else 0
        else:
            n = int(max(0.0, min(np.floor(left_m / pm), np.floor(left_ws / pws) if math.isfinite(left_ws) else math.inf)))
            if n * pm >= left_m or n * pws >= left_ws:
                n -= 1
        return max(n, 0), pm, pws

    def energy_over(self, t0, t1, beta2, soc, temps_c):
        fc = self.fc
        s = fc.soc_ref if soc is None else float(soc)
        w = fc._weights(temps_c)
        power = {k: np.interp(beta2, fc.beta2, [self.at(k, j, s, {}, w)[0] for j in range(fc.beta2.size)])
                 for k in {k for k, _ in fc.segments}}
        left = max(float(t1) - float(t0), 0.0)
        passes = np.floor(left / fc.period_s)
        energy = passes * sum(d * power[k] for k, d in fc.segments)
        left -= passes * fc.period_s
        i, into = fc._locate(float(t0) % fc.period_s)
        while left > 1e-9:
            key, dur = fc.segments[i]
            take = min(dur - into, left)
            energy += take * power[key]
            left -= take
            i, into = (i + 1) % len(fc.segments), 0.0
        return float(energy)


# -- random forecasts --------------------------------------------------------------------------
def random_forecast(rng, heat: bool, pieces: int = 5, table_grid=None) -> RoadForecast:
    grid = np.array([0.0, 0.5, 1.0, 2.0, 3.5]) if table_grid is None else table_grid
    socs = np.sort(rng.choice(np.linspace(0.01, 0.6, 40), size=int(rng.integers(1, 6)), replace=False))
    corners = 4 if heat else 0
    tables = {}
    for i in range(pieces):
        key = f"{'urban' if i % 2 else 'rural'}@{i}"
        speed = rng.uniform(0.0 if i == 3 else 2.0, 15.0, size=(corners or 1, grid.size, socs.size))
        power = speed * rng.uniform(20.0, 120.0, size=speed.shape)
        if i == 4:   # a braking piece that gives energy back
            power = -power * 0.2
        if heat:
            hb = np.stack([power, speed, 0.05 * np.abs(power), 0.02 * np.abs(power)], axis=1)
            tables[key] = XiSocTable(grid, socs, power[0], speed[0], heat=hb)
        else:
            tables[key] = XiSocTable(grid, socs, power[0], speed[0])
    durations = rng.uniform(5.0, 2.5 * CHUNK_S, size=pieces)
    segments = [(k, float(d)) for k, d in zip(tables, durations)]
    charge = PackCharge(OCV_SOC, OCV_V, capacity_ah=float(rng.uniform(1.0, 8.0)))
    ph = None
    if heat:
        ph = PackHeat((0.05, 0.1, 0.2), (30.0, 400.0, 3000.0), (0.3, 0.4), (5.0, 200.0), (25.0, 25.0),
                      (25.0, 35.0, 45.0), lambda t: (t - 25.0) / 75.0)
    return RoadForecast(tables, segments, charge=charge, heat=ph)


@pytest.mark.parametrize("heat", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_the_vectorised_walk_is_the_scalar_walk(seed, heat):
    rng = np.random.default_rng(seed)
    fc = random_forecast(rng, heat)
    ref = ScalarWalk(fc)
    nb = fc.beta2.size
    for _ in range(6):
        start = float(rng.uniform(0.0, 3 * fc.period_s))
        soc = None if rng.random() < 0.25 else float(rng.uniform(0.02, 0.7))
        temps = (float(rng.uniform(10.0, 50.0)), float(rng.uniform(20.0, 90.0))) if heat and rng.random() < 0.8 else None
        factor = {"urban": float(rng.uniform(0.8, 1.2))} if rng.random() < 0.5 else 1.0
        scale = fc._scale(factor)
        distance = float(rng.uniform(1.0, 20_000.0))
        curve = fc.curve_ahead(start, distance, factor, soc=soc, temps_c=temps)
        want = np.array([ref.walk(j, start, soc, scale, distance_m=distance, temps_c=temps)[1] for j in range(nb)])
        np.testing.assert_array_equal(fc._walk(start, soc, scale, distance_m=distance, temps_c=temps)[1], want)
        # the curve handed to the loop (XiCurve makes xi non-increasing in beta2)
        np.testing.assert_array_equal(curve.xi_ws_per_m, XiCurve(fc.beta2, np.maximum(want / distance, 1e-3),
                                                                 speed_mps=curve.speed_mps).xi_ws_per_m)
        energy = float(rng.uniform(1.0, 2e6))
        got = fc.distance_on(start, energy, soc=soc, factor=factor, temps_c=temps)
        want = np.array([ref.walk(j, start, soc, scale, energy_ws=energy, temps_c=temps)[0] for j in range(nb)])
        np.testing.assert_array_equal(got, want)
        t1 = start + float(rng.uniform(0.0, 4 * fc.period_s))
        beta2 = float(rng.choice(fc.beta2)) if rng.random() < 0.3 else float(rng.uniform(-0.5, 4.0))
        assert fc.energy_over(start, t1, beta2, soc, temps) == ref.energy_over(start, t1, beta2, soc, temps)


def test_tables_on_another_grid_are_read_as_before():
    rng = np.random.default_rng(11)
    fc = random_forecast(rng, True, table_grid=np.array([0.0, 0.7, 1.0, 2.0, 3.5]))
    other = random_forecast(np.random.default_rng(12), True)
    mixed = RoadForecast({**fc.tables, "rural@9": other.tables["rural@0"]}, fc.segments + [("rural@9", 30.0)],
                         charge=fc.charge, heat=fc.heat)
    ref = ScalarWalk(mixed)
    assert mixed.beta2.tolist() == [0.0, 1.0, 2.0, 3.5]
    got = mixed.distance_on(10.0, 5e5, soc=0.4, temps_c=(30.0, 40.0))
    want = [ref.walk(j, 10.0, 0.4, {}, energy_ws=5e5, temps_c=(30.0, 40.0))[0] for j in range(mixed.beta2.size)]
    np.testing.assert_array_equal(got, want)
