"""Driving-style estimator (docs/method.md §8, thesis §4.4.1, Tables 4.8-4.9).

>>> style, score, strengths = classify_style(5.0, 1.2, "urban")
>>> style
'normal'
>>> style_profile("dynamic")
'wltc-class-1:rural'

Every ``window_s`` (100 s) the mean speed and the maximum acceleration of the window, with the road
type (urban/rural), go through a Mamdani classifier whose rules are exactly Table 4.9 (one table per
road type). The centroid of the aggregated output on a [0, 1] "style score" universe is the score;
the style is Relaxed below 1/3, Normal below 2/3, Dynamic above. Each style stands for the
representative speed profile of Table 4.8 (``datasets/registry.toml`` ``[styles]``).

The thesis gives the rule cells but not the membership functions. Ours are trapezoids whose
transitions are centred on the table's cell edges (so an input well inside a cell gets that cell's
style, exactly as the table reads) with half-widths of 1 m/s on speed and 0.15 / 0.15 / 0.25 m/s2
on acceleration, a modest overlap that gives the "no strong change for small input changes" the
thesis wants from fuzzy logic.

Note: the thesis's own representative profiles do not all land in their own cells (Table 4.8 gives
WLTC class 1 rural, "Dynamic", a mean speed of 11.7 m/s and a maximum acceleration of 0.7 m/s2,
which Table 4.9 rural classifies Normal); the reported 72% accuracy at 120 s windows reflects that.
We keep the tables as published and let the energy loop and the road-category fallback absorb it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ecobench.control.fuzzy import FuzzyVariable, MamdaniSystem, Rule, trapezoid, triangle
from ecobench.data.cycles import ROADS, registry
from ecobench.errors import InputError

STYLES = ("relaxed", "normal", "dynamic")
#: |xi estimated - xi measured| above which the road guess is replaced by the route's category (thesis §5.3.3)
ROAD_FALLBACK_THRESHOLD_WS_PER_M = 10.0

SPEED = FuzzyVariable("mean_speed_mps", (0.0, 40.0), {
    "lt3": trapezoid(0.0, 0.0, 2.0, 4.0),
    "3to7": trapezoid(2.0, 4.0, 6.0, 8.0),
    "gt7": trapezoid(6.0, 8.0, 40.0, 40.0),
})
ACCEL = FuzzyVariable("max_accel_mps2", (0.0, 10.0), {
    "lt0.8": trapezoid(0.0, 0.0, 0.65, 0.95),
    "0.8to1.5": trapezoid(0.65, 0.95, 1.35, 1.65),
    "1.5to2.5": trapezoid(1.35, 1.65, 2.25, 2.75),
    "gt2.5": trapezoid(2.25, 2.75, 10.0, 10.0),
})
SCORE = FuzzyVariable("style_score", (0.0, 1.0), {
    "relaxed": triangle(0.0, 0.0, 0.5),
    "normal": triangle(0.0, 0.5, 1.0),
    "dynamic": triangle(0.5, 1.0, 1.0),
})

#: Table 4.9, rows = acceleration range, columns = speed range (<3, 3-7, >7 m/s)
RULE_TABLES: dict[str, dict[str, tuple[str, str, str]]] = {
    "urban": {
        "lt0.8": ("relaxed", "relaxed", "normal"),
        "0.8to1.5": ("relaxed", "normal", "dynamic"),
        "1.5to2.5": ("normal", "dynamic", "dynamic"),
        "gt2.5": ("dynamic", "dynamic", "dynamic"),
    },
    "rural": {
        "lt0.8": ("relaxed", "relaxed", "normal"),
        "0.8to1.5": ("relaxed", "normal", "normal"),
        "1.5to2.5": ("relaxed", "normal", "dynamic"),
        "gt2.5": ("normal", "dynamic", "dynamic"),
    },
}


def _build_system(road: str) -> MamdaniSystem:
    speeds = tuple(SPEED.terms)
    rules = [Rule((speed, accel), style)
             for accel, row in RULE_TABLES[road].items()
             for speed, style in zip(speeds, row)]
    return MamdaniSystem([SPEED, ACCEL], SCORE, rules)


_SYSTEMS = {road: _build_system(road) for road in ROADS}


def _check_road(road: str) -> str:
    key = str(road).strip().lower()
    if key not in ROADS:
        raise InputError(f"unknown road type '{road}'; expected one of {', '.join(ROADS)}")
    return key


def style_from_score(score: float) -> str:
    """The style a defuzzified score in [0, 1] stands for (thirds of the universe)."""
    return STYLES[min(int(np.clip(score, 0.0, 1.0) * 3.0), 2)]


def classify_style_detail(mean_speed_mps: float, max_accel_mps2: float, road: str):
    """Like :func:`classify_style`, returning the full :class:`~ecobench.control.fuzzy.Inference` too."""
    inference = _SYSTEMS[_check_road(road)].infer([mean_speed_mps, max_accel_mps2])
    return style_from_score(inference.crisp), inference


def classify_style(mean_speed_mps: float, max_accel_mps2: float, road: str) -> tuple[str, float, dict]:
    """Mamdani classification of one window (Table 4.9), centroid defuzzification.

    Parameters
    ----------
    mean_speed_mps, max_accel_mps2
        Window features. Any finite or infinite value gets an answer: outside every membership
        function the rule nearest to the input is used (never "crisp output cannot be calculated").
    road
        ``"urban"`` or ``"rural"``: which rule table applies.

    Returns
    -------
    (style, score, strengths)
        Style name, the centroid score in [0, 1] and the firing strength of each style.

    Raises
    ------
    InputError
        Unknown road type, or a NaN input.
    """
    style, inference = classify_style_detail(mean_speed_mps, max_accel_mps2, road)
    return style, inference.crisp, dict(inference.strengths)


def style_profile(style: str, road: str | None = None) -> str:
    """The representative profile of a style (Table 4.8) as ``"cycle:road"`` for ``load_cycle``/``.part``.

    With ``road`` given (the road-category fallback is active) the style's cycle is taken on that
    road's part when the cycle has one, so the profile's urban/rural component follows the route.
    """
    styles = registry().get("styles", {})
    key = str(style).strip().lower()
    if key not in styles:
        raise InputError(f"unknown driving style '{style}'; known styles: {', '.join(sorted(styles))}")
    entry = styles[key]
    part = entry["road"]
    if road is not None:
        wanted = _check_road(road)
        roads = {p["road"] for p in registry()["cycles"][entry["cycle"]]["parts"]}
        part = wanted if wanted in roads else part
    return f"{entry['cycle']}:{part}"


@dataclass(frozen=True)
class StyleEstimate:
    """One window's estimate."""

    time_s: float
    style: str
    road: str
    mean_speed_mps: float
    max_accel_mps2: float
    score: float
    memberships: dict
    nearest_rule: bool = False     # no rule fired: the nearest rule decided
    road_fallback: bool = False    # the road came from the route's category (fallback active)
    profile: str = ""


