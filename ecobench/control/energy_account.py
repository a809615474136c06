"""The energy loop's account of the pack: energy counted at the battery losses of the xi estimate.

The xi(beta2) curves come from open-loop runs at one SoC (:func:`ecobench.sim.xi_curves.xi_curve`,
the middle of the trip's SoC range). The battery's share of that xi is not constant over a trip:
for the same power at the terminals the pack current goes as 1 / OCV, its losses (R0 i^2 and the
RC branch) as 1 / OCV^2, and the OCV falls towards the end of the charge (the Forest-Litio pack
from 71 V at 20 % SoC to 60 V at 0 %). A trip that ends near empty therefore spends more per metre
in its last periods than the curve says, and the last periods are the ones the loop has no time
left to correct (measured on the Table 4.10 SoC 20 % beta2 = 2 cell, six noise seeds: -0.89 %
mean distance error, -0.28 % with the OCV table made flat).

The account counts every Ws drawn at SoC ``s`` as ``1 / g(s)`` reference Ws, with

    g(s) = 1 - lambda + lambda * (OCV(s_ref) / OCV(s))^2

the xi at ``s`` relative to the xi at the curves' SoC ``s_ref``, and ``lambda`` the battery's share
of the energy drawn, referred to ``s_ref``. The remaining energy in reference Ws is
``3600 Q * integral_{soc_min}^{s} OCV(u) / g(u) du``, so remaining / xi(beta2) is the distance the
pack covers down to ``soc_min`` with its losses rising as it empties. ``lambda`` is measured on the
trip (what a BMS knows: the pack current and its model's OCV), each control step's battery loss
referred to ``OCV(s_ref)``, and updated when the energy loop updates. Before the first update
``lambda`` is 0 and the account is the plain chemical energy.

>>> acct = EnergyAccount([0.0, 1.0], [60.0, 84.0], soc_ref=0.5, soc_min=0.0)
>>> acct.factor(0.2, 0.0)                                  # lambda = 0: chemical energy
1.0
>>> for _ in range(100):                                   # steps at 72 V (s_ref) losing 10 %
...     acct.measure(1000.0, 100.0, 0.5)
>>> acct.update()
0.1
>>> round(acct.factor(0.2, 0.0), 4)                        # near empty a Ws buys less distance
0.9679
>>> round(acct.factor(1.0, 0.8), 4)                        # near full, more
1.0226
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence

import numpy as np
from scipy.integrate import cumulative_trapezoid

from ecobench.errors import InputError
from ecobench.models.powertrain import interp_scalar

#: SoC points of the integration grid over [soc_min, 1] (the OCV table's knots are added)
GRID_POINTS = 400
#: largest battery share of the energy drawn the account accepts (a measurement beyond is clipped)
LOSS_SHARE_MAX = 0.5


class EnergyAccount:
    """Stepping account: ``measure`` every control step, ``update`` at every energy-loop update.

    Parameters
    ----------
    ocv_soc, ocv_volts
        The pack's OCV table (SoC ascending, volts).
    soc_ref
        SoC of the xi estimate's open-loop runs (where ``g`` is 1).
    soc_min
        SoC at which the usable energy ends.
    """

    def __init__(self, ocv_soc: Sequence[float], ocv_volts: Sequence[float], *, soc_ref: float, soc_min: float) -> None:
        xs, ys = [float(x) for x in ocv_soc], [float(v) for v in ocv_volts]
        if len(xs) < 1 or len(xs) != len(ys) or any(b <= a for a, b in zip(xs, xs[1:])) or min(ys) <= 0:
            raise InputError("energy account: the OCV table needs ascending SoC values and positive volts")
        if not 0.0 <= soc_min < 1.0 or not 0.0 <= soc_ref <= 1.0:
            raise InputError(f"energy account: soc_min {soc_min:g} and soc_ref {soc_ref:g} must be in [0, 1]")
        self._xs, self._ys = xs, ys
        self.soc_ref, self.soc_min = float(soc_ref), float(soc_min)
        self.ocv_ref_v = interp_scalar(self.soc_ref, xs, ys)
        grid = np.union1d(np.linspace(self.soc_min, 1.0, GRID_POINTS + 1), [x for x in xs if self.soc_min < x < 1.0])
        self._grid = grid
        self._grid_list = grid.tolist()
        self._ocv = np.interp(grid, xs, ys)
        self._chem = cumulative_trapezoid(self._ocv, grid, initial=0.0).tolist()
        self._eq = list(self._chem)
        self._weight_table = [1.0] * len(grid)
        self.loss_share = 0.0
        self._loss_ref_ws = 0.0      # battery losses referred to OCV(s_ref)
        self._drawn_ref_ws = 0.0     # energy drawn with its losses referred to OCV(s_ref)

    # -- stepping ------------------------------------------------------------------------------
    def measure(self, drawn_ws: float, battery_loss_ws: float, soc: float) -> None:
        """One control step: chemical energy drawn and battery losses over it, at (mid-step) ``soc``."""
        r2 = (interp_scalar(soc, self._xs, self._ys) / self.ocv_ref_v) ** 2
        loss_ref = battery_loss_ws * r2
        self._loss_ref_ws += loss_ref
        self._drawn_ref_ws += drawn_ws - battery_loss_ws + loss_ref

    def update(self) -> float:
        """Take ``lambda`` from the steps measured so far (unchanged without a positive draw); returns it."""
        if self._drawn_ref_ws > 0.0 and self._loss_ref_ws >= 0.0:
            share = min(self._loss_ref_ws / self._drawn_ref_ws, LOSS_SHARE_MAX)
            if share != self.loss_share:
                self.loss_share = share
                g = 1.0 - share + share * (self.ocv_ref_v / self._ocv) ** 2
                self._weight_table = (1.0 / g).tolist()
                self._eq = cumulative_trapezoid(self._ocv / g, self._grid, initial=0.0).tolist()
        return self.loss_share

    # -- reading -------------------------------------------------------------------------------
    def weight(self, soc: float) -> float:
        """Reference Ws per chemical Ws drawn at ``soc`` (``1 / g``)."""
        return interp_scalar(soc, self._grid_list, self._weight_table)

    def factor(self, soc_high: float, soc_low: float) -> float:
        """Reference Ws per chemical Ws of the charge between two SoC values (either order)."""
        hi, lo = (soc_high, soc_low) if soc_high >= soc_low else (soc_low, soc_high)
        if self.loss_share == 0.0:
            return 1.0
        chem = self._integral(hi, self._chem) - self._integral(lo, self._chem)
        if chem <= 1e-12:
            return self.weight(hi)
        return (self._integral(hi, self._eq) - self._integral(lo, self._eq)) / chem

    def _integral(self, soc: float, table: list[float]) -> float:
        """The cumulative table at ``soc`` (the integrand taken linear between grid points)."""
        g = self._grid_list
        if soc <= g[0]:
            return table[0]
        if soc >= g[-1]:
            return table[-1]
        j = bisect_right(g, soc)
        return table[j - 1] + (table[j] - table[j - 1]) * (soc - g[j - 1]) / (g[j] - g[j - 1])


class PackCharge:
    """Chemical energy of the pack against SoC: ``3600 Q * integral OCV(s) ds`` (Ws), both ways.

    The road forecast walks the road ahead with the SoC falling as the energy is spent
    (:meth:`ecobench.control.road_forecast.RoadForecast.curve_ahead`), so it needs the SoC after
    a given chemical energy, for an array of beta2 at once. The OCV is linear between its table's
    knots, so the integral is exact on a grid holding the knots.

    >>> charge = PackCharge([0.0, 1.0], [60.0, 84.0], capacity_ah=1.0)
    >>> round(float(charge.energy_ws(1.0, 0.0)) / 3600, 6)         # 1 Ah at a mean 72 V
    72.0
    >>> round(float(charge.soc_after(1.0, 36.0 * 3600)), 4)         # half the energy: above mid-SoC
    0.5414
    """

    def __init__(self, ocv_soc: Sequence[float], ocv_volts: Sequence[float], *, capacity_ah: float,
                 soc_min: float = 0.0) -> None:
        xs, ys = np.asarray(ocv_soc, dtype=float), np.asarray(ocv_volts, dtype=float)
        if xs.size < 1 or xs.shape != ys.shape or (np.diff(xs) <= 0).any() or (ys <= 0).any():
            raise InputError("pack charge: the OCV table needs ascending SoC values and positive volts")
        if not (np.isfinite(capacity_ah) and capacity_ah > 0):
            raise InputError(f"pack charge: capacity {capacity_ah:g} Ah must be > 0")
        self.soc_min = float(soc_min)
        grid = np.union1d(np.linspace(0.0, 1.0, GRID_POINTS + 1), xs[(xs > 0.0) & (xs < 1.0)])
        self._grid = grid
        self._cum_ws = 3600.0 * float(capacity_ah) * cumulative_trapezoid(np.interp(grid, xs, ys), grid, initial=0.0)

    def _cum(self, soc):
        return np.interp(soc, self._grid, self._cum_ws)

    def energy_ws(self, soc_high, soc_low):
        """Chemical energy (Ws) between two SoC values (clipped to [0, 1])."""
        return self._cum(soc_high) - self._cum(soc_low)

    def soc_after(self, soc, energy_ws):
        """SoC after drawing ``energy_ws`` from ``soc`` (never below 0; regeneration raises it)."""
        return np.interp(self._cum(soc) - np.asarray(energy_ws, dtype=float), self._cum_ws, self._grid)
