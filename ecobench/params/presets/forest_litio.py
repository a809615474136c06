"""The thesis's simulated electric motorcycle ("Forest-Litio", chapter 4).

Sources (thesis table numbers): vehicle Table 4.3 (mass, frontal area, wheel radius, air density,
drag coefficient, gravity); rolling resistance Table 3.7; torque and speed bounds Table 4.5;
electrical data Table 4.1 (72 V, 45 Ah pack of LIR18650 cells, STP75NF75 MOSFETs); battery
R and C at 25 C and the temperature tables Table 3.4; paraboloid Table 4.2; NMPC settings §4.5
(Ts = 1 s, Np = Nc = 10, energy loop every 1000 s). Numbers the thesis does not publish are marked
"assumed" in ``sources`` with the reason.
"""

from __future__ import annotations

from ecobench.params.presets.common import battery_tables, pack_ocv, rds_on_table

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
            "temperature_c": 25.0,
            **battery_tables(),
            "sources": {
                "voltage_nominal_v": "Table 4.1", "capacity_ah": "Table 4.1",
                "r0_ohm": "Table 3.4 battery resistance at 25 C (0.35 Ohm), taken as the pack series resistance",
                "c1_f": "Table 3.4 at 25 C (960 F)",
                "r1_ohm": "assumed: not published; 0.02 Ohm gives a 19 s polarisation time constant",
                "cell": "Table 4.1, §3.2.3", "cells_series": "20 x 3.6 V = 72 V (§3.2.3 ideal series)",
                "cells_parallel": "17 x 2.6 Ah = 44.2 Ah ~ 45 Ah (§3.2.3 ideal parallel)",
                "ocv_table": "assumed: generic Li-ion cell OCV (3.0-4.2 V) x 20 cells; not published",
                "current_max_a": "assumed: 2C; the thesis quotes 1C for its thermal check (§3.3)",
                "resistance_factor_table": "Table 3.4 battery resistance %", "capacity_factor_table": "Table 3.4 battery capacity %",
            },
        },
        "inverter": {
            "device": "STP75NF75", "devices": 6,
            "rds_on_ohm": 0.010, "switching_frequency_hz": 16000.0,
            "switching_energy_on_j": 2.0e-4, "switching_energy_off_j": 1.5e-4,
            "diode_voltage_v": 0.8, "diode_resistance_ohm": 0.005, "temperature_c": 25.0,
            "rds_on_table": rds_on_table(),
            "sources": {
                "device": "Table 4.1", "rds_on_ohm": "Table 3.4 at 25 C (10 mOhm)",
                "rds_on_table": "Table 3.4 inverter resistance",
                "switching_frequency_hz": "assumed: typical BLDC controller PWM (not published)",
                "switching_energy_on_j": "assumed: STP75NF75 datasheet order of magnitude at ~40 A, 72 V",
                "switching_energy_off_j": "assumed: STP75NF75 datasheet order of magnitude at ~40 A, 72 V",
                "diode_voltage_v": "assumed: STP75NF75 body-diode forward voltage order of magnitude",
                "diode_resistance_ohm": "assumed: not published",
            },
        },
        "efficiency": {
            "b0_pct": 95.79, "b1_per_rpm2": 1.3149e-4, "b2_per_nm2": 0.0013,
            "speed_center_rpm": 157.65, "torque_center_nm": 73.2, "floor_pct": 5.0,
            "rms_error_pct": 6.26,
            "sources": {
                "b0_pct": "Table 4.2", "b1_per_rpm2": "Table 4.2 (speed axis, SPEC §3)",
                "b2_per_nm2": "Table 4.2 (torque axis, SPEC §3)", "speed_center_rpm": "Table 4.2",
                "torque_center_nm": "Table 4.2", "rms_error_pct": "§4.2.1, whole map",
                "floor_pct": "assumed: model clipped at 5 % in simulation (issue #8 reference problem)",
            },
        },
        "controller": {
            "horizon_steps": 10, "control_horizon_steps": 10, "sample_time_s": 1.0,
            "beta1": 1.0, "beta2": 1.0, "beta2_min": 0.0, "beta2_max": 5.0,
            "energy_loop_period_s": 1000.0, "style_window_s": 100.0,
            "sources": {
                "horizon_steps": "§4.5 (Np = 10)", "control_horizon_steps": "§4.5 (Nc = 10)",
                "sample_time_s": "§4.5 (1 s)", "beta2_max": "§4.4 (up to 5 for autonomous use)",
                "energy_loop_period_s": "§4.5.2 (every 1000 s)",
                "energy_loop_min_period_s": "ecobench default: refines the 1000 s period near the end of a trip", "style_window_s": "§4.4.1 (100 s windows)",
                "torque_noise_fraction": "§4.5.1 (15 % of T_max)", "speed_noise_fraction": "§4.5.1 (5 % of v_max)",
                "xi_estimate_noise_s": "ecobench default: noisy open-loop driving behind each xi(beta2) point (docs/method.md)",
            },
        },
    }