def window_features(time_s: np.ndarray, speed_mps: np.ndarray) -> tuple[float, float]:
    """Time-weighted mean speed and maximum (positive) acceleration of one window of samples."""
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    if t.size < 2 or t[-1] <= t[0]:
        return (float(v.mean()) if v.size else 0.0), 0.0
    mean = float(np.trapezoid(v, t) / (t[-1] - t[0]))
    dt = np.diff(t)
    accel = np.diff(v)[dt > 0] / dt[dt > 0]
    return mean, float(max(accel.max(initial=0.0), 0.0))


@dataclass
class StyleEstimator:
    """Stepping estimator: feed (time, measured speed) each control step; an estimate per window.

    Example
    -------
    >>> est = StyleEstimator(window_s=100.0, road="urban")
    >>> outs = [est.make_step(float(t), 5.0 + 0.01 * t) for t in range(101)]
    >>> outs[-1].style, outs[-1].profile      # 3-7 m/s, gentle: Table 4.9 urban says Relaxed
    ('relaxed', 'manhattan:urban')
    """

    window_s: float = 100.0
    road: str = "urban"
    estimates: list[StyleEstimate] = field(default_factory=list)
    road_fallback: bool = False

    def __post_init__(self) -> None:
        if not (np.isfinite(self.window_s) and self.window_s > 0):
            raise InputError(f"style window must be > 0 s, got {self.window_s}")
        self.road = _check_road(self.road)
        self._t: list[float] = []
        self._v: list[float] = []

    @property
    def latest(self) -> StyleEstimate | None:
        return self.estimates[-1] if self.estimates else None

    def make_step(self, time_s: float, speed_mps: float, road: str | None = None) -> StyleEstimate | None:
        """Record one sample; return a new estimate when a window closes, else ``None``.

        ``road`` updates the urban/rural guess (ignored once the road-category fallback is active).
        A NaN speed sample is skipped (a sensor dropout does not stop the estimator).
        """
        if road is not None and not self.road_fallback:
            self.road = _check_road(road)
        if not np.isfinite(speed_mps):
            return None
        if self._t and time_s <= self._t[-1]:
            raise InputError(f"style estimator: time must increase, got {time_s} after {self._t[-1]}")
        self._t.append(float(time_s))
        self._v.append(float(speed_mps))
        if self._t[-1] - self._t[0] < self.window_s - 1e-9:
            return None
        mean, accel = window_features(np.array(self._t), np.array(self._v))
        self._t, self._v = self._t[-1:], self._v[-1:]   # the next window starts at this sample
        return self._record(float(time_s), mean, accel)

    def _record(self, time_s: float, mean: float, accel: float) -> StyleEstimate:
        style, inference = classify_style_detail(mean, accel, self.road)
        estimate = StyleEstimate(time_s, style, self.road, mean, accel, inference.crisp,
                                 dict(inference.strengths), inference.fallback, self.road_fallback,
                                 style_profile(style, self.road if self.road_fallback else None))
        self.estimates.append(estimate)
        return estimate

    @property
    def profile(self) -> str | None:
        """The representative profile of the latest estimate (``None`` before the first window)."""
        return self.latest.profile if self.latest else None

    def apply_road_fallback(self, xi_estimated: float, xi_measured: float, road_category: str) -> bool:
        """Replace the road guess by the route's category when the xi estimate is off by > 10 Ws/m.

        Returns ``True`` when the fallback applied; the latest window is then re-classified at once
        (a new estimate with the same time), so the profile follows without waiting a window.
        """
        category = _check_road(road_category)
        if not (np.isfinite(xi_estimated) and np.isfinite(xi_measured)):
            return False
        if abs(xi_estimated - xi_measured) <= ROAD_FALLBACK_THRESHOLD_WS_PER_M:
            return False
        self.road_fallback = True
        self.road = category
        if self.latest is not None:
            last = self.latest
            self._record(last.time_s, last.mean_speed_mps, last.max_accel_mps2)
        return True
