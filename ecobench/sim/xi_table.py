"""The energy loop's xi estimate over beta2 x SoC x piece of the cycle (docs/method.md "The closed loop").

The thesis estimates the energy coefficient xi(beta2) by open-loop runs of the estimated profile
and the autonomy as usable energy / xi (§4.5.2). One open-loop pass at one SoC is not the trip's
xi when the pack's behaviour changes over the trip's SoC range, and on the Forest-Litio pack it
does: for the same power at the terminals the current goes as 1 / OCV and the losses as 1 / OCV^2,
and near the pack's power and current limit the bike cannot hold the cycle's speed. Noise-free
HWFET at beta2 = 0 costs 173 Ws/m at 100 % SoC, 198 at 20 % and 210 at 1 % (the pack's losses
30-40 % of the energy drawn). A pass started at a low SoC also runs out before the pass ends, and
its xi is then that of the cycle's first part only (from 10 % SoC HWFET's pass stops after 354 of
765 s, whose xi is 21 % below the whole cycle's).

Here the estimate is a table. Each point is a noise-free open-loop pass of the whole (capped)
cycle at a *held* SoC: the pack's capacity multiplied by :data:`HOLD_CAPACITY_FACTOR`, so the OCV,
the losses and the power limit are those of that SoC all pass long. The SoC points are the OCV
table's knots (the OCV is linear between them) from just above ``soc_min`` up to the trip's
start. Each pass is cut into pieces of at most :data:`PIECE_S` seconds within each road part,
and each piece keeps its energy and distance: the road forecast walks the pieces ahead with the
SoC falling (:class:`ecobench.control.road_forecast.RoadForecast`), so a trip of a fraction of a
pass is forecast on the part of the cycle it drives. The road categories' tables are the sums of
their pieces.

The trip's disturbances (docs/method.md §8) are carried as today's curves carry them
(:func:`ecobench.sim.xi_curves.xi_curve` with noise: noisy passes anchored at the noise-free
beta2_min), at one held SoC: each road's xi and speed are scaled at every SoC by the noisy / noise-free
ratio of its curve at that beta2.

Passes are cached as the curves are (memory and ``$ECOBENCH_CACHE_DIR``/``xi``), keyed by the
parameter set, the cycle's speed trace, beta2, SoC, substep and the code's fingerprint.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ecobench.control.road_forecast import PackHeat, XiSocTable
from ecobench.cache import source_fingerprint
from ecobench.data.cycles import Cycle, capped_profile, load_profile, split_profile
from ecobench.errors import InputError
from ecobench.params.schema import ParameterSet, controller_section, speed_limit_mps
from ecobench.sim.open_loop import open_loop_run, reference_period
from ecobench.sim.xi_curves import MIN_COVERAGE, cache_dir, default_beta2_grid, estimate_soc, params_hash, xi_curve

#: capacity multiplier that holds the SoC over a pass (a 765 s HWFET pass moves it by ~2e-7)
HOLD_CAPACITY_FACTOR = 1e6
#: longest piece (s) of a road part: the forecast's resolution within the cycle
PIECE_S = 50.0
#: lowest SoC point above ``soc_min`` (the plant starts above it)
SOC_FLOOR_STEP = 0.01
#: largest OCV change (V) between two SoC points of the table
MAX_OCV_STEP_V = 2.0
#: beta2 grid of the table as fractions of [beta2_min, beta2_max]: xi(beta2) is convex, and linear
#: interpolation on the curves' five points (xi_curves.GRID_FRACTIONS) was up to 4.5 % high between
#: them (noise-free HWFET at 60 % SoC, beta2 = 4); on these nine, within 1 % (docs/method.md)
GRID_FRACTIONS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0)

#: the table's temperature corners: the battery at every CORNER_STEP_K knot (5 + 10 k C) from the
#: one at or below the trip's start to the first at least BATTERY_RISE_K above it (none beyond the
#: end of the battery's temperature tables, :func:`heat_corners`), the inverter at the knot at or
#: below its start and HOT_INVERTER_K above that. The Forest-Litio pack's resistance factor falls
#: from 1.0 at 25 C to 0.84 at 35 C and 0.77 at 40 C (its table's end), the MOSFETs' R_ds_on rises
#: to 100 C (Table 3.4). Knots shared by every start temperature, and one set for a whole run of
#: trials (:func:`corner_span`), let trials at other ambient temperatures reuse the passes.
CORNER_STEP_K = 10.0
BATTERY_RISE_K = 20.0
HOT_INVERTER_K = 75.0

_PASSES: dict[tuple, tuple] = {}
#: the tables of :func:`cycle_tables` kept per process (the oldest dropped beyond TABLES_KEPT)
_TABLES: dict[tuple, "CycleTables"] = {}
TABLES_KEPT = 16


def table_grid(params: ParameterSet) -> tuple[float, ...]:
    """The table's beta2 grid: :data:`GRID_FRACTIONS` of ``[beta2_min, beta2_max]``.

    >>> from ecobench.params.presets import load_preset
    >>> table_grid(load_preset("forest-litio"))
    (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.5, 5.0)
    """
    c = controller_section(params)
    return tuple(sorted({round(c.beta2_min + f * (c.beta2_max - c.beta2_min), 6) for f in GRID_FRACTIONS}))


def held_soc_params(params: ParameterSet) -> ParameterSet:
    """``params`` with a pack so large that a pass does not move its SoC."""
    battery = params.battery.model_copy(update={"capacity_ah": params.battery.capacity_ah * HOLD_CAPACITY_FACTOR})
    return params.model_copy(update={"battery": battery})


def held_temperature_params(params: ParameterSet, temps_c: tuple[float, float]) -> ParameterSet:
    """``params`` without thermal networks, the battery and inverter held at ``temps_c``."""
    tb, ti = (float(t) for t in temps_c)
    return params.model_copy(update={"thermal": {}, "battery": params.battery.model_copy(update={"temperature_c": tb}),
                                     "inverter": params.inverter.model_copy(update={"temperature_c": ti})})


def _knot_below(t_c: float) -> float:
    return CORNER_STEP_K * math.floor((t_c - 5.0) / CORNER_STEP_K + 1e-9) + 5.0


def heat_corners(temps_c: tuple[float, float],
                 span_c: tuple[tuple[float, float], tuple[float, float]] | None = None,
                 battery_top_c: float | None = None) -> tuple[tuple[float, float], ...]:
    """The (battery, inverter) temperature corners of a table for a trip starting at ``temps_c``: the
    battery's knots (the inverter at its base knot), then the inverter hot (the battery at its
    lowest knot).

    ``span_c`` (lowest and highest (battery, inverter) start of a run of trips, see
    :func:`corner_span`) widens the corners to one set that serves every start in it: the base knots
    below the lowest start, the battery's knots up to the highest start's rise.

    ``battery_top_c`` (:func:`battery_table_top`): the battery's temperature tables end there and
    hold their last value above it, so a pass held above it is the pass held at it (bit for bit).
    The knots above it are replaced by one corner at it: the walk, linear in temperature between
    corners, then bends where the tables do (the Forest-Litio resistance factor 0.84 at 35 C, 0.77
    at 40 C and above; a corner at 45 C put 0.805 at 40 C) and holds the top corner's values above
    it (:class:`ecobench.control.road_forecast.PackHeat`).

    >>> heat_corners((25.0, 25.0))
    ((25.0, 25.0), (35.0, 25.0), (45.0, 25.0), (25.0, 100.0))
    >>> heat_corners((21.3, 21.3))
    ((15.0, 15.0), (25.0, 15.0), (35.0, 15.0), (45.0, 15.0), (15.0, 90.0))
    >>> heat_corners((27.0, 27.0), ((20.0, 20.0), (30.0, 30.0)))
    ((15.0, 15.0), (25.0, 15.0), (35.0, 15.0), (45.0, 15.0), (55.0, 15.0), (15.0, 90.0))
    >>> heat_corners((27.0, 27.0), ((20.0, 20.0), (30.0, 30.0)), battery_top_c=40.0)
    ((15.0, 15.0), (25.0, 15.0), (35.0, 15.0), (40.0, 15.0), (15.0, 90.0))
    """
    tb, ti = (float(t) for t in temps_c)
    tb_lo = tb_hi = tb
    ti_lo = ti
    if span_c is not None:
        (sb_lo, si_lo), (sb_hi, _) = span_c
        tb_lo, tb_hi, ti_lo = min(tb, float(sb_lo)), max(tb, float(sb_hi)), min(ti, float(si_lo))
    lo, ti0 = _knot_below(tb_lo), _knot_below(ti_lo)
    n = int(math.ceil((tb_hi + BATTERY_RISE_K - lo) / CORNER_STEP_K - 1e-9))
    knots = [lo + CORNER_STEP_K * k for k in range(n + 1)]
    if battery_top_c is not None and battery_top_c < knots[-1]:
        knots = [k for k in knots if k < battery_top_c - 1e-9] + [float(battery_top_c)] if battery_top_c > lo else [lo]
    return (*((k, ti0) for k in knots), (lo, ti0 + HOT_INVERTER_K))


def battery_table_top(params: ParameterSet) -> float:
    """The highest temperature (C) of the battery's temperature tables (resistance and capacity
    factors, interpolated and held flat beyond their ends, :func:`ecobench.models.lookup.lookup`):
    above it a held pass no longer depends on the battery's temperature (``-inf``: never does).

    >>> from ecobench.params.presets import load_preset
    >>> battery_table_top(load_preset("forest-litio"))
    40.0
    """
    b = params.battery
    tops = [float(max(t.x)) for t in (b.resistance_factor_table, b.capacity_factor_table) if t is not None]
    return max(tops) if tops else -math.inf


#: the start-temperature span of the run of trips in progress (:func:`corner_span`)
_SPAN: list = []


@contextmanager
def corner_span(span_c: tuple[tuple[float, float], tuple[float, float]] | None):
    """Within the block, every trip's tables take the corners of ``span_c`` (lowest and highest
    (battery, inverter) start temperature of a run of trips, :func:`heat_corners`), so trips of one
    Monte Carlo run at different ambient temperatures share one set of passes. ``None``: each
    trip's own corners."""
    _SPAN.append(None if span_c is None else tuple(tuple(float(t) for t in pair) for pair in span_c))
    try:
        yield
    finally:
        _SPAN.pop()


