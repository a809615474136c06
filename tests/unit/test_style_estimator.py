"""Driving-style estimator: Mamdani machinery, Table 4.9 cells, windows, fallbacks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ecobench.control.fuzzy import FuzzyVariable, MamdaniSystem, Rule, trapezoid, triangle
from ecobench.control.style_estimator import (
    RULE_TABLES, STYLES, StyleEstimator, classify_style, style_from_score,
    style_profile, window_features,
)
from ecobench.data.cycles import load_cycle, split_profile
from ecobench.errors import InputError

# a point well inside each cell of Table 4.9 (columns: speed <3, 3-7, >7; rows: accel ranges)
SPEED_CENTRES = {"lt3": 1.0, "3to7": 5.0, "gt7": 12.0}
ACCEL_CENTRES = {"lt0.8": 0.3, "0.8to1.5": 1.15, "1.5to2.5": 2.0, "gt2.5": 4.0}

TABLE_4_9 = {  # transcribed independently of the module, straight from docs/method.md §8
    "urban": ["relaxed relaxed normal", "relaxed normal dynamic", "normal dynamic dynamic", "dynamic dynamic dynamic"],
    "rural": ["relaxed relaxed normal", "relaxed normal normal", "relaxed normal dynamic", "normal dynamic dynamic"],
}


# ---------------------------------------------------------------- membership functions


def test_trapezoid_and_triangle_shapes():
    f = trapezoid(1.0, 2.0, 3.0, 5.0)
    x = np.array([0.0, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_allclose(f(x), [0, 0, 0.5, 1, 1, 1, 0.5, 0, 0])
    g = triangle(0.0, 1.0, 2.0)
    np.testing.assert_allclose(g(np.array([-1, 0, 0.5, 1, 1.5, 2, 3])), [0, 0, 0.5, 1, 0.5, 0, 0])
    shoulder = trapezoid(0.0, 0.0, 1.0, 2.0)
    assert shoulder(0.0) == 1.0 and shoulder(-0.1) == 0.0
    with pytest.raises(InputError):
        trapezoid(2.0, 1.0, 3.0, 4.0)


def test_centroid_of_single_triangle_and_clipped_sets():
    out = FuzzyVariable("y", (0.0, 1.0), {"lo": triangle(0, 0, 1), "hi": triangle(0, 1, 1)}, resolution=2001)
    x = FuzzyVariable("x", (0.0, 1.0), {"a": trapezoid(0, 0, 0.4, 0.6), "b": trapezoid(0.4, 0.6, 1, 1)})
    system = MamdaniSystem([x], out, [Rule(("a",), "lo"), Rule(("b",), "hi")])
    # only rule a fires fully: centroid of the triangle (0, 0, 1) is 1/3
    assert system.infer([0.1]).crisp == pytest.approx(1 / 3, abs=1e-4)
    assert system.infer([0.9]).crisp == pytest.approx(2 / 3, abs=1e-4)
    # both at 0.5: symmetric aggregate -> 0.5
    mid = system.infer([0.5])
    assert mid.crisp == pytest.approx(0.5, abs=1e-4)
    assert mid.strengths == pytest.approx({"lo": 0.5, "hi": 0.5})
    # min implication: "lo" clipped at w; centroid of the clipped triangle computed by hand
    w = 0.25
    res = system.infer([0.55])  # a: 0.25, b: 0.75
    grid = np.linspace(0, 1, 20001)
    agg = np.maximum(np.minimum(w, 1 - grid), np.minimum(0.75, grid))
    assert res.crisp == pytest.approx(np.trapezoid(agg * grid, grid) / np.trapezoid(agg, grid), abs=1e-4)


def test_nearest_rule_when_no_rule_fires():
    out = FuzzyVariable("y", (0.0, 1.0), {"lo": triangle(0, 0, 1), "hi": triangle(0, 1, 1)})
    x = FuzzyVariable("x", (0.0, 10.0), {"a": triangle(1, 2, 3), "b": triangle(7, 8, 9)})
    system = MamdaniSystem([x], out, [Rule(("a",), "lo"), Rule(("b",), "hi")])
    gap = system.infer([5.5])   # between the supports: nothing fires
    assert gap.fallback and gap.crisp == pytest.approx(2 / 3, abs=1e-2)
    for value, expect in [(-1e9, 1 / 3), (np.inf, 2 / 3), (-np.inf, 1 / 3), (1e300, 2 / 3)]:
        res = system.infer([value])
        assert res.fallback and np.isfinite(res.crisp)
        assert res.crisp == pytest.approx(expect, abs=1e-2)
    assert not system.infer([2.0]).fallback
    with pytest.raises(InputError, match="NaN"):
        system.infer([np.nan])


# ---------------------------------------------------------------- Table 4.9


@pytest.mark.parametrize("road", ["urban", "rural"])
def test_every_rule_table_cell(road):
    speeds, accels = list(SPEED_CENTRES), list(ACCEL_CENTRES)
    for row, accel_term in enumerate(accels):
        expected_row = TABLE_4_9[road][row].split()
        for col, speed_term in enumerate(speeds):
            style, score, strengths = classify_style(SPEED_CENTRES[speed_term], ACCEL_CENTRES[accel_term], road)
            assert style == expected_row[col], (road, accel_term, speed_term)
            assert strengths[style] == 1.0
            assert 0.0 <= score <= 1.0


def test_module_table_matches_spec_transcription():
    for road, rows in TABLE_4_9.items():
        assert [" ".join(r) for r in RULE_TABLES[road].values()] == rows


def test_score_thirds():
    assert [style_from_score(s) for s in (0.0, 0.2, 0.34, 0.6, 0.7, 1.0, 5.0, -1.0)] == \
        ["relaxed", "relaxed", "normal", "normal", "dynamic", "dynamic", "dynamic", "relaxed"]


def test_small_input_changes_give_small_score_changes():
    speeds = np.linspace(0.0, 15.0, 301)
    scores = np.array([classify_style(v, 1.2, "urban")[1] for v in speeds])
    assert np.max(np.abs(np.diff(scores))) < 0.05  # no jumps: fuzzy, not crisp


def test_graceful_degradation_far_outside_and_at_edges():
    extremes = [-1e6, -1.0, 0.0, 40.0, 1e6, np.inf, -np.inf]
    accels = [-1e6, -1.0, 0.0, 10.0, 1e6, np.inf, -np.inf]
    for road, v, a in itertools.product(["urban", "rural"], extremes, accels):
        style, score, strengths = classify_style(v, a, road)
        assert style in STYLES and np.isfinite(score) and 0.0 <= score <= 1.0
        assert set(strengths) == set(STYLES)
    # beyond the universes the nearest rule decides, and it is the sensible one
    assert classify_style(1e6, 1e6, "urban")[0] == "dynamic"
    assert classify_style(-5.0, -5.0, "urban")[0] == "relaxed"
    assert classify_style(1e6, -3.0, "rural")[0] == "normal"   # fast, gentle: row < 0.8, col > 7
    with pytest.raises(InputError, match="road"):
        classify_style(5.0, 1.0, "motorway")
    with pytest.raises(InputError, match="NaN"):
        classify_style(np.nan, 1.0, "urban")


def test_boundaries_between_cells_are_blends():
    style, score, strengths = classify_style(7.0, 1.15, "urban")   # 3-7 | >7 edge: normal | dynamic
    assert strengths["normal"] == pytest.approx(0.5) and strengths["dynamic"] == pytest.approx(0.5)
    assert 0.5 < score < 0.7


# ---------------------------------------------------------------- profiles


def test_style_profiles_from_registry():
    assert style_profile("relaxed") == "manhattan:urban"
    assert style_profile("normal") == "wltc-class-1:urban"
    assert style_profile("Dynamic") == "wltc-class-1:rural"
    assert style_profile("normal", road="rural") == "wltc-class-1:rural"
    assert style_profile("relaxed", road="rural") == "manhattan:urban"   # manhattan has no rural part
    name, part = split_profile(style_profile("dynamic"))
    assert load_cycle(name).part(part).distance_m > 1000
    assert split_profile("my.csv") == ("my.csv", None)
    with pytest.raises(InputError, match="known styles"):
        style_profile("sporty")


# ---------------------------------------------------------------- windows of real cycles


def _cell(v: float, a: float, road: str) -> str:
    col, row = int(np.searchsorted([3.0, 7.0], v)), int(np.searchsorted([0.8, 1.5, 2.5], a))
    return TABLE_4_9[road][row].split()[col]


def _neighbour_cells(v: float, a: float, road: str, margin_v=1.0, margin_a=0.25) -> set[str]:
    """Styles of the cells within the membership transitions around (v, a)."""
    return {_cell(v + dv, a + da, road) for dv in (-margin_v, 0.0, margin_v) for da in (-margin_a, 0.0, margin_a)}


BUNDLED = [("wltc-class-1", "urban"), ("wltc-class-1", "rural"), ("manhattan", "urban"),
           ("nycc", "urban"), ("hwfet", "rural"), ("wltc-class-2", "urban")]


def _windows(cycle: str, road: str):
    c = load_cycle(cycle).part(road).resample(1.0)
    est = StyleEstimator(window_s=100.0, road=road)
    return c, [e for e in (est.make_step(t, v) for t, v in zip(c.time_s, c.speed_mps)) if e is not None]


@pytest.mark.parametrize("cycle,road", BUNDLED)
def test_bundled_cycle_windows(cycle, road):
    c, out = _windows(cycle, road)
    assert len(out) == int((c.time_s[-1] - c.time_s[0]) // 100)
    for e in out:
        m = (c.time_s >= e.time_s - 100.0) & (c.time_s <= e.time_s)
        mean, accel = window_features(c.time_s[m], c.speed_mps[m])
        assert (e.mean_speed_mps, e.max_accel_mps2) == pytest.approx((mean, accel))
        near = _neighbour_cells(mean, accel, road)
        assert e.style in near, (e, near)
        if len(near) == 1:        # well inside one cell: exactly the table's answer
            assert e.style == near.pop()
        assert not e.nearest_rule


def test_most_bundled_windows_sit_inside_one_cell():
    inside = sum(len(_neighbour_cells(e.mean_speed_mps, e.max_accel_mps2, road)) == 1
                 for cycle, road in BUNDLED for e in _windows(cycle, road)[1])
    assert inside >= 15


def test_gentle_fast_rural_is_not_dynamic_and_stop_go_urban_is():
    # HWFET: fast and gentle -> Normal on a rural table; NYCC: brisk stop-and-go -> Dynamic/Normal
    def styles(cycle, road):
        c = load_cycle(cycle).part(road).resample(1.0)
        est = StyleEstimator(road=road)
        return [e.style for e in (est.make_step(t, v) for t, v in zip(c.time_s, c.speed_mps)) if e]
    assert "relaxed" not in styles("hwfet", "rural")
    assert styles("nycc", "urban").count("relaxed") <= 1


# ---------------------------------------------------------------- stepping and fallback


def test_estimator_windows_and_nan_samples():
    est = StyleEstimator(window_s=100.0)
    results = [est.make_step(float(t), 12.0 if t % 2 else np.nan) for t in range(0, 302)]
    emitted = [r for r in results if r is not None]
    assert [e.time_s for e in emitted] == [101.0, 201.0, 301.0]
    assert all(e.mean_speed_mps == pytest.approx(12.0) and e.max_accel_mps2 == 0.0 for e in emitted)
    with pytest.raises(InputError, match="increase"):
        est.make_step(10.0, 1.0)
    with pytest.raises(InputError):
        StyleEstimator(window_s=0.0)


def test_road_fallback_above_10_ws_per_m():
    est = StyleEstimator(road="urban")
    for t in range(0, 101):
        est.make_step(float(t), 12.0 + 3.45 * np.sin(t / 3.0))   # fast, accel ~1.15
    assert est.latest.style == "dynamic" and est.latest.road == "urban"
    assert not est.apply_road_fallback(60.0, 69.9, "rural")
    assert est.latest.road == "urban" and not est.road_fallback
    assert est.apply_road_fallback(60.0, 70.5, "rural")
    assert est.road_fallback and est.latest.road == "rural" and est.latest.road_fallback
    assert est.latest.style == "normal"          # rural table, accel 0.8-1.5, > 7 m/s
    assert est.profile == "wltc-class-1:rural"   # the profile now follows the route's road
    assert len(est.estimates) == 2 and est.estimates[0].time_s == est.estimates[1].time_s
    est.make_step(101.5, 12.0, road="urban")     # the guess no longer overrides the route category
    assert est.road == "rural"
    assert not est.apply_road_fallback(np.nan, 70.0, "rural")
