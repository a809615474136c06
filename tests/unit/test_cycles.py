"""Bundled drive cycles against the published phase durations and distances."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from ecobench.data.cycles import cycle_names, dataset_path, load_cycle, load_route, registry
from ecobench.errors import InputError

# (name, duration s, distance km, tolerance km) — published values:
# WLTC class 1 (GTR 15 Annex 1: Low1 + Medium1 + Low1) 1611 s, 11.428 km; class 2 1800 s, 22.649 km;
# class 3b 1800 s, 23.266 km; NEDC 1180 s, 11.013 km (R83); UDDS 1369 s, 7.45 mi = 11.99 km (40 CFR 86);
# WMTC parts 1-3 600 s each (GTR 2), 28.92 km; HWFET 765 s, 10.26 mi = 16.51 km.
PUBLISHED = [
    ("wltc-class-1", 1611, 11.428, 0.005),
    ("wltc-class-2", 1800, 22.649, 0.005),
    ("wltc-class-3b", 1800, 23.266, 0.005),
    ("nedc", 1179, 11.013, 0.01),
    ("udds", 1369, 11.99, 0.01),
    ("wmtc", 1800, 28.92, 0.05),
    ("hwfet", 765, 16.51, 0.02),
]


@pytest.mark.parametrize(("name", "duration_s", "distance_km", "tol_km"), PUBLISHED)
def test_published_duration_and_distance(name, duration_s, distance_km, tol_km):
    cycle = load_cycle(name)
    assert cycle.duration_s == pytest.approx(duration_s)
    # GTR 15 distances are sums of 1 Hz speeds; at 1 Hz with zero end speed the trapezoid equals the sum
    assert cycle.distance_m / 1000 == pytest.approx(distance_km, abs=tol_km)


def test_wltc_class_1_phases():
    cycle = load_cycle("wltc-class-1")
    assert [p.name for p in cycle.parts] == ["low1", "medium1", "low1-repeat"]
    # GTR 15: Low1 589 s / 3.324 km, Medium1 433 s / 4.767 km
    low = cycle.part("urban")
    assert low.distance_m / 1000 == pytest.approx(2 * 3.324, abs=0.02)
    assert cycle.part("rural").distance_m / 1000 == pytest.approx(4.767, abs=0.01)
    assert cycle.speed_mps.max() * 3.6 == pytest.approx(64.4, abs=0.05)


def test_registry_hashes_match_files():
    for name, entry in registry()["cycles"].items():
        digest = hashlib.sha256(dataset_path(entry["file"]).read_bytes()).hexdigest()
        assert digest == entry["sha256"], name
        assert entry["kind"] == "real" and entry["source"] and entry["licence"]


def test_stand_ins_are_declared_for_the_unpublished_nrel_cycles():
    stand_ins = registry()["stand_ins"]
    for name in ("nrel-class-3", "nrel-class-6"):
        assert stand_ins[name]["available"] is False
        assert stand_ins[name]["stand_in"] in cycle_names()


def test_unknown_cycle_suggests_and_lists():
    with pytest.raises(InputError, match="did you mean 'wltc-class-1'.*known cycles: "):
        load_cycle("wltc-clas-1")


def test_repeat_and_road_lookup():
    cycle = load_cycle("wltc-class-1")
    t = np.array([10.0, 700.0, 1611.0 + 10.0])
    assert list(cycle.road_at(t)) == ["urban", "rural", "urban"]
    assert cycle.speed_at(1611.0 + 100.0) == pytest.approx(cycle.speed_at(100.0))


def test_user_cycle_csv_in_kmh(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("time_s,speed_kmh,road\n0,0,urban\n1,36,urban\n2,36,rural\n3,0,rural\n")
    cycle = load_cycle(path)
    assert cycle.speed_mps[1] == pytest.approx(10.0)
    assert [p.road for p in cycle.parts] == ["urban", "rural"]


def test_route_grade_is_plausible():
    route = load_route("vail-to-golden")
    assert route.length_m / 1000 == pytest.approx(139.2, abs=0.5)
    assert -9 < route.grade_pct.min() < -4 and 4 < route.grade_pct.max() < 9
    # elevation difference Vail (2535 m) -> Golden (~1740 m)
    assert route.elevation_m[0] - route.elevation_m[-1] == pytest.approx(795, abs=40)
