"""One grammar for ranges, grids and weighted lists, wherever a value set is given as text.

* ``LOW:HIGH`` — an interval, ``LOW <= HIGH`` (``"15:35"``, ``"-5:30"``);
* ``START:STOP:STEP`` — a grid, both ends included when on the grid (``"0:2:0.5"`` is
  0, 0.5, 1, 1.5, 2), ``STEP > 0``;
* ``A,B,C`` — an explicit list of values (sorted, duplicates dropped);
* ``NAME=START:STOP:STEP`` — a named grid (the tyre sweep's ranges);
* ``NAME:WEIGHT,NAME:WEIGHT`` — weighted names (a name may itself contain ``:``; only a last
  ``:`` followed by a number is the weight, and a name without one weighs 1).

Every parser refuses non-finite numbers, and a grid refuses more than ``max_values`` values
before building it (a typo such as ``0:1e12:1e-6`` is an error, not minutes of work). Errors name
the input (``what``) and show the text.

>>> parse_interval("-5:30", "ambient range")
(-5.0, 30.0)
>>> parse_values("0:2:0.5", "beta2")
[0.0, 0.5, 1.0, 1.5, 2.0]
>>> parse_values("1,0,0.5", "beta2")
[0.0, 0.5, 1.0]
>>> parse_named_grid("cf1=5000:6000:500", "range")
('cf1', (5000.0, 6000.0, 500.0))
>>> parse_weighted("wltc-class-1:0.8,wltc-class-2:urban:0.2", "driven cycles")
{'wltc-class-1': 0.8, 'wltc-class-2:urban': 0.2}
"""

from __future__ import annotations

import math

import numpy as np

from ecobench.errors import InputError

#: the most values a grid may hold unless the caller says otherwise
MAX_GRID_VALUES = 100_000


def _numbers(text: str, what: str, count: int, form: str, example: str) -> list[float]:
    parts = str(text).strip().split(":")
    try:
        if len(parts) != count:
            raise ValueError
        values = [float(x) for x in parts]
    except ValueError:
        raise InputError(f"{what} '{text}': expected {form}, e.g. {example}") from None
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{what} '{text}': values must be finite")
    return values


def parse_interval(text: str, what: str = "range") -> tuple[float, float]:
    """``"LOW:HIGH"`` -> ``(low, high)`` with ``low <= high``."""
    lo, hi = _numbers(text, what, 2, "LOW:HIGH", "15:35")
    if lo > hi:
        raise InputError(f"{what} '{text}': LOW {lo:g} is above HIGH {hi:g}")
    return lo, hi


def grid_values(start: float, stop: float, step: float) -> np.ndarray:
    """``start, start + step, ..., <= stop`` (both ends included when on the grid).

    >>> grid_values(0.0, 1.0, 0.25).tolist()
    [0.0, 0.25, 0.5, 0.75, 1.0]
    """
    n = int(np.floor((stop - start) / step + 1e-9)) + 1
    return start + step * np.arange(n)


def check_grid(start: float, stop: float, step: float, what: str, text: str, max_values: int = MAX_GRID_VALUES) -> None:
    """Refuse a grid that is empty, reversed, has a step <= 0 or more than ``max_values`` values."""
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise InputError(f"{what} '{text}': values must be finite")
    if step <= 0:
        raise InputError(f"{what} '{text}': STEP {step:g} must be > 0")
    if stop < start:
        raise InputError(f"{what} '{text}': STOP {stop:g} is below START {start:g}")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > max_values:
        raise InputError(f"{what} '{text}': {count:.3g} values, at most {max_values} (a larger STEP?)")


def parse_grid(text: str, what: str = "grid", max_values: int = MAX_GRID_VALUES) -> tuple[float, float, float]:
    """``"START:STOP:STEP"`` -> ``(start, stop, step)``, checked by :func:`check_grid`."""
    start, stop, step = _numbers(text, what, 3, "START:STOP:STEP", "0:2:0.5")
    check_grid(start, stop, step, what, text, max_values)
    return start, stop, step


def parse_values(text: str, what: str = "values", max_values: int = MAX_GRID_VALUES) -> list[float]:
    """A grid ``START:STOP:STEP`` or a list ``A,B,C`` as sorted distinct floats (rounded to 1e-10)."""
    text = str(text)
    if ":" in text:
        values = [round(float(v), 10) for v in grid_values(*parse_grid(text, what, max_values))]
    else:
        try:
            values = [float(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise InputError(f"{what} '{text}': expected START:STOP:STEP or a comma list of numbers") from None
        if not values:
            raise InputError(f"{what} '{text}': no value given")
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{what} '{text}': values must be finite")
        if len(values) > max_values:
            raise InputError(f"{what} '{text}': {len(values)} values, at most {max_values}")
    return sorted(set(values))


def parse_named_grid(text: str, what: str = "range", names: tuple[str, ...] | None = None,
                     max_values: int = MAX_GRID_VALUES) -> tuple[str, tuple[float, float, float]]:
    """``"NAME=START:STOP:STEP"`` -> ``(name, (start, stop, step))``; ``name`` lower-cased and,
    with ``names``, one of them."""
    name, sep, spec = str(text).partition("=")
    name = name.strip().lower()
    if not sep or not name or (names is not None and name not in names):
        known = f" with NAME one of {', '.join(names)}" if names else ""
        raise InputError(f"{what} '{text}': expected NAME=START:STOP:STEP{known}")
    start, stop, step = _numbers(spec, f"{what} '{text}': the grid", 3, "START:STOP:STEP", "5000:90000:100")
    check_grid(start, stop, step, what, text, max_values)
    return name, (start, stop, step)


def parse_weighted(text: str, what: str = "weighted list") -> dict[str, float]:
    """``"NAME:WEIGHT,NAME:WEIGHT"`` -> ``{name: weight}`` (see the module docstring)."""
    out: dict[str, float] = {}
    for item in (s.strip() for s in str(text).split(",")):
        if not item:
            continue
        name, _, weight = item.rpartition(":")
        try:
            value = float(weight) if name else 1.0
        except ValueError:
            name, value = item, 1.0
        if not math.isfinite(value) or value < 0:
            raise InputError(f"{what} '{text}': weight of '{name}' must be a finite number >= 0")
        out[name or weight] = value
    if not out:
        raise InputError(f"{what} '{text}': nothing given (expected NAME:WEIGHT,NAME:WEIGHT)")
    return out