def current_span() -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The span set by the innermost :func:`corner_span` (``None`` outside one)."""
    return _SPAN[-1] if _SPAN else None


def start_span(params: ParameterSet, ambient_range_c: tuple[float, float]) -> tuple[tuple[float, float], tuple[float, float]]:
    """The (battery, inverter) start temperatures of trips whose ambient temperature is in
    ``ambient_range_c``: lowest and highest of each (:func:`start_temperatures` at both ends)."""
    ends = [start_temperatures(params, float(t)) for t in ambient_range_c]
    return ((min(e[0] for e in ends), min(e[1] for e in ends)), (max(e[0] for e in ends), max(e[1] for e in ends)))


def start_temperatures(params: ParameterSet, ambient_c: float | None = None) -> tuple[float, float]:
    """The (battery, inverter) temperatures a trip's plant starts at (:class:`ecobench.sim.plant.Plant`):
    a thermal network's initial temperature, else the section's ``temperature_c`` (or ``ambient_c``)."""
    from ecobench.models.thermal import ThermalNetwork

    out = []
    for name, section in (("battery", params.battery), ("inverter", params.inverter)):
        if params.thermal and name in params.thermal:
            out.append(ThermalNetwork.from_section(params.thermal[name], ambient_c=ambient_c).temperature_c)
        else:
            out.append(float(section.temperature_c if ambient_c is None else ambient_c))
    return float(out[0]), float(out[1])


def pack_heat(params: ParameterSet, temps_c: tuple[float, float], ambient_c: float | None = None,
              span_c: tuple[tuple[float, float], tuple[float, float]] | None = None) -> PackHeat | None:
    """The walk's :class:`ecobench.control.road_forecast.PackHeat` for tables made at
    :func:`heat_corners` of ``temps_c`` and ``span_c`` (``None`` when the parameter set has no
    thermal network)."""
    from ecobench.control.road_forecast import InverterWeight
    from ecobench.models import lookup
    from ecobench.models.thermal import ThermalNetwork

    if not params.thermal or not ({"battery", "inverter"} & set(params.thermal)):
        return None
    nets = {name: ThermalNetwork.from_section(params.thermal[name], ambient_c=ambient_c) if name in params.thermal else None
            for name in ("battery", "inverter")}
    corners = heat_corners(temps_c, span_c, battery_table_top(params))
    base, hot_i = corners[0], corners[-1]

    def weight(t0, t1):
        f = lambda t: lookup.rds_on_ohm(params.inverter, t)   # noqa: E731
        f0, f1 = float(f(t0)), float(f(t1))
        table = getattr(params.inverter, "rds_on_table", None) if params.inverter is not None else None
        if table is None or not abs(f1 - f0) > 1e-12:
            return InverterWeight(None, f0, f1)
        return InverterWeight(lookup.ScalarTable(table, "inverter.rds_on_table"), f0, f1)

    def net(name):
        n = nets[name]
        return ((), ()) if n is None else (tuple(float(x) for x in n.r), tuple(float(x) for x in n.tau))

    amb = tuple(nets[k].ambient_c if nets[k] is not None else float(temps_c[i]) for i, k in enumerate(("battery", "inverter")))
    return PackHeat(*net("battery"), *net("inverter"), amb,
                    tuple(c[0] for c in corners[:-1]), weight(base[1], hot_i[1]))


def soc_points(params: ParameterSet, soc_high: float) -> tuple[float, ...]:
    """SoC points of the table: ``soc_min + SOC_FLOOR_STEP`` and the OCV table's knots above it, each
    interval cut so the OCV moves by at most :data:`MAX_OCV_STEP_V` between points, up to the first
    point at or above ``soc_high``.

    Near empty the pack's power limit makes xi bend between the knots (noise-free HWFET at 7.4 %
    SoC: a piece's energy 1.3 % below the straight line between 5 % and 10 %), so the points are
    denser where the OCV falls fastest.

    >>> from ecobench.params.presets import load_preset
    >>> soc_points(load_preset("forest-litio"), 0.3)
    (0.01, 0.0167, 0.0333, 0.05, 0.075, 0.1, 0.2, 0.3)
    """
    b = params.battery
    xs, vs = [float(x) for x in b.ocv_table.soc], [float(v) for v in b.ocv_table.volts]
    floor = round(b.soc_min + SOC_FLOOR_STEP, 9)
    points = {floor, 1.0}
    for (x0, v0), (x1, v1) in zip(zip(xs, vs), zip(xs[1:], vs[1:])):
        n = max(1, int(np.ceil(abs(v1 - v0) / MAX_OCV_STEP_V - 1e-9)))
        points |= {round(x0 + (x1 - x0) * k / n, 4) for k in range(1, n + 1)}
    knots = sorted(x for x in points if floor <= x <= 1.0)
    top = next((k for k in knots if k >= soc_high - 1e-9), knots[-1])
    return tuple(k for k in knots if k <= top)


@dataclass(frozen=True)
class Piece:
    """A stretch of the cycle: its key (``"rural@3"``), road category and control steps ``[start, end)``."""

    key: str
    road: str
    start: int
    end: int


def cycle_pieces(cycle: Cycle, sample_time_s: float, piece_s: float = PIECE_S) -> list[Piece]:
    """The cycle's road parts, in time order, cut into near-equal pieces of at most ``piece_s``.

    >>> from ecobench.data.cycles import load_cycle
    >>> [(p.key, p.end - p.start) for p in cycle_pieces(load_cycle("nedc"), 1.0, 400.0)]
    [('urban@0', 390), ('urban@1', 390), ('rural@2', 399)]
    """
    steps = len(reference_period(cycle, sample_time_s))
    roads = list(cycle.road_at(np.arange(steps) * sample_time_s + cycle.time_s[0]))
    pieces: list[Piece] = []
    start = 0
    for k in range(1, steps + 1):
        if k < steps and roads[k] == roads[start]:
            continue
        n = max(1, int(np.ceil((k - start) * sample_time_s / piece_s - 1e-9)))
        edges = np.round(np.linspace(start, k, n + 1)).astype(int)
        for a, b in zip(edges, edges[1:]):
            pieces.append(Piece(f"{roads[start]}@{len(pieces)}", str(roads[start]), int(a), int(b)))
        start = k
    return pieces


class CycleTables:
    """The tables of one cycle: per piece and per road category (see the module docstring).

    Made by :func:`cycle_tables`; a road's noise ratio is computed when a table of that road is
    first asked for (the noisy passes are the costly part).
    """

    def __init__(self, cycle: str, pieces: list[Piece], sample_time_s: float, grid: tuple, socs: tuple,
                 distance_m: np.ndarray, energy_ws: np.ndarray, noise_ratio: Callable | None,
                 heat: np.ndarray | None = None) -> None:
        self.cycle, self.pieces, self.sample_time_s = cycle, pieces, float(sample_time_s)
        self.grid, self.socs = tuple(grid), tuple(socs)
        self._m, self._ws = distance_m, energy_ws          # (piece, beta2, soc)
        self._heat = heat    # (corner, distance / energy / battery loss / inverter loss, piece, beta2, soc) or None
        self._dur = np.array([(p.end - p.start) * self.sample_time_s for p in pieces])
        self._noise_ratio = noise_ratio
        self._ratios: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._road_tables: dict[str, XiSocTable] = {}
        self._piece_tables: dict[str, XiSocTable] | None = None
        self.cycle_roads = sorted({p.road for p in pieces})

    def step_keys(self) -> list[str]:
        """The piece key of every control step of one pass."""
        return [p.key for p in self.pieces for _ in range(p.end - p.start)]

    def _group(self, road: str) -> str:
        """The cycle's road whose pieces stand for ``road`` (``"all"``: every piece)."""
        if road in self.cycle_roads and len(self.cycle_roads) > 1:
            return road
        return self.cycle_roads[0] if len(self.cycle_roads) == 1 else "all"

    def _ratio(self, group: str) -> tuple[np.ndarray, np.ndarray]:
        """(xi, speed) noisy / noise-free ratios of a group over the grid (1 without noise)."""
        if group not in self._ratios:
            ones = np.ones(len(self.grid))
            profile = self.cycle if group == "all" or len(self.cycle_roads) == 1 else f"{self.cycle}:{group}"
            self._ratios[group] = self._noise_ratio(profile) if self._noise_ratio is not None else (ones, ones)
        return self._ratios[group]

    def _table(self, idx: list[int], group: str, profile: str) -> XiSocTable:
        r_xi, r_v = self._ratio(group)
        total_s = self._dur[idx].sum()
        # xi scaled by the noise ratio and speed by its own: the power goes as their product
        rp, rv = (r_xi * r_v)[:, None], r_v[:, None]
        heat = None
        if self._heat is not None:
            h = self._heat[:, :, idx].sum(axis=2) / total_s            # (corner, quantity, beta2, soc)
            heat = np.stack([h[:, 1] * rp, h[:, 0] * rv, h[:, 2] * rp, h[:, 3] * rp], axis=1)
        return XiSocTable(self.grid, self.socs, self._ws[idx].sum(axis=0) / total_s * rp,
                          self._m[idx].sum(axis=0) / total_s * rv, profile=profile, heat=heat)

    def road_table(self, road: str) -> XiSocTable:
        """The table of a road category (``"all"``: the whole cycle); a road the cycle lacks takes
        the whole cycle's."""
        group = self._group(road)
        if group not in self._road_tables:
            idx = [k for k, p in enumerate(self.pieces) if group == "all" or p.road == group]
            self._road_tables[group] = self._table(idx, group, self.cycle if group == "all" or len(self.cycle_roads) == 1
                                                   else f"{self.cycle}:{group}")
        return self._road_tables[group]

    @property
    def tables(self) -> dict[str, XiSocTable]:
        """Piece key -> table."""
        if self._piece_tables is None:
            self._piece_tables = {p.key: self._table([k], self._group(p.road), f"{self.cycle}:{p.key}")
                                  for k, p in enumerate(self.pieces)}
        return self._piece_tables


