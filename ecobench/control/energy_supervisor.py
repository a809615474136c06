"""The energy supervision of a trip: the outer loops above the NMPC (docs/method.md §8, thesis §4.5.2).

An *outer controller* tells the trip, at every control step, the beta2 the NMPC uses, and what
it expects: its xi(beta2) curve, the xi at a beta2, the energy left as it counts it. Two exist:

* :class:`FixedBeta2` — beta2 given, the energy loop off (the curve only for the expected autonomy);
* :class:`EnergySupervisor` — the thesis's energy loop with what ecobench adds to it:

  - the road forecast (:mod:`ecobench.control.road_forecast`): the road categories ahead walked with
    one xi(beta2) curve per category, the estimated cycle's part of that category;
  - the profile following the driving-style estimator: window estimates counted by cycle over the
    trip, the curves changed only when another cycle leads and its curves explain the measured
    energy better;
  - the road-category fallback (thesis §4.4.1): when the curves' xi for the beta2 in use differs from
    the xi measured over the last period by more than 10 Ws/m, the estimator's urban/rural guess is
    replaced by the road category of the route;
  - the calibration over whole road stretches: at each update every road's curve is scaled by its
    energy measured / energy predicted over the finished stretches (whole runs of one road category);
  - the SoC table (``xi_table``, :mod:`ecobench.sim.xi_table`): xi over beta2 x SoC x piece of the
    cycle from held-SoC open-loop passes, the forecast walking the road ahead from the present time
    and SoC with the SoC falling as the energy is spent; each road's calibration then carries
    :data:`CALIBRATION_PRIOR_S` of the table's own prediction;
  - without the SoC table, the energy account (:mod:`ecobench.control.energy_account`): energy drawn
    and left counted at the curves' battery losses.

The trip (:mod:`ecobench.sim.trip`) gives the supervisor the plant's states, the driven cycle's road
categories and a *curve source* ``(profile, grid, required) -> XiCurve | None`` (open-loop runs,
cached: :func:`ecobench.sim.xi_curves.xi_curve`) or, with the SoC table, a *forecast source*
``(profile, required) -> RoadForecast | None``; the supervisor never runs the plant itself.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from ecobench.control.energy_account import EnergyAccount
from ecobench.control.energy_loop import EnergyLoop, XiCurve
from ecobench.control.road_forecast import RoadForecast
from ecobench.data.cycles import load_profile, split_profile

#: the forecast's single road category when the road forecast is off
ALL_ROADS = "all"

#: seconds of driving the SoC table's own prediction weighs in each road's calibration (see
#: :meth:`EnergySupervisor._calibration`)
CALIBRATION_PRIOR_S = 600.0
#: how much better (|predicted / measured - 1|) another profile must explain the finished stretches
#: before the style estimate swaps the curves (see :meth:`EnergySupervisor._follow_style`)
STYLE_SWITCH_MARGIN = 0.15

#: ``curve_source(profile, grid, required)``: the xi(beta2) curve of a profile (``None`` when it cannot
#: be had and is not required); ``grid=None`` for the supervisor's own grid
CurveSource = Callable[[str, "tuple[float, ...] | None", bool], "XiCurve | None"]


def road_profiles(profile: str, segments: list, road_forecast: bool = True) -> dict[str, str]:
    """Road category -> the profile whose xi curve forecasts it: the part of ``profile``'s cycle on
    that road when the cycle has one, else ``profile`` itself (one curve for every road without the
    road forecast). ``segments`` are the trip's road segments (:func:`ecobench.control.road_forecast.road_segments`)."""
    roads = {r for r, _ in segments}
    if not road_forecast:
        return {ALL_ROADS: profile}
    name, _ = split_profile(profile)
    has = {p.road for p in load_profile(name).parts}
    return {r: (f"{name}:{r}" if r in has else profile) for r in sorted(roads)}


def forecast_of(profile: str, segments: list, road_forecast: bool, curve_source: CurveSource,
                required: bool = False) -> RoadForecast | None:
    """The road forecast of a profile (``None`` when a curve cannot be had and is not ``required``)."""
    curves = {}
    for road, prof in road_profiles(profile, segments, road_forecast).items():
        curve = curve_source(prof, required=required)
        if curve is None:
            return None
        curves[road] = curve
    return RoadForecast(curves, segments)


