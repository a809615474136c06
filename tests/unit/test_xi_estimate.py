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
