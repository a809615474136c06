"""``ecobench sweep-beta2``: open-loop xi(beta2) per cycle part (Table 5.5)."""

from __future__ import annotations

import pytest

from ecobench.params import load_preset
from ecobench.sim.beta2_sweep import sweep_table


@pytest.mark.parametrize("bad", ["0:2:0", "2:0:0.5", "a,b", "-1,0", "0:1e12:1e-6", "nan"])
def test_bad_grids_are_refused_before_any_work(cli, bad):
    code, _, err = cli("sweep-beta2", "--beta2", bad)
    assert code == 2 and "--beta2" in err and len(err.strip().splitlines()) == 1


def test_xi_falls_with_beta2_and_autonomy_grows():
    table = sweep_table(load_preset("forest-litio"), ["ece-15"], [0.0, 1.0, 2.0], parts=["urban"], distance_km=300)
    assert list(table["beta2"]) == [0.0, 1.0, 2.0]
    assert (table["xi_ws_per_m"].diff().dropna() < 0).all()
    assert table["autonomy_gain_pct"].iloc[0] == 0.0 and table["autonomy_gain_pct"].iloc[-1] > 10.0
    assert table["reaches_distance"].dtype == bool


def test_cli_json_equals_library(cli):
    out = cli.json("sweep-beta2", "--cycles", "ece-15", "--beta2", "0,2", "--parts", "urban")
    lib = sweep_table(load_preset("forest-litio"), ["ece-15"], [0.0, 2.0], parts=["urban"])
    assert [r["xi_ws_per_m"] for r in out["rows"]] == pytest.approx(list(lib["xi_ws_per_m"]), rel=1e-12)
    assert out["xi_monotone_non_increasing"] == {"ece-15:urban": True}


@pytest.mark.parametrize(("args", "message"), [
    (["--cycles", "nope"], "unknown cycle 'nope'"),
    (["--parts", "suburban"], "--parts"),
    (["--soc", "0"], "--soc"),
    (["--beta2", "2:0:1"], "--beta2"),
])
def test_bad_input(cli, args, message):
    code, _, err = cli("sweep-beta2", *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
