"""The energy loop's forecast of the rest of the trip, from the road categories ahead.

The energy loop (:mod:`ecobench.control.energy_loop`) picks the smallest beta2 whose predicted
energy coefficient xi meets the required one. One xi(beta2) per trip, the estimated profile's
average, is right while many passes of the profile remain, but the last kilometres of a trip fall
in one part of the route: on WLTC class 1 the rural part costs ~1.6x the urban parts per metre
(open loop, beta2 = 0), so a trip whose last update sees an average and whose end lies in the
rural part runs out early (measured 2 % short).

The forecast uses what the thesis's road-category fallback (§4.4.1) already takes as known: the
road category (urban/rural) of the route ahead. Each category has its own xi(beta2) and mean
speed(beta2), from open-loop runs of the estimated profile's part of that category. The road
ahead is a list of ``(category, duration_s)`` segments, one period of the route repeated. At each
beta2 the forecast walks it from the present time, a segment covering ``duration x speed``
metres, until the remaining distance is covered; the forecast xi is energy / distance.

>>> import numpy as np
>>> from ecobench.control.energy_loop import XiCurve
>>> grid = np.array([0.0, 2.0])
>>> curves = {"urban": XiCurve(grid, np.array([40.0, 30.0]), speed_mps=np.array([5.0, 4.0])),
...           "rural": XiCurve(grid, np.array([80.0, 60.0]), speed_mps=np.array([10.0, 8.0]))}
>>> fc = RoadForecast(curves, [("urban", 100.0), ("rural", 100.0)])
>>> fc.curve_ahead(0.0, 500.0).xi_ws_per_m.tolist()     # beta2 0: all urban (100 s x 5 m/s); 2: 400 m urban + 100 rural
[40.0, 36.0]
>>> round(fc.curve_ahead(0.0, 1500.0).xi_at(0.0), 2)    # 500 m urban then 1000 m rural
66.67

With SoC tables (:class:`XiSocTable`, xi and speed over beta2 x SoC from open-loop passes at a held
SoC, :mod:`ecobench.sim.xi_table`) and the pack's charge (:class:`PackCharge`), the walk also
follows the SoC down as the energy is spent, and each stretch of road costs its xi at the SoC the
pack has there: the battery's losses per Ws grow as the OCV falls, and near empty the pack's
power limit slows the bike (noise-free HWFET at beta2 = 0: 173 Ws/m at 100 % SoC, 198 at 20 %,
210 at 1 %). The keys of the segments may be *pieces* of a road category (``"rural@3"``, the
fourth piece of the cycle, a few tens of seconds): a trip shorter than a few passes of its cycle
depends on where in the cycle it ends (HWFET's first 350 s cost 21 % less per metre than the
whole cycle at 10 % SoC). A piece key's road category is the text before ``@``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from bisect import bisect_right
from dataclasses import dataclass

from ecobench.control.energy_account import PackCharge
from ecobench.control.energy_loop import XiCurve
from ecobench.errors import InputError

#: longest stretch (s) the SoC walk takes at one SoC; longer segments are cut (the SoC falls inside)
CHUNK_S = 60.0
#: largest SoC drop of a whole pass the walk takes in one go (at the pass's mid SoC)
PASS_SOC_STEP = 0.02
#: smallest xi of a forecast curve (a stretch ahead that regenerates more than it draws)
MIN_XI_WS_PER_M = 1e-3


def road_segments(roads: Sequence[str], step_s: float) -> list[tuple[str, float]]:
    """Run-length segments ``(road, duration_s)`` of a per-step road list (one period of the route)."""
    if not roads:
        raise InputError("the road ahead needs at least one step")
    segments: list[tuple[str, float]] = []
    for road in roads:
        if segments and segments[-1][0] == road:
            segments[-1] = (road, segments[-1][1] + step_s)
        else:
            segments.append((road, step_s))
    return segments


def road_of(key: str) -> str:
    """Road category of a forecast key: ``"rural@3"`` (a piece of the rural part) -> ``"rural"``."""
    return key.split("@", 1)[0]


@dataclass(frozen=True)
class XiSocTable:
    """Battery power (W) and mean speed (m/s) over beta2 x SoC for one road category or piece.

    ``power_w`` and ``speed_mps`` have shape ``(len(beta2), len(soc))``: the chemical energy
    drawn and the distance covered per second of the cycle. A piece may regenerate (power < 0)
    or stand still (speed 0); xi is ``power / speed``.
    """

    beta2: np.ndarray
    soc: np.ndarray
    power_w: np.ndarray
    speed_mps: np.ndarray
    profile: str = ""
    #: optional, shape ``(corners, 4, len(beta2), len(soc))``: at each temperature corner
    #: (:class:`PackHeat`: the battery's temperatures at the base inverter temperature, then the
    #: inverter hot at the base battery temperature), the power, speed, battery loss (W) and
    #: inverter loss (W); ``power_w`` and ``speed_mps`` are then the first corner's
    heat: np.ndarray | None = None

    def __post_init__(self) -> None:
        b = np.asarray(self.beta2, dtype=float).ravel()
        soc = np.asarray(self.soc, dtype=float).ravel()
        if b.size < 1 or soc.size < 1 or (np.diff(b) <= 0).any() or (np.diff(soc) <= 0).any():
            raise InputError("xi SoC table: beta2 and SoC must be non-empty and ascending")
        p = np.asarray(self.power_w, dtype=float).reshape(b.size, soc.size)
        v = np.asarray(self.speed_mps, dtype=float).reshape(b.size, soc.size)
        if not (np.isfinite(p).all() and np.isfinite(v).all() and (v >= 0).all()):
            raise InputError(f"xi SoC table '{self.profile}': power and speed must be finite, speed >= 0")
        for name, value in (("beta2", b), ("soc", soc), ("power_w", p), ("speed_mps", v)):
            object.__setattr__(self, name, value)
        if self.heat is not None:
            h = np.asarray(self.heat, dtype=float)
            if h.ndim != 4 or h.shape[0] < 2 or h.shape[1:] != (4, b.size, soc.size) or not np.isfinite(h).all():
                raise InputError(f"xi SoC table '{self.profile}': heat must be finite, of shape "
                                 f"(corners >= 2, 4, {b.size}, {soc.size})")
            object.__setattr__(self, "heat", h)

    @classmethod
    def from_curve(cls, curve: XiCurve) -> XiSocTable:
        """A one-column table of an xi(beta2) curve with its speeds (the SoC is not followed)."""
        return cls(curve.beta2, [0.0], (curve.xi_ws_per_m * curve.speed_mps)[:, None], curve.speed_mps[:, None],
                   curve.profile)

    def at_soc(self, soc: float) -> XiCurve:
        """The xi(beta2) curve at one SoC (linear in SoC between the table's columns, held beyond)."""
        p = np.array([np.interp(soc, self.soc, row) for row in self.power_w])
        v = np.array([np.interp(soc, self.soc, row) for row in self.speed_mps])
        return XiCurve(self.beta2, p / v, profile=self.profile, speed_mps=v)


@dataclass(frozen=True)
class PackHeat:
    """The battery's and inverter's thermal networks as the walk follows them (thesis §3.3).

    The pack's resistance falls as it warms and the MOSFETs' rises (Table 3.4), so a piece's
    energy depends on the temperatures the trip has reached there (noise-free HWFET held at 20 %
    SoC, beta2 = 0: -9.9 % with the cells at 45 C instead of 25 C, +1.2 % with the inverter at
    100 C). The tables hold each piece at temperature corners (:attr:`XiSocTable.heat`): the
    battery at ``battery_corners_c`` (its resistance table's knots; near the pack's power limit a
    piece's energy is not linear in the resistance), read piecewise linearly in temperature, and
    the inverter hot, mixed linearly in R_ds_on (``weight_inverter``). The walk steps the Foster
    networks with the pieces' losses. An empty network holds its component at the start
    temperature.
    """

    battery_r_k_per_w: tuple[float, ...]
    battery_tau_s: tuple[float, ...]
    inverter_r_k_per_w: tuple[float, ...]
    inverter_tau_s: tuple[float, ...]
    ambient_c: tuple[float, float]
    #: the battery temperatures (C, ascending) of the first corners
    battery_corners_c: tuple[float, ...]
    #: inverter temperature (C) -> weight of the inverter-hot corner against the first one
    weight_inverter: Callable[[float], float]

    def start(self, temps_c: tuple[float, float]) -> tuple:
        """The walk's thermal state at temperatures ``(battery, inverter)`` (stages at steady split)."""
        def split(r, t, amb):
            total = sum(r)
            return tuple((t - amb) * x / total for x in r) if r else ()
        tb, ti = (float(t) for t in temps_c)
        return (split(self.battery_r_k_per_w, tb, self.ambient_c[0]), split(self.inverter_r_k_per_w, ti, self.ambient_c[1]),
                tb, ti)

    def temperatures(self, state: tuple) -> tuple[float, float]:
        sb, si, tb, ti = state
        return (self.ambient_c[0] + sum(sb) if sb else tb, self.ambient_c[1] + sum(si) if si else ti)

    def weights(self, state: tuple) -> tuple[int, float, float]:
        """(battery corner below, share of the one above, inverter weight) at the state's temperatures."""
        tb, ti = self.temperatures(state)
        knots = self.battery_corners_c
        wi = float(self.weight_inverter(ti))
        if len(knots) == 1 or tb <= knots[0]:
            return 0, 0.0, wi
        if tb >= knots[-1]:
            return len(knots) - 2, 1.0, wi
        j = bisect_right(knots, tb) - 1
        return j, (tb - knots[j]) / (knots[j + 1] - knots[j]), wi

    def weights_many(self, state: tuple) -> tuple:
        """:meth:`weights` at a state whose stages are arrays (one element per beta2 of a walk):
        the same numbers element by element, as arrays (or one value where the state holds one)."""
        sb, si, tb, ti = state
        tb = self.ambient_c[0] + sum(sb) if sb else tb
        ti = self.ambient_c[1] + sum(si) if si else ti
        f = self.weight_inverter
        wi = np.array([float(f(t)) for t in ti.tolist()]) if np.ndim(ti) else float(f(ti))
        knots = self.battery_corners_c
        if len(knots) == 1:
            return 0, 0.0, wi
        if np.ndim(tb) == 0:
            if tb <= knots[0]:
                return 0, 0.0, wi
            if tb >= knots[-1]:
                return len(knots) - 2, 1.0, wi
            j = bisect_right(knots, tb) - 1
            return j, (tb - knots[j]) / (knots[j + 1] - knots[j]), wi
        k = np.asarray(knots)
        j = np.searchsorted(k[1:-1], tb, side="right")   # bisect_right - 1, kept within 0 .. len - 2
        share = (tb - k[j]) / (k[j + 1] - k[j])
        low, high = tb <= knots[0], tb >= knots[-1]
        return (np.where(low, 0, np.where(high, len(knots) - 2, j)),
                np.where(low, 0.0, np.where(high, 1.0, share)), wi)

    def step_many(self, battery_stages: list, inverter_stages: list, battery_loss_w: np.ndarray,
                  inverter_loss_w: np.ndarray, dt_s: float) -> tuple[list, list]:
        """:meth:`step` of stages that are arrays (one element per beta2), ``dt_s`` common to all."""
        def adv(stages, r, tau, p):
            out = []
            for x, rk, tk in zip(stages, r, tau):
                a = math.exp(-dt_s / tk)
                out.append(a * x + rk * (1.0 - a) * p)
            return out
        return (adv(battery_stages, self.battery_r_k_per_w, self.battery_tau_s, battery_loss_w),
                adv(inverter_stages, self.inverter_r_k_per_w, self.inverter_tau_s, inverter_loss_w))

    def step(self, state: tuple, battery_loss_w: float, inverter_loss_w: float, dt_s: float) -> tuple:
        """The state after ``dt_s`` with the losses held (:meth:`ecobench.models.thermal.ThermalNetwork.step`)."""
        def adv(stages, r, tau, p):
            out = []
            for x, rk, tk in zip(stages, r, tau):
                a = math.exp(-dt_s / tk)
                out.append(a * x + rk * (1.0 - a) * p)
            return tuple(out)
        sb, si, tb, ti = state
        return (adv(sb, self.battery_r_k_per_w, self.battery_tau_s, battery_loss_w),
                adv(si, self.inverter_r_k_per_w, self.inverter_tau_s, inverter_loss_w), tb, ti)


@dataclass(frozen=True)
class InverterWeight:
    """The inverter-hot corner's weight at an inverter temperature: ``(R(t) - f0) / (f1 - f0)``,
    ``R`` the R_ds_on table read as :class:`ecobench.models.lookup.ScalarTable` (it refuses a
    temperature beyond its range and margin), ``f0`` / ``f1`` its values at the base and hot
    corners; 0 everywhere without a table (a constant R_ds_on).

    >>> from ecobench.models.lookup import ScalarTable
    >>> round(InverterWeight(ScalarTable({"x": [25.0, 125.0], "y": [0.010, 0.015]}), 0.010, 0.015)(75.0), 12)
    0.5
    """

    table: object | None
    f0: float
    f1: float

    def __call__(self, t: float) -> float:
        if self.table is None:
            return 0.0
        return (float(self.table(t)) - self.f0) / (self.f1 - self.f0)


#: the weights of the first temperature corner alone
NO_HEAT = (0, 0.0, 0.0)
#: the rows of a table: power, speed, battery loss and inverter loss
POWER, SPEED, BATTERY_LOSS, INVERTER_LOSS = range(4)


def _interp_rows(x, xs: np.ndarray, xl: list[float], rows: np.ndarray) -> np.ndarray:
    """Rows over SoC (last axis of ``rows``, knots ``xs``, the same as the list ``xl``) at SoC ``x``,
    one value or one per element of the second-last axis.

    The arithmetic is the scalar walk's (``y0 + w * (y1 - y0)``, the ends held) element by
    element, so the numbers are those of a loop over beta2 (``tests/unit/test_road_forecast.py``
    compares them with the scalar walk on random tables).
    """
    m = len(xl)
    if m == 1:
        return rows[..., 0]
    if np.ndim(x) == 0:
        if x <= xl[0]:
            return rows[..., 0]
        if x >= xl[-1]:
            return rows[..., -1]
        k = bisect_right(xl, x)
        w = (x - xl[k - 1]) / (xl[k] - xl[k - 1])
        lo = rows[..., k - 1]
        return lo + w * (rows[..., k] - lo)
    k = np.searchsorted(xs[1:-1], x, side="right") + 1   # bisect_right, kept within 1 .. m - 1
    r = np.arange(k.size)
    lo = rows[..., r, k - 1]
    w = (x - xs[k - 1]) / (xs[k] - xs[k - 1])
    out = lo + w * (rows[..., r, k] - lo)
    return np.where(x <= xl[0], rows[..., 0], np.where(x >= xl[-1], rows[..., -1], out))


def _mix_rows(x, xs: np.ndarray, xl: list[float], table: np.ndarray, w) -> np.ndarray:
    """``table`` (rows x temperature corners x beta2 x SoC) at SoC ``x``, mixed between its
    temperature corners with weights ``w`` (:meth:`PackHeat.weights`: one tuple, or a tuple of
    arrays over beta2): rows x beta2."""
    corners = table.shape[1]
    if corners == 1 or w is NO_HEAT:
        return _interp_rows(x, xs, xl, table[:, 0])
    at = _interp_rows(x, xs, xl, table)      # rows x corners x beta2
    j, share, wi = w
    if np.ndim(j) == 0:
        lo = at[:, j]
        value = lo if share == 0.0 else lo + share * (at[:, j + 1] - lo)
        if np.ndim(wi):   # the battery held (no network), the inverter followed per beta2
            return np.where(wi != 0.0, value + wi * (at[:, -1] - at[:, 0]), value)
        return value + wi * (at[:, -1] - at[:, 0]) if wi != 0.0 else value
    r = np.arange(j.size)
    lo = at[:, j, r]
    value = np.where(share == 0.0, lo, lo + share * (at[:, np.minimum(j + 1, corners - 1), r] - lo))
    return np.where(wi != 0.0, value + wi * (at[:, -1] - at[:, 0]), value)


class RoadForecast:
    """xi(beta2) over the rest of a trip from per-road curves and the road segments ahead.

    Parameters
    ----------
    curves
        ``key -> XiCurve`` with ``speed_mps``, or ``key -> XiSocTable``, for every key in
        ``segments``. A key is a road category or a piece of one (``"rural@3"``, see :func:`road_of`).
    segments
        One period of the road ahead as ``(key, duration_s)``, repeated end to end; time 0 is the
        start of the first segment.
    charge
        The pack's charge against SoC; with it (and a ``soc`` given to the walks) the forecast
        follows the SoC down the road ahead. Without it, or without a ``soc``, every table is read
        at ``soc_ref``.
    soc_ref
        SoC at which the tables are read when the walk does not follow the SoC (default: the
        middle of the tables' SoC range).
    heat
        The thermal networks; with it, tables that have temperature corners and the ``temps_c``
        given to the walks, the forecast follows the temperatures too (:class:`PackHeat`).
    """

    def __init__(self, curves: Mapping[str, XiCurve | XiSocTable], segments: Sequence[tuple[str, float]], *,
                 charge: PackCharge | None = None, soc_ref: float | None = None, heat: PackHeat | None = None) -> None:
        missing = sorted({key for key, _ in segments} - set(curves))
        if missing:
            raise InputError(f"road forecast: no xi curve for road categor{'ies' if len(missing) > 1 else 'y'} "
                             f"{', '.join(missing)}")
        if any(isinstance(c, XiCurve) and c.speed_mps is None for c in curves.values()):
            raise InputError("road forecast: every xi curve needs its mean speeds (speed_mps)")
        if not segments or any(d <= 0 for _, d in segments):
            raise InputError("road forecast: segments need positive durations")
        self.tables = {k: c if isinstance(c, XiSocTable) else XiSocTable.from_curve(c) for k, c in curves.items()}
        self.segments = [(str(r), float(d)) for r, d in segments]
        self.period_s = float(sum(d for _, d in self.segments))
        self.charge = charge
        self.heat = heat if heat is not None and all(t.heat is not None for t in self.tables.values()) else None
        #: set by a caller whose segments are the driven cycle's own pieces, time 0 the trip's start
        self.in_phase = False
        grids = [c.beta2 for c in self.tables.values()]
        self.beta2 = grids[0]
        for g in grids[1:]:
            self.beta2 = np.intersect1d(self.beta2, g)
        if self.beta2.size == 0:
            raise InputError("road forecast: the per-road xi curves share no beta2 value")
        socs = np.unique(np.concatenate([t.soc for t in self.tables.values()]))
        self.soc_ref = float(0.5 * (socs[0] + socs[-1]) if soc_ref is None else soc_ref)
        # per key: the SoC knots (array and list) and the rows (power, speed, battery loss,
        # inverter loss) x temperature corners x beta2 of the shared grid x SoC, for the walk
        self._rows = {k: self._row(t) for k, t in self.tables.items()}
        self._road_key = {k: road_of(k) for k in self.tables}
        self._at_ref: dict[str, np.ndarray] = {}   # key -> (power, speed) over beta2 at soc_ref, first corner
        self.roads = sorted({road_of(k) for k, _ in self.segments})
        # the road-level curves at soc_ref (distance-weighted over a road's pieces): what the
        # calibration and the profile guard compare with the energy measured per road category
        self.curves = {r: self._road_curve(r, self.soc_ref) for r in self.roads}
        # the walk's chunks: segments cut to at most CHUNK_S when the SoC is followed
        self._chunks = [(k, d / n) for k, d in self.segments for n in [max(1, int(np.ceil(d / CHUNK_S - 1e-9)))]
                        for _ in range(n)]
        self._mean_speed = None
        self._stacks = None
        #: the C walk's packed tables (road_walk.PackedWalk); False where it does not serve
        self._native = None

    def __getstate__(self) -> dict:
        # the C walk's packed tables point into this process's memory: a copy packs its own
        return {**self.__dict__, "_native": None}

    # -- reading the tables --------------------------------------------------------------------
    def _row(self, t: XiSocTable) -> tuple[np.ndarray, list[float], np.ndarray]:
        if self.heat is None:
            q = np.stack([t.power_w, t.speed_mps, np.zeros_like(t.power_w), np.zeros_like(t.power_w)])[:, None]
        else:
            q = np.swapaxes(t.heat, 0, 1)   # rows x corners x beta2 x SoC
        if t.beta2.shape != self.beta2.shape or (t.beta2 != self.beta2).any():
            # np.interp at each beta2 of the shared grid (on the table's own knots it returns the knot's value)
            q = np.stack([np.interp(self.beta2, t.beta2, col) for col in np.moveaxis(q, 2, -1).reshape(-1, t.beta2.size)])
            q = np.moveaxis(q.reshape(4, -1, t.soc.size, self.beta2.size), -1, 2)
        return t.soc, t.soc.tolist(), np.ascontiguousarray(q, dtype=float)

    def _at(self, key: str, soc, factor: Mapping[str, float], w=NO_HEAT, idx: np.ndarray | None = None,
            rows: slice = slice(0, 2)) -> np.ndarray:
        """``rows`` of ``key`` (power and speed by default) over beta2 (the indices ``idx`` of the
        grid, all when ``None``) at ``soc`` (one value or one per beta2) and temperature weights
        ``w``; power and losses scaled by their road's factor."""
        xs, xl, table = self._rows[key]
        table = table[rows] if idx is None else table[rows, :, idx]
        out = _mix_rows(soc, xs, xl, table, w)
        f = factor.get(self._road_key[key], 1.0)
        if f != 1.0:   # the energies scale, the speed does not
            scaled = out * f
            if rows.start <= SPEED < rows.stop:
                scaled[SPEED - rows.start] = out[SPEED - rows.start]
            out = scaled
        return out

    def _ref(self, key: str) -> np.ndarray:
        """(power, speed) of ``key`` over the whole grid at ``soc_ref`` and the first temperature corner."""
        out = self._at_ref.get(key)
        if out is None:
            out = self._at_ref[key] = self._at(key, self.soc_ref, {})
        return out

    def _weights(self, temps_c: tuple[float, float] | None) -> tuple[int, float, float]:
        if temps_c is None or self.heat is None:
            return NO_HEAT
        return self.heat.weights(self.heat.start(temps_c))

    def _road_curve(self, road: str, soc: float, w: tuple[int, float, float] = NO_HEAT) -> XiCurve:
        m = np.zeros(self.beta2.size)
        ws = np.zeros(self.beta2.size)
        for key, dur in self.segments:
            if road_of(key) != road:
                continue
            p, v = self._at(key, soc, {}, w)
            m += dur * v
            ws += dur * p
        if (m <= 0).any():
            raise InputError(f"road forecast: the bike never moves on road '{road}'")
        return XiCurve(self.beta2, np.maximum(ws / m, MIN_XI_WS_PER_M), profile=road, speed_mps=m / self.period_s)

    def _scale(self, factor: float | Mapping[str, float]) -> dict[str, float]:
        return dict(factor) if isinstance(factor, Mapping) else dict.fromkeys(self.roads, float(factor))

    # -- the walk ------------------------------------------------------------------------------
    def _walk(self, start_s: float, soc: float | None, factor: Mapping[str, float], *,
              distance_m: float = math.inf, energy_ws: float = math.inf,
              temps_c: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Drive every beta2 of the grid from ``start_s`` until ``distance_m`` is covered or
        ``energy_ws`` is spent, from temperatures ``temps_c`` when given; returns (distance,
        energy) over beta2.

        Every beta2 walks the same chunks; one that has finished leaves the arrays. Element by
        element the arithmetic is that of a walk of one beta2 at a time (the chunk a beta2 ends in
        is the only one cut short, and the networks are stepped only for the beta2 that go on, all
        over the whole chunk), so the numbers do not depend on the vectorisation.
        """
        nb = self.beta2.size
        follow = soc is not None and self.charge is not None
        hot = follow and temps_c is not None and self.heat is not None
        heat, charge = self.heat, self.charge
        idx = np.arange(nb)
        out_m, out_ws = np.zeros(nb), np.zeros(nb)
        covered, spent = np.zeros(nb), np.zeros(nb)
        s = np.full(nb, float(soc)) if follow else self.soc_ref
        if hot:
            sb, si, tb, ti = heat.start(temps_c)
            sb = [np.full(nb, x) for x in sb]
            si = [np.full(nb, x) for x in si]
        w = NO_HEAT
        chunks = self._chunks if follow else self.segments
        i, into = _locate(chunks, float(start_s) % self.period_s)
        if hot and self._native is not False:   # the same walk in C (road_walk.py), when it is there
            native = self._native_walk(i, into, float(soc), heat.start(temps_c), temps_c, factor, distance_m, energy_ws)
            if native is not None:
                return native
        d_end, e_end = distance_m * (1 - 1e-12), energy_ws * (1 - 1e-12)
        sub = None   # idx while some beta2 have finished (None: the whole grid)
        for _ in range(100_000_000):
            if i == 0 and into == 0.0 and not hot:   # at a pass's start: whole passes in one go while they fit
                n, pm, pws = self._passes(s, factor, follow, distance_m - covered, energy_ws - spent, sub)
                some = n > 0
                if some.any():
                    covered = np.where(some, covered + n * pm, covered)
                    spent = np.where(some, spent + n * pws, spent)
                    if follow:
                        s = np.where(some, charge.soc_after(s, n * pws), s)
            key, dur = chunks[i]
            if hot:
                w = heat.weights_many((sb, si, tb, ti))
            left = dur - into
            if follow:   # midpoint in SoC over the chunk
                p = self._at(key, s, factor, w, sub, slice(0, 1))[0]
                s_mid = charge.soc_after(s, 0.5 * left * p)
                if hot:
                    p, v, lb, li = self._at(key, s_mid, factor, w, sub, slice(0, 4))
                else:
                    p, v = self._at(key, s_mid, factor, w, sub)
            elif sub is None:
                p, v = self._ref(key) if factor.get(self._road_key[key], 1.0) == 1.0 else self._at(key, s, factor)
            else:
                p, v = self._at(key, s, factor, w, sub)
            dm, de = left * v, left * p
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.minimum(np.minimum(1.0, np.where(dm > 0, (distance_m - covered) / dm, math.inf)),
                               np.where(de > 0, (energy_ws - spent) / de, math.inf))
            covered = covered + f * dm
            spent = spent + f * de
            done = (f < 1.0) | (covered >= d_end) | (spent >= e_end)
            if done.any():
                ends = idx[done]
                out_m[ends], out_ws[ends] = covered[done], spent[done]
                if done.all():
                    return out_m, out_ws
                go = ~done
                idx, covered, spent = idx[go], covered[go], spent[go]
                sub = idx
                if follow:
                    s, s_mid, f, de = s[go], s_mid[go], f[go], de[go]
                if hot:
                    sb, si = [x[go] for x in sb], [x[go] for x in si]
                    lb, li = lb[go], li[go]
                    w = tuple(x[go] if np.ndim(x) else x for x in w)
            if hot:   # the chunk's losses heat the networks (whole chunk: f is 1 for every beta2 going on)
                sb, si = heat.step_many(sb, si, lb, li, left)
            if follow:
                s = charge.soc_after(s, f * de)
            i, into = (i + 1) % len(chunks), 0.0
        raise InputError("road forecast: the walk did not end")   # pragma: no cover (speeds are > 0)

    def _native_walk(self, i, into, soc, start, temps_c, factor, distance_m, energy_ws):
        from ecobench.control import road_walk

        if self._native is None:
            heat = self.heat
            packable = (isinstance(heat.weight_inverter, InverterWeight) and len(heat.battery_corners_c) >= 1
                        and max(len(heat.battery_r_k_per_w), len(heat.inverter_r_k_per_w)) <= road_walk.MAX_STAGES)
            self._native = road_walk.PackedWalk(self, sorted(self.tables)) if packable and road_walk.library() is not None else False
        if self._native is False:
            return None
        return road_walk.walk(self._native, i, into, soc, start[:2], temps_c, factor, distance_m, energy_ws)

    def _passes(self, soc, factor, follow, left_m, left_ws, sub) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Whole passes that fit in what is left (one at most while the SoC is followed), with the
        distance and energy of one at the pass's mid SoC, over the beta2 ``sub`` (all when ``None``)."""
        def one(s):
            pm = pws = 0.0
            for key, dur in self.segments:
                p, v = self._at(key, s, factor, NO_HEAT, sub)
                pm = pm + dur * v
                pws = pws + dur * p
            return pm, pws

        pm, pws = one(soc)
        ok = (pm > 0) & (pws > 0)
        if follow:
            ok &= ~(soc - self.charge.soc_after(soc, pws) > PASS_SOC_STEP)
            pm2, pws2 = one(self.charge.soc_after(soc, 0.5 * pws))
            pm, pws = np.where(ok, pm2, pm), np.where(ok, pws2, pws)
            return np.where(ok & (pm < left_m) & (pws < left_ws), 1.0, 0.0), pm, pws
        with np.errstate(divide="ignore", invalid="ignore"):
            n_m = np.floor(left_m / pm)
            n_ws = np.where(np.isfinite(left_ws), np.floor(left_ws / pws), math.inf)
        n = np.maximum(0.0, np.minimum(n_m, n_ws))
        n = np.where((n * pm >= left_m) | (n * pws >= left_ws), n - 1.0, n)   # the last pass is walked
        return np.where(ok, np.maximum(n, 0.0), 0.0), pm, pws

    def curve_ahead(self, time_s: float, distance_m: float, factor: float | Mapping[str, float] = 1.0,
                    profile: str = "", soc: float | None = None, temps_c: tuple[float, float] | None = None) -> XiCurve:
        """xi(beta2) over the next ``distance_m`` metres from ``time_s``, each road's curve scaled by
        ``factor`` (one number, or ``road -> factor``; a road left out keeps its curve); from
        ``soc`` down when given (and the forecast has the pack's charge), from the temperatures
        ``temps_c`` (battery, inverter) when given (and the forecast has :class:`PackHeat`)."""
        scale = self._scale(factor)
        distance = max(float(distance_m), 0.0)
        if distance == 0.0:   # nothing left to drive: the present segment's road
            i, _ = _locate(self.segments, float(time_s) % self.period_s)
            road = road_of(self.segments[i][0])
            c = self._road_curve(road, soc if soc is not None and self.charge is not None else self.soc_ref,
                                 self._weights(temps_c))
            return XiCurve(self.beta2, c.xi_ws_per_m * scale.get(road, 1.0), profile=profile, speed_mps=c.speed_mps)
        energy = self._walk(time_s, soc, scale, distance_m=distance, temps_c=temps_c)[1]
        if self._mean_speed is None:
            total = 0
            for k, d in self.segments:
                total = total + d * self._ref(k)[1]
            self._mean_speed = total / self.period_s
        # the last metres of a trip may lie in a braking piece that gives energy back: nothing is
        # needed there, which any beta2 meets (xi is kept positive for the loop's curve)
        return XiCurve(self.beta2, np.maximum(energy / distance, MIN_XI_WS_PER_M), profile=profile,
                       speed_mps=self._mean_speed.copy())

    def distance_on(self, time_s: float, energy_ws: float, soc: float | None = None,
                    factor: float | Mapping[str, float] = 1.0, temps_c: tuple[float, float] | None = None) -> np.ndarray:
        """Distance (m) ``energy_ws`` covers from ``time_s`` at each beta2 of :attr:`beta2`, from
        ``soc`` down when given: the estimator's expected autonomy when ``energy_ws`` is the usable
        energy."""
        scale = self._scale(factor)
        return self._walk(time_s, soc, scale, energy_ws=max(float(energy_ws), 0.0), temps_c=temps_c)[0]

    def energy_over(self, t0_s: float, t1_s: float, beta2: float, soc: float | None = None,
                    temps_c: tuple[float, float] | None = None) -> float:
        """Energy the unscaled tables predict for driving from ``t0_s`` to ``t1_s`` at ``beta2`` (at
        ``soc`` held, else at ``soc_ref``; at ``temps_c`` held when given): a stretch of the road
        ahead measured in time."""
        s = self.soc_ref if soc is None else float(soc)
        w = self._weights(temps_c)
        power = {}
        for keys, xs, xl, table in self._power_stacks():   # the keys that share SoC knots, in one go
            power.update(zip(keys, _interp_like_numpy(beta2, self.beta2, _mix_rows(s, xs, xl, table, w))))
        left = max(float(t1_s) - float(t0_s), 0.0)
        passes = np.floor(left / self.period_s)
        energy = passes * sum(d * power[k] for k, d in self.segments)
        left -= passes * self.period_s
        i, into = _locate(self.segments, float(t0_s) % self.period_s)
        while left > 1e-9:
            key, dur = self.segments[i]
            take = min(dur - into, left)
            energy += take * power[key]
            left -= take
            i, into = (i + 1) % len(self.segments), 0.0
        return float(energy)

    def _power_stacks(self) -> list[tuple[list[str], np.ndarray, list[float], np.ndarray]]:
        """The power tables of the segments' keys stacked (keys x corners x beta2 x SoC), one stack
        per set of SoC knots: :meth:`energy_over` reads them all at one SoC."""
        if self._stacks is None:
            groups: dict[tuple, list[str]] = {}
            for k in sorted({k for k, _ in self.segments}):
                xs, xl, table = self._rows[k]
                groups.setdefault((tuple(xl), table.shape), []).append(k)
            self._stacks = [(keys, self._rows[keys[0]][0], self._rows[keys[0]][1],
                             np.stack([self._rows[k][2][POWER] for k in keys])) for keys in groups.values()]
        return self._stacks

    def _locate(self, t_s: float) -> tuple[int, float]:
        """Index of the segment containing ``t_s`` (within one period) and the time into it."""
        return _locate(self.segments, t_s)

    def energy_ws(self, distance_by_road: Mapping[str, float], beta2: float, soc: float | None = None,
                  temps_c: tuple[float, float] | None = None) -> dict[str, float]:
        """Energy the unscaled road-level curves predict, per road, for the distances driven on each
        at ``beta2`` (at ``soc`` when given, else at ``soc_ref``; at ``temps_c`` when given)."""
        w = self._weights(temps_c)
        curves = (self.curves if soc is None and w == NO_HEAT
                  else {r: self._road_curve(r, self.soc_ref if soc is None else soc, w) for r in distance_by_road})
        return {r: d * curves[r].xi_at(beta2) for r, d in distance_by_road.items()}


def _interp_like_numpy(x: float, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``np.interp(x, xp, row)`` for one ``x`` and every row of ``fp`` (last axis over ``xp``): numpy's
    own operations for a single point (the knot's value on a knot, else ``slope * (x - x_j) + y_j``)."""
    n = xp.size
    if not x >= xp[0] or n == 1:   # (a NaN x is not asked for)
        return fp[..., 0]
    if x > xp[-1]:
        return fp[..., -1]
    j = int(np.searchsorted(xp, x, side="right")) - 1
    if j == n - 1 or xp[j] == x:
        return fp[..., j]
    slope = (fp[..., j + 1] - fp[..., j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[..., j]
    if np.isnan(out).any():   # numpy's fall-backs for a non-finite slope
        alt = slope * (x - xp[j + 1]) + fp[..., j + 1]
        alt = np.where(np.isnan(alt) & (fp[..., j] == fp[..., j + 1]), fp[..., j], alt)
        out = np.where(np.isnan(out), alt, out)
    return out


def _locate(segments: Sequence[tuple[str, float]], t_s: float) -> tuple[int, float]:
    elapsed = 0.0
    for i, (_, dur) in enumerate(segments):
        if t_s < elapsed + dur:
            return i, t_s - elapsed
        elapsed += dur
    return len(segments) - 1, segments[-1][1]