def cycle_tables(params: ParameterSet, profile: str, grid: Sequence[float], socs: Sequence[float], *,
                 substep_s: float = 0.1, controller_factory: Callable | None = None, noise: bool = True,
                 noise_soc: float = 0.5, sample_time_s: float | None = None,
                 noise_grid: Sequence[float] | None = None,
                 temps_c: tuple[float, float] | None = None,
                 span_c: tuple[tuple[float, float], tuple[float, float]] | None = None) -> CycleTables:
    """xi and speed of ``profile``'s cycle over ``grid`` x ``socs``, per piece and per road category.

    Parameters
    ----------
    params
        The parameter set the estimate believes (plant and controller).
    profile
        A profile name (``"wltc-class-1"``, ``"wltc-class-1:urban"``: the tables are of the whole
        cycle of the name) or a CSV.
    grid, socs
        beta2 values and held SoC points.
    noise
        Carry the trip's disturbances: each road's table scaled by the noisy / noise-free ratio of
        :func:`ecobench.sim.xi_curves.xi_curve` at ``noise_soc`` (held).
    sample_time_s
        The controller's step (default: ``[controller] sample_time_s``).
    noise_grid
        beta2 values of the noise ratio's curves (default: ``grid``), interpolated onto ``grid``.
    temps_c
        The trip's starting (battery, inverter) temperatures: the passes are then held at the
        :func:`heat_corners` of them too (the thermal networks removed), and the tables carry the
        corners and the losses (:attr:`ecobench.control.road_forecast.XiSocTable.heat`). ``None``:
        the passes keep the parameter set's thermal networks.
    span_c
        With ``temps_c``: the start-temperature span of a run of trips, the corners then serve
        every start in it (:func:`heat_corners`).
    """
    grid = tuple(float(b) for b in grid)
    socs = tuple(float(s) for s in socs)
    # a run of trials asks for the same tables once per trip: the whole result is kept per process
    # (its passes are in _PASSES already; what is saved is ~250 pass keys hashed per trip)
    memo = None
    if controller_factory is None or isinstance(controller_factory, type):
        memo = (params_hash(params), str(profile), grid, socs, float(substep_s), _factory_name(controller_factory),
                bool(noise), float(noise_soc), sample_time_s, None if noise_grid is None else tuple(noise_grid),
                temps_c, span_c)
        if memo in _TABLES:
            return _TABLES[memo]
    out = _cycle_tables(params, profile, grid, socs, substep_s, controller_factory, noise, noise_soc,
                        sample_time_s, noise_grid, temps_c, span_c)
    if memo is not None:
        if len(_TABLES) >= TABLES_KEPT:
            _TABLES.pop(next(iter(_TABLES)))
        _TABLES[memo] = out
    return out