@dataclass(frozen=True)
class SupervisorSettings:
    """What the supervisor needs to know of the trip."""

    profile: str                    # the estimated profile at the start (the trip's cycle)
    required_m: float
    initial_soc: float
    sample_time_s: float
    road_forecast: bool = True
    road_category: str | None = None
    calibrate_curve: bool = True
    energy_account: bool = False
    xi_table: bool = False          # the forecast walks SoC tables from the present SoC (forecast source)


class FixedBeta2:
    """The outer controller of a trip at a fixed beta2 (energy loop off)."""

    def __init__(self, beta2: float, curve: XiCurve | None, remaining_energy_ws: Callable[[], float]) -> None:
        self.beta2 = float(beta2)
        self.curve = curve
        self.remaining_energy_ws = remaining_energy_ws
        self.account = None
        self.loop = None
        self.calibrations: list[dict] = []
        self._xi_memo = (None, float("nan"), float("nan"))

    def observe_window(self, estimate) -> None:
        """A style window's estimate (not used at a fixed beta2)."""

    def make_step(self, s) -> float:
        return self.beta2

    def remaining_ws(self, soc: float) -> float:
        """Usable energy left (plain chemical Ws)."""
        return self.remaining_energy_ws()

    def xi_estimate(self, beta2: float) -> float:
        """The curve's xi at ``beta2`` (NaN without a curve)."""
        if self.curve is None:
            return float("nan")
        curve, b, xi = self._xi_memo
        if curve is not self.curve or b != beta2:
            xi = self.curve.xi_at(beta2)
            self._xi_memo = (self.curve, beta2, xi)
        return xi


