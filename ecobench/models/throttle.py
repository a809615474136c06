"""Throttle voltage <-> wheel speed (docs/method.md §7, thesis eq. 5.1).

Between the dead band and saturation the speed follows the voltage linearly,
``V = volts_per_mps * v + offset_v``; below ``dead_band_v`` the motor does not turn, above
``saturation_v`` the speed no longer rises.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def throttle_speed(
    voltage_v: ArrayLike, volts_per_mps: float, offset_v: float, dead_band_v: float, saturation_v: float
) -> np.ndarray:
    """Steady-state wheel speed (m/s) for a throttle voltage.

    Example
    -------
    >>> float(throttle_speed(2.0, 1 / 9.23, 12.4 / 9.23, 1.35, 2.65))  # doctest: +ELLIPSIS
    6.06...
    """
    v = np.clip(np.asarray(voltage_v, dtype=float), None, saturation_v)
    speed = (v - offset_v) / volts_per_mps
    return np.where(np.asarray(voltage_v) < dead_band_v, 0.0, np.maximum(speed, 0.0))


def throttle_voltage(
    speed_mps: ArrayLike, volts_per_mps: float, offset_v: float, dead_band_v: float, saturation_v: float
) -> np.ndarray:
    """Voltage to command for a wheel speed, clipped to ``[dead_band_v, saturation_v]``.

    A speed of zero (or below) maps to 0 V: the throttle released, under the dead band.
    """
    s = np.asarray(speed_mps, dtype=float)
    v = np.clip(volts_per_mps * s + offset_v, dead_band_v, saturation_v)
    return np.where(s <= 0.0, 0.0, v)