def _factory_name(factory) -> str | None:
    return None if factory is None else f"{factory.__module__}.{factory.__qualname__}"


def _cycle_tables(params, profile, grid, socs, substep_s, controller_factory, noise, noise_soc, sample_time_s,
                  noise_grid, temps_c, span_c) -> CycleTables:
    name, cycle, ts, pieces, corners, helds = _plan(params, profile, sample_time_s, temps_c, span_c)
    held = helds[0]
    nb, ns, npc = len(grid), len(socs), len(pieces)
    sums = np.zeros((len(corners), 4, npc, nb, ns))
    for c, h in enumerate(helds):
        for j, b in enumerate(grid):
            for i, soc in enumerate(socs):
                sums[c, :, :, j, i] = _piece_sums(h, cycle, b, soc, pieces, substep_s, controller_factory)
    m, ws = sums[0, 0], sums[0, 1]
    # the grid ends before the first beta2 at which the controller stops following the profile
    # (as :func:`ecobench.sim.xi_curves.xi_curve` ends it): its passes say nothing of a trip
    coverage = m[:, :, -1].sum(axis=0) / max(cycle.distance_m, 1e-9)
    keep = int(np.argmax(coverage < MIN_COVERAGE)) if (coverage < MIN_COVERAGE).any() else nb
    if keep == 0:
        raise InputError(f"the controller does not follow the profile '{name}' in open loop even at beta2 = "
                         f"{grid[0]:g} (covers {coverage[0]:.0%} of its distance); no xi(beta2) table")
    grid, m, ws, nb = grid[:keep], m[:, :keep], ws[:, :keep], keep
    heat = sums[..., :keep, :] if temps_c is not None else None
    ratio = None
    if noise:
        kw = dict(initial_soc=noise_soc, substep_s=substep_s, controller_factory=controller_factory)

        def ratio(road_profile: str) -> tuple[np.ndarray, np.ndarray]:
            # on the curves' own (coarser) grid: the ratio is smooth in beta2, the noisy passes costly
            coarse = tuple(noise_grid) if noise_grid is not None else grid
            key = _key(held, cycle, controller_factory, "noise", road_profile, coarse, grid, noise_soc, float(substep_s))
            if key is not None and key in _PASSES:
                return _PASSES[key]
            value = _ratio(road_profile, coarse)
            if key is not None:
                _PASSES[key] = value
            return value

        def _ratio(road_profile: str, coarse: tuple) -> tuple[np.ndarray, np.ndarray]:
            noisy = xi_curve(held, road_profile, coarse, noise=True, **kw)
            clean = xi_curve(held, road_profile, coarse, noise=False, **kw)
            k = min(len(noisy.beta2), len(clean.beta2))
            # beyond the curves' grid (the controller stops following the profile) the last ratio holds
            return (np.interp(grid, noisy.beta2[:k], noisy.xi_ws_per_m[:k] / clean.xi_ws_per_m[:k]),
                    np.interp(grid, noisy.beta2[:k], noisy.speed_mps[:k] / clean.speed_mps[:k]))
    return CycleTables(name, pieces, ts, grid, socs, m, ws, ratio, heat)


