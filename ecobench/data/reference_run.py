"""Reference runs of the lateral study (thesis §3.4): a manoeuvre logged by a vehicle-dynamics
simulator (or a test ride), in SI, that the linear lateral model is tuned against.

Columns: ``time_s``, ``vx_mps`` (or ``vx_kmh``), ``vy_mps``, ``yaw_rad`` (or ``yaw_deg``),
``steer_rad``, ``roll_rad`` (or ``_deg``), optional ``torque_nm``, ``grade_rad``, ``bank_rad``,
``yaw_rate_radps``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ecobench.data.tables import angle_column, numeric_column, pick_column, read_table, require_increasing
from ecobench.errors import InputError
from ecobench.models.lateral import DriveSeries, State


@dataclass
class ReferenceRun:
    """A reference run in SI. ``torque_nm`` None: the speed profile ``vx_mps`` is an input."""

    time_s: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    yaw_rad: np.ndarray
    steer_rad: np.ndarray
    roll_rad: np.ndarray
    grade_rad: np.ndarray
    bank_rad: np.ndarray
    torque_nm: np.ndarray | None = None
    yaw_rate_radps: np.ndarray | None = None
    where: str = "reference"

    def series(self) -> DriveSeries:
        """The inputs of the run for :func:`ecobench.models.lateral.simulate`."""
        return DriveSeries(self.time_s, self.steer_rad, self.roll_rad, self.grade_rad, self.bank_rad, self.torque_nm, self.vx_mps)

    def initial(self, n: int) -> State:
        r0 = float(self.yaw_rate_radps[0]) if self.yaw_rate_radps is not None else float(np.gradient(self.yaw_rad, self.time_s)[0])
        return State.initial(n, self.vx_mps[0], self.vy_mps[0], r0, self.yaw_rad[0])


def _opt_angle(frame, base: str, size: int) -> np.ndarray:
    got = angle_column(frame, base, what=base, required=False)
    return np.zeros(size) if got is None else got


def load_reference(path: str | os.PathLike, *, columns: Mapping[str, str] | None = None) -> ReferenceRun:
    """Read a reference run.

    Columns: ``time_s``, ``vx_mps`` (or ``vx_kmh``), ``vy_mps``, ``yaw_rad`` (or ``yaw_deg``),
    ``steer_rad``, ``roll_rad`` (or ``_deg``), optional ``torque_nm`` (wheel torque; without it the
    longitudinal speed follows ``vx`` and its error is zero), ``grade_rad``, ``bank_rad``,
    ``yaw_rate_radps``. ``columns`` maps these names to the file's own
    (:func:`~ecobench.data.tables.read_table`).

    Raises
    ------
    InputError
        Missing columns, time not strictly increasing, a speed <= 0 (the model divides by vx),
        steering/roll/grade/bank in a ``_rad`` column that look like degrees.
    """
    frame = read_table(path, min_rows=3, columns=columns)
    where = frame.attrs["path"]
    time_s = numeric_column(frame, pick_column(frame, ["time_s"], what="time"))
    require_increasing(time_s, where=where, column="time_s")
    vcol = pick_column(frame, ["vx_mps", "vx_kmh"], what="longitudinal speed")
    vx = numeric_column(frame, vcol) * (1 / 3.6 if vcol == "vx_kmh" else 1.0)
    bad = vx <= 0
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"{where}: column '{vcol}' row {row + 2}: speed {vx[row]:g}; the lateral model divides by the speed, expected > 0 "
                         "(cut the standstill parts out of the run)")
    vy = numeric_column(frame, pick_column(frame, ["vy_mps"], what="lateral speed"))
    ycol = pick_column(frame, ["yaw_rad", "yaw_deg"], what="yaw angle")
    yaw = numeric_column(frame, ycol) * (np.pi / 180 if ycol == "yaw_deg" else 1.0)
    steer = angle_column(frame, "steer", what="steering angle")
    roll = angle_column(frame, "roll", what="roll angle")
    torque = numeric_column(frame, "torque_nm") if "torque_nm" in frame.columns else None
    rate = numeric_column(frame, "yaw_rate_radps") if "yaw_rate_radps" in frame.columns else None
    n = time_s.size
    return ReferenceRun(time_s, vx, vy, yaw, steer, roll, _opt_angle(frame, "grade", n), _opt_angle(frame, "bank", n), torque, rate, where)
