"""The thesis's reduced-scale test bench (chapter 5): 1.2 kW BLDC hub motor on a training roller.

Sources: Table 5.1 (motor 1200 W nominal / 1365 W max, 98 Nm, 40 km/h), §5.2.1 (36 V supply,
25 A inverter limit, 26-28 inch wheels on the roller), Table 5.2 (torque-speed lines), Table 5.3
(paraboloid), eq. 5.1 (throttle line), §5.2.3 (0-12 m/s reference range). The bench emulates road
load with a brake generator; the thesis gives no vehicle mass or drag for it, so those are
"assumed" (a bicycle with rider) and marked in ``sources``. The battery energy is inferred from
Table 5.6 with Table 5.5: 79.7 km at ~63 Ws/m is ~5.0 MJ, i.e. about 38.5 Ah at 36 V.

Wheel radius 0.21 m, from the thesis's own speed conversion (§5.2.6: "4.5 m/s which can be
translated to 204.6 RPM", 4.5 / (204.6 x 2 pi / 60) = 0.210 m) and Table 5.1's "Wheel [cm] 21"
(labelled a diameter, but a 21 cm diameter would make 4.5 m/s 409 rpm). With it the Table 5.3
centre (225 rpm = 4.95 m/s, 32.6 Nm) lies inside the Table 5.2 envelope (41.1 Nm there); with a
26 inch wheel (0.34 m, the smallest the roller takes, §5.2.1) 225 rpm would be 8.0 m/s, where the
envelope allows only 17.5 Nm. The thesis's figures disagree with the roller's 26-28 inch range;
its numbers are followed here.
"""

from __future__ import annotations

from ecobench.params.presets.common import battery_tables, pack_ocv, rds_on_table

SUMMARY = "thesis reduced-scale test bench, 1.2 kW BLDC on a roller, 36 V (Tables 5.1-5.3, eq. 5.1)"

CELLS_SERIES = 10  # 10 x 3.6 V = 36 V (§5.2.1 inverter supply)
CELLS_PARALLEL = 15  # 15 x 2.6 Ah = 39 Ah ~ the 38.5 Ah inferred from Tables 5.5-5.6

TABLE_5_2_LINES = [(-2.92, 40.86), (-6.45, 68.96), (-10.81, 94.57), (-37.97, 219.74), (-97.18, 443.03)]