def trip_tables_args(model: ParameterSet, config, soc_min: float, sample_time_s: float,
                     grid: Sequence[float] | None = None,
                     span_c: tuple[tuple[float, float], tuple[float, float]] | None = None) -> dict:
    """The :func:`cycle_tables` (and :func:`table_jobs`) arguments of a trip's tables, after the
    profile: ``config`` a :class:`ecobench.sim.trip.TripConfig`, ``grid`` the beta2 values asked
    for (``None``: the trip's grid, the noise ratio on the curves' grid)."""
    temps = start_temperatures(model, config.ambient_c)
    own = tuple(config.beta2_grid) if config.beta2_grid else table_grid(model)
    return dict(grid=tuple(grid or own), socs=soc_points(model, config.initial_soc), substep_s=config.substep_s,
                noise=config.noise, noise_soc=estimate_soc(0.5 * (config.initial_soc + soc_min)),
                sample_time_s=sample_time_s, noise_grid=None if grid else default_beta2_grid(model),
                temps_c=temps if pack_heat(model, temps, config.ambient_c) is not None else None, span_c=span_c)


def _plan(params: ParameterSet, profile: str, sample_time_s: float | None, temps_c, span_c) -> tuple:
    """(cycle name, capped cycle, control step, pieces, temperature corners, held parameter sets) of a table."""
    name, _ = split_profile(str(profile))
    cycle, _ = capped_profile(load_profile(name), speed_limit_mps(params))
    ts = float(sample_time_s or controller_section(params).sample_time_s)
    corners = heat_corners(temps_c, span_c, battery_table_top(params)) if temps_c is not None else (None,)
    helds = [held_soc_params(params if c is None else held_temperature_params(params, c)) for c in corners]
    return name, cycle, ts, cycle_pieces(cycle, ts), corners, helds


