"""Temperature logs of a heated component (thesis §3.3): time, dissipated power, measured
temperature(s) and ambient, validated and in SI units.

Columns: ``time_s``; ``power_w`` (or ``current_a`` with a resistance, ``P = I^2 R``);
``temperature_c`` or several ``temperature_<node>_c``; ``ambient_c`` unless an ambient
temperature is given. Beyond the table checks, a log is refused when its temperature cannot come
from a passive network heated by the logged power (:func:`check_rises_with_power`: the wrong
column, or a sign error).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ecobench.data.tables import numeric_column, pick_column, read_table, require_increasing
from ecobench.errors import InputError

_NODE_COLUMN = re.compile(r"^temperature_(.+)_c$")


@dataclass
class ThermalLog:
    """A validated temperature log in SI units.

    ``temperatures`` maps node name -> temperature (C) per sample; the node of a plain
    ``temperature_c`` column is named ``"junction"``. ``power_w[k]`` is held until sample k+1.
    """

    time_s: np.ndarray
    power_w: np.ndarray
    ambient_c: np.ndarray
    temperatures: dict[str, np.ndarray]
    path: str = "log"

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    def temperature(self, node: str | None = None) -> tuple[str, np.ndarray]:
        """(node name, temperature) of ``node`` (the first node when ``None``)."""
        if node is None:
            node = next(iter(self.temperatures))
        if node not in self.temperatures:
            raise InputError(f"{self.path}: no temperature column for node '{node}'; nodes found: {', '.join(self.temperatures)}")
        return node, self.temperatures[node]


def load_thermal_log(
    path: str | os.PathLike,
    *,
    resistance_ohm: float | None = None,
    ambient_c: float | None = None,
    columns: Mapping[str, str] | None = None,
) -> ThermalLog:
    """Read and check a temperature log.

    Columns: ``time_s``; ``power_w`` (or ``current_a`` with ``resistance_ohm``, ``P = I^2 R``);
    ``temperature_c`` or several ``temperature_<node>_c``; ``ambient_c`` unless ``ambient_c`` is
    given (the option wins over the column). ``columns`` maps these names to the file's own
    (:func:`~ecobench.data.tables.read_table`).

    Raises
    ------
    InputError
        Missing columns, NaN gaps or text, time running backwards or repeated, negative power,
        a temperature that falls while the power is on and ambient fixed (wrong column).
    """
    frame = read_table(path, min_rows=2, columns=columns)
    where = frame.attrs["path"]
    time = numeric_column(frame, pick_column(frame, ["time_s"], what="sample time"))
    require_increasing(time, where=where, column="time_s")
    power = _power(frame, where, resistance_ohm)
    if ambient_c is not None:
        ambient = np.full(time.size, float(ambient_c))
    elif "ambient_c" in frame.columns:
        ambient = numeric_column(frame, "ambient_c")
    else:
        raise InputError(f"{where}: no 'ambient_c' column; give the ambient temperature `ambient_c`")
    temps = _temperatures(frame, where)
    log = ThermalLog(time, power, ambient, temps, where)
    for node in temps:
        check_rises_with_power(log, node)
    return log


def _power(frame, where: str, resistance_ohm: float | None) -> np.ndarray:
    column = pick_column(frame, ["power_w", "current_a"], what="dissipated power")
    if column == "current_a":
        if resistance_ohm is None:
            raise InputError(f"{where}: column 'current_a' needs the resistance `resistance_ohm` to compute the dissipated power I^2 R")
        if not resistance_ohm > 0:
            raise InputError(f"`resistance_ohm` {resistance_ohm:g}: must be > 0")
        return numeric_column(frame, "current_a") ** 2 * resistance_ohm
    power = numeric_column(frame, "power_w")
    if (power < 0).any():
        row = int(np.flatnonzero(power < 0)[0])
        raise InputError(f"{where}: column 'power_w' row {row + 2}: negative power {power[row]:g} W; expected dissipated power >= 0")
    return power


def _temperatures(frame, where: str) -> dict[str, np.ndarray]:
    temps = {}
    if "temperature_c" in frame.columns:
        temps["junction"] = numeric_column(frame, "temperature_c")
    for col in frame.columns:
        m = _NODE_COLUMN.match(col)
        if m:
            temps[m.group(1)] = numeric_column(frame, col)
    if not temps:
        pick_column(frame, ["temperature_c"], what="measured temperature (or temperature_<node>_c)")
    return temps


def noise_estimate_k(temperature_c: np.ndarray) -> float:
    """Robust noise level of a slowly varying signal from its sample-to-sample differences."""
    d = np.diff(temperature_c)
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2)) if d.size else 0.0


def check_rises_with_power(log: ThermalLog, node: str) -> None:
    """Refuse a temperature that cannot come from a passive network heated by the logged power.

    From rest at ambient, with a power that has not yet decreased and a fixed ambient, every node
    of a passive network warms monotonically; a fall of the smoothed temperature larger than its
    noise (at least 0.3 K) over that stretch means the column is not the heated temperature.

    Raises
    ------
    InputError
        Naming the column, the fall and the time span; or a log with no power at all.
    """
    _, temp = log.temperature(node)
    column = "temperature_c" if node == "junction" else f"temperature_{node}_c"
    p, t, amb = log.power_w, log.time_s, log.ambient_c
    pmax = float(p.max())
    if pmax <= 0:
        raise InputError(f"{log.path}: column 'power_w' is zero throughout; a thermal network needs heating")
    # a moving average keeps a monotone signal monotone and shrinks the noise, whose extremes over
    # thousands of samples would otherwise look like a fall; 12 sigma of the average, >= 0.3 K
    width = int(np.clip(p.size // 20, 1, 25))
    smooth = np.convolve(temp, np.ones(width) / width, mode="valid")
    thr = max(0.3, 12 * noise_estimate_k(temp) / math.sqrt(width))
    # stretch over which the power has not dropped (running maximum minus 2 % of the peak)
    dropped = p < np.maximum.accumulate(p) - 0.02 * pmax
    end = int(np.argmax(dropped)) if dropped.any() else p.size
    first_on = int(np.argmax(p > 0.01 * pmax))
    start_c = float(np.mean(temp[:first_on])) if first_on > 0 else float(temp[0])
    at_rest = abs(start_c - amb[0]) < thr
    fixed = _ambient_fixed(amb[:end], width)
    if not (at_rest and fixed and end > width + 1):
        _check_kinks_follow_power(log, column, temp, width)
        return
    end = min(end - width + 1, smooth.size)  # windows that end before the power drops
    on = p[:end] > 0.01 * pmax
    fall = np.maximum.accumulate(smooth[:end]) - smooth[:end]
    bad = on & (fall > thr)
    if bad.any():
        k = int(np.argmax(fall * on))
        start = int(np.argmax(smooth[:k + 1]))
        raise InputError(
            f"{log.path}: column '{column}' falls by {fall[k]:.2f} K (t = {t[start]:g} to {t[k]:g} s) while the power is on "
            f"and ambient fixed; a heated temperature must rise: wrong column?"
        )


def _ambient_fixed(ambient_c: np.ndarray, width: int) -> bool:
    """Ambient steady within 0.5 K once its sensor noise is averaged out."""
    if ambient_c.size < width:
        return False
    return float(np.ptp(np.convolve(ambient_c, np.ones(width) / width, mode="valid"))) < 0.5


def _check_kinks_follow_power(log: ThermalLog, column: str, temp: np.ndarray, width: int) -> None:
    """Weaker check for a log that does not start at rest: power steps must bend the curve their way.

    At a power step up, the warming rate of every node of a passive network increases (and
    decreases at a step down). The second difference of three windows of ``width`` samples
    around each step, signed by the step, is summed over the steps; a sum more than 5 standard
    errors below zero means the column cools when heated.
    """
    if not _ambient_fixed(log.ambient_c, width):
        return
    p = log.power_w
    steps = np.flatnonzero(np.abs(np.diff(p)) > 0.05 * p.max()) + 1
    sigma = max(noise_estimate_k(temp), 1e-3)
    total, variance = 0.0, 0.0
    for k in steps:
        w = min(width, k // 2, p.size - k)  # shorter windows near the ends of the log
        if w < 2:
            continue
        total += np.sign(p[k] - p[k - 1]) * (temp[k:k + w].mean() - 2 * temp[k - w:k].mean() + temp[k - 2 * w:k - w].mean())
        variance += 6.0 * sigma**2 / w
    if variance == 0.0:
        return
    score = total / math.sqrt(variance)
    if score < -5.0:
        raise InputError(
            f"{log.path}: column '{column}' bends down at the power steps up (and up at the steps down) while ambient is "
            f"fixed; a heated temperature must rise with power: wrong column?"
        )


# --------------------------------------------------------------------------------------------
# Parametrisation
# --------------------------------------------------------------------------------------------
