"""Synthetic motor efficiency maps with known truth (tests, benchmarks, shipped examples).

Two kinds:

* :func:`paraboloid_map`: the paraboloid of docs/method.md §3 itself on a grid, plus seeded Gaussian noise
  (the fit must give the parameters back).
* :func:`loss_model_map`: a map from a physical loss model of a hub motor, copper losses
  ``k_cu T^2``, iron losses ``k_fe n^1.5``, friction ``k_fr n`` and, optionally, the copper
  losses of field weakening ``k_fw (n - n_b)^2`` above a base speed ``n_b``; cells above the
  torque limit ``min(T_max, P_max / omega)`` are NaN, as an FEA export leaves them blank. It is
  not a paraboloid, so a fit can only be judged against the least-squares optimum.

Why the field-weakening term: with copper, iron and friction only (or with any speed loss
growing no faster than ``n^2``, e.g. eddy currents at constant flux) the map has no interior
efficiency maximum. The maximum over torque at speed ``n`` lies where the copper loss equals the
speed losses ``F(n)``, and along that ridge the efficiency keeps rising with speed unless
``n F'(n) > 2 F(n)`` somewhere; the island then sits against the torque limit. Above the base
speed a voltage-limited drive injects demagnetising (d-axis) current growing with the speed, a
copper loss that grows faster than ``n^2`` relative to its onset, which closes the island.

Both return a tidy frame (``speed_rpm``, ``torque_nm``, ``efficiency_pct``) of every grid node.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ecobench.models.efficiency import RAD_S_PER_RPM, paraboloid_pct

#: the thesis's paraboloid fitted to its 3 kW hub-motor FEA map (Table 4.2, docs/method.md §3 reading)
THESIS_PARABOLOID = {
    "b0_pct": 95.79, "b1_per_rpm2": 1.3149e-4, "b2_per_nm2": 0.0013,
    "speed_center_rpm": 157.65, "torque_center_nm": 73.2,
}

#: loss coefficients giving a ~3 kW hub motor peaking near 90 % (illustrative, not measured)
HUB_MOTOR_LOSSES = {
    "copper_w_per_nm2": 0.016, "iron_w_per_rpm1p5": 0.014, "friction_w_per_rpm": 0.10,
    "power_max_w": 3000.0, "torque_max_nm": 185.0,
}

#: optional loss-model keys and their defaults (off): field-weakening copper loss
#: ``field_weakening_w_per_rpm2 * max(0, n - base_speed_rpm)^2``
FIELD_WEAKENING_DEFAULTS = {"field_weakening_w_per_rpm2": 0.0, "base_speed_rpm": 0.0}


def _grid(speed_max_rpm: float, torque_min_nm: float, torque_max_nm: float, n_speed: int, n_torque: int,
          zero_axes: bool = True):
    """Speed x torque grid; without ``zero_axes`` the zero-speed column and zero-torque row are
    left out (an FEA export starts at its first computed point, not at the origin)."""
    speed = np.linspace(0.0, speed_max_rpm, n_speed)
    torque = np.linspace(torque_min_nm, torque_max_nm, n_torque)
    if not zero_axes:
        speed, torque = speed[np.abs(speed) > 1e-9], torque[np.abs(torque) > 1e-9]
    return np.meshgrid(speed, torque)


def paraboloid_map(
    seed: int,
    *,
    params: dict | None = None,
    speed_max_rpm: float = 800.0,
    torque_max_nm: float = 185.0,
    n_speed: int = 41,
    n_torque: int = 38,
    noise_pct: float = 0.5,
) -> pd.DataFrame:
    """An exact paraboloid on a speed x torque grid with Gaussian noise (standard deviation
    ``noise_pct`` percentage points), clipped to 0-100 %.

    Example
    -------
    >>> m = paraboloid_map(seed=1, noise_pct=0.0)
    >>> round(float(m.efficiency_pct.max()), 1)
    95.8
    """
    p = dict(THESIS_PARABOLOID if params is None else params)
    rng = np.random.default_rng(seed)
    ss, tt = _grid(speed_max_rpm, 0.0, torque_max_nm, n_speed, n_torque)
    eta = paraboloid_pct(ss, tt, **p) + rng.normal(0.0, noise_pct, ss.shape)
    return pd.DataFrame({"speed_rpm": ss.ravel(), "torque_nm": tt.ravel(),
                         "efficiency_pct": np.clip(eta, 0.0, 100.0).ravel()})


def loss_model_loss_w(speed_rpm: np.ndarray, torque_nm: np.ndarray, losses: dict | None = None) -> np.ndarray:
    """Loss power (W) of the loss model: ``k_cu T^2 + k_fe n^1.5 + k_fr n + k_fw max(0, n - n_b)^2``
    (the last term only when ``losses`` gives ``field_weakening_w_per_rpm2``)."""
    c = FIELD_WEAKENING_DEFAULTS | dict(HUB_MOTOR_LOSSES if losses is None else losses)
    n = np.abs(np.asarray(speed_rpm, dtype=float))
    t = np.asarray(torque_nm, dtype=float)
    above_base = np.maximum(n - c["base_speed_rpm"], 0.0)
    return (c["copper_w_per_nm2"] * t**2 + c["iron_w_per_rpm1p5"] * n**1.5 + c["friction_w_per_rpm"] * n
            + c["field_weakening_w_per_rpm2"] * above_base**2)


def loss_model_efficiency_pct(speed_rpm: np.ndarray, torque_nm: np.ndarray, losses: dict | None = None) -> np.ndarray:
    """Efficiency (percent) of the loss model; motoring P_mech / (P_mech + P_loss), generating
    (P_mech < 0) (|P_mech| - P_loss) / |P_mech| (floored at 0). Zero at zero speed or torque."""
    n = np.abs(np.asarray(speed_rpm, dtype=float))
    t = np.asarray(torque_nm, dtype=float)
    p_mech = t * n * RAD_S_PER_RPM
    p_loss = loss_model_loss_w(n, t, losses)
    with np.errstate(invalid="ignore", divide="ignore"):
        motoring = p_mech / (p_mech + p_loss)
        generating = (np.abs(p_mech) - p_loss) / np.abs(p_mech)
    eta = np.where(p_mech > 0, motoring, np.where(p_mech < 0, generating, 0.0))
    return 100.0 * np.clip(np.nan_to_num(eta, nan=0.0), 0.0, 1.0)


def torque_limit_nm(speed_rpm: np.ndarray, losses: dict | None = None) -> np.ndarray:
    """The loss model's torque limit: ``min(T_max, P_max / omega)``."""
    c = dict(HUB_MOTOR_LOSSES if losses is None else losses)
    omega = np.abs(np.asarray(speed_rpm, dtype=float)) * RAD_S_PER_RPM
    with np.errstate(divide="ignore"):
        return np.minimum(c["torque_max_nm"], np.where(omega > 0, c["power_max_w"] / np.maximum(omega, 1e-12), np.inf))


