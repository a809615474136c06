"""Force-slip points of a tyre (thesis §3.4): slip angle, camber, load and lateral force, in SI.

Columns: ``slip_angle_rad`` (or ``slip_angle_deg``), ``fy_n``, ``fz_n`` and optionally
``camber_rad`` (or ``camber_deg``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ecobench.data.tables import angle_column, numeric_column, pick_column, read_table
from ecobench.errors import InputError


@dataclass
class ForceSlip:
    """Force-slip points in SI: slip (rad), camber (rad), load (N), lateral force (N)."""

    alpha_rad: np.ndarray
    gamma_rad: np.ndarray
    fz_n: np.ndarray
    fy_n: np.ndarray
    where: str = "data"


def load_force_slip(path: str | os.PathLike, *, columns: Mapping[str, str] | None = None) -> ForceSlip:
    """Read ``slip_angle_rad`` (or ``_deg``), ``fy_n``, ``fz_n`` and optional ``camber_rad`` (or ``_deg``).

    ``columns`` maps these names to the file's own (:func:`~ecobench.data.tables.read_table`).
    The sign convention of ``fy_n`` is not changed here: the fit finds it (thesis §3.4).

    Raises
    ------
    InputError
        Missing columns, text or NaN cells, an angle in a ``_rad`` column that looks like degrees,
        a load <= 0.
    """
    frame = read_table(path, min_rows=5, columns=columns)
    alpha = angle_column(frame, "slip_angle", what="slip angle")
    gamma = angle_column(frame, "camber", what="camber angle", required=False)
    fy = numeric_column(frame, pick_column(frame, ["fy_n"], what="lateral force"))
    fz = numeric_column(frame, pick_column(frame, ["fz_n"], what="vertical load"))
    bad = fz <= 0
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"{frame.attrs['path']}: column 'fz_n' row {row + 2}: load {fz[row]:g} N; expected > 0")
    return ForceSlip(alpha, np.zeros_like(alpha) if gamma is None else gamma, fz, fy, frame.attrs["path"])
