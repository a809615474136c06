"""Torque-speed limit as the clipped upper envelope of straight lines (docs/method.md §4, Table 5.2).

    T_limit(v) = min(T_max, max(0, max_i(m_i v + b_i)))        v: wheel speed in m/s

:func:`torque_limit_nm` is the exact envelope (numpy, vectorised). :func:`smooth_torque_limit_nm`
replaces max/min by log-sum-exp / soft-min with a sharpness ``k`` (per Nm), so gradient solvers see
a differentiable constraint; it is written with plain arithmetic and ``exp``/``log`` from the
namespace given (numpy or casadi).

:func:`envelope_pieces` says which line is active over which speed interval (the breakpoints),
:func:`zero_torque_speed_mps` where the envelope reaches zero, :func:`local_line` the line to use
as a linear constraint near a predicted speed, and :func:`power_limited_torque_nm` is the
constant-power limit of eq. 4.6, the curve the thesis replaced by the lines because it is too
optimistic at high speed.

In an optimiser: the limit is the MAXIMUM of the lines (a convex function of speed), so
``T <= m_i v + b_i`` for every ``i`` is wrong (that is the lower envelope, infeasible for Table
5.2 at 5 m/s). Use :func:`smooth_torque_limit_nm` as one smooth constraint, or the line that is
active at the predicted speed (:func:`local_line`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ecobench.errors import InputError


def _lines(section) -> tuple[np.ndarray, np.ndarray]:
    slopes = np.array([ln.slope_nm_per_mps for ln in section.lines], dtype=float)
    intercepts = np.array([ln.intercept_nm for ln in section.lines], dtype=float)
    return slopes, intercepts


def _section(params):
    """The ``[torque_limit]`` section of a parameter set, or the section itself."""
    section = getattr(params, "torque_limit", params)
    if section is None:
        raise InputError("parameter set lacks table [torque_limit]")
    return section


def envelope_nm(speed_mps: ArrayLike, slopes: ArrayLike, intercepts: ArrayLike, torque_max_nm: float) -> np.ndarray:
    """Exact clipped envelope for line coefficients given as arrays.

    Parameters
    ----------
    speed_mps
        Wheel speed(s), m/s (any shape).
    slopes, intercepts
        Line coefficients ``m_i`` (Nm per m/s) and ``b_i`` (Nm).
    torque_max_nm
        Upper clip ``T_max``. With no lines the limit is ``T_max`` everywhere.

    Returns
    -------
    numpy.ndarray
        ``min(T_max, max(0, max_i(m_i v + b_i)))``, shape of ``speed_mps``.
    """
    v = np.asarray(speed_mps, dtype=float)
    m = np.asarray(slopes, dtype=float)
    b = np.asarray(intercepts, dtype=float)
    if m.size == 0:
        return np.full(v.shape, float(torque_max_nm))
    upper = np.array(m[0] * v + b[0], dtype=float)
    for mi, bi in zip(m[1:], b[1:]):
        np.maximum(upper, mi * v + bi, out=upper)  # one line at a time: no K x N temporary
    return np.clip(upper, 0.0, torque_max_nm)


def torque_limit_nm(speed_mps: ArrayLike, section) -> np.ndarray:
    """Maximum motoring torque (Nm) at wheel speed(s) from a ``[torque_limit]`` section.

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> round(float(torque_limit_nm(5.0, load_preset("test-bench").torque_limit)), 2)
    40.52
    """
    m, b = _lines(section)
    return envelope_nm(speed_mps, m, b, section.torque_max_nm)


def torque_limit(speed_mps: ArrayLike, params) -> np.ndarray:
    """:func:`torque_limit_nm` taking either a whole :class:`ParameterSet` or its section."""
    return torque_limit_nm(speed_mps, _section(params))


def smooth_torque_limit_nm(speed_mps, section, sharpness_per_nm: float = 0.5, xp=np):
    """Differentiable approximation of :func:`torque_limit_nm`.

    The max over lines is a log-sum-exp (at most ``log(K)/k`` Nm above the exact envelope), the
    clip to ``[0, T_max]`` two softplus steps (at most ``log(2)/k`` Nm each, near the corners).

    Parameters
    ----------
    speed_mps
        Speed(s) in m/s: numpy array or a CasADi symbol / expression.
    section
        ``[torque_limit]`` section.
    sharpness_per_nm
        ``k``; larger is closer to the exact envelope and stiffer for the solver.
    xp
        Math namespace (``numpy`` or ``casadi``): needs ``exp``, ``log``, ``fmax`` and ``fabs``.
    """
    m, b = _lines(section)
    k = sharpness_per_nm
    t_max = section.torque_max_nm
    if m.size == 0:
        return t_max + 0 * speed_mps
    values = [mi * speed_mps + bi for mi, bi in zip(m, b)]
    # shift by the exact max at each speed: exp() never overflows nor underflows to an all-zero
    # sum; the shift cancels in value and gradient (d/dx of LSE is the softmax whatever the shift)
    shift = values[0]
    for val in values[1:]:
        shift = xp.fmax(shift, val)
    acc = 0
    for val in values:
        acc = acc + xp.exp(k * (val - shift))
    upper = shift + xp.log(acc) / k
    # soft clip to [0, T_max]: soft max(0, .) then soft min(T_max, .) = T_max - softplus(T_max - .)
    lower_clipped = _softplus(k * upper, xp) / k
    return t_max - _softplus(k * (t_max - lower_clipped), xp) / k


def _softplus(x, xp):
    """log(1 + exp(x)) without overflow, for numpy or casadi."""
    fabs = getattr(xp, "fabs", None) or xp.abs
    return xp.fmax(x, 0) + xp.log(1 + xp.exp(-fabs(x)))


@dataclass(frozen=True)
class EnvelopePiece:
    """One stretch of the clipped envelope: ``line`` (index, or ``None`` on a clip) over [start, end]."""

    start_mps: float
    end_mps: float
    line: int | None
    kind: str  # "torque_max", "line" or "zero"


def _upper_hull(m: np.ndarray, b: np.ndarray) -> list[int]:
    """Indices of the lines on the upper envelope over the whole real axis, by increasing slope."""
    order = sorted(range(m.size), key=lambda i: (m[i], b[i]))
    hull: list[int] = []
    for i in order:
        if hull and m[hull[-1]] == m[i]:
            hull.pop()  # same slope: the later one has the larger intercept
        while len(hull) >= 2 and _crossing(m, b, hull[-2], i) <= _crossing(m, b, hull[-2], hull[-1]):
            hull.pop()
        hull.append(i)
    return hull


def _crossing(m: np.ndarray, b: np.ndarray, i: int, j: int) -> float:
    return float((b[i] - b[j]) / (m[j] - m[i]))


def envelope_pieces(slopes: ArrayLike, intercepts: ArrayLike, torque_max_nm: float, speed_from_mps: float = 0.0) -> list[EnvelopePiece]:
    """Split the clipped envelope over speeds ``>= speed_from_mps`` into pieces, ordered by speed.

    Returns
    -------
    list of EnvelopePiece
        The ``T_max`` plateau (if any), then each active line over its interval, then the zero
        stretch (``end_mps`` infinite). A line that never appears is left out: compare
        ``{p.line for p in pieces}`` with the number of lines to find unused ones.

    Example
    -------
    >>> from ecobench.params.presets.test_bench import TABLE_5_2_LINES
    >>> m, b = zip(*TABLE_5_2_LINES)
    >>> [round(p.end_mps, 2) for p in envelope_pieces(m, b, 98.0)][:6]
    [3.55, 3.77, 4.61, 5.87, 7.96, 13.99]
    """
    m = np.asarray(slopes, dtype=float)
    b = np.asarray(intercepts, dtype=float)
    lo = float(speed_from_mps)
    if m.size == 0:
        return [EnvelopePiece(lo, math.inf, None, "torque_max")]
    hull = _upper_hull(m, b)
    # hull line h is on top over (x_{h-1,h}, x_{h,h+1}) of the unclipped maximum
    edges = [-math.inf] + [_crossing(m, b, hull[k], hull[k + 1]) for k in range(len(hull) - 1)] + [math.inf]
    pieces: list[EnvelopePiece] = []
    for k, idx in enumerate(hull):
        start, end = max(edges[k], lo), edges[k + 1]
        if end <= start:
            continue
        pieces += _clip_piece(m[idx], b[idx], idx, start, end, torque_max_nm)
    return _merge(pieces)


def _clip_piece(mi: float, bi: float, idx: int, start: float, end: float, t_max: float) -> list[EnvelopePiece]:
    """One line's interval cut where it crosses T_max and zero."""
    cuts = [start, end]
    for level in (t_max, 0.0):
        if mi != 0:
            x = (level - bi) / mi
            if start < x < end:
                cuts.append(float(x))
    cuts = sorted(cuts)
    out = []
    for a, c in zip(cuts, cuts[1:]):
        mid = _midpoint(a, c)
        val = mi * mid + bi
        kind = "torque_max" if val >= t_max else "zero" if val <= 0 else "line"
        out.append(EnvelopePiece(float(a), float(c), int(idx) if kind == "line" else None, kind))
    return out


