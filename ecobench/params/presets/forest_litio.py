"""The thesis's simulated electric motorcycle ("Forest-Litio", chapter 4).

Sources (thesis table numbers): vehicle Table 4.3 (mass, frontal area, wheel radius, air density,
drag coefficient, gravity); rolling resistance Table 3.7; torque and speed bounds Table 4.5;
electrical data Table 4.1 (72 V, 45 Ah pack of LIR18650 cells, STP75NF75 MOSFETs); battery
R and C at 25 C and the temperature tables Table 3.4; paraboloid Table 4.2; NMPC settings §4.5
(Ts = 1 s, Np = Nc = 10, energy loop every 1000 s); battery and inverter thermal networks §3.3
(Figures 3.11, 3.12, Table 3.3 materials). Numbers the thesis does not publish are marked
"assumed" in ``sources`` with the reason.
"""

from __future__ import annotations

from types import SimpleNamespace

from ecobench.models.powertrain import inverter_loss_w
from ecobench.params.presets.common import RDS_ON_MOHM, battery_tables, pack_ocv, rds_on_table

#: §3.3.4 inverter validation: the largest output current and the STP75NF75's largest junction temperature
VALIDATION_CURRENT_A = 80.0
JUNCTION_MAX_C = 175.0

#: the inverter's loss data (the ``[inverter]`` table's; the §3.3.4 validation uses it too)
_INVERTER_LOSS_DATA = SimpleNamespace(devices=6, switching_frequency_hz=16000.0, switching_energy_on_j=2.0e-4,
                                      switching_energy_off_j=1.5e-4, diode_voltage_v=0.8, diode_resistance_ohm=0.005)
#: how far beyond Table 3.4's range its end values are held (C)
RDS_ON_HOLD_C = 80.0
BATTERY_TABLE_HOLD_C = 25.0

#: Foster stages carrying less than this share of a network's total resistance are dropped
#: (the physical networks' fast air/case modes: 1e-6 of the resistance, no effect on the junction)
MIN_STAGE_SHARE = 1e-3

SUMMARY = "thesis simulated motorcycle Forest-Litio, 3 kW hub motor, 72 V 45 Ah (Tables 3.4, 3.7, 4.1-4.5)"

CELLS_SERIES = 20  # 20 x 3.6 V = 72 V (Table 4.1 voltage; ideal series/parallel, §3.2.3)
CELLS_PARALLEL = 17  # 17 x 2.6 Ah = 44.2 Ah, nearest whole count to the 45 Ah of Table 4.1


