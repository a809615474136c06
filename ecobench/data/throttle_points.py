"""Steady-state throttle points (thesis §5.2.3): the accelerator voltage commanded and the wheel
speed the motor settled to, speed in m/s.

Columns: ``voltage_v`` and ``speed_mps`` (or ``speed_kmh``, or ``speed_rpm`` with the wheel radius).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from ecobench.data.tables import numeric_column, pick_column, read_table, require_increasing
from ecobench.errors import InputError

#: speed columns accepted, with the factor to m/s (rpm needs the wheel radius)
SPEED_COLUMNS = ("speed_mps", "speed_kmh", "speed_rpm")


class ThrottlePoints(NamedTuple):
    """Steady points, voltage increasing: ``voltage_v`` (V) and ``speed_mps`` (m/s)."""

    voltage_v: np.ndarray
    speed_mps: np.ndarray


def load_throttle_points(path: str | os.PathLike, wheel_radius_m: float | None = None) -> ThrottlePoints:
    """Read steady-state points: ``voltage_v`` and a speed column, speed returned in m/s.

    Raises
    ------
    InputError
        Missing columns (with a suggestion), non-numeric or missing values, unsorted or repeated
        voltages, negative speeds, ``speed_rpm`` without a wheel radius.
    """
    frame = read_table(path, min_rows=1)
    volts = numeric_column(frame, pick_column(frame, ["voltage_v"], what="throttle voltage"))
    col = pick_column(frame, list(SPEED_COLUMNS), what="steady speed")
    speed = numeric_column(frame, col)
    if col == "speed_kmh":
        speed = speed / 3.6
    elif col == "speed_rpm":
        if wheel_radius_m is None:
            raise InputError(f"{path}: column 'speed_rpm' needs the wheel radius `wheel_radius_m` to convert to m/s")
        speed = speed * 2 * np.pi / 60 * wheel_radius_m
    require_increasing(volts, where=str(path), column="voltage_v")
    if (speed < 0).any():
        row = int(np.flatnonzero(speed < 0)[0]) + 2
        raise InputError(f"{path}: column '{col}' row {row}: negative speed; expected >= 0")
    return ThrottlePoints(volts, speed)