class EnergySupervisor:
    """The energy loop with the road forecast, style following, road fallback, calibration and
    energy account (see the module docstring). A stepping object: :meth:`make_step` once per
    control step, :meth:`observe_window` for each style window's estimate."""

    def __init__(self, settings: SupervisorSettings, *, style, driven_road: list[str], segments: list,
                 curve_source: CurveSource, controller, account: EnergyAccount,
                 remaining_energy_ws: Callable[[], float], soc_min: float,
                 forecast_source: Callable[[str, bool], RoadForecast | None] | None = None) -> None:
        self.settings, self.style, self.driven_road, self.segments = settings, style, driven_road, segments
        self.curve_source, self.account = curve_source, account
        self.forecast_source = forecast_source
        self.remaining_energy_ws, self.soc_min = remaining_energy_ws, soc_min
        self.ts = settings.sample_time_s
        self.required_m = settings.required_m
        # what the loop plans for: the required distance and the reserve (docs/method.md §8 "Reserve")
        self.target_m = settings.required_m * (1.0 + controller.energy_loop_reserve_pct / 100.0)
        self.profile = settings.profile
        self.window_profiles: list[str] = []
        self.curve = None
        self._xi_memo = (None, float("nan"), float("nan"))
        self.calibrations: list[dict] = []
        self.factor = 1.0
        # finished road stretches, what the calibration and the profile guard compare with the
        # curves: (beta2, distance and energy on the stretch's road category, mean SoC, time span),
        # one entry per beta2 and update driven on the stretch. A stretch is a whole run of one road category of the driven cycle
        # (a part such as WLTC class 1's rural part), closed when the road changes, or at each
        # update when the forecast has one category: the curves are averages over whole parts, and
        # a period's cut through a part (its costly start, say) is not one.
        self.stretches: list[tuple[float, dict[str, float], dict[str, float], float, tuple[float, float]]] = []
        self._open_road: str | None = None
        # (beta2, update) -> [distance, energy, distance x SoC, start and end time] of the open stretch
        self._open_chunks: dict[tuple[float, int], list[float]] = {}
        # the last period's distance and energy per road category (the road-fallback check)
        self.period_road_m: dict[str, float] = {}
        self.period_road_ws: dict[str, float] = {}
        self.family_counts: Counter = Counter()   # window profiles seen so far, by cycle
        # time, distance, energy drawn, SoC and battery losses at the previous control step
        self._last_step = (0.0, 0.0, 0.0, settings.initial_soc, 0.0)
        self.forecast = self._forecast(self.profile, required=True)
        self.curve = self.forecast.curve_ahead(0.0, self.target_m, profile=self.profile,
                                               soc=self._soc_ahead(settings.initial_soc))
        self.loop = EnergyLoop(self.curve, period_s=controller.energy_loop_period_s, gain=controller.energy_loop_gain,
                               beta2_min=controller.beta2_min, beta2_max=controller.beta2_max,
                               min_period_s=controller.energy_loop_min_period_s)
        self.next_update_s = 0.0
        self.last_update_m = 0.0   # distance at the previous update
        self.last_update_soc = settings.initial_soc

    def _soc_ahead(self, soc: float) -> float | None:
        """The SoC the forecast walks from (``None``: it reads its tables at one SoC)."""
        return soc if self.settings.xi_table else None

    def _temps_ahead(self, temps: tuple[float, float] | None) -> tuple[float, float] | None:
        """The (battery, inverter) temperatures the forecast walks from (``None``: not followed)."""
        return temps if self.settings.xi_table else None

    @staticmethod
    def _temps_of(s) -> tuple[float, float]:
        t = s.temperatures_c
        return float(t["battery"]), float(t["inverter"])

    def observe_window(self, estimate) -> None:
        """A style window's estimate: its profile counts at the next update."""
        self.window_profiles.append(estimate.profile or self.profile)

    def road_profiles(self, profile: str) -> dict[str, str]:
        """Road category -> the profile whose xi curve forecasts it (see :func:`road_profiles`)."""
        return road_profiles(profile, self.segments, self.settings.road_forecast)

    def _forecast(self, profile: str, required: bool = False):
        if self.forecast_source is not None:
            return self.forecast_source(profile, required)
        return forecast_of(profile, self.segments, self.settings.road_forecast, self.curve_source, required)

    def _road_key(self, time_s: float) -> str:
        """The forecast's road category of the step starting at ``time_s``."""
        if not self.settings.road_forecast:
            return ALL_ROADS
        return self.settings.road_category or self._road_now(time_s)

    def make_step(self, s) -> float:
        """The beta2 for the control step that starts at plant state ``s`` (books the step that led to it)."""
        self._book_step(s)
        if s.time_s >= self.next_update_s - 1e-9:   # between updates the loop keeps its beta2
            self._outer_update(s)
            # the loop sees the trip in the account's Ws: drawn since the start, and left down to soc_min
            self.loop.make_step(s.time_s, s.energy_drawn_ws * self.account.factor(self.settings.initial_soc, s.soc),
                                s.distance_m, self.remaining_ws(s.soc), max(self.target_m - s.distance_m, 0.0))
            self.next_update_s = self.loop.next_update_s  # the loop refines its period near the end
        return self.loop.beta2

    def _book_step(self, s) -> None:
        """Book the control step that led to ``s``: the account's measurement, and the step's
        distance and energy (account Ws) on its road, for the period and for the open stretch."""
        t_prev, d_prev, e_prev, soc_prev, loss_prev = self._last_step
        loss = s.energy_by_component_ws["battery"]
        self._last_step = (s.time_s, s.distance_m, s.energy_drawn_ws, s.soc, loss)
        temps = self._temps_of(s)
        if s.time_s <= 0:
            return
        drawn = s.energy_drawn_ws - e_prev
        self.account.measure(drawn, loss - loss_prev, 0.5 * (soc_prev + s.soc))
        drawn_ref = drawn * self.account.factor(soc_prev, s.soc)
        road = self._road_key(t_prev)
        step_m = s.distance_m - d_prev
        self.period_road_m[road] = self.period_road_m.get(road, 0.0) + step_m
        self.period_road_ws[road] = self.period_road_ws.get(road, 0.0) + drawn_ref
        if road != self._open_road:
            self._close_stretch()
            self._open_road = road
        # one chunk per beta2 and update: a beta2 met again later in the stretch is another time span
        key = (self.loop.beta2, len(self.loop.history))
        chunk = self._open_chunks.setdefault(key, [0.0, 0.0, 0.0, t_prev, s.time_s, 0.0, 0.0])
        chunk[0] += step_m
        chunk[1] += drawn_ref
        chunk[2] += step_m * 0.5 * (soc_prev + s.soc)
        chunk[4] = s.time_s
        chunk[5] += step_m * temps[0]
        chunk[6] += step_m * temps[1]

    def _outer_update(self, s) -> None:
        """At an energy-loop update: road fallback check, profile of the recent windows, calibration,
        and the forecast of the rest of the trip handed to the loop."""
        d0 = self.last_update_m
        beta2_used = self.loop.beta2
        xi_period = float("nan")
        if s.time_s > 0 and s.distance_m - d0 > 1.0 and beta2_used is not None:
            xi_period = sum(self.period_road_ws.values()) / (s.distance_m - d0)
            road = self.settings.road_category or self._road_now(s.time_s)
            soc_period = self._soc_ahead(0.5 * (self.last_update_soc + s.soc))
            temps_period = self._temps_ahead(self._temps_of(s))
            xi_open_loop = (sum(self.forecast.energy_ws(self.period_road_m, beta2_used, soc_period, temps_period).values())
                            / (s.distance_m - d0))
            if (not self.style.road_fallback and self.style.apply_road_fallback(xi_open_loop, xi_period, road)
                    and self.style.profile is not None):   # before the first style window there is none to follow
                self.window_profiles.append(self.style.profile)
            if len(self.forecast.curves) == 1:
                self._close_stretch()
        if self.window_profiles:
            self._follow_style()
        if self.settings.calibrate_curve and self.stretches:
            self.factor = self._calibration()
            self.calibrations.append({"time_s": s.time_s, "profile": self.profile, "beta2": beta2_used,
                                      "xi_period_ws_per_m": xi_period, "factor": dict(self.factor)})
        remaining_m = max(self.target_m - s.distance_m, 0.0)
        self.curve = self.forecast.curve_ahead(s.time_s, remaining_m, self.factor, profile=self.profile,
                                               soc=self._soc_ahead(s.soc), temps_c=self._temps_ahead(self._temps_of(s)))
        self.loop.set_curve(self.curve)
        self.window_profiles = []
        self.period_road_m, self.period_road_ws = {}, {}
        self.last_update_m = s.distance_m
        self.last_update_soc = s.soc
        if self.settings.energy_account:
            self.account.update()   # the battery's loss share measured so far, for the loop's inputs

    def _follow_style(self) -> None:
        """Take the profile the style windows point to, once their cycle is the most frequent so far.

        Windows are counted by cycle over the whole trip (a single window is right ~72 % of the
        time, ~500 s of evidence 88 %, thesis §4.4.1), so one period of odd windows does not swap the
        curves; within the winning cycle the most frequent profile of the recent windows is taken
        (ties go to the most recent). The new profile is taken only when its curves explain the
        energy measured over the finished road stretches better than the current ones: the style windows
        classify speed and acceleration, not energy, and on a scaled test bench (half-speed WLTC)
        they call every window "relaxed", whose full-size profile predicts twice the energy drawn.
        A forecast on the driven cycle's own pieces (``in_phase``) is kept.
        """
        self.family_counts.update(split_profile(p)[0] for p in self.window_profiles)
        if getattr(self.forecast, "in_phase", False):
            # the rider drives the estimated cycle itself and the forecast walks its own pieces: a
            # style's representative profile can only be a worse forecast. Under the noise one
            # stretch reads up to ~18 % off the in-phase forecast (WMTC from 10 % SoC, seed 2501,
            # beta2 2: 0.176 against 0.004 for WLTC class 1's urban curve), and the swap then
            # forecast WMTC's 108 km/h parts with WLTC class 1's rural curve: -31 %
            return
        current = split_profile(self.profile)[0]
        best = max(self.family_counts.values())
        if self.family_counts.get(current, 0) == best:
            return
        family = next(f for f, n in self.family_counts.most_common() if n == best)
        recent = [p for p in self.window_profiles if split_profile(p)[0] == family] or [family]
        counts = Counter(recent)
        profile = next(p for p in reversed(recent) if counts[p] == max(counts.values()))
        if self.road_profiles(profile) != self.road_profiles(self.profile):
            forecast = self._forecast(profile)
            # better by more than one noisy stretch's error: under the docs/method.md §8 disturbances a
            # stretch reads up to ~14 % off the right profile, and WMTC from 10 % SoC (seed 202) swapped
            # to WLTC class 1 on one urban stretch (10.6 % against 0.9 %), whose rural curve then
            # forecast WMTC's 108 km/h parts: -47.7 %
            if forecast is not None and (self._prediction_error(forecast) + STYLE_SWITCH_MARGIN
                                         < self._prediction_error(self.forecast)):
                self.profile, self.forecast = profile, forecast

    def _close_stretch(self) -> None:
        """The open road stretch is finished: hand it to the calibration."""
        for (beta2, _), (m, ws, soc_m, t0, t1, tb_m, ti_m) in self._open_chunks.items():
            soc = soc_m / m if m > 0 else self._last_step[3]
            temps = (tb_m / m, ti_m / m) if m > 0 else None
            self.stretches.append((beta2, {self._open_road: m}, {self._open_road: ws}, soc, (t0, t1), temps))
        self._open_chunks = {}

    def _period_energy(self, forecast) -> tuple[Counter, Counter]:
        """Per road category over the finished road stretches: energy ``forecast``'s unscaled curves
        predict at each stretch's beta2, and energy measured."""
        predicted: Counter = Counter()
        measured: Counter = Counter()
        for beta2, road_m, road_ws, soc, (t0, t1), temps in self.stretches:
            temps = self._temps_ahead(temps)
            if getattr(forecast, "in_phase", False):   # pieces of the driven cycle: over the stretch's cycle time
                predicted.update({r: forecast.energy_over(t0, t1, beta2, soc, temps) for r in road_m})
            else:
                predicted.update(forecast.energy_ws(road_m, beta2, self._soc_ahead(soc), temps))
            measured.update(road_ws)
        return predicted, measured

    def _prediction_error(self, forecast) -> float:
        """``|energy predicted / energy measured - 1|`` over the finished stretches (unscaled curves)."""
        predicted, measured = (sum(c.values()) for c in self._period_energy(forecast))
        return abs(predicted / measured - 1.0) if measured > 0 else 0.0

    def _calibration(self) -> dict[str, float]:
        """Per road category: energy measured / energy the curves predict over the finished stretches.

        With the SoC table the prediction carries :data:`CALIBRATION_PRIOR_S` seconds of its own
        driving at factor 1 on each road: the table is the noise-free plant's within ~1 % and the
        noise's mean effect, while one stretch under the docs/method.md §8 disturbances reads up to
        ~14 % off (a tight 20 km trip: urban 1.143, rural 0.887 after the first stretches, 0.998 /
        1.01 without noise), and the loop acted on that.
        """
        predicted, measured = self._period_energy(self.forecast)
        if self.settings.xi_table and CALIBRATION_PRIOR_S > 0:
            seconds: Counter = Counter()
            for _, road_m, _, _, (t0, t1), _ in self.stretches:
                seconds.update(dict.fromkeys(road_m, t1 - t0))
            prior = {r: predicted[r] * CALIBRATION_PRIOR_S / seconds[r] for r in predicted if seconds[r] > 0}
            predicted = Counter({r: predicted[r] + prior.get(r, 0.0) for r in predicted})
            measured = Counter({r: measured[r] + prior.get(r, 0.0) for r in predicted})
        total_predicted = sum(predicted.values())
        total = sum(measured.values()) / total_predicted if total_predicted > 0 else 1.0
        # a road with little driving yet (or with regeneration dominating) takes the overall factor
        return {r: (measured[r] / predicted[r] if predicted[r] > 0.1 * total_predicted and measured[r] > 0
                    else total) for r in self.forecast.curves}

    def _road_now(self, time_s: float) -> str:
        return self.driven_road[int(round(time_s / self.ts)) % len(self.driven_road)]

    def remaining_ws(self, soc: float) -> float:
        """Usable energy left as the xi estimate counts it (the account's Ws with the loop)."""
        remaining = self.remaining_energy_ws()
        return remaining * self.account.factor(soc, self.soc_min) if self.account is not None else remaining

    def xi_estimate(self, beta2: float) -> float:
        """The current curve's xi at ``beta2`` (kept between changes: beta2 moves every period)."""
        if self.curve is None:
            return float("nan")
        curve, b, xi = self._xi_memo
        if curve is not self.curve or b != beta2:
            xi = self.curve.xi_at(beta2)
            self._xi_memo = (self.curve, beta2, xi)
        return xi
