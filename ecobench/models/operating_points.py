"""Motor operating points (speed, torque) of a drive cycle from the longitudinal model (docs/method.md §1).

The wheel torque that makes the vehicle follow a speed trace is

    T = Rw * (m dv/dt + F_aero + F_roll + F_grade)
    F_aero  = 0.5 rho Cd Af v_rel |v_rel|,   v_rel = v + v_wind cos(alpha_air)
    F_roll  = (mu0 + mu1 v^2) m g cos(theta)
    F_grade = m g sin(theta)

and, for a hub motor, the motor speed is the wheel speed ``v / Rw`` (a gear ratio multiplies the
speed and divides the torque). This is the inverse
(quasi-static) use of the model, which is all the efficiency error analysis (thesis §4.2.1)
needs; the forward plant for a trip lives elsewhere.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from ecobench.errors import InputError
from ecobench.models.efficiency import wheel_speed_to_rpm
from ecobench.models.vehicle import aero_force_n, grade_force_n, grade_sin_cos, rolling_force_n

#: below this speed (m/s) with no acceleration the vehicle is standing: the brakes hold it
STANDSTILL_MPS = 1e-3


def resistance_force_n(speed_mps: ArrayLike, vehicle, grade_pct: ArrayLike = 0.0) -> np.ndarray:
    """Aerodynamic + rolling + grade force (N) opposing motion at speed ``speed_mps``.

    ``vehicle`` is a ``[vehicle]`` section (:class:`ecobench.params.schema.Vehicle`).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> veh = load_preset("forest-litio").vehicle
    >>> round(float(resistance_force_n(10.0, veh)), 2)
    30.85
    """
    v = np.asarray(speed_mps, dtype=float)
    sin_t, cos_t = grade_sin_cos(np.asarray(grade_pct, dtype=float))
    rolling = np.where(v > STANDSTILL_MPS, rolling_force_n(v, cos_t, vehicle), 0.0)  # no rolling loss while standing
    return aero_force_n(v, vehicle) + rolling + grade_force_n(sin_t, vehicle)


def wheel_torque_nm(speed_mps: ArrayLike, accel_mps2: ArrayLike, vehicle, grade_pct: ArrayLike = 0.0) -> np.ndarray:
    """Wheel torque (Nm) that gives acceleration ``accel_mps2`` at ``speed_mps``; zero at standstill."""
    v = np.asarray(speed_mps, dtype=float)
    a = np.asarray(accel_mps2, dtype=float)
    torque = vehicle.wheel_radius_m * (vehicle.mass_kg * a + resistance_force_n(v, vehicle, grade_pct))
    return np.where((v <= STANDSTILL_MPS) & (a <= 0), 0.0, torque)


def cycle_operating_points(cycle, vehicle, route=None, dt_s: float = 1.0, gear_ratio: float = 1.0) -> pd.DataFrame:
    """Operating points of a drive cycle driven by ``vehicle``.

    Parameters
    ----------
    cycle
        A :class:`ecobench.data.cycles.Cycle`; resampled every ``dt_s`` seconds.
    vehicle
        ``[vehicle]`` section: mass, drag, rolling resistance, wheel radius, torque limits.
    route
        Optional :class:`ecobench.data.cycles.Route` (grade by distance); flat road otherwise.
    gear_ratio
        Motor turns per wheel turn (1 for a hub motor, the thesis's case); motor torque is the
        wheel torque divided by it (gear losses neglected).

    Returns
    -------
    pandas.DataFrame
        ``time_s, speed_mps, accel_mps2, grade_pct, torque_demand_nm, wheel_torque_nm,
        torque_nm, speed_rpm, clipped``: ``wheel_torque_nm`` is the demand clipped to
        ``[torque_min_nm, torque_max_nm]`` (beyond the minimum the friction brake takes over;
        beyond the maximum the cycle cannot be followed, ``clipped`` says where); ``torque_nm``
        and ``speed_rpm`` are at the motor.
    """
    if not gear_ratio > 0:
        raise InputError(f"`gear_ratio` {gear_ratio:g}: must be > 0")
    c = cycle.resample(dt_s)
    t, v = c.time_s, np.maximum(c.speed_mps, 0.0)
    accel = np.gradient(v, t) if t.size > 1 else np.zeros_like(v)
    if route is not None:
        distance = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
        grade = route.grade_at(distance + route.distance_m[0], repeat=True)
    else:
        grade = np.zeros_like(v)
    demand = wheel_torque_nm(v, accel, vehicle, grade)
    torque = np.clip(demand, vehicle.torque_min_nm, vehicle.torque_max_nm)
    return pd.DataFrame({
        "time_s": t, "speed_mps": v, "accel_mps2": accel, "grade_pct": grade,
        "torque_demand_nm": demand, "wheel_torque_nm": torque, "torque_nm": torque / gear_ratio,
        "speed_rpm": wheel_speed_to_rpm(v, vehicle.wheel_radius_m) * gear_ratio,
        "clipped": np.abs(torque - demand) > 1e-9,
    })
