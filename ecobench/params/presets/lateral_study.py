"""The motorcycle of the thesis's lateral-dynamics study (§3.4, Tables 3.7 and 3.8).

Sources (thesis table numbers): mass with rider, yaw inertia, gravity, rear wheel radius, caster
angle, wheel-base split Lf/Lr, drag coefficient, air density, frontal area and the rolling
coefficients mu0/mu1: Table 3.7 ("Constant values of the mechanical model"). The four linear tyre
coefficients are the a-priori estimate of Table 3.8 ("Friction coefficients a priori estimation",
citing the thesis's reference [47]); the tuned values of Table 3.10 are kept in ``sources`` for
comparison. The thesis publishes no torque or speed limits for this study; those keys are marked
"assumed". This is a different vehicle from ``forest-litio`` (docs/method.md §1: do not mix them).
"""

from __future__ import annotations

import math

SUMMARY = "thesis lateral-study motorcycle, 234.36 kg with rider, linear tyres a priori (Tables 3.7, 3.8)"

#: Table 3.8 a-priori linear tyre coefficients (N/rad)
A_PRIORI = {"cf1": 14900.0, "cr1": 27296.0, "cf2": 927.0, "cr2": 1527.0}
#: Table 3.10 coefficients after the thesis's sensitivity test (N/rad)
TABLE_3_10 = {"cf1": 37700.0, "cr1": 58100.0, "cf2": 600.0, "cr2": 1300.0}
CASTER_DEG = 27.72


def build() -> dict:
    """The preset as a plain dict (validated by :func:`ecobench.params.presets.load_preset`)."""
    return {
        "meta": {"name": "lateral-study", "preset": "lateral-study", "description": SUMMARY},
        "vehicle": {
            "name": "lateral-study motorcycle (thesis §3.4)",
            "mass_kg": 234.36, "frontal_area_m2": 0.6, "drag_coefficient": 0.52,
            "air_density_kg_m3": 1.167, "wheel_radius_m": 0.29, "gravity_mps2": 9.81,
            "rolling_mu0": 0.008, "rolling_mu1_s2_per_m2": 7e-6,
            "torque_min_nm": -220.0, "torque_max_nm": 280.0, "speed_min_mps": 0.0, "speed_max_mps": 30.0,
            "sources": {
                "mass_kg": "Table 3.7 (M, with rider)", "frontal_area_m2": "Table 3.7 (A_f)",
                "drag_coefficient": "Table 3.7 (C_d)", "air_density_kg_m3": "Table 3.7 (rho)",
                "wheel_radius_m": "Table 3.7 (Rwr)", "gravity_mps2": "Table 3.7 (g)",
                "rolling_mu0": "Table 3.7 (mu_0)", "rolling_mu1_s2_per_m2": "Table 3.7 (mu_1)",
                "torque_min_nm": "assumed: not published for this study; Table 4.5 bounds of the simulated motorcycle",
                "torque_max_nm": "assumed: not published for this study; Table 4.5 bounds of the simulated motorcycle",
                "speed_max_mps": "assumed: not published for this study; Table 4.5 bound",
            },
        },
        "lateral": {
            "lf_m": 0.56, "lr_m": 0.81, "yaw_inertia_kg_m2": 14.0, "caster_rad": math.radians(CASTER_DEG),
            "sources": {
                "lf_m": "Table 3.7 (Lf)", "lr_m": "Table 3.7 (Lr)", "yaw_inertia_kg_m2": "Table 3.7 (I_zz)",
                "caster_rad": "Table 3.7 (epsilon = 27.72 deg)",
            },
        },
        "tyre": {
            "front_cornering_n_per_rad": A_PRIORI["cf1"], "rear_cornering_n_per_rad": A_PRIORI["cr1"],
            "front_camber_n_per_rad": A_PRIORI["cf2"], "rear_camber_n_per_rad": A_PRIORI["cr2"],
            "sources": {
                "front_cornering_n_per_rad": "Table 3.8 (C_f1 a priori); Table 3.10 tuned: 37700",
                "rear_cornering_n_per_rad": "Table 3.8 (C_r1 a priori); Table 3.10 tuned: 58100",
                "front_camber_n_per_rad": "Table 3.8 (C_f2 a priori); Table 3.10 tuned: 600",
                "rear_camber_n_per_rad": "Table 3.8 (C_r2 a priori); Table 3.10 tuned: 1300",
            },
        },
    }
