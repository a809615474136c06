"""Thermal model: Foster impedance, exact ZOH simulation, stepping network, Cauer, node networks."""

from __future__ import annotations

import numpy as np
import pytest

from ecobench.errors import InputError
from ecobench.models.thermal import (
    MATERIALS,
    STRUCTURES,
    TABLE_3_3,
    ThermalLink,
    ThermalNetwork,
    cauer_impedance_s,
    cauer_network,
    constant_power_response,
    foster_impedance,
    foster_impedance_s,
    foster_to_cauer,
    node_network,
    simulate_foster,
)
from ecobench.params.schema import Thermal

R = np.array([0.12, 0.28, 0.45])
TAU = np.array([3.0, 90.0, 3000.0])


def _reference(time_s, power_w, r, tau, ambient, x0):
    """Plain per-sample recurrence (the definition of zero-order hold)."""
    x = np.array(x0, dtype=float)
    out = [ambient + x.sum()]
    for k in range(time_s.size - 1):
        a = np.exp(-(time_s[k + 1] - time_s[k]) / tau)
        x = a * x + r * (1 - a) * power_w[k]
        out.append(ambient + x.sum())
    return np.array(out)


def test_impedance_limits_and_monotone():
    t = np.geomspace(1e-3, 3e4, 200)
    z = foster_impedance(t, R, TAU)
    assert foster_impedance(0.0, R, TAU) == 0.0
    assert float(foster_impedance(1e6, R, TAU)) == pytest.approx(R.sum(), rel=1e-12)
    assert (np.diff(z) > 0).all()


@pytest.mark.parametrize("irregular", [False, True])
def test_simulation_matches_recurrence(seed, irregular):
    rng = np.random.default_rng(seed)
    dt = rng.uniform(0.2, 3.0, 3000) if irregular else np.full(3000, 1.5)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    p = rng.uniform(0, 60, t.size)
    x0 = np.array([0.5, 1.0, 3.0])
    tau = np.array([0.4, 90.0, 3000.0])  # a fast stage forces many blocks
    got = simulate_foster(t, p, R, tau, 20.0, x0)
    np.testing.assert_allclose(got, _reference(t, p, R, tau, 20.0, x0), atol=1e-9)


def test_long_gaps_are_exact():
    t = np.array([0.0, 1.0, 2.0, 1e5, 1e5 + 1, 1e5 + 2, 3e5])
    p = np.array([10.0, 0.0, 5.0, 7.0, 7.0, 1.0, 0.0])
    got = simulate_foster(t, p, R, TAU, 25.0)
    np.testing.assert_allclose(got, _reference(t, p, R, TAU, 25.0, [0, 0, 0]), atol=1e-9)


def test_constant_power_reaches_steady_state_and_energy_balance():
    t = np.arange(0.0, 90000.0, 3.0)
    temp = simulate_foster(t, np.full(t.size, 40.0), R, TAU, 25.0)
    assert temp[-1] == pytest.approx(25.0 + 40.0 * R.sum(), abs=1e-6)
    assert (np.diff(temp) >= -1e-12).all()  # heating from rest never cools
    # rise equals power times the step impedance at every sample
    np.testing.assert_allclose(temp - 25.0, 40.0 * foster_impedance(t, R, TAU), atol=1e-9)
    resp = constant_power_response(40.0, R, TAU, 25.0, 1e6)
    assert resp["steady_c"] == pytest.approx(59.0)
    assert resp["peak_c"] == pytest.approx(59.0, abs=1e-6)


def test_stepping_network_matches_simulation(seed):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 2.0, 500))])
    p = rng.uniform(0, 50, t.size)
    net = ThermalNetwork(R, TAU / R, ambient_c=25.0)
    assert net.temperature_c == 25.0
    stepped = [net.step(p[k], t[k + 1] - t[k]) for k in range(t.size - 1)]
    np.testing.assert_allclose(stepped, simulate_foster(t, p, R, TAU, 25.0)[1:], atol=1e-10)
    before = net.temperature_c
    assert net.step(100.0, 0.0) == pytest.approx(before)
    with pytest.raises(InputError):
        net.step(1.0, -1.0)


def test_stepping_network_from_section_and_ambient():
    section = Thermal(ambient_c=30.0, initial_c=40.0, stages=[{"resistance_k_per_w": 0.5, "capacitance_j_per_k": 100.0}])
    net = ThermalNetwork.from_section(section)
    assert net.temperature_c == pytest.approx(40.0)
    assert net.step(0.0, 1e5, ambient_c=10.0) == pytest.approx(10.0)
    with pytest.raises(InputError):
        ThermalNetwork([0.1, -0.2], [1.0, 1.0])


