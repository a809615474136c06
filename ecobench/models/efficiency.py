"""Paraboloid motor efficiency model (docs/method.md §3, thesis §4.2).

    eta(n, T) = B0 - B1 (n - n_c)^2 - B2 (T - T_c)^2      [percent]

``n`` is the motor speed in rpm, ``T`` the shaft torque in Nm (B1 goes with speed, B2 with
torque). Written with plain arithmetic so the same function evaluates numpy arrays and CasADi
symbols.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

RAD_S_PER_RPM = 2.0 * np.pi / 60.0


def paraboloid_pct(
    speed_rpm: ArrayLike,
    torque_nm: ArrayLike,
    b0_pct: float,
    b1_per_rpm2: float,
    b2_per_nm2: float,
    speed_center_rpm: float,
    torque_center_nm: float,
):
    """Unclipped paraboloid efficiency in percent (numpy arrays or CasADi expressions).

    Example
    -------
    >>> float(paraboloid_pct(157.65, 73.2, 95.79, 1.3149e-4, 0.0013, 157.65, 73.2))
    95.79
    """
    dn = speed_rpm - speed_center_rpm
    dt = torque_nm - torque_center_nm
    return b0_pct - b1_per_rpm2 * dn * dn - b2_per_nm2 * dt * dt


def efficiency_pct(speed_rpm: ArrayLike, torque_nm: ArrayLike, section) -> np.ndarray:
    """Efficiency (percent) from an ``[efficiency]`` section, clipped to ``[floor_pct, b0_pct]``.

    ``|T|`` is used so that braking reads the motoring map (docs/method.md §2), as the thesis does when no
    generating map is given.
    """
    eta = paraboloid_pct(
        np.asarray(speed_rpm, dtype=float), np.abs(np.asarray(torque_nm, dtype=float)),
        section.b0_pct, section.b1_per_rpm2, section.b2_per_nm2,
        section.speed_center_rpm, section.torque_center_nm,
    )
    return np.clip(eta, section.floor_pct, section.b0_pct)


def wheel_speed_to_rpm(speed_mps: ArrayLike, wheel_radius_m: float):
    """Hub-motor speed (rpm) for a wheel speed (m/s)."""
    return speed_mps / wheel_radius_m / RAD_S_PER_RPM
