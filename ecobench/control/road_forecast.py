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
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ecobench.control.energy_loop import XiCurve
from ecobench.errors import InputError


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


class RoadForecast:
    """xi(beta2) over the rest of a trip from per-road curves and the road segments ahead.

    Parameters
    ----------
    curves
        ``road -> XiCurve`` with ``speed_mps``, for every road category in ``segments``.
    segments
        One period of the road ahead as ``(road, duration_s)``, repeated end to end; time 0 is the
        start of the first segment.
    """

    def __init__(self, curves: Mapping[str, XiCurve], segments: Sequence[tuple[str, float]]) -> None:
        missing = sorted({road for road, _ in segments} - set(curves))
        if missing:
            raise InputError(f"road forecast: no xi curve for road categor{'ies' if len(missing) > 1 else 'y'} "
                             f"{', '.join(missing)}")
        if any(c.speed_mps is None for c in curves.values()):
            raise InputError("road forecast: every xi curve needs its mean speeds (speed_mps)")
        if not segments or any(d <= 0 for _, d in segments):
            raise InputError("road forecast: segments need positive durations")
        self.curves = dict(curves)
        self.segments = [(str(r), float(d)) for r, d in segments]
        self.period_s = float(sum(d for _, d in self.segments))
        grids = [c.beta2 for c in self.curves.values()]
        self.beta2 = grids[0]
        for g in grids[1:]:
            self.beta2 = np.intersect1d(self.beta2, g)
        if self.beta2.size == 0:
            raise InputError("road forecast: the per-road xi curves share no beta2 value")

    def _tables(self, factor: float | Mapping[str, float]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        scale = factor if isinstance(factor, Mapping) else dict.fromkeys(self.curves, float(factor))
        xi = {r: np.interp(self.beta2, c.beta2, c.xi_ws_per_m) * scale.get(r, 1.0) for r, c in self.curves.items()}
        speed = {r: np.interp(self.beta2, c.beta2, c.speed_mps) for r, c in self.curves.items()}
        return xi, speed

    def curve_ahead(self, time_s: float, distance_m: float, factor: float | Mapping[str, float] = 1.0,
                    profile: str = "") -> XiCurve:
        """xi(beta2) over the next ``distance_m`` metres from ``time_s``, each road's curve scaled by
        ``factor`` (one number, or ``road -> factor``; a road left out keeps its curve)."""
        xi, speed = self._tables(factor)
        distance = max(float(distance_m), 0.0)
        start = float(time_s) % self.period_s
        # whole passes of the route first (same for every start), then the walk from the present segment
        pass_m = sum(d * speed[r] for r, d in self.segments)
        pass_ws = sum(d * speed[r] * xi[r] for r, d in self.segments)
        passes = np.floor(distance / pass_m)
        left = distance - passes * pass_m
        energy = passes * pass_ws
        i, into = self._locate(start)
        if distance == 0.0:   # nothing left to drive: the present segment's xi
            return XiCurve(self.beta2, xi[self.segments[i][0]], profile=profile, speed_mps=speed[self.segments[i][0]])
        covered = np.zeros_like(left)
        for _ in range(2 * len(self.segments) + 1):
            road, dur = self.segments[i]
            reach = (dur - into) * speed[road]
            take = np.minimum(reach, left - covered)
            energy = energy + take * xi[road]
            covered = covered + take
            if np.all(covered >= left - 1e-9):
                break
            i, into = (i + 1) % len(self.segments), 0.0
        mean_speed = np.full_like(left, pass_m / self.period_s)
        return XiCurve(self.beta2, energy / distance, profile=profile, speed_mps=mean_speed)

    def _locate(self, t_s: float) -> tuple[int, float]:
        """Index of the segment containing ``t_s`` (within one period) and the time into it."""
        elapsed = 0.0
        for i, (_, dur) in enumerate(self.segments):
            if t_s < elapsed + dur:
                return i, t_s - elapsed
            elapsed += dur
        return len(self.segments) - 1, self.segments[-1][1]

    def energy_ws(self, distance_by_road: Mapping[str, float], beta2: float) -> dict[str, float]:
        """Energy the unscaled curves predict, per road, for the distances driven on each at ``beta2``."""
        return {r: d * self.curves[r].xi_at(beta2) for r, d in distance_by_road.items()}
