"""Steady-state throttle points (thesis §5.2.3): the accelerator voltage commanded and the wheel
speed the motor settled to, speed in m/s.

Columns: ``voltage_v`` and ``speed_mps`` (or ``speed_kmh``, or ``speed_rpm`` with the wheel
radius, or ``erpm`` with the pole pairs and the wheel radius). A file with a ``time_s`` (or
``time_ms``) column is a time series (a ride or bench log): it is reduced to its steady
segments (voltage held, speed settled) first, one point per segment.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ecobench.data.tables import numeric_column, pick_column, read_table, require_increasing, speed_column
from ecobench.errors import InputError

#: speed columns accepted (rpm and erpm need the wheel radius, erpm also the pole pairs)
SPEED_COLUMNS = ("speed_mps", "speed_kmh", "speed_rpm", "erpm")
#: steady segments whose mean voltages differ by less than this are one point (V)
SAME_VOLTAGE_V = 1e-3


class ThrottlePoints(NamedTuple):
    """Steady points, voltage increasing: ``voltage_v`` (V) and ``speed_mps`` (m/s)."""

    voltage_v: np.ndarray
    speed_mps: np.ndarray


def load_throttle_points(
    path: str | os.PathLike,
    wheel_radius_m: float | None = None,
    *,
    pole_pairs: int | None = None,
    columns: Mapping[str, str] | None = None,
    min_duration_s: float = 3.0,
    window_s: float = 2.0,
) -> ThrottlePoints:
    """Read steady-state points (or a time series reduced to them), speed returned in m/s.

    Parameters
    ----------
    path
        CSV file, or ``-`` for standard input (separator and decimal comma detected).
    wheel_radius_m, pole_pairs
        For ``speed_rpm`` / ``erpm`` columns (:func:`~ecobench.data.tables.speed_column`).
    columns
        ``{KEY: NAME}``: canonical column -> the name in this file.
    min_duration_s, window_s
        Steady-segment detection of a time series (:func:`ecobench.data.steady_segments.find_steady_segments`).

    Raises
    ------
    InputError
        Missing columns (with a suggestion), non-numeric or missing values, unsorted or repeated
        voltages, negative speeds, a speed column without what converts it, a time series with
        no steady segment.
    """
    frame = read_table(path, min_rows=1, columns=columns)
    where = frame.attrs["path"]
    volts = numeric_column(frame, pick_column(frame, ["voltage_v"], what="throttle voltage"))
    speed, col = speed_column(frame, wheel_radius_m=wheel_radius_m, pole_pairs=pole_pairs, what="steady speed")
    if (speed < 0).any():
        row = int(np.flatnonzero(speed < 0)[0]) + 2
        raise InputError(f"{where}: column '{col}' row {row}: negative speed; expected >= 0")
    if "time_s" in frame.columns or "time_ms" in frame.columns:
        time_col = "time_s" if "time_s" in frame.columns else "time_ms"
        time = numeric_column(frame, time_col) * (1e-3 if time_col == "time_ms" else 1.0)
        require_increasing(time, where=where, column=time_col)
        return steady_throttle_points(time, volts, speed, where=where, min_duration_s=min_duration_s, window_s=window_s)
    require_increasing(volts, where=where, column="voltage_v")
    return ThrottlePoints(volts, speed)


def steady_throttle_points(
    time_s: np.ndarray,
    voltage_v: np.ndarray,
    speed_mps: np.ndarray,
    *,
    where: str = "log",
    min_duration_s: float = 3.0,
    window_s: float = 2.0,
) -> ThrottlePoints:
    """Reduce a throttle time series to steady points (voltage held, speed settled).

    The segments are found as for the rotor-blocking test (the voltage takes the place of the
    held load, :func:`ecobench.data.steady_segments.find_steady_segments`), at rest included (they
    locate the dead band); segments at the same voltage are averaged.

    Raises
    ------
    InputError
        Fewer than two steady segments.
    """
    from ecobench.data.rotor_blocking import RotorBlockingLog
    from ecobench.data.steady_segments import find_steady_segments

    log = RotorBlockingLog(np.asarray(time_s, float), np.asarray(speed_mps, float), np.asarray(voltage_v, float), "voltage_v", where)
    found = find_steady_segments(log, window_s=window_s, min_duration_s=min_duration_s, keep_standstill=True)
    volts, speed = found.points.torque_nm, found.points.speed_mps
    if volts.size < 2:
        raise InputError(f"{where}: {volts.size} steady segment(s) in the time series (voltage held, speed settled "
                         f"for {min_duration_s:g} s); need at least 2")
    order = np.argsort(volts)
    volts, speed, weight = volts[order], speed[order], found.points.n_samples[order]
    groups = np.concatenate([[0], np.cumsum(np.diff(volts) > SAME_VOLTAGE_V)])
    v_out = np.array([np.average(volts[groups == g], weights=weight[groups == g]) for g in np.unique(groups)])
    s_out = np.array([np.average(speed[groups == g], weights=weight[groups == g]) for g in np.unique(groups)])
    return ThrottlePoints(v_out, s_out)
