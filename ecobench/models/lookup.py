"""Temperature-dependent electrical parameters from lookup tables (docs/method.md §5, thesis Table 3.4).

A :class:`~ecobench.params.schema.LookupTable` is interpolated linearly; within
``extrapolation_margin`` outside its range the end value is held, further out the evaluation is
refused with an :class:`~ecobench.errors.InputError` naming the table and the value (a cell at
-40 C is not something Table 3.4 can answer).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ecobench.errors import InputError


def _fields(table) -> tuple[np.ndarray, np.ndarray, float, str, str]:
    data = table if isinstance(table, Mapping) else table.model_dump()
    return (np.asarray(data["x"], dtype=float), np.asarray(data["y"], dtype=float),
            float(data.get("extrapolation_margin", 5.0)), data.get("x_name", "x"), data.get("y_name", "value"))


def interp_like_numpy(x: float, xs: Sequence[float], ys: Sequence[float]) -> float:
    """``np.interp(x, xs, ys)`` for one finite ``x`` on ascending ``xs``, without the array set-up.

    The same operations as numpy's own loop (the knot's value on a knot, else
    ``slope * (x - x_j) + y_j``, the ends held), so the same bits: the plant reads its Table 3.4
    lookups at every control step (``tests/unit/test_lookup.py`` compares the two on random tables).

    Example
    -------
    >>> interp_like_numpy(2.5, [0.0, 10.0], [1.0, 2.0]) == float(np.interp(2.5, [0.0, 10.0], [1.0, 2.0]))
    True
    """
    n = len(xs)
    if x < xs[0] or n == 1:
        return float(ys[0])
    if x > xs[-1]:
        return float(ys[-1])
    j = bisect_right(xs, x) - 1
    if j == n - 1 or xs[j] == x:
        return float(ys[j])
    slope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    out = slope * (x - xs[j]) + ys[j]
    if out != out:   # numpy's fall-backs for a non-finite slope
        out = slope * (x - xs[j + 1]) + ys[j + 1]
        if out != out and ys[j] == ys[j + 1]:
            out = ys[j]
    return float(out)


def _scalar_fields(table) -> tuple[list[float], list[float], float, str, str]:
    if isinstance(table, Mapping):
        get = table.get
        xs, ys = table["x"], table["y"]
    else:
        get = lambda key, default=None: getattr(table, key, default)  # noqa: E731
        xs, ys = table.x, table.y
    return ([float(v) for v in xs], [float(v) for v in ys], float(get("extrapolation_margin", 5.0)),
            get("x_name", "x"), get("y_name", "value"))


class ScalarTable:
    """A table read one value at a time: :func:`lookup` of a scalar with the table's lists taken once.

    Example
    -------
    >>> ScalarTable({"x": [0, 10], "y": [1.0, 2.0]}, "demo")(2.5)
    1.25
    """

    def __init__(self, table, name: str | None = None) -> None:
        self.xs, self.ys, self.margin, self.x_name, y_name = _scalar_fields(table)
        self.label = name or y_name
        self.low, self.high = self.xs[0] - self.margin, self.xs[-1] + self.margin

    def __call__(self, x: float) -> float:
        if x != x or x < self.low or x > self.high:
            raise InputError(
                f"lookup table '{self.label}': {self.x_name} = {float(x):g} is outside its range "
                f"[{self.xs[0]:g}, {self.xs[-1]:g}] by more than the margin {self.margin:g}"
            )
        return interp_like_numpy(float(x), self.xs, self.ys)


#: id of a table model -> (the model, its contents when read, its ScalarTable); see _scalar_table
_READ: dict[int, tuple] = {}
_READ_MAX = 256


def _scalar_table(table, name: str | None) -> ScalarTable:
    """The :class:`ScalarTable` of a table, kept for a table model (not a dict) while the model holds
    the same contents (a model read once per value costs more than the interpolation)."""
    if isinstance(table, Mapping):
        return ScalarTable(table, name)
    contents = (table.x, table.y, getattr(table, "extrapolation_margin", 5.0), name)
    entry = _READ.get(id(table))
    if entry is not None and entry[0] is table and entry[1] == contents:
        return entry[2]
    reader = ScalarTable(table, name)
    if len(_READ) >= _READ_MAX:
        _READ.clear()
    _READ[id(table)] = (table, (list(contents[0]), list(contents[1]), *contents[2:]), reader)
    return reader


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
    if type(x) is float or type(x) is int or type(x) is np.float64:   # one value: no arrays
        return _scalar_table(table, name)(x)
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
