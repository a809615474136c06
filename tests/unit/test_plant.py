"""Trip plant (thesis §2.4, §3.2): energy balance, regeneration, limits, substeps, temperatures, bad input,
the written-out and compiled substep loops against the substep methods."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from ecobench.data.cycles import Route, load_cycle
from ecobench.errors import InputError
from ecobench.models.powertrain import ocv_energy_ws
from ecobench.models.vehicle import wheel_torque_for_nm
from ecobench.params.presets import load_preset
from ecobench.params.schema import ParameterSet
from ecobench.sim.plant import Plant


@pytest.fixture
def pset() -> ParameterSet:
    return load_preset("forest-litio")


def with_thermal(pset: ParameterSet) -> ParameterSet:
    data = pset.model_dump()
    data["thermal"] = {
        "battery": {"ambient_c": 25.0, "stages": [{"resistance_k_per_w": 0.05, "capacitance_j_per_k": 2.0e4}]},
        "inverter": {"ambient_c": 25.0, "stages": [{"resistance_k_per_w": 0.4, "capacitance_j_per_k": 300.0},
                                                   {"resistance_k_per_w": 0.3, "capacitance_j_per_k": 3000.0}]},
    }
    return ParameterSet.model_validate(data)


def without_thermal(pset: ParameterSet) -> ParameterSet:
    data = pset.model_dump()
    data["thermal"] = {}
    return ParameterSet.model_validate(data)


def follow(plant: Plant, speeds, grade_pct: float = 0.0):
    """Feed-forward torque to reach each next speed, one 1 s step each; returns (torques, distances)."""
    vh = plant.vehicle
    torques, distances = [], []
    for target in speeds:
        s = plant.state
        torque = float(wheel_torque_for_nm(s.speed_mps, target - s.speed_mps, grade_pct, vh))
        before = s.distance_m
        s = plant.make_step(torque, 1.0)
        torques.append(s.torque_nm)
        distances.append(s.distance_m - before)
    return np.array(torques), np.array(distances)


def test_energy_balance_closes_within_0p1_percent(pset):
    """Chemical energy from the SoC change = wheel work (torque x distance) + component losses.

    The capacity is held (no capacity table): one SoC unit then stands for the same charge all along
    (a warming pack's capacity is tested in test_warming_gives_back_charge_and_keeps_the_energy_balance).
    """
    data = pset.model_dump()
    data["battery"]["capacity_factor_table"] = None
    pset = ParameterSet.model_validate(data)
    plant = Plant(with_thermal(pset), initial_soc=0.8)
    cycle = load_cycle("wltc-class-1")
    torques, distances = follow(plant, cycle.speed_at(np.arange(1.0, 1023.0)))
    s = plant.state
    from_soc = ocv_energy_ws(0.8, s.soc, pset.battery, plant.capacity_ah)
    traction = float(np.sum(torques * distances) / pset.vehicle.wheel_radius_m)
    e = s.energy_by_component_ws
    losses = e["motor"] + e["inverter"] + e["battery"]
    assert abs(from_soc - (traction + losses)) / from_soc < 1e-3
    assert abs(s.energy_drawn_ws - from_soc) / from_soc < 1e-3
    assert traction == pytest.approx(e["traction"], rel=1e-3)
    assert min(e["motor"], e["inverter"], e["battery"]) > 0


def test_regeneration_never_returns_more_than_was_spent(pset):
    plant = Plant(pset, initial_soc=0.5)
    speeds = np.r_[np.linspace(1.0, 20.0, 20), np.full(10, 20.0)]
    follow(plant, speeds)
    spent = plant.state.energy_drawn_ws
    kinetic = 0.5 * pset.vehicle.mass_kg * plant.state.speed_mps ** 2
    drawn = []
    for _ in range(40):  # hardest regenerative braking to a stop
        drawn.append(plant.make_step(pset.vehicle.torque_min_nm, 1.0).energy_drawn_ws)
    assert plant.state.speed_mps == 0.0
    assert min(drawn) > 0.0
    returned = spent - plant.state.energy_drawn_ws
    assert 0.0 < returned <= plant.regen_wheel_ws <= kinetic
    assert plant.regen_battery_ws <= plant.regen_wheel_ws


def test_substeps_converge(pset):
    cycle = load_cycle("wltc-class-1")
    speeds = cycle.speed_at(np.arange(1.0, 400.0))
    results = []
    for h in (0.1, 0.02):
        plant = Plant(pset, initial_soc=0.5, substep_s=h)
        follow(plant, speeds)
        results.append((plant.state.distance_m, plant.state.energy_drawn_ws))
    assert results[0][0] == pytest.approx(results[1][0], rel=5e-3)
    assert results[0][1] == pytest.approx(results[1][1], rel=1e-2)


def test_torque_is_clipped_to_the_torque_limit():
    bench = load_preset("test-bench")
    plant = Plant(bench, initial_soc=0.9)
    for _ in range(30):
        s = plant.make_step(500.0, 1.0)
    from ecobench.models.torque_limit import torque_limit_nm

    assert s.speed_mps <= bench.vehicle.speed_max_mps + 1e-9
    assert s.torque_nm <= float(torque_limit_nm(s.speed_mps, bench.torque_limit)) + 2.0
    s = plant.make_step(-500.0, 1.0)
    assert s.torque_nm >= bench.vehicle.torque_min_nm


def test_speed_never_goes_negative(pset):
    plant = Plant(pset, initial_soc=0.5, grade_pct=8.0)
    for _ in range(5):
        s = plant.make_step(-220.0, 1.0)
    assert s.speed_mps == 0.0
    assert s.distance_m == 0.0


def test_route_grade_costs_energy_uphill(pset):
    """Same speed trace on the flat and up a 6 % route (repeated beyond its 500 m)."""
    route = Route("ramp", np.array([0.0, 500.0]), np.array([6.0, 6.0]))
    flat, hill = Plant(pset, initial_soc=0.5), Plant(pset, initial_soc=0.5, route=route)
    speeds = np.r_[np.linspace(1.0, 8.0, 8), np.full(120, 8.0)]
    follow(flat, speeds)
    follow(hill, speeds, grade_pct=6.0)
    assert hill.state.grade_pct == pytest.approx(6.0)
    assert hill.state.distance_m == pytest.approx(flat.state.distance_m, rel=1e-3)
    climb = pset.vehicle.mass_kg * pset.vehicle.gravity_mps2 * 0.06 / np.sqrt(1.0036) * hill.state.distance_m
    extra = hill.state.energy_by_component_ws["traction"] - flat.state.energy_by_component_ws["traction"]
    assert extra == pytest.approx(climb, rel=0.02)


def test_thermal_networks_heat_up_and_raise_losses(pset):
    hot = Plant(with_thermal(pset), initial_soc=0.8)
    cold = Plant(without_thermal(pset), initial_soc=0.8)
    for p in (hot, cold):
        for _ in range(600):
            p.make_step(150.0 if p.state.speed_mps < 15 else 40.0, 1.0)
    t = hot.state.temperatures_c
    assert t["battery"] > 26.0 and t["inverter"] > 26.0
    assert cold.state.temperatures_c == {"battery": 25.0, "inverter": 25.0}
    # hotter MOSFETs conduct worse; a warmer pack has less resistance (Table 3.4)
    assert hot._rds > cold._rds
    assert hot._r0 < cold._r0


def test_cold_battery_has_less_usable_energy(pset):
    warm = Plant(pset, initial_soc=1.0)
    cold = Plant(pset, initial_soc=1.0, ambient_c=0.0)
    assert cold.usable_energy_ws / warm.usable_energy_ws == pytest.approx(0.82, rel=1e-9)
    assert cold._r0 == pytest.approx(2.69 * warm._r0)


def test_pack_power_limit_reduces_torque_and_is_counted(pset):
    plant = Plant(pset, initial_soc=0.05)
    for _ in range(15):
        plant.make_step(280.0, 1.0)
    assert plant.limited_s > 0
    e = plant.state.energy_by_component_ws
    assert plant.state.energy_drawn_ws == pytest.approx(sum(e.values()), rel=1e-9)


def test_depletion_is_detected_inside_a_step(pset):
    plant = Plant(pset, initial_soc=0.002)
    for _ in range(300):
        s = plant.make_step(60.0, 1.0)
        if s.depleted:
            break
    assert s.depleted
    assert s.depletion_distance_m <= s.distance_m
    assert plant.remaining_energy_ws() == 0.0
    assert plant.make_step(60.0, 1.0) is s


def test_missing_tables_are_named(pset):
    data = pset.model_dump()
    data["inverter"] = None
    data["battery"]["ocv_table"] = None
    with pytest.raises(InputError, match=r"\[battery\]\.ocv_table, \[inverter\]"):
        Plant(ParameterSet.model_validate(data), initial_soc=0.5)


@pytest.mark.parametrize("soc", [0.0, -0.1, 1.2])
def test_soc_outside_range_is_refused(pset, soc):
    with pytest.raises(InputError, match="must be in"):
        Plant(pset, initial_soc=soc)


def test_remaining_energy_is_the_ocv_integral_down_to_soc_min(pset):
    pset = without_thermal(pset)   # a constant temperature: the capacity holds
    plant = Plant(pset, initial_soc=0.63)
    assert plant.remaining_energy_ws() == pytest.approx(plant.usable_energy_ws, rel=1e-12)
    follow(plant, np.full(200, 12.0))
    s = plant.state
    assert plant.remaining_energy_ws() == pytest.approx(ocv_energy_ws(s.soc, 0.0, pset.battery, plant.capacity_ah), rel=1e-12)
    # what was drawn plus what is left is what there was (to the rounding of the SoC integration)
    assert s.energy_drawn_ws + plant.remaining_energy_ws() == pytest.approx(plant.usable_energy_ws, rel=1e-4)


# -- temperatures in the trip (thesis §3.3, Tables 3.4-3.5) ----------------------------------------

def test_forest_litio_has_battery_and_inverter_networks(pset):
    assert set(pset.thermal) >= {"battery", "inverter"}
    for name in ("battery", "inverter"):
        assert "assumed" in pset.thermal[name].sources["geometry"]


def following(pset: ParameterSet) -> ParameterSet:
    return pset.model_copy(update={"battery": pset.battery.model_copy(update={"capacity_follows_temperature": True})})


def test_cold_pack_warms_and_its_parameters_follow_the_lookups(pset):
    from ecobench.models import lookup

    held = Plant(pset, initial_soc=0.9, ambient_c=0.0)
    for _ in range(300):
        held.make_step(150.0 if held.state.speed_mps < 15 else 40.0, 1.0)
    assert held.state.temperatures_c["battery"] > 0.1
    assert held.capacity_ah == pytest.approx(0.82 * pset.battery.capacity_ah, rel=1e-12)   # by default
    pset = following(pset)
    plant = Plant(pset, initial_soc=0.9, ambient_c=0.0)
    r0_cold, cap_cold = plant._r0, plant.capacity_ah
    for _ in range(1800):
        plant.make_step(150.0 if plant.state.speed_mps < 15 else 40.0, 1.0)
    t_b = plant.state.temperatures_c["battery"]
    t_i = plant.state.temperatures_c["inverter"]
    assert t_b > 1.0 and t_i > t_b   # the small inverter heats faster than the 15 kg pack
    # every Table 3.4 parameter is the lookup at the temperature the network reached
    b = pset.battery
    assert plant._r0 == pytest.approx(b.r0_ohm * lookup.battery_resistance_factor(b, t_b), rel=2e-3)
    assert plant.capacity_ah == pytest.approx(b.capacity_ah * lookup.battery_capacity_factor(b, t_b), rel=2e-3)
    assert plant._rds == pytest.approx(lookup.rds_on_ohm(pset.inverter, t_i), rel=2e-3)
    assert plant._r0 < r0_cold and plant.capacity_ah > cap_cold


def test_warming_gives_back_charge_and_keeps_the_energy_balance(pset):
    pset = following(pset)
    plant = Plant(pset, initial_soc=0.9, ambient_c=0.0)
    frozen = Plant(without_thermal(pset), initial_soc=0.9, ambient_c=0.0)
    for p in (plant, frozen):
        for _ in range(1800):
            p.make_step(150.0 if p.state.speed_mps < 15 else 40.0, 1.0)
    e = plant.state.energy_by_component_ws
    assert plant.state.energy_drawn_ws == pytest.approx(sum(e.values()), rel=1e-9)
    # warmer: less battery loss for the same drive, and more energy left
    assert e["battery"] < frozen.state.energy_by_component_ws["battery"]
    assert plant.remaining_energy_ws() > frozen.remaining_energy_ws()


# -- constant-efficiency plant (Table 3.5, fourth column) -----------------------------------------

def test_constant_efficiency_plant_books_fixed_shares(pset):
    from ecobench.sim.constant_efficiency import ConstantEfficiencyPlant

    plant = ConstantEfficiencyPlant(pset, initial_soc=0.8, ambient_c=0.0)
    for _ in range(300):
        plant.make_step(120.0 if plant.state.speed_mps < 12 else 30.0, 1.0)
    e = plant.state.energy_by_component_ws
    drawn = plant.state.energy_drawn_ws
    assert drawn == pytest.approx(sum(e.values()), rel=1e-9)
    # all motoring here: each stage passes 0.80 / 0.90 / 0.90 of its input (forest-litio preset)
    assert e["battery"] / drawn == pytest.approx(1 - 0.90, rel=1e-9)
    assert e["inverter"] / (drawn - e["battery"]) == pytest.approx(1 - 0.90, rel=1e-9)
    assert e["traction"] / (e["traction"] + e["motor"]) == pytest.approx(0.80, rel=1e-9)
    # no temperature effect: it stays at the ambient and the pack's resistance plays no part
    assert plant.state.temperatures_c == {"battery": 0.0, "inverter": 0.0}


def test_constant_efficiency_plant_regenerates_at_the_fixed_efficiencies(pset):
    from ecobench.sim.constant_efficiency import ConstantEfficiencyPlant

    plant = ConstantEfficiencyPlant(pset, initial_soc=0.8)
    for _ in range(40):
        plant.make_step(200.0, 1.0)
    before = plant.regen_battery_ws
    wheel_before = plant.regen_wheel_ws
    for _ in range(5):
        plant.make_step(-100.0, 1.0)
    back = plant.regen_battery_ws - before
    assert back == pytest.approx((plant.regen_wheel_ws - wheel_before) * 0.8 * 0.9 * 0.9, rel=1e-9)


def test_constant_efficiency_plant_names_missing_keys(pset):
    from ecobench.sim.constant_efficiency import ConstantEfficiencyPlant

    data = pset.model_dump()
    data["inverter"]["constant_efficiency"] = None
    with pytest.raises(InputError, match=r"\[inverter\]\.constant_efficiency"):
        ConstantEfficiencyPlant(ParameterSet.model_validate(data), initial_soc=0.5)


def _reference_step(plant: Plant, torque_cmd_nm: float, dt_s: float):
    """The control step as the substep methods define it (:meth:`Plant._step_by_methods`:
    ``Plant._chain`` per substep, the pack limit through ``_limited_chain``): what ``make_step``'s
    written-out and compiled loops must reproduce."""
    if plant.state.depleted:
        return plant.state
    return plant._step_by_methods(torque_cmd_nm, max(1, int(round(dt_s / plant.substep_s))))


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=pytest.mark.skipif(
    shutil.which("gcc") is None, reason="no C compiler on this machine"))], ids=["python loop", "compiled loop"])
@pytest.mark.parametrize("case", ["flat", "grade", "route", "thermal", "pack_limit", "torque_limit", "depletion",
                                  "substeps", "capacity_follows", "constant_efficiency"])
def test_make_step_is_the_substep_chain_bit_for_bit(pset, case, compiled):
    """``make_step`` runs the substep loop written out in Python, or compiled
    (``ecobench.sim.plant_compiled``); either must give exactly the bits of the substep methods,
    over torques that reach the pack's limit, the torque envelope, top speed, standstill,
    regeneration, a grade, a route's grade changes, thermal networks, a capacity that follows the
    pack's temperature (docs/method.md §5) and depletion. The constant-efficiency plant (Table 3.5,
    its own loss chain) takes neither: it steps through its methods."""
    from ecobench.sim.constant_efficiency import ConstantEfficiencyPlant

    route = Route("hills", np.array([0.0, 300.0, 700.0, 1200.0]), np.array([0.0, 7.0, -9.0, 2.0]))
    kwargs = {"flat": dict(params=pset, initial_soc=0.5), "grade": dict(params=pset, initial_soc=0.5, grade_pct=-4.5),
              "route": dict(params=pset, initial_soc=0.5, route=route),
              "thermal": dict(params=with_thermal(pset), initial_soc=0.8, ambient_c=5.0),
              "pack_limit": dict(params=pset, initial_soc=0.05),
              "torque_limit": dict(params=load_preset("test-bench"), initial_soc=0.7),
              "depletion": dict(params=pset, initial_soc=0.0015),
              "substeps": dict(params=pset, initial_soc=0.5, substep_s=0.03),
              "capacity_follows": dict(params=following(with_thermal(pset)), initial_soc=0.6, ambient_c=0.0),
              "constant_efficiency": dict(params=without_thermal(pset), initial_soc=0.5, ambient_c=0.0)}[case]
    params = kwargs.pop("params")
    kind = ConstantEfficiencyPlant if case == "constant_efficiency" else Plant
    fast, reference = kind(params, compiled=compiled, **kwargs), kind(params, compiled=False, **kwargs)
    capacity_start = fast.capacity_ah
    rng = np.random.default_rng(7)
    vh = params.vehicle
    targets = load_cycle("wltc-class-1").speed_at(np.arange(1.0, 1501.0))
    for k in range(1500):
        # mostly following WLTC class 1 with a noisy throttle (rounding differences show at part
        # load), and full throttle, braking, coasting and random torques, a few odd step lengths
        follow_nm = float(wheel_torque_for_nm(fast.state.speed_mps, targets[k] - fast.state.speed_mps, 0.0, vh))
        torque = [follow_nm + float(rng.uniform(-40.0, 40.0)), vh.torque_max_nm * 1.5, vh.torque_min_nm * 1.2, 0.0,
                  float(rng.uniform(-150.0, 280.0))][max((k // 25) % 10 - 5, 0)]
        dt = 1.0 if k % 37 else 0.7
        a, b = fast.make_step(torque, dt), _reference_step(reference, torque, dt)
        assert a == b, (case, k)
        assert (fast._u1, fast._u_term, fast.limited_s, fast.regen_wheel_ws, fast.regen_battery_ws) == \
               (reference._u1, reference._u_term, reference.limited_s, reference.regen_wheel_ws, reference.regen_battery_ws)
        assert fast.remaining_energy_ws() == reference.remaining_energy_ws()
    if case == "pack_limit":
        assert fast.limited_s > 0
    if case == "depletion":
        assert fast.state.depleted
    if case == "capacity_follows":
        assert fast.capacity_ah != capacity_start   # the pack warmed and its capacity moved
    # the compiled loop serves every full plant without a route (its rare steps at a limit go the
    # Python way)
    assert (fast._fast is not None) == (compiled and case not in ("route", "constant_efficiency"))


def test_remaining_energy_follows_the_capacity_at_a_standstill(pset):
    """At rest the SoC holds while the warmed pack cools: with the capacity following the
    temperature the energy left must shrink with it (not a value remembered for the SoC)."""
    plant = Plant(following(pset), initial_soc=0.9, ambient_c=0.0)
    for _ in range(600):
        plant.make_step(150.0 if plant.state.speed_mps < 15 else 40.0, 1.0)
    while plant.state.speed_mps > 0.0:
        plant.make_step(plant.torque_min_nm, 1.0)
    soc, warm, capacity = plant.state.soc, plant.remaining_energy_ws(), plant.capacity_ah
    for _ in range(600):
        plant.make_step(0.0, 1.0)
    assert plant.state.soc == soc and plant.capacity_ah < capacity
    fresh = (plant._ocv_integral(soc) - plant._ocv_integral(plant.soc_min)) * 3600.0 * plant.capacity_ah
    assert plant.remaining_energy_ws() == pytest.approx(fresh, rel=1e-12)
    assert plant.remaining_energy_ws() < warm


def test_a_pack_heated_past_its_tables_holds_their_end_values_and_says_so(pset):
    """A battery the trip heats beyond its Table 3.4 range and margin (40 C + 25 K on the preset)
    keeps the tables' end values, as np.interp holds them inside the margin, and the plant keeps
    the hottest temperature reached for the trip's warning; a NaN temperature is still refused."""
    data = with_thermal(pset).model_dump()
    data["thermal"]["battery"]["stages"] = [{"resistance_k_per_w": 2.0, "capacitance_j_per_k": 2.0e3}]
    plant = Plant(ParameterSet.model_validate(data), initial_soc=0.9)
    r0_at_top = pset.battery.r0_ohm * float(np.interp(40.0, pset.battery.resistance_factor_table.x,
                                                      pset.battery.resistance_factor_table.y))
    while plant.state.temperatures_c["battery"] < 70.0:
        plant.make_step(150.0 if plant.state.speed_mps < 15 else 40.0, 1.0)
        assert plant.state.time_s < 3000.0, "the pack did not heat up"
    t, lo, hi, margin = plant.beyond_tables["battery.resistance_factor_table"]
    assert t >= 70.0 and (lo, hi, margin) == (-15.0, 40.0, 25.0)
    assert plant._r0 == r0_at_top
    cool = Plant(pset, initial_soc=0.9)
    assert cool.beyond_tables == {}
    with pytest.raises(InputError, match="outside its range"):
        plant._lookup_tables[0](float("nan"))