@dataclass(frozen=True)
class TableJob:
    """One independent unit of a table's build (:func:`table_jobs`): a held pass, or one of the
    noise ratio's curves."""

    kind: str                           # "pass" or "curve"
    profile: str                        # the cycle (a pass) or the road's profile (a curve)
    corner: tuple[float, float] | None  # the held temperatures (None: the thermal networks kept)
    beta2: float = 0.0                  # a pass's beta2 and held SoC
    soc: float = 0.0
    substep_s: float = 0.1
    sample_time_s: float = 1.0
    grid: tuple[float, ...] = ()        # a curve's beta2 grid, its noise and SoC
    noise: bool = False


def table_jobs(params: ParameterSet, profile: str, grid: Sequence[float], socs: Sequence[float], *,
               substep_s: float = 0.1, noise: bool = True, noise_soc: float = 0.5,
               sample_time_s: float | None = None, noise_grid: Sequence[float] | None = None,
               temps_c: tuple[float, float] | None = None,
               span_c: tuple[tuple[float, float], tuple[float, float]] | None = None) -> list[TableJob]:
    """The passes and noise-ratio curves :func:`cycle_tables` with these arguments (and the default
    controller) would compute, the passes already on disk left out; the noisy curves first (the
    longest). Run them anywhere with :func:`build_table_job`: each writes the disk cache, so the
    tables are then read, not built (a Monte Carlo run spreads them over its workers)."""
    name, cycle, ts, pieces, corners, helds = _plan(params, profile, sample_time_s, temps_c, span_c)
    jobs: list[TableJob] = []
    if noise:
        roads = sorted({p.road for p in pieces})
        coarse = tuple(float(b) for b in (noise_grid if noise_grid is not None else grid))
        for flag in (True, False):
            for road in roads:
                road_profile = name if len(roads) == 1 else f"{name}:{road}"
                if _curve_on_disk(helds[0], road_profile, coarse, flag, noise_soc, substep_s):
                    continue
                jobs.append(TableJob("curve", road_profile, corners[0], substep_s=float(substep_s), sample_time_s=ts,
                                     grid=coarse, noise=flag, soc=float(noise_soc)))
    spans = tuple((p.start, p.end) for p in pieces)
    for c, h in zip(corners, helds):
        for b in grid:
            for soc in socs:
                key = _key(h, cycle, None, float(b), round(float(soc), 9), float(substep_s), spans)
                path = _disk_path(key)
                if path is not None and _read(path, len(pieces)) is not None:
                    continue
                jobs.append(TableJob("pass", name, c, beta2=float(b), soc=float(soc), substep_s=float(substep_s),
                                     sample_time_s=ts))
    return jobs


