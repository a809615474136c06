"""Longitudinal vehicle model (docs/method.md §1, thesis §2.4, §4.3.1).

    dd/dt = v
    dv/dt = (T / Rw - F_aero - F_roll - F_grade) / m
    F_aero  = 0.5 rho Cd Af v_rel |v_rel|,   v_rel = v + v_wind cos(alpha_air)
    F_roll  = (mu0 + mu1 v^2) m g cos(theta)
    F_grade = m g sin(theta),                theta = atan(grade_pct / 100)

Resistances oppose motion (the physically consistent form docs/method.md §1 asks for). Written with plain
arithmetic (``abs``, ``**``) so the same functions take Python floats (the plant's hot path) and
numpy arrays.
"""

from __future__ import annotations

from numpy.typing import ArrayLike


def grade_sin_cos(grade_pct: ArrayLike):
    """``(sin(theta), cos(theta))`` of the road angle for a grade in percent (rise / run * 100).

    Example
    -------
    >>> s, c = grade_sin_cos(100.0)
    >>> round(s, 6), round(c, 6)
    (0.707107, 0.707107)
    """
    g = grade_pct / 100.0
    c = 1.0 / (1.0 + g * g) ** 0.5
    return g * c, c


def road_load_force_n(speed_mps: ArrayLike, grade_pct: ArrayLike, vehicle):
    """Aerodynamic + rolling + grade force (N) resisting motion at ``speed_mps`` on ``grade_pct``.

    Parameters
    ----------
    speed_mps : float or array
        Vehicle speed (m/s), >= 0.
    grade_pct : float or array
        Road grade in percent, positive uphill.
    vehicle : ecobench.params.schema.Vehicle
        The ``[vehicle]`` table.

    Returns
    -------
    float or array
        Total resisting force in N (negative downhill when the grade outweighs the rest).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> round(road_load_force_n(10.0, 0.0, load_preset("forest-litio").vehicle), 3)
    30.85
    """
    sin_t, cos_t = grade_sin_cos(grade_pct)
    return aero_force_n(speed_mps, vehicle) + rolling_force_n(speed_mps, cos_t, vehicle) + grade_force_n(sin_t, vehicle)


def aero_force_n(speed_mps: ArrayLike, vehicle):
    """Aerodynamic drag (N) on the air-relative speed; a head wind adds to it."""
    vh = vehicle
    v_rel = speed_mps + vh.wind_speed_mps * _cos(vh.wind_angle_rad)
    return 0.5 * vh.air_density_kg_m3 * vh.drag_coefficient * vh.frontal_area_m2 * v_rel * abs(v_rel)


def rolling_force_n(speed_mps: ArrayLike, cos_theta: ArrayLike, vehicle):
    """Rolling resistance (N), ``(mu0 + mu1 v^2) m g cos(theta)``."""
    vh = vehicle
    return (vh.rolling_mu0 + vh.rolling_mu1_s2_per_m2 * speed_mps * speed_mps) * vh.mass_kg * vh.gravity_mps2 * cos_theta


def grade_force_n(sin_theta: ArrayLike, vehicle):
    """Grade force (N), ``m g sin(theta)``; negative downhill."""
    return vehicle.mass_kg * vehicle.gravity_mps2 * sin_theta


def acceleration_mps2(speed_mps: ArrayLike, wheel_torque_nm: ArrayLike, grade_pct: ArrayLike, vehicle):
    """dv/dt (m/s^2) for a wheel torque (Nm, positive traction) at a speed on a grade.

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> vh = load_preset("forest-litio").vehicle
    >>> round(acceleration_mps2(0.0, 58.0, 0.0, vh), 4)  # 100 N of traction from rest
    0.5882
    """
    return (wheel_torque_nm / vehicle.wheel_radius_m - road_load_force_n(speed_mps, grade_pct, vehicle)) / vehicle.mass_kg


def wheel_torque_for_nm(speed_mps: ArrayLike, accel_mps2: ArrayLike, grade_pct: ArrayLike, vehicle):
    """Wheel torque (Nm) that gives acceleration ``accel_mps2`` at ``speed_mps`` (inverse model)."""
    return (vehicle.mass_kg * accel_mps2 + road_load_force_n(speed_mps, grade_pct, vehicle)) * vehicle.wheel_radius_m


def _cos(angle_rad: float) -> float:
    import math

    return math.cos(angle_rad)