def _midpoint(a: float, c: float) -> float:
    if math.isinf(a) and math.isinf(c):
        return 0.0
    if math.isinf(c):
        return a + 1.0
    if math.isinf(a):
        return c - 1.0
    return 0.5 * (a + c)


def _merge(pieces: list[EnvelopePiece]) -> list[EnvelopePiece]:
    out: list[EnvelopePiece] = []
    for p in pieces:
        if out and out[-1].kind == p.kind and out[-1].line == p.line:
            out[-1] = EnvelopePiece(out[-1].start_mps, p.end_mps, p.line, p.kind)
        else:
            out.append(p)
    return out


def breakpoints_mps(slopes: ArrayLike, intercepts: ArrayLike, torque_max_nm: float) -> list[float]:
    """Speeds (m/s, >= 0) where the active line of the envelope changes from one line to the next.

    The ends of the ``T_max`` plateau and the zero-torque speed are not breakpoints here
    (see :func:`envelope_pieces` and :func:`zero_torque_speed_mps`).
    """
    pieces = [p for p in envelope_pieces(slopes, intercepts, torque_max_nm) if p.kind == "line"]
    return [a.end_mps for a, c in zip(pieces, pieces[1:]) if a.end_mps == c.start_mps]


def active_lines(slopes: ArrayLike, intercepts: ArrayLike, torque_max_nm: float) -> list[int]:
    """Indices of the lines that form part of the envelope at speeds >= 0, ordered by speed."""
    return [p.line for p in envelope_pieces(slopes, intercepts, torque_max_nm) if p.kind == "line"]