def _curve_on_disk(held: ParameterSet, profile: str, grid: tuple, noise: bool, soc: float, substep_s: float) -> bool:
    """Whether :func:`ecobench.sim.xi_curves.xi_curve` of these arguments is in its disk cache."""
    from ecobench.sim import xi_curves

    seeds = xi_curves.estimate_seeds(held, load_profile(profile), noise)
    key = (params_hash(held), str(profile), grid, estimate_soc(soc), float(substep_s), seeds)
    path = xi_curves._disk_path(key)
    return path is not None and xi_curves._read_disk(path, grid) is not None


def build_table_job(params: ParameterSet, job: TableJob) -> None:
    """Compute one :class:`TableJob` of ``params`` (the nominal set) into the caches."""
    base = params if job.corner is None else held_temperature_params(params, job.corner)
    held = held_soc_params(base)
    if job.kind == "curve":
        xi_curve(held, job.profile, job.grid, noise=job.noise, initial_soc=job.soc, substep_s=job.substep_s)
        return
    cycle, _ = capped_profile(load_profile(job.profile), speed_limit_mps(params))
    _piece_sums(held, cycle, job.beta2, job.soc, cycle_pieces(cycle, job.sample_time_s), job.substep_s, None)


def _piece_sums(held: ParameterSet, cycle: Cycle, beta2: float, soc: float, pieces: list[Piece],
                substep_s: float, factory: Callable | None) -> tuple[np.ndarray, ...]:
    """Distance, energy, battery and inverter losses of each piece of one noise-free pass at a held
    SoC (cached).

    A caller's controller (``factory``) is cached in memory only, and only when it is a class
    (named by its module and qualified name): a function could make anything.
    """
    key = _key(held, cycle, factory, float(beta2), round(float(soc), 9), float(substep_s),
               tuple((p.start, p.end) for p in pieces))
    if key is not None and key in _PASSES:
        return _PASSES[key]
    path = _disk_path(key) if factory is None else None
    got = _read(path, len(pieces))
    if got is not None:
        _PASSES[key] = got
        return got
    run = open_loop_run(held, cycle, beta2, initial_soc=soc, substep_s=substep_s,
                                controller_factory=factory, record=True)
    ends = np.array([p.end for p in pieces])
    starts = np.array([p.start for p in pieces])
    # a pass cut short (the controller stopped) holds its last values to the end of the cycle
    cum = [np.concatenate([[0.0], x, np.full(max(0, ends[-1] - len(x)), x[-1] if len(x) else 0.0)]) for x in run.trace]
    out = tuple(c[ends] - c[starts] for c in cum)
    if key is not None:
        _PASSES[key] = out
        _write(path, key, out)
    return out


