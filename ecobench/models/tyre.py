"""Lateral tyre forces: the magic formula with a camber term, and the linear tyre (docs/method.md §6).

Sign convention (used by every tyre function in ecobench): the slip angle ``alpha`` is positive
when the lateral force it produces is positive (the vehicle-dynamics textbook convention of the
thesis, eqs. 2.48-2.53), and a camber (lean) ``gamma`` towards +y pushes towards +y. ISO-W ``.tir``
files use the opposite sign for the slip angle; :mod:`ecobench.data.tir` converts.

Magic formula (pure side slip, load-proportional peak):

    Fy = D sin(C atan(B a - E (B a - atan(B a)))) + k_gamma Fz gamma,    D = mu Fz

Its slope at zero slip, ``B C D``, is the linear cornering stiffness ``C1`` and
``k_gamma Fz`` the linear camber stiffness ``C2`` at that load. This is exactly the PAC2002 pure
lateral force with the load, camber and shift terms other than ``PVY3`` set to zero.

All functions broadcast over numpy arrays (any mix of scalars and arrays).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def magic_formula_fy(
    alpha_rad: ArrayLike,
    fz_n: ArrayLike,
    b: ArrayLike,
    c: ArrayLike,
    mu: ArrayLike,
    e: ArrayLike,
    camber_per_n: ArrayLike = 0.0,
    gamma_rad: ArrayLike = 0.0,
) -> np.ndarray:
    """Lateral force (N) of the magic formula with a linear camber-thrust term.

    Parameters
    ----------
    alpha_rad
        Slip angle (rad), positive for positive force.
    fz_n
        Vertical load (N), > 0.
    b, c, mu, e
        Stiffness, shape, peak friction (``D = mu * Fz``) and curvature factors.
    camber_per_n
        Camber thrust per newton of load and radian of camber (1/rad).
    gamma_rad
        Camber (lean) angle (rad).

    Returns
    -------
    numpy.ndarray
        Lateral force (N), broadcast over the inputs.

    Example
    -------
    >>> f = magic_formula_fy(1e-6, 1000.0, 10.0, 1.3, 1.0, 0.5)
    >>> round(float(f) / 1e-6)  # slope B*C*D
    13000
    """
    a = np.asarray(alpha_rad, dtype=float)
    fz = np.asarray(fz_n, dtype=float)
    ba = np.asarray(b, dtype=float) * a
    shape = np.sin(np.asarray(c, dtype=float) * np.arctan(ba - np.asarray(e, dtype=float) * (ba - np.arctan(ba))))
    return np.asarray(mu, dtype=float) * fz * shape + np.asarray(camber_per_n, dtype=float) * fz * np.asarray(gamma_rad, dtype=float)


def cornering_stiffness_n_per_rad(fz_n: ArrayLike, b: ArrayLike, c: ArrayLike, mu: ArrayLike) -> np.ndarray:
    """Slope of the magic formula at zero slip, ``B * C * D`` with ``D = mu * Fz`` (N/rad)."""
    return np.asarray(b, dtype=float) * np.asarray(c, dtype=float) * np.asarray(mu, dtype=float) * np.asarray(fz_n, dtype=float)


def linear_fy(alpha_rad: ArrayLike, gamma_rad: ArrayLike, c1_n_per_rad: ArrayLike, c2_n_per_rad: ArrayLike) -> np.ndarray:
    """Linear tyre force ``C1 * alpha + C2 * gamma`` (N), thesis eqs. 2.52-2.53.

    Example
    -------
    >>> float(linear_fy(0.01, 0.1, 14900.0, 927.0))
    241.7
    """
    return np.asarray(c1_n_per_rad, dtype=float) * np.asarray(alpha_rad, dtype=float) + np.asarray(c2_n_per_rad, dtype=float) * np.asarray(gamma_rad, dtype=float)


def peak_slip_rad(b: float, c: float, e: float) -> float:
    """Slip angle (rad) of the force peak of the magic formula (``C >= 1``, ``E < 1``).

    At the peak ``C atan(B a - E (B a - atan(B a))) = pi / 2``; solved for ``a`` by bisection
    on the monotone inner function.
    """
    target = np.tan(np.pi / (2.0 * c))
    lo, hi = 0.0, 1.0
    inner = lambda a: b * a - e * (b * a - np.arctan(b * a))  # noqa: E731
    while inner(hi) < target and hi < 1e3:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inner(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)