def test_cauer_has_same_impedance():
    ladder = foster_to_cauer(R, TAU / R)
    assert len(ladder) == 3
    assert sum(s["resistance_k_per_w"] for s in ladder) == pytest.approx(R.sum(), rel=1e-9)
    # at high frequency Z ~ 1/(s C1) with 1/C1 = sum 1/C_i
    assert ladder[0]["capacitance_j_per_k"] == pytest.approx(1.0 / np.sum(R / TAU), rel=1e-9)
    s = 1j * np.geomspace(1e-6, 10.0, 50)
    np.testing.assert_allclose(cauer_impedance_s(ladder, s), foster_impedance_s(R, TAU, s), rtol=1e-8, atol=1e-12)
    assert all(v["capacitance_j_per_k"] > 0 and v["resistance_k_per_w"] > 0 for v in ladder)


def test_cauer_ladder_nodes_simulate_like_the_foster_network(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 6000.0, 1.5)
    p = np.repeat(rng.uniform(0, 50, t.size // 100 + 1), 100)[:t.size]
    net = cauer_network(foster_to_cauer(R, TAU / R))
    temps = net.simulate(t, p, ambient_c=25.0)
    np.testing.assert_allclose(temps["node1"], simulate_foster(t, p, R, TAU, 25.0), atol=1e-8)
    # heat flows from the input node outwards: node temperatures ordered at steady state
    rise = net.steady_rise_k(10.0)
    assert rise["node1"] > rise["node2"] > rise["node3"] > 0


def test_one_stage_cauer_is_itself():
    ladder = foster_to_cauer([0.7], [100.0])
    assert ladder == [pytest.approx({"capacitance_j_per_k": 100.0, "resistance_k_per_w": 0.7})]


def test_node_network_single_body():
    net = node_network({"body": (2.0, "aluminium")},
                       [ThermalLink("body", "ambient", area_m2=0.1, convection_w_per_m2_k=10.0)], {"body": 1.0})
    assert net.capacitance_j_per_k[0] == pytest.approx(2.0 * 920.0)
    assert net.steady_rise_k(10.0)["body"] == pytest.approx(10.0)
    r, tau = net.foster_of("body")
    assert r == pytest.approx([1.0]) and tau == pytest.approx([1840.0])


@pytest.mark.parametrize("name", sorted(STRUCTURES))
def test_structures_are_physical(name):
    net = STRUCTURES[name]()
    heated = next(n for n, share in net.inputs.items() if share > 0)
    rise = net.steady_rise_k(100.0)
    # the heated node is the hottest, every node above ambient
    assert max(rise, key=rise.get) == heated
    assert min(rise.values()) > 0
    # driving-point impedance is a Foster network with positive stages, same steady state
    r, tau = net.foster_of(heated)
    assert (r > 0).all() and (tau > 0).all()
    assert r.sum() * 100.0 == pytest.approx(rise[heated], rel=1e-9)
    # the modal simulation agrees with that Foster network
    t = np.linspace(0.0, 5 * tau.max(), 2001)
    temps = net.simulate(t, 100.0, ambient_c=20.0)
    np.testing.assert_allclose(temps[heated], simulate_foster(t, np.full(t.size, 100.0), r, tau, 20.0), atol=1e-8)
    # energy balance at steady state: the heat to ambient equals the input
    g_amb = net.conductance_w_per_k.sum(axis=1)
    assert float(g_amb @ np.array([rise[n] for n in net.names])) == pytest.approx(100.0, rel=1e-9)


def test_node_network_refuses_bad_input():
    with pytest.raises(InputError, match="ambient"):
        node_network({"a": (1.0, "air")}, [], {"a": 1.0})
    with pytest.raises(InputError, match="unknown"):
        node_network({"a": (1.0, "air")}, [ThermalLink("a", "ambient", resistance_k_per_w=1.0)], {"b": 1.0})
    with pytest.raises(InputError, match="link"):
        ThermalLink("a", "b").resistance()


def test_table_3_3_values_kept():
    assert TABLE_3_3["lithium"]["specific_heat_printed"] == 3.56
    assert TABLE_3_3["aluminium"]["conductivity_printed"] == 209.3
    assert MATERIALS["lithium"]["specific_heat_j_per_kg_k"] == 3560.0


def test_a_network_of_one_or_two_stages_steps_as_numpy_does():
    """The float path of small networks gives the array recurrence's bits (and its sum's)."""
    from ecobench.models.thermal import ThermalNetwork

    rng = np.random.default_rng(5)
    for stages in (1, 2, 3):
        r, c = rng.uniform(0.01, 0.5, stages), rng.uniform(10.0, 5000.0, stages)
        net = ThermalNetwork(r, c, ambient_c=21.5, initial_c=30.0)
        x = net.state_k.copy()
        tau = r * c
        for k in range(400):
            dt = 1.0 if k % 7 else float(rng.uniform(0.1, 3.0))
            p = float(rng.uniform(-20.0, 300.0))
            got = net.step(p, dt)
            a = np.exp(-dt / tau)
            x = a * x + r * (1.0 - a) * p
            assert got == float(21.5 + x.sum())
            np.testing.assert_array_equal(net.state_k, x)