def loss_model_map(
    seed: int,
    *,
    losses: dict | None = None,
    speed_max_rpm: float = 800.0,
    torque_min_nm: float = 0.0,
    n_speed: int = 41,
    n_torque: int = 38,
    noise_pct: float = 0.0,
    zero_axes: bool = False,
) -> pd.DataFrame:
    """A map from the copper/iron/friction (optionally field-weakening) loss model with a
    torque-limit boundary.

    Parameters
    ----------
    seed
        Seed of the optional Gaussian noise (``noise_pct`` percentage points).
    torque_min_nm
        Lowest torque of the grid; below zero adds a generating region (limit mirrored).
    zero_axes
        Include the zero-speed column and zero-torque row (efficiency 0 there).

    Returns
    -------
    pandas.DataFrame
        Every grid node; ``efficiency_pct`` is NaN above the torque limit.

    Example
    -------
    >>> m = loss_model_map(seed=1)
    >>> bool(m.efficiency_pct.isna().any()), round(float(m.efficiency_pct.max()))
    (True, 93)
    """
    c = dict(HUB_MOTOR_LOSSES if losses is None else losses)
    rng = np.random.default_rng(seed)
    ss, tt = _grid(speed_max_rpm, torque_min_nm, c["torque_max_nm"], n_speed, n_torque, zero_axes)
    eta = loss_model_efficiency_pct(ss, tt, c) + rng.normal(0.0, noise_pct, ss.shape)
    eta = np.clip(eta, 0.0, 100.0)
    eta[np.abs(tt) > torque_limit_nm(ss, c) + 1e-9] = np.nan
    return pd.DataFrame({"speed_rpm": ss.ravel(), "torque_nm": tt.ravel(), "efficiency_pct": eta.ravel()})
