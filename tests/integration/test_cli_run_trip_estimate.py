"""``run-trip --distance-of-estimate``: the required distance from the estimator (Tables 4.10, 5.6)."""

from __future__ import annotations

import pytest

from ecobench.params import load_preset
from ecobench.sim.trip import TripConfig, estimated_distance_km


@pytest.mark.slow
def test_required_distance_is_the_fraction_of_the_estimate(cli):
    pset = load_preset("forest-litio")
    quiet = TripConfig(initial_soc=0.03, noise=False)   # the estimate expects the trip's disturbances
    expected = estimated_distance_km(pset, quiet, 2.0, 0.9)
    whole = estimated_distance_km(pset, quiet, 2.0)
    assert expected == pytest.approx(0.9 * whole)
    assert estimated_distance_km(pset, quiet, 0.0) < whole  # more beta2, more range
    # under the docs/method.md §8 disturbances beta2 buys less: the noisy estimate is the smaller one
    assert estimated_distance_km(pset, TripConfig(initial_soc=0.03), 2.0) < whole
    out = cli.json("run-trip", "--soc", "0.03", "--distance-of-estimate", "2", "--distance-fraction", "0.9",
                   "--no-noise", "--beta2", "2")
    assert out["required_km"] == pytest.approx(expected, rel=1e-12)
    out_max = cli.json("run-trip", "--soc", "0.03", "--distance-of-estimate", "max", "--no-noise", "--beta2", "5")
    assert out_max["required_km"] == pytest.approx(estimated_distance_km(pset, quiet, 5.0))


@pytest.mark.parametrize(("args", "message"), [
    (["--distance-of-estimate", "lots"], "expected a beta2 value or 'max'"),
    (["--distance-of-estimate", "1", "--distance-fraction", "0"], "distance fraction 0"),
    (["--distance-of-estimate", "-1"], "must be >= 0"),
])
def test_bad_estimate_options(cli, args, message):
    code, _, err = cli("run-trip", "--soc", "0.03", *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