def build() -> dict:
    """The preset as a plain dict (validated by :func:`ecobench.params.presets.load_preset`)."""
    return {
        "meta": {"name": "forest-litio", "preset": "forest-litio", "description": SUMMARY},
        "vehicle": {
            "name": "Forest-Litio (simulation)",
            "mass_kg": 150.0, "frontal_area_m2": 0.94, "drag_coefficient": 0.40,
            "air_density_kg_m3": 0.96, "wheel_radius_m": 0.58, "gravity_mps2": 9.81,
            "rolling_mu0": 0.008, "rolling_mu1_s2_per_m2": 7e-6,
            "torque_min_nm": -220.0, "torque_max_nm": 280.0,
            "speed_min_mps": 0.0, "speed_max_mps": 30.0,
            "sources": {
                "mass_kg": "Table 4.3", "frontal_area_m2": "Table 4.3", "drag_coefficient": "Table 4.3",
                "air_density_kg_m3": "Table 4.3", "wheel_radius_m": "Table 4.3", "gravity_mps2": "Table 4.3",
                "rolling_mu0": "Table 3.7", "rolling_mu1_s2_per_m2": "Table 3.7",
                "torque_min_nm": "Table 4.5", "torque_max_nm": "Table 4.5",
                "speed_min_mps": "Table 4.5", "speed_max_mps": "Table 4.5",
            },
        },
        "battery": {
            "voltage_nominal_v": 72.0, "capacity_ah": 45.0,
            "r0_ohm": 0.35, "r1_ohm": 0.02, "c1_f": 960.0,
            "cell": "LIR18650 2600 mAh", "cells_series": CELLS_SERIES, "cells_parallel": CELLS_PARALLEL,
            "ocv_table": pack_ocv(CELLS_SERIES), "soc_min": 0.0, "current_max_a": 90.0,
            "temperature_c": 25.0, "constant_efficiency": 0.90,
            **{name: {**table, "extrapolation_margin": BATTERY_TABLE_HOLD_C} for name, table in battery_tables().items()},
            "sources": {
                "voltage_nominal_v": "Table 4.1", "capacity_ah": "Table 4.1",
                "r0_ohm": "Table 3.4 battery resistance at 25 C (0.35 Ohm), taken as the pack series resistance",
                "c1_f": "Table 3.4 at 25 C (960 F)",
                "r1_ohm": "assumed: not published; 0.02 Ohm gives a 19 s polarisation time constant",
                "cell": "Table 4.1, §3.2.3", "cells_series": "20 x 3.6 V = 72 V (§3.2.3 ideal series)",
                "cells_parallel": "17 x 2.6 Ah = 44.2 Ah ~ 45 Ah (§3.2.3 ideal parallel)",
                "ocv_table": "assumed: generic Li-ion cell OCV (3.0-4.2 V) x 20 cells; not published",
                "current_max_a": "assumed: 2C; the thesis quotes 1C for its thermal check (§3.3)",
                "resistance_factor_table": "Table 3.4 battery resistance %; end values held 25 C beyond -15 / 40 C (a warm pack must not stop a trip)",
                "capacity_factor_table": "Table 3.4 battery capacity %; end values held 25 C beyond -15 / 40 C",
                "constant_efficiency": "derived from Table 3.6 Eff=cte column: losses 190.92 / 171.81 / 309.7 Wh of 1.90 kWh give battery, inverter and motor efficiencies of 0.90, 0.90, 0.80",
            },
        },
        "inverter": {
            "device": "STP75NF75", "rds_on_ohm": 0.010, **vars(_INVERTER_LOSS_DATA), "temperature_c": 25.0,
            "rds_on_table": {**rds_on_table(), "extrapolation_margin": RDS_ON_HOLD_C}, "constant_efficiency": 0.90,
            "sources": {
                "device": "Table 4.1", "rds_on_ohm": "Table 3.4 at 25 C (10 mOhm)",
                "rds_on_table": "Table 3.4 inverter resistance; held at its 100 C value up to the device's 175 C "
                                "(the table stops at 100 C; a hot drain must not stop a trip)",
                "switching_frequency_hz": "assumed: typical BLDC controller PWM (not published)",
                "switching_energy_on_j": "assumed: STP75NF75 datasheet order of magnitude at ~40 A, 72 V",
                "switching_energy_off_j": "assumed: STP75NF75 datasheet order of magnitude at ~40 A, 72 V",
                "diode_voltage_v": "assumed: STP75NF75 body-diode forward voltage order of magnitude",
                "diode_resistance_ohm": "assumed: not published",
                "constant_efficiency": "derived from Table 3.6 Eff=cte column: losses 190.92 / 171.81 / 309.7 Wh of 1.90 kWh give battery, inverter and motor efficiencies of 0.90, 0.90, 0.80",
            },
        },
        "efficiency": {
            "b0_pct": 95.79, "b1_per_rpm2": 1.3149e-4, "b2_per_nm2": 0.0013,
            "speed_center_rpm": 157.65, "torque_center_nm": 73.2, "floor_pct": 5.0,
            "rms_error_pct": 6.26, "constant_efficiency": 0.80,
            "sources": {
                "b0_pct": "Table 4.2", "b1_per_rpm2": "Table 4.2 (speed axis, docs/method.md §3)",
                "b2_per_nm2": "Table 4.2 (torque axis, docs/method.md §3)", "speed_center_rpm": "Table 4.2",
                "torque_center_nm": "Table 4.2", "rms_error_pct": "§4.2.1, whole map",
                "floor_pct": "assumed: model clipped at 5 % in simulation (the reference problem of benchmarks/bench_nmpc.py)",
                "constant_efficiency": "derived from Table 3.6 Eff=cte column: losses 190.92 / 171.81 / 309.7 Wh of 1.90 kWh give battery, inverter and motor efficiencies of 0.90, 0.90, 0.80",
            },
        },
        "thermal": {"battery": _battery_network(), "inverter": _inverter_network()},
        "controller": {
            "horizon_steps": 10, "control_horizon_steps": 10, "sample_time_s": 1.0,
            "beta1": 1.0, "beta2": 1.0, "beta2_min": 0.0, "beta2_max": 5.0,
            "energy_loop_period_s": 1000.0, "style_window_s": 100.0,
            "sources": {
                "horizon_steps": "§4.5 (Np = 10)", "control_horizon_steps": "§4.5 (Nc = 10)",
                "sample_time_s": "§4.5 (1 s)", "beta2_max": "§4.4 (up to 5 for autonomous use)",
                "energy_loop_period_s": "§4.5.2 (every 1000 s)",
                "energy_loop_min_period_s": "ecobench default: refines the 1000 s period near the end of a trip",
                "energy_loop_reserve_pct": "ecobench default: plans 0.5 % beyond the required distance (docs/method.md)",
                "nmpc_pack_losses": "off: the thesis's NMPC model charges the motor's losses only (§4.4, eq. 4.24); ecobench option, docs/method.md §8",
                "style_window_s": "§4.4.1 (100 s windows)",
                "torque_noise_fraction": "§4.5.1 (15 % of T_max)", "speed_noise_fraction": "§4.5.1 (5 % of v_max)",
                "xi_estimate_noise_s": "ecobench default: noisy open-loop driving behind each xi(beta2) point (docs/method.md)",
            },
        },
    }


