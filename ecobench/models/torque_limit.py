"""Torque-speed limit as the clipped upper envelope of straight lines (SPEC §4, Table 5.2).

    T_limit(v) = min(T_max, max(0, max_i(m_i v + b_i)))        v: wheel speed in m/s

:func:`torque_limit_nm` is the exact envelope (numpy, vectorised). :func:`smooth_torque_limit_nm`
replaces max/min by log-sum-exp / soft-min with a sharpness ``k`` (per Nm), so gradient solvers see
a differentiable constraint; it is written with plain arithmetic and ``exp``/``log`` from the
namespace given (numpy or casadi).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def _lines(section) -> tuple[np.ndarray, np.ndarray]:
    slopes = np.array([ln.slope_nm_per_mps for ln in section.lines], dtype=float)
    intercepts = np.array([ln.intercept_nm for ln in section.lines], dtype=float)
    return slopes, intercepts


def envelope_nm(speed_mps: ArrayLike, slopes: ArrayLike, intercepts: ArrayLike, torque_max_nm: float) -> np.ndarray:
    """Exact clipped envelope for line coefficients given as arrays."""
    v = np.asarray(speed_mps, dtype=float)
    m = np.asarray(slopes, dtype=float)
    b = np.asarray(intercepts, dtype=float)
    if m.size == 0:
        return np.full(v.shape, float(torque_max_nm))
    upper = np.max(m[:, None] * v.reshape(1, -1) + b[:, None], axis=0).reshape(v.shape)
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


def smooth_torque_limit_nm(speed_mps, section, sharpness_per_nm: float = 0.5, xp=np):
    """Differentiable approximation of :func:`torque_limit_nm` (within ~log(K)/k Nm of it).

    ``xp`` is the math namespace (``numpy`` or ``casadi``); ``speed_mps`` may be a CasADi symbol.
    """
    m, b = _lines(section)
    k = sharpness_per_nm
    t_max = section.torque_max_nm
    if m.size == 0:
        return t_max + 0 * speed_mps
    # soft max over the lines (shifted by the largest intercept for numerical range)
    shift = float(b.max())
    acc = 0
    for mi, bi in zip(m, b):
        acc = acc + xp.exp(k * (mi * speed_mps + bi - shift))
    upper = shift + xp.log(acc) / k
    # soft clip to [0, T_max]: soft max(0, .) then soft min(T_max, .) = T_max - softplus(T_max - .)
    lower_clipped = _softplus(k * upper, xp) / k
    return t_max - _softplus(k * (t_max - lower_clipped), xp) / k


def _softplus(x, xp):
    """log(1 + exp(x)) without overflow, for numpy or casadi."""
    fabs = getattr(xp, "fabs", None) or xp.abs
    return xp.fmax(x, 0) + xp.log(1 + xp.exp(-fabs(x)))