def _key(params: ParameterSet, cycle: Cycle, factory: Callable | None, *rest) -> tuple | None:
    """Memory-cache key of a pass or a noise ratio (``None``: not cached, a non-class factory)."""
    if factory is not None and not isinstance(factory, type):
        return None
    who = _factory_name(factory)
    trace = hashlib.sha256(np.ascontiguousarray(cycle.speed_mps).tobytes()
                           + np.ascontiguousarray(cycle.time_s).tobytes()).hexdigest()
    return (params_hash(params), cycle.name, trace, who, *rest)


def _disk_path(key: tuple) -> Path | None:
    folder = cache_dir()
    if folder is None:
        return None
    own = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
    digest = hashlib.sha256(repr((key, source_fingerprint(), own)).encode()).hexdigest()[:32]
    return folder / f"pass-{digest}.json"


#: the stored quantities of a pass, per piece
_FIELDS = ("distance_m", "energy_ws", "battery_loss_ws", "inverter_loss_ws")


def _read(path: Path | None, n: int) -> tuple[np.ndarray, ...] | None:
    if path is None or not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        out = tuple(np.array(data[f], dtype=float) for f in _FIELDS)
        return out if all(x.shape == (n,) for x in out) else None
    except (OSError, ValueError, KeyError, TypeError):
        return None   # a damaged cache file is recomputed (and rewritten)


def _write(path: Path | None, key: tuple, value: tuple[np.ndarray, ...]) -> None:
    if path is None:
        return
    from ecobench.data.files import atomic_write_text

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps({"key": repr(key), **{f: [float(x) for x in v] for f, v in zip(_FIELDS, value)}}))
    except OSError:
        pass      # a read-only cache folder: the cache is an optimisation, never a failure


def clear_cache() -> None:
    """Forget the passes and tables cached in memory (the disk cache is left alone)."""
    _PASSES.clear()
    _TABLES.clear()


__all__ = ["CycleTables", "Piece", "TableJob", "battery_table_top", "build_table_job", "corner_span", "current_span", "cycle_pieces",
           "cycle_tables", "heat_corners", "held_soc_params", "held_temperature_params", "pack_heat", "soc_points",
           "start_span", "start_temperatures", "table_grid", "table_jobs", "trip_tables_args"]
