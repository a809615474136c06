"""Pieces shared by the presets: the Table 3.4 temperature tables and a Li-ion OCV curve."""

from __future__ import annotations

#: Table 3.4, temperatures in C.
TABLE_3_4_TEMPERATURE_C = [-15, -10, -5, 0, 5, 10, 15, 20, 25, 30, 35, 40]
#: Table 3.4 "Battery Resistance [%]" relative to 25 C. The 20 C entry (114 %, 0.31 Ohm) is
#: inconsistent with its own ohm value (0.31 < 0.35 at 25 C); the percentage is kept as printed.
BATTERY_RESISTANCE_PCT = [733, 497, 358, 269, 207, 163, 130, 114, 100, 91, 84, 77]
#: Table 3.4 "Battery Capacity [%]" relative to 25 C.
BATTERY_CAPACITY_PCT = [71, 75, 78, 82, 86, 89, 93, 97, 100, 104, 107, 109]
#: Table 3.4 inverter device resistance in mOhm, -15 C .. 100 C in 5 C steps. The 20, 95 and 100 C
#: entries print no ohm value; their percentages (97, 160, 165 % of 10 mOhm) are used.
RDS_ON_TEMPERATURE_C = list(range(-15, 101, 5))
RDS_ON_MOHM = [8, 8.2, 8.5, 8.7, 9, 9.2, 9.5, 9.7, 10, 10.5, 11, 11.5, 12, 12.2, 12.5, 12.7, 13,
               13.5, 14, 14.5, 15, 15.5, 16, 16.5]

#: Open-circuit voltage of one Li-ion (LiCoO2) cell versus SoC. The thesis does not publish the
#: curve of its LIR18650 cell; this is a generic shape between 3.0 V (empty) and 4.2 V (full) with
#: 3.6-3.7 V over the plateau, scaled to the pack's series count by the presets.
CELL_OCV_SOC = [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0]
CELL_OCV_V = [3.00, 3.30, 3.45, 3.55, 3.61, 3.66, 3.71, 3.77, 3.85, 3.94, 4.04, 4.10, 4.20]


def battery_tables() -> dict:
    """Table 3.4 battery resistance and capacity multipliers (1.0 at 25 C)."""
    return {
        "resistance_factor_table": {
            "x": TABLE_3_4_TEMPERATURE_C, "y": [p / 100 for p in BATTERY_RESISTANCE_PCT],
            "x_name": "temperature_c", "y_name": "r0_factor", "extrapolation_margin": 5.0,
        },
        "capacity_factor_table": {
            "x": TABLE_3_4_TEMPERATURE_C, "y": [p / 100 for p in BATTERY_CAPACITY_PCT],
            "x_name": "temperature_c", "y_name": "capacity_factor", "extrapolation_margin": 5.0,
        },
    }


def rds_on_table() -> dict:
    """Table 3.4 MOSFET on-resistance in ohm versus temperature."""
    return {
        "x": RDS_ON_TEMPERATURE_C, "y": [m / 1000 for m in RDS_ON_MOHM],
        "x_name": "temperature_c", "y_name": "rds_on_ohm", "extrapolation_margin": 5.0,
    }


def pack_ocv(cells_series: int) -> dict:
    """OCV table of ``cells_series`` cells in series."""
    return {"soc": CELL_OCV_SOC, "volts": [round(v * cells_series, 4) for v in CELL_OCV_V]}
