"""Temperature-dependent electrical parameters from lookup tables (docs/method.md §5, thesis Table 3.4).

A :class:`~ecobench.params.schema.LookupTable` is interpolated linearly; within
``extrapolation_margin`` outside its range the end value is held, further out the evaluation is
refused with an :class:`~ecobench.errors.InputError` naming the table and the value (a cell at
-40 C is not something Table 3.4 can answer).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from ecobench.errors import InputError


def _fields(table) -> tuple[np.ndarray, np.ndarray, float, str, str]:
    data = table if isinstance(table, Mapping) else table.model_dump()
    return (np.asarray(data["x"], dtype=float), np.asarray(data["y"], dtype=float),
            float(data.get("extrapolation_margin", 5.0)), data.get("x_name", "x"), data.get("y_name", "value"))


def lookup(table, x: ArrayLike, *, name: str | None = None) -> np.ndarray | float:
    """Interpolate ``table`` at ``x``.

    Parameters
    ----------
    table
        A :class:`~ecobench.params.schema.LookupTable` or its dict.
    x
        Point(s) in the table's x units.
    name
        Table name for messages (defaults to the table's ``y_name``).

    Returns
    -------
    float or numpy.ndarray
        Interpolated value(s); a float for a scalar ``x``.

    Raises
    ------
    InputError
        ``x`` is NaN or further than ``extrapolation_margin`` outside ``[x[0], x[-1]]``.

    Example
    -------
    >>> lookup({"x": [0, 10], "y": [1.0, 2.0], "extrapolation_margin": 5}, 12.0)
    2.0
    """
    xs, ys, margin, x_name, y_name = _fields(table)
    label = name or y_name
    q = np.asarray(x, dtype=float)
    bad = np.isnan(q) | (q < xs[0] - margin) | (q > xs[-1] + margin)
    if bad.any():
        value = float(q.reshape(-1)[np.flatnonzero(bad.reshape(-1))[0]])
        raise InputError(
            f"lookup table '{label}': {x_name} = {value:g} is outside its range "
            f"[{xs[0]:g}, {xs[-1]:g}] by more than the margin {margin:g}"
        )
    out = np.interp(q, xs, ys)
    return float(out) if out.ndim == 0 else out


def rds_on_ohm(inverter, temperature_c: ArrayLike) -> np.ndarray | float:
    """MOSFET on-resistance at a junction temperature (the table, else the constant)."""
    table = _get(inverter, "rds_on_table")
    if table is None:
        return _const(_get(inverter, "rds_on_ohm"), temperature_c)
    return lookup(table, temperature_c, name="inverter.rds_on_table")


def battery_resistance_factor(battery, temperature_c: ArrayLike) -> np.ndarray | float:
    """Multiplier of the battery resistances at a cell temperature (1.0 without a table)."""
    table = _get(battery, "resistance_factor_table")
    return _const(1.0, temperature_c) if table is None else lookup(table, temperature_c, name="battery.resistance_factor_table")


def battery_capacity_factor(battery, temperature_c: ArrayLike) -> np.ndarray | float:
    """Multiplier of the battery capacity at a cell temperature (1.0 without a table)."""
    table = _get(battery, "capacity_factor_table")
    return _const(1.0, temperature_c) if table is None else lookup(table, temperature_c, name="battery.capacity_factor_table")


def check_temperature(battery, inverter, temperature_c: float, input_name: str) -> None:
    """Refuse a temperature the parameter set's Table 3.4 lookups cannot answer, naming the input
    that asked for it (an ambient the trip starts from, an end of a drawn range)."""
    try:
        if battery is not None:
            battery_resistance_factor(battery, temperature_c)
            battery_capacity_factor(battery, temperature_c)
        if inverter is not None:
            rds_on_ohm(inverter, temperature_c)
    except InputError as exc:
        raise InputError(f"`{input_name}` {temperature_c:g} C: {exc}") from None


def _get(section, key: str):
    return section.get(key) if isinstance(section, Mapping) else getattr(section, key, None)


def _const(value: float, like: ArrayLike) -> np.ndarray | float:
    q = np.asarray(like, dtype=float)
    return float(value) if q.ndim == 0 else np.full(q.shape, float(value))