def zero_torque_speed_mps(slopes: ArrayLike, intercepts: ArrayLike) -> float:
    """Lowest speed >= 0 from which every line is <= 0, i.e. the envelope is zero (inf if never).

    Every line must fall (negative slope) for the envelope to reach zero: it is then
    ``max_i(-b_i / m_i)``.

    Example
    -------
    >>> from ecobench.params.presets.test_bench import TABLE_5_2_LINES
    >>> m, b = zip(*TABLE_5_2_LINES)
    >>> round(zero_torque_speed_mps(m, b), 2)
    13.99
    """
    m = np.asarray(slopes, dtype=float)
    b = np.asarray(intercepts, dtype=float)
    if m.size == 0 or ((m > 0) | ((m == 0) & (b > 0))).any():
        return math.inf
    falling = m < 0
    roots = -b[falling] / m[falling]
    return float(max(0.0, roots.max())) if roots.size else 0.0


def section_breakpoints_mps(section) -> list[float]:
    """:func:`breakpoints_mps` of a ``[torque_limit]`` section."""
    m, b = _lines(section)
    return breakpoints_mps(m, b, section.torque_max_nm)


def section_zero_torque_speed_mps(section) -> float:
    """:func:`zero_torque_speed_mps` of a ``[torque_limit]`` section."""
    m, b = _lines(section)
    return zero_torque_speed_mps(m, b)


def local_line(speed_mps: float, section) -> tuple[float, float]:
    """``(slope, intercept)`` of the envelope piece at ``speed_mps``: the active line, or a flat
    ``(0, T_max)`` / ``(0, 0)`` on the clips. ``slope * v + intercept`` equals the limit there.

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> local_line(9.0, load_preset("test-bench").torque_limit)
    (-2.92, 40.86)
    """
    m, b = _lines(section)
    for p in envelope_pieces(m, b, section.torque_max_nm):
        if p.start_mps <= speed_mps <= p.end_mps:
            if p.kind == "line":
                return float(m[p.line]), float(b[p.line])
            return 0.0, float(section.torque_max_nm) if p.kind == "torque_max" else 0.0
    return 0.0, float(section.torque_max_nm)  # negative speed: below the first piece


def power_limited_torque_nm(
    speed_rpm: ArrayLike,
    power_max_w: float,
    eta_bat: float,
    eta_inv: float,
    eta_mot: float,
) -> np.ndarray:
    """Constant-power torque limit of eq. 4.6, as torque AT THE SHAFT (Nm).

        T_lim = P_max * eta_bat * eta_inv * eta_mot / (n * 2 pi / 60)

    The thesis also multiplies the angular speed by the wheel radius, which makes the result a
    force at the tyre; here it stays a shaft torque (docs/method.md §3). Iron and copper losses are ignored
    (mean efficiencies), which is why the curve is optimistic at high speed.

    Parameters
    ----------
    speed_rpm
        Motor speed (= wheel speed for a hub motor), rpm, >= 0. At 0 rpm the limit is infinite:
        clip it to ``T_max`` yourself.
    power_max_w
        Maximum electrical (battery-side) power, W.
    eta_bat, eta_inv, eta_mot
        Mean efficiencies as fractions in (0, 1].

    Raises
    ------
    InputError
        A non-positive power, an efficiency outside (0, 1] (percentages are refused), a
        negative speed.

    Example
    -------
    >>> round(float(power_limited_torque_nm(300.0, 1200.0, 0.95, 0.98, 0.9)), 2)
    32.01
    """
    if not power_max_w > 0:
        raise InputError(f"power_max_w {power_max_w:g}: must be > 0 W")
    for name, eta in (("eta_bat", eta_bat), ("eta_inv", eta_inv), ("eta_mot", eta_mot)):
        if not 0 < eta <= 1:
            raise InputError(f"{name} {eta:g}: expected a fraction in (0, 1] (not a percentage)")
    n = np.asarray(speed_rpm, dtype=float)
    if (n < 0).any():
        raise InputError("speed_rpm: negative speed; expected >= 0 rpm")
    omega = n * 2 * np.pi / 60
    with np.errstate(divide="ignore"):
        return np.where(omega > 0, power_max_w * eta_bat * eta_inv * eta_mot / np.where(omega > 0, omega, 1.0), np.inf)