def build() -> dict:
    """The preset as a plain dict (validated by :func:`ecobench.params.presets.load_preset`)."""
    return {
        "meta": {"name": "test-bench", "preset": "test-bench", "description": SUMMARY},
        "vehicle": {
            "name": "reduced-scale test bench (roller)",
            "mass_kg": 100.0, "frontal_area_m2": 0.5, "drag_coefficient": 0.9,
            "air_density_kg_m3": 1.2, "wheel_radius_m": 0.21, "gravity_mps2": 9.81,
            "rolling_mu0": 0.008, "rolling_mu1_s2_per_m2": 7e-6,
            "torque_min_nm": -40.0, "torque_max_nm": 98.0,
            "speed_min_mps": 0.0, "speed_max_mps": 12.0,
            "sources": {
                "mass_kg": "assumed: bicycle with rider emulated by the roller load (not published)",
                "frontal_area_m2": "assumed: upright cyclist", "drag_coefficient": "assumed: upright cyclist",
                "air_density_kg_m3": "assumed: ISA sea level", "wheel_radius_m": "§5.2.6 (4.5 m/s = 204.6 rpm -> 0.210 m) and Table 5.1 (wheel 21 cm)",
                "rolling_mu0": "Table 3.7", "rolling_mu1_s2_per_m2": "Table 3.7",
                "torque_max_nm": "Table 5.1 (98 Nm)", "gravity_mps2": "Table 4.3", "speed_min_mps": "Table 4.5",
                "torque_min_nm": "assumed: regeneration limited by the 300 W brake generator (§5.2.1)",
                "speed_max_mps": "§5.2.3 (reference 0-12 m/s)",
            },
        },
        "battery": {
            "voltage_nominal_v": 36.0, "capacity_ah": 38.5,
            "r0_ohm": 0.175, "r1_ohm": 0.01, "c1_f": 1920.0,
            "cell": "LIR18650 2600 mAh", "cells_series": CELLS_SERIES, "cells_parallel": CELLS_PARALLEL,
            "ocv_table": pack_ocv(CELLS_SERIES), "soc_min": 0.0, "current_max_a": 25.0,
            "temperature_c": 25.0,
            **battery_tables(),
            "sources": {
                "voltage_nominal_v": "§5.2.1 (inverter fed with 36 V)",
                "capacity_ah": "inferred: Table 5.6 (79.7 km at 100 % SoC) x Table 5.5 (~63 Ws/m) ~ 5.0 MJ at 36 V",
                "r0_ohm": "assumed: the Forest-Litio pack resistance (Table 3.4) scaled to half the series cells",
                "c1_f": "assumed: Table 3.4 capacitance scaled like r0 (same time constant)",
                "r1_ohm": "assumed: not published", "current_max_a": "§5.2.1 (inverter limited to 25 A)",
                "cells_series": "10 x 3.6 V = 36 V (§5.2.1 supply, ideal series)",
                "cells_parallel": "15 x 2.6 Ah = 39 Ah ~ the inferred capacity (ideal parallel)",
                "ocv_table": "assumed: generic Li-ion cell OCV (3.0-4.2 V) x 10 cells",
                "resistance_factor_table": "Table 3.4", "capacity_factor_table": "Table 3.4",
            },
        },
        "inverter": {
            "device": "STP75NF75", "devices": 6,
            "rds_on_ohm": 0.010, "switching_frequency_hz": 16000.0,
            "switching_energy_on_j": 1.0e-4, "switching_energy_off_j": 0.8e-4,
            "diode_voltage_v": 0.8, "diode_resistance_ohm": 0.005, "temperature_c": 25.0,
            "rds_on_table": rds_on_table(),
            "sources": {
                "device": "assumed: the thesis does not name the bench inverter's MOSFETs; STP75NF75 as in Table 4.1",
                "rds_on_ohm": "Table 3.4 at 25 C", "rds_on_table": "Table 3.4",
                "switching_frequency_hz": "assumed", "switching_energy_on_j": "assumed (36 V bus)",
                "switching_energy_off_j": "assumed (36 V bus)", "diode_voltage_v": "assumed",
                "diode_resistance_ohm": "assumed",
            },
        },
        "efficiency": {
            "b0_pct": 92.6, "b1_per_rpm2": 1.2859e-4, "b2_per_nm2": 0.0011,
            "speed_center_rpm": 225.0, "torque_center_nm": 32.6, "floor_pct": 5.0,
            "sources": {k: "Table 5.3" for k in ("b0_pct", "b1_per_rpm2", "b2_per_nm2", "speed_center_rpm", "torque_center_nm")}
            | {"floor_pct": "assumed: as the simulation preset"},
        },
        "torque_limit": {
            "torque_max_nm": 98.0, "speed_max_mps": 14.0,
            "lines": [{"slope_nm_per_mps": m, "intercept_nm": b} for m, b in TABLE_5_2_LINES],
            "sources": {"lines": "Table 5.2", "torque_max_nm": "Table 5.1",
                        "speed_max_mps": "zero-torque speed of the Table 5.2 envelope (docs/method.md §4)"},
        },
        "throttle": {
            "volts_per_mps": round(1 / 9.23, 8), "offset_v": round(12.4 / 9.23, 8),
            "dead_band_v": 1.35, "saturation_v": 2.65, "speed_max_mps": 12.0,
            "rms_error_mps": 0.4,
            "sources": {"volts_per_mps": "eq. 5.1", "offset_v": "eq. 5.1", "dead_band_v": "§5.2.3 (1.35 V)",
                        "saturation_v": "§5.2.3 (2.65 V)", "rms_error_mps": "§5.2.5 (0.4 through the DAC)"},
        },
        "controller": {
            "horizon_steps": 10, "control_horizon_steps": 10, "sample_time_s": 1.0,
            "beta1": 1.0, "beta2": 1.0, "beta2_min": 0.0, "beta2_max": 2.0,
            "energy_loop_period_s": 1000.0, "style_window_s": 100.0,
            "torque_noise_fraction": 0.03, "speed_noise_fraction": 0.05,
            "sources": {"beta2_max": "Table 5.5 (beta2 0-2 on the bench)", "sample_time_s": "§4.5",
                        "torque_noise_fraction": "assumed: bench torque ripple ~3 Nm; the §4.5.1 simulation amplitude "
                                                 "(15 % of 98 Nm = +-70 N at the 0.21 m roller) is 3-9x the bench's road "
                                                 "load, which its Table 5.6 errors (< 5.5 %) rule out",
                        "speed_noise_fraction": "§5.2.5 (0.4 m/s RMS speed error: +-0.7 m/s bound = 5 % of 14 m/s)",
                        "xi_estimate_noise_s": "ecobench default: noisy open-loop driving behind each xi(beta2) point (docs/method.md)",
                        "horizon_steps": "§4.5 (Np = 10)", "control_horizon_steps": "§4.5 (Nc = 10)",
                        "energy_loop_period_s": "§4.5.2", "energy_loop_min_period_s": "ecobench default: refines the 1000 s period near the end of a trip",
                "energy_loop_reserve_pct": "ecobench default: plans 0.5 % beyond the required distance (docs/method.md)",
                "nmpc_pack_losses": "off: the thesis's NMPC model charges the motor's losses only (§4.4, eq. 4.24); ecobench option, docs/method.md §8",
                        "style_window_s": "§4.4.1 (100 s windows)"},
        },
    }
