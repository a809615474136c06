"""Rotor-blocking bench logs (thesis §5.2.4): the time series of the test, or steady points
already reduced from one, in SI units (speed at the wheel in m/s, load torque at the shaft in Nm).

:func:`load_torque_limit_input` reads either: a time series (``time_s`` or ``time_ms``, a speed
column, and ``torque_nm`` or ``brake_current_a`` with the brake model
``torque = torque_per_amp * I + friction_nm``), or already-reduced steady points (no time column;
optional ``speed_sd_mps``, ``torque_sd_nm`` and ``n_samples``). Bad input is refused with one
line naming the file, column and row.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ecobench.data.tables import numeric_column, pick_column, read_table, require_increasing, speed_column
from ecobench.errors import InputError

#: a load reading this far below zero is a sign error, not noise around a zero load
NEGATIVE_TORQUE_TOLERANCE_NM = 0.5


@dataclass
class RotorBlockingLog:
    """A rotor-blocking time series in SI units (speed at the wheel, load torque at the shaft)."""

    time_s: np.ndarray
    speed_mps: np.ndarray
    torque_nm: np.ndarray
    load_column: str = "torque_nm"
    where: str = "log"


@dataclass
class SteadyPoints:
    """Steady (speed, torque) points with their spread (standard deviations within the segment).

    ``n_samples`` is the number of log samples averaged (1 for points given directly);
    ``start_s``/``end_s`` are NaN for points given directly.
    """

    speed_mps: np.ndarray
    torque_nm: np.ndarray
    speed_sd_mps: np.ndarray
    torque_sd_nm: np.ndarray
    n_samples: np.ndarray
    start_s: np.ndarray
    end_s: np.ndarray
    where: str = "points"

    @property
    def size(self) -> int:
        return int(self.speed_mps.size)

    @property
    def speed_se_mps(self) -> np.ndarray:
        return self.speed_sd_mps / np.sqrt(self.n_samples)

    @property
    def torque_se_nm(self) -> np.ndarray:
        return self.torque_sd_nm / np.sqrt(self.n_samples)

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame({
            "speed_mps": self.speed_mps, "torque_nm": self.torque_nm, "speed_sd_mps": self.speed_sd_mps,
            "torque_sd_nm": self.torque_sd_nm, "n_samples": self.n_samples, "start_s": self.start_s, "end_s": self.end_s,
        })


def _speed(frame: pd.DataFrame, where: str, wheel_radius_m: float | None, pole_pairs: int | None = None) -> tuple[np.ndarray, str]:
    speed, col = speed_column(frame, wheel_radius_m=wheel_radius_m, pole_pairs=pole_pairs)
    if (speed < 0).any():
        row = int(np.flatnonzero(speed < 0)[0]) + 2
        raise InputError(f"{where}: column '{col}' row {row}: negative speed {speed[row - 2]:g}; expected >= 0")
    return speed, col


def _torque(frame: pd.DataFrame, where: str, torque_per_amp: float | None, friction_nm: float) -> tuple[np.ndarray, str]:
    col = pick_column(frame, ["torque_nm", "brake_current_a"], what="brake load")
    values = numeric_column(frame, col)
    if col == "brake_current_a":
        if torque_per_amp is None:
            raise InputError(f"{where}: column 'brake_current_a' needs the brake model `torque_per_amp` (and `friction_nm`)")
        values = torque_per_amp * values + friction_nm
    bad = values < -NEGATIVE_TORQUE_TOLERANCE_NM
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{where}: column '{col}' row {row + 2}: negative load torque {values[row]:.4g} Nm; "
            "the brake load must be >= 0 (wrong sign or brake model?)"
        )
    return values, col


def load_rotor_blocking_log(
    path: str | os.PathLike,
    *,
    wheel_radius_m: float | None = None,
    torque_per_amp: float | None = None,
    friction_nm: float = 0.0,
    pole_pairs: int | None = None,
    columns: Mapping[str, str] | None = None,
) -> RotorBlockingLog:
    """Read a rotor-blocking time series.

    Raises
    ------
    InputError
        Missing columns, NaN gaps or text cells (with the row), unsorted or repeated time,
        negative speeds or torques, ``speed_rpm`` without a wheel radius, ``brake_current_a``
        without a brake model. ``columns`` maps canonical names to the file's (:func:`read_table`);
        ``erpm`` needs ``pole_pairs`` (:func:`~ecobench.data.tables.speed_column`).
    """
    frame = read_table(path, min_rows=2, columns=columns)
    where = frame.attrs["path"]
    time_col = pick_column(frame, ["time_s", "time_ms"], what="time")
    time = numeric_column(frame, time_col) * (1e-3 if time_col == "time_ms" else 1.0)
    require_increasing(time, where=where, column=time_col)
    speed, _ = _speed(frame, where, wheel_radius_m, pole_pairs)
    torque, load_col = _torque(frame, where, torque_per_amp, friction_nm)
    return RotorBlockingLog(time, speed, torque, load_col, where)


def load_steady_points(
    path: str | os.PathLike,
    *,
    wheel_radius_m: float | None = None,
    torque_per_amp: float | None = None,
    friction_nm: float = 0.0,
    pole_pairs: int | None = None,
    columns: Mapping[str, str] | None = None,
) -> SteadyPoints:
    """Read already-reduced steady points: a speed column, a load column, optional spreads.

    Optional columns ``speed_sd_mps``, ``torque_sd_nm`` (standard deviations) and ``n_samples``.
    """
    frame = read_table(path, min_rows=1, columns=columns)
    where = frame.attrs["path"]
    speed, _ = _speed(frame, where, wheel_radius_m, pole_pairs)
    torque, _ = _torque(frame, where, torque_per_amp, friction_nm)
    n = speed.size

    def optional(name: str, default: float) -> np.ndarray:
        if name not in frame.columns:
            return np.full(n, default)
        vals = numeric_column(frame, name)
        if (vals < 0).any():
            row = int(np.flatnonzero(vals < 0)[0]) + 2
            raise InputError(f"{where}: column '{name}' row {row}: negative value; expected >= 0")
        return vals

    count = optional("n_samples", 1.0)
    if (count < 1).any():
        raise InputError(f"{where}: column 'n_samples' must be >= 1")
    return SteadyPoints(speed, torque, optional("speed_sd_mps", 0.0), optional("torque_sd_nm", 0.0), count,
                        np.full(n, np.nan), np.full(n, np.nan), where)


def load_torque_limit_input(path: str | os.PathLike, **kwargs) -> RotorBlockingLog | SteadyPoints:
    """A time series when the file has a ``time_s`` (or ``time_ms``) column, otherwise steady points."""
    header = read_table(path, min_rows=1, columns=kwargs.get("columns")).columns
    if "time_s" in header or "time_ms" in header:
        return load_rotor_blocking_log(path, **kwargs)
    return load_steady_points(path, **kwargs)