def _foster_stages(network, node: str) -> list[dict]:
    """Foster stages (R, C) of the impedance from a physical network's power input to ``node``."""
    r, tau = network.foster_of(node)
    keep = r > MIN_STAGE_SHARE * r.sum()
    return [{"resistance_k_per_w": float(ri), "capacitance_j_per_k": float(ti / ri)} for ri, ti in zip(r[keep], tau[keep])]


def _battery_network() -> dict:
    """``[thermal.battery]``: the cells' node of the Figure 3.11 network (thesis §3.3.1)."""
    from ecobench.models.thermal import battery_structure

    return {
        "ambient_c": 25.0, "node": "cells", "stages": _foster_stages(battery_structure(), "cells"),
        "limit_c": 40.0,
        "sources": {
            "stages": "Foster equivalent of the Figure 3.11 network (cells - inner air - aluminium case - ambient, "
                      "82 % / 15 % contact shares of §3.3.1) built by ecobench.models.thermal.battery_structure "
                      "with Table 3.3's lithium and aluminium specific heats and conductivities",
            "geometry": "assumed: the thesis gives no masses or areas; 15 kg of cells (340 LIR18650 of ~45 g), "
                        "3 kg aluminium case, 0.5 / 0.6 m2 cell / case areas, 3 mm case wall, inner / outer "
                        "convection 5 / 10 W/(m2 K) (still air)",
            "limit_c": "§3.3.4: the LIR18650 datasheet's largest temperature (40 C)",
        },
    }


def _inverter_network() -> dict:
    """``[thermal.inverter]``: the MOSFET drain node of the Figure 3.12 network (thesis §3.3.2)."""
    from ecobench.models.thermal import inverter_structure

    stages = _foster_stages(inverter_structure(), "drain")
    # §3.3.4: at the largest output current (80 A) the drain settles at the datasheet's largest
    # junction temperature (the thesis: within 2 %); the resistances are scaled so it does,
    # the time constants kept
    loss_w = inverter_loss_w(VALIDATION_CURRENT_A, max(RDS_ON_MOHM) / 1000.0, _INVERTER_LOSS_DATA)
    scale = (JUNCTION_MAX_C - 25.0) / loss_w / sum(st["resistance_k_per_w"] for st in stages)
    stages = [{"resistance_k_per_w": st["resistance_k_per_w"] * scale,
               "capacitance_j_per_k": st["capacitance_j_per_k"] / scale} for st in stages]
    return {
        "ambient_c": 25.0, "node": "drain", "stages": stages, "limit_c": JUNCTION_MAX_C,
        "sources": {
            "stages": "Foster equivalent of the Figure 3.12 network (drain - heatsink - inner air - aluminium "
                      "case - ambient) built by ecobench.models.thermal.inverter_structure with Table 3.3's "
                      "aluminium values, resistances scaled (capacitances inversely, time constants kept) so "
                      "that 80 A held settles the drain at 175 C, the §3.3.4 validation",
            "limit_c": "§3.3.4: the STP75NF75 datasheet's largest junction temperature (175 C)",
            "geometry": "assumed: the thesis names the Sabvoton 72200 case and STP75NF75 devices but gives no "
                        "dimensions; 12 g of dies, 0.4 kg heatsink, 0.6 kg case, 0.4 K/W drain-heatsink "
                        "(six devices in parallel plus pad, datasheet order), 0.05 / 0.08 m2 heatsink / case "
                        "areas, convection 8 / 15 W/(m2 K)",
        },
    }
