"""The closed-loop eco-driving trial (docs/method.md §8, thesis §4.5, Tables 4.10 and 5.6).

One trip is a loop over stepping objects, once per control step (1 s)::

    speed seen   = plant speed + speed-sensor noise
    style        = StyleEstimator.make_step(t, speed seen)          (every 100 s window)
    beta2        = outer controller .make_step(state)              (fixed, or the energy loop every 1000 s)
    torque       = NmpcController.make_step([d, v seen, e], preview of the driven cycle, beta2)
    plant        = Plant.make_step(torque + actuator noise, 1 s)    (ten 0.1 s substeps)

Trial protocol: the driven cycle repeats until the usable energy runs out (SoC reaches
``soc_min``); the obtained autonomy is the distance covered then, the distance error is
``(obtained - required) / required`` and the trip is *completed* when ``|error| <= tolerance``
(1.5 % by default; a positive error, energy left, is the preferred side). A trip that passes the
required distance by more than the tolerance with energy left cannot be completed any more; it
is stopped there (``outcome = "surplus"``) and its autonomy extrapolated from the measured xi,
unless ``run_to_empty`` asks for the full protocol.

beta2 comes from the trip's *outer controller* (:mod:`ecobench.control.energy_supervisor`): a fixed
value, or the energy supervisor (the thesis's energy loop with the road forecast, the profile
following the style estimator, the road-category fallback, the calibration over whole road
stretches; docs/method.md §8). The trip gives it the plant's states and a source of its forecasts.

SoC table (``xi_table``, on by default; :mod:`ecobench.sim.xi_table`): xi depends on the SoC (the
pack's losses go as 1 / OCV^2, its power limit slows the bike near empty), so the estimate is a
table over beta2 x SoC x piece of the cycle from open-loop passes at a held SoC, and the forecast
walks the road ahead from the present time and SoC with the SoC falling as the energy is spent
(the estimator's autonomy is the distance the usable energy covers on that walk). When the rider
drives the estimated cycle itself, the forecast walks its pieces (<= 50 s) in phase with the trip
and a stretch's energy is predicted over its cycle time; otherwise it walks the road categories
(the sums of their pieces). ``xi_table=False`` restores one curve per road at the middle of the
trip's SoC range (open-loop runs, :func:`ecobench.sim.xi_curves.xi_curve`), with the energy account
(``energy_account``, :mod:`ecobench.control.energy_account`).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ecobench.control.energy_loop import XiCurve
from ecobench.control.energy_supervisor import ALL_ROADS
from ecobench.data.cycles import Cycle, Route, capped_profile, load_profile, load_route, split_profile
from ecobench.errors import InputError
from ecobench.models.torque_limit import torque_limit_nm
from ecobench.models.vehicle import wheel_torque_for_nm
from ecobench.params.schema import ParameterSet, controller_section, speed_limit_mps
from ecobench.sim.disturbances import params_noises
from ecobench.sim.plant import Plant, check_plant_params
from ecobench.sim.open_loop import reference_period
from ecobench.sim.xi_curves import default_beta2_grid, estimate_soc, xi_curve

DEFAULT_TOLERANCE_PCT = 1.5
#: margin (fraction of the limit, plus 1 Nm) before a cycle's torque demand is called infeasible
FEASIBILITY_MARGIN = 0.02
#: summary keys (inside ``"nmpc"``) that measure the machine, not the trip
TIMING_KEYS = ("solve_time_median_s", "solve_time_p99_s", "solve_time_max_s")
#: the loss rows of thesis Table 3.6, carried cumulatively (Wh) by the trace and in the summary's energy table
LOSS_COMPONENTS = ("motor", "inverter", "battery")


@dataclass
class TripConfig:
    """What to drive and how (see the module docstring)."""

    cycle: str = "wltc-class-1"          # the estimated/intended profile name (registry) or CSV
    driven_cycle: str | None = None      # what the rider actually drives (default: cycle)
    initial_soc: float = 0.5
    distance_km: float = 35.0            # required distance
    beta2: float | None = None           # fixed beta2 (energy loop off) or None = energy loop on
    route: str | None = None
    grade_pct: float = 0.0
    noise: bool = True
    seed: int = 0
    ambient_c: float | None = None
    max_time_s: float | None = None      # default: generous, from the distance and the cycle's mean speed
    road_category: str | None = None     # "urban"/"rural" for the style fallback (default: the driven cycle's part)
    tolerance_pct: float = DEFAULT_TOLERANCE_PCT
    substep_s: float = 0.1
    beta2_grid: tuple[float, ...] | None = None   # xi-curve grid (default: xi_curves.default_beta2_grid)
    run_to_empty: bool = False           # keep driving after a surplus is certain
    estimate_autonomy: bool = True       # with a fixed beta2, still compute xi(beta2) for the expected autonomy
    start_offset_s: float = 0.0          # where in the driven cycle the trip starts (phase of the style windows)
    calibrate_curve: bool = True         # scale xi(beta2) by the energy measured / predicted over finished road stretches
    road_forecast: bool = True           # forecast xi over the road categories ahead (False: one profile curve)
    energy_account: bool = False         # the loop counts energy at the curves' battery losses (only without xi_table)
    xi_table: bool = True                # xi over beta2 x SoC x cycle piece, the forecast following the SoC (False: one curve per road)
    strict_reference: bool = False       # refuse a cycle above the top speed (False: cap the reference there, with a note)
    plant_model: str = "full"            # "full" loss chain, or "constant-efficiency" (Table 3.5, fourth column)


@dataclass
class TripResult:
    """A finished trip: the per-step trace and the summary."""

    trace: pd.DataFrame   # every TRACE_COLUMNS column; with run_trip(trace=False) the SUMMARY_COLUMNS only
    info: dict
    config: TripConfig
    energy_loop_history: list[dict] = field(default_factory=list)
    style_estimates: list[dict] = field(default_factory=list)

    def summary(self) -> dict:
        """Plain, JSON-ready dict: outcome, energy by component, beta2/xi history, styles, timing."""
        return {**self.info, "config": asdict(self.config),
                "energy_loop_history": self.energy_loop_history, "style_estimates": self.style_estimates}

    def to_pandas(self) -> pd.DataFrame:
        """The trace, one row per control step."""
        return self.trace.copy()

    def plot(self, path: str | os.PathLike) -> Path:
        """Speed vs reference, beta2 and xi, SoC and expected autonomy (Figures 4.19-4.22)."""
        from ecobench.data.files import save_figure
        from ecobench.report.trip import plot_trip

        return save_figure(plot_trip(self), path)


# ------------------------------------------------------------------------------------------------
# Validation
# ------------------------------------------------------------------------------------------------

#: steepest constant grade a trip takes, in % (steeper than any road a two-wheeler climbs)
MAX_GRADE_PCT = 40.0


def check_config(config: TripConfig) -> None:
    """Refuse impossible trip settings with one line naming the value."""
    if not 0.0 < config.initial_soc <= 1.0:
        raise InputError(f"initial SoC {config.initial_soc:g}: must be in (0, 1]")
    if not (math.isfinite(config.distance_km) and config.distance_km > 0):
        raise InputError(f"required distance {config.distance_km:g} km: must be > 0")
    if config.beta2 is not None and not (math.isfinite(config.beta2) and config.beta2 >= 0):
        raise InputError(f"beta2 {config.beta2:g}: must be >= 0")
    if not (math.isfinite(config.grade_pct) and abs(config.grade_pct) <= MAX_GRADE_PCT):
        raise InputError(f"grade {config.grade_pct:g} %: must be within +-{MAX_GRADE_PCT:g} %")
    if config.route is not None and config.grade_pct != 0.0:
        raise InputError("give either a route or a constant grade, not both")
    if config.tolerance_pct <= 0:
        raise InputError(f"tolerance {config.tolerance_pct:g} %: must be > 0")
    if config.road_category is not None and config.road_category not in ("urban", "rural"):
        raise InputError(f"road category '{config.road_category}': expected 'urban' or 'rural'")
    if not (math.isfinite(config.start_offset_s) and config.start_offset_s >= 0):
        raise InputError(f"start offset {config.start_offset_s:g} s: must be >= 0")
    if config.max_time_s is not None and config.max_time_s <= 0:
        raise InputError(f"max time {config.max_time_s:g} s: must be > 0")
    if config.xi_table and config.energy_account:
        raise InputError("energy_account goes with xi_table=False: the SoC table already holds the battery's "
                         "losses as the pack empties")
    from ecobench.sim.constant_efficiency import plant_class

    plant_class(config.plant_model)


def check_reference_feasible(params: ParameterSet, cycle: Cycle, grade_pct: float = 0.0) -> None:
    """Refuse a cycle the vehicle cannot follow: above the top speed or the torque limit.

    The torque demand is the inverse longitudinal model at each sample interval's mean speed and
    acceleration (flat road, or ``grade_pct``), compared with ``min(torque_max, T_limit(v))``
    plus :data:`FEASIBILITY_MARGIN`.

    Raises
    ------
    InputError
        Naming the time and speed where the reference is infeasible.
    """
    vh = params.vehicle
    v_max = vh.speed_max_mps
    if params.torque_limit is not None:
        v_max = min(v_max, params.torque_limit.speed_max_mps)
    t, v = cycle.time_s, cycle.speed_mps
    over = np.flatnonzero(v > v_max + 1e-9)
    if over.size:
        k = int(over[0])
        raise InputError(f"cycle '{cycle.name}' asks for {v[k]:.2f} m/s at t = {t[k]:g} s, above the "
                         f"vehicle's top speed {v_max:g} m/s (infeasible reference)")
    dt = np.diff(t)
    v_mid = 0.5 * (v[1:] + v[:-1])
    accel = np.diff(v) / dt
    demand = wheel_torque_for_nm(v_mid, accel, grade_pct, vh)
    limit = np.full(v_mid.shape, float(vh.torque_max_nm))
    if params.torque_limit is not None:
        limit = np.minimum(limit, torque_limit_nm(v_mid, params.torque_limit))
    bad = np.flatnonzero(demand > limit * (1 + FEASIBILITY_MARGIN) + 1.0)
    if bad.size:
        k = int(bad[0])
        raise InputError(f"cycle '{cycle.name}' needs {demand[k]:.1f} Nm at t = {t[k]:g} s (speed {v_mid[k]:.2f} m/s, "
                         f"acceleration {accel[k]:.2f} m/s2) but the torque limit allows {limit[k]:.1f} Nm "
                         "(infeasible reference)")


# ------------------------------------------------------------------------------------------------
# The loop
# ------------------------------------------------------------------------------------------------

@dataclass
class _Setup:
    estimated: Cycle
    driven: Cycle
    route: Route | None
    notes: list[str]
    max_time_s: float
    reference_capped_s: float = 0.0   # time per pass the driven cycle is held at the top speed


def _prepare(params: ParameterSet, config: TripConfig) -> _Setup:
    check_config(config)
    check_plant_params(params)
    estimated = load_profile(config.cycle)
    driven = load_profile(config.driven_cycle) if config.driven_cycle else estimated
    notes: list[str] = []
    held_s = 0.0
    if not config.strict_reference:
        # a rider cannot ride faster than the bike: the reference (and the xi curves' open-loop
        # runs, ecobench.sim.open_loop) is capped at the top speed instead of refused
        v_max = speed_limit_mps(params)
        estimated, _ = capped_profile(estimated, v_max)
        peak = float(driven.speed_mps.max())
        driven, held_s = capped_profile(driven, v_max)
        if held_s > 0:
            notes.append(f"cycle '{driven.name}' asks for up to {peak:.2f} m/s, above the vehicle's top speed "
                         f"{v_max:g} m/s: the reference is capped there for {held_s:.0f} s of each "
                         f"{driven.duration_s:.0f} s pass (strict_reference refuses it)")
    check_reference_feasible(params, driven, config.grade_pct)
    route = None
    required_m = config.distance_km * 1000.0
    if config.route is not None:
        route = load_route(config.route)
        if route.length_m < required_m:
            notes.append(f"route '{route.name}' is {route.length_m / 1000:.2f} km, shorter than the "
                         f"{config.distance_km:g} km trip: it is repeated end to end")
    max_time = config.max_time_s
    if max_time is None:
        max_time = 6.0 * required_m / max(driven.mean_speed_mps, 0.5) + 3600.0
    return _Setup(estimated, driven, route, notes, float(max_time), held_s)


def estimated_distance_km(params: ParameterSet, config: TripConfig, beta2: float, fraction: float = 1.0) -> float:
    """The required distance of the thesis's trial protocol (Tables 4.10 and 5.6): ``fraction`` of
    the estimator's expected autonomy at ``beta2``, computed as the trip's energy loop sees it at
    its first update: usable energy / xi(beta2) forecast over the trip's road ahead (same curves,
    same SoC), the distance and the forecast solved together.

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> d = estimated_distance_km(load_preset("forest-litio"), TripConfig(initial_soc=0.2), 2.0, 0.9)  # doctest: +SKIP
    """
    if not 0 < fraction <= 10:
        raise InputError(f"distance fraction {fraction:g}: expected a value in (0, 10]")
    if beta2 < 0:
        raise InputError(f"beta2 {beta2:g}: must be >= 0")
    from ecobench.control.energy_supervisor import forecast_of

    config = replace(config, beta2=None)
    setup = _prepare(params, config)
    ts = controller_section(params).sample_time_s
    steps = len(reference_period(setup.driven, ts))
    shift = int(round(config.start_offset_s / ts)) % steps
    plant = _plant(params, config, setup)
    usable = plant.usable_energy_ws
    segments = _road_segments(config, _driven_roads(setup.driven, steps, ts, shift), ts)
    curves = _Curves(params, config, plant.soc_min, None, setup.notes)
    if config.xi_table:
        # the walk spends the usable energy down the road ahead, the SoC falling with it
        source = _Tables(params, config, plant, None, setup.notes, segments, steps, ts)
        fc = source.forecast(str(config.cycle), True)
        xi = np.interp(beta2, fc.beta2, usable / fc.distance_on(0.0, usable, soc=config.initial_soc, temps_c=tables_temps(source)))
        return fraction * usable / xi / 1000.0
    forecast = forecast_of(str(config.cycle), segments, config.road_forecast, curves, required=True)
    # the forecast depends on the distance (where the trip ends): fixed point, started from the
    # long-trip average so the answer does not depend on the config's own distance
    distance = usable / forecast.curve_ahead(0.0, 1e12).xi_at(beta2)
    for _ in range(100):
        new = usable / forecast.curve_ahead(0.0, distance).xi_at(beta2)
        if abs(new - distance) <= 1e-12 * distance:
            break
        distance = new
    return fraction * distance / 1000.0


def run_trip(params: ParameterSet, config: TripConfig, progress: Callable[[float], None] | None = None, *,
             controller_factory: Callable | None = None, model_params: ParameterSet | None = None,
             trace: bool = True) -> TripResult:
    """Run one closed-loop trial.

    Parameters
    ----------
    params
        Parameter set (plant, NMPC, energy loop settings from ``[controller]``).
    config
        The trip (cycle, SoC, required distance, beta2 or energy loop, disturbances...).
    progress
        Called with the distance covered (km) since the previous call, every few steps.
    controller_factory
        ``factory(params) -> controller`` for the trip and for the open-loop xi runs; the
        controller has the :class:`ecobench.control.nmpc.NmpcController` interface
        (``make_step(state, speed_ref, beta2, grade) -> step`` with ``torque_nm``). Default: the
        NMPC on ``params`` (and xi curves cached).
    model_params
        The parameter set the controller and the xi(beta2) estimate believe (the nominal model);
        the plant always runs ``params`` (the truth). Default: ``params``. A Monte Carlo over
        parameter uncertainty passes the nominal set here, so the curves are computed once.
    trace
        Keep the whole per-step trace (:data:`TRACE_COLUMNS`). ``False`` keeps the columns the
        summary reads (:data:`SUMMARY_COLUMNS`) and skips the rest at every step: a Monte Carlo
        trial needs the summary alone. The closed loop and the summary are the same to the bit.

    Returns
    -------
    TripResult

    Raises
    ------
    InputError
        Bad settings, a parameter set missing plant tables, an unknown cycle or route, an
        infeasible reference.
    """
    setup = _prepare(params, config)
    model = model_params if model_params is not None else params
    if controller_factory is None:
        from ecobench.control.nmpc import NmpcController

        controller = NmpcController(model, count_iterations=False)   # the trip reports times, not iterations
    else:
        controller = controller_factory(model)
    return _TripLoop(params, config, setup, controller, progress, controller_factory, model, trace).run()


def _plant(params: ParameterSet, config: TripConfig, setup: _Setup) -> Plant:
    """The trip's plant: the full loss chain or the constant-efficiency one (``config.plant_model``)."""
    from ecobench.sim.constant_efficiency import plant_class

    return plant_class(config.plant_model)(params, initial_soc=config.initial_soc, route=setup.route,
                                           grade_pct=config.grade_pct, substep_s=config.substep_s,
                                           ambient_c=config.ambient_c)


class _Curves:
    """The trip's curve source: xi(beta2) of a profile by open-loop runs of the nominal model
    (:func:`ecobench.sim.xi_curves.xi_curve`, cached), at the middle of the trip's SoC range; ``None``
    (and a note) when a curve cannot be had and is not ``required``."""

    def __init__(self, model: ParameterSet, config: TripConfig, soc_min: float, factory, notes: list[str]) -> None:
        self.model, self.config, self.factory, self.notes = model, config, factory, notes
        self.grid = tuple(config.beta2_grid) if config.beta2_grid else default_beta2_grid(model)
        self.soc = 0.5 * (config.initial_soc + soc_min)
        self.used: dict[str, dict] = {}

    def __call__(self, profile: str, grid=None, required: bool = True):
        grid = tuple(grid or self.grid)
        try:
            curve = xi_curve(self.model, profile, grid, initial_soc=self.soc, substep_s=self.config.substep_s,
                             controller_factory=self.factory, noise=self.config.noise)
        except InputError as exc:
            if required:
                raise
            self.notes.append(f"no xi estimate for '{profile}': {exc}")
            return None
        self.used[profile] = curve.summary()
        if len(curve.beta2) < len(grid):
            self.notes.append(f"xi(beta2) of '{profile}' stops at beta2 = {curve.beta2[-1]:g}: in open loop the "
                              "controller does not follow the profile at larger beta2, so the energy loop stays below it")
        return curve



def tables_temps(source) -> tuple[float, float] | None:
    """The starting temperatures the walk follows from (``None`` without thermal networks)."""
    return source.temps_c if source.heat is not None else None


class _Tables:
    """The trip's forecast source with the SoC table: the road forecast of a profile from
    :func:`ecobench.sim.xi_table.cycle_tables` (held-SoC open-loop passes of the nominal model,
    cached), walking the SoC down from the present one; ``None`` (and a note) when the tables cannot
    be had and are not ``required``."""

    def __init__(self, model: ParameterSet, config: TripConfig, plant: Plant, factory, notes: list[str],
                 segments: list, steps: int, ts: float) -> None:
        from ecobench.control.energy_account import PackCharge
        from ecobench.sim.xi_table import table_grid

        self.model, self.config, self.factory, self.notes = model, config, factory, notes
        self.segments, self.steps, self.ts = segments, steps, ts
        self.grid = tuple(config.beta2_grid) if config.beta2_grid else table_grid(model)
        ocv = plant.battery.ocv_table
        self.charge = PackCharge(ocv.soc, ocv.volts, capacity_ah=plant.capacity_ah, soc_min=plant.soc_min)
        self.soc = 0.5 * (config.initial_soc + plant.soc_min)
        self.used: dict[str, dict] = {}
        # the passes are held at the trip's starting temperatures and two hotter corners, and the
        # walk follows the battery's and inverter's networks (docs/method.md §8, thesis §3.3)
        # (a Monte Carlo run's corners serve its whole start-temperature span: xi_table.corner_span)
        from ecobench.sim.xi_table import current_span, pack_heat, start_temperatures

        self.soc_min, self.span_c = plant.soc_min, current_span()
        self.temps_c = start_temperatures(model, config.ambient_c)
        self.heat = pack_heat(model, self.temps_c, config.ambient_c, self.span_c)

    def tables(self, profile: str, grid=None, required: bool = True):
        """The SoC tables of a profile's cycle (``None``, and a note, when they cannot be had)."""
        from ecobench.sim.xi_table import cycle_tables, trip_tables_args

        try:
            return cycle_tables(self.model, profile, controller_factory=self.factory,
                                **trip_tables_args(self.model, self.config, self.soc_min, self.ts, grid, self.span_c))
        except InputError as exc:
            if required:
                raise
            self.notes.append(f"no xi estimate for '{profile}': {exc}")
            return None

    def _note(self, table) -> None:
        """Keep a road's table for the summary: its curve at the middle of the trip's SoC, and xi by SoC."""
        curve = table.at_soc(self.soc)
        self.used[table.profile] = curve.summary() | {
            "soc": table.soc.tolist(), "xi_by_soc_ws_per_m": (table.power_w / table.speed_mps).tolist()}

    def forecast(self, profile: str, required: bool = False, grid=None):
        """The road forecast of ``profile`` (see the class docstring)."""
        from ecobench.control.energy_supervisor import road_profiles
        from ecobench.control.road_forecast import RoadForecast, road_segments

        tables = self.tables(profile, grid, required)
        if tables is None:
            return None
        cfg = self.config
        driven = cfg.driven_cycle or cfg.cycle
        if (cfg.road_forecast and cfg.road_category is None and split_profile(driven)[1] is None
                and split_profile(driven)[0] == tables.cycle and len(tables.step_keys()) == self.steps):
            # the rider drives the estimated cycle itself: forecast on its pieces, in phase
            shift = int(round(cfg.start_offset_s / self.ts)) % self.steps
            keys = list(np.roll(np.array(tables.step_keys(), dtype=object), -shift))
            forecast = RoadForecast(tables.tables, road_segments(keys, self.ts), charge=self.charge, soc_ref=self.soc,
                                    heat=self.heat)
            for road in tables.cycle_roads:
                self._note(tables.road_table(road))
            forecast.in_phase = True   # its time 0 is the trip's start: stretches are predicted over their time
            return forecast
        curves = {road: tables.road_table(road) for road in road_profiles(profile, self.segments, cfg.road_forecast)}
        for table in curves.values():
            self._note(table)
        return RoadForecast(curves, self.segments, charge=self.charge, soc_ref=self.soc, heat=self.heat)

    def __call__(self, profile: str, required: bool = False):
        return self.forecast(profile, required)


def _driven_roads(driven: Cycle, steps: int, ts: float, shift: int) -> list[str]:
    """The road category of each control step of the driven cycle, started ``shift`` steps in."""
    return list(np.roll(driven.road_at(np.arange(steps) * ts + driven.time_s[0]), -shift))


def _road_segments(config: TripConfig, driven_road: list[str], ts: float) -> list:
    """The forecast's road segments: the driven cycle's categories, the configured one, or one for all."""
    from ecobench.control.road_forecast import road_segments

    if config.road_forecast:
        roads = [config.road_category] * len(driven_road) if config.road_category else driven_road
    else:
        roads = [ALL_ROADS] * len(driven_road)
    return road_segments(roads, ts)


class _TripLoop:
    """The state of one trip while it runs (kept apart so :func:`run_trip` reads in one screen)."""

    def __init__(self, params, config: TripConfig, setup: _Setup, controller, progress, factory=None, model=None,
                 trace: bool = True) -> None:
        self.params, self.config, self.setup, self.ctrl, self.progress = params, config, setup, controller, progress
        self.keep_trace = bool(trace)
        self.factory = factory
        self.model = model if model is not None else params
        csec = controller_section(self.model)
        self.ts = float(getattr(controller, "sample_time_s", csec.sample_time_s))
        self.n = int(getattr(controller, "horizon_steps", csec.horizon_steps))
        self.plant = _plant(params, config, setup)
        if hasattr(controller, "energy_budget_ws"):
            controller.energy_budget_ws = self.plant.usable_energy_ws
        self.required_m = config.distance_km * 1000.0
        self.ref = reference_period(setup.driven, self.ts)
        shift = int(round(config.start_offset_s / self.ts)) % len(self.ref)
        self.ref = np.roll(self.ref, -shift)
        self.driven_road = _driven_roads(setup.driven, len(self.ref), self.ts, shift)
        self.est_road = list(setup.estimated.road_at(np.arange(len(self.ref)) * self.ts + setup.estimated.time_s[0]))
        self.torque_noise, self.speed_noise = params_noises(params, config.seed, config.noise)
        self._init_outer_loops(csec)

    # -- outer loops ---------------------------------------------------------------------------
    def _init_outer_loops(self, csec) -> None:
        from ecobench.control.energy_account import EnergyAccount
        from ecobench.control.energy_supervisor import EnergySupervisor, FixedBeta2, SupervisorSettings
        from ecobench.control.style_estimator import StyleEstimator

        cfg = self.config
        self.curves = _Curves(self.model, cfg, self.plant.soc_min, self.factory, self.setup.notes)
        self.curves_used = self.curves.used
        self.profile = str(cfg.cycle)
        self.style = StyleEstimator(window_s=csec.style_window_s, road=self.est_road[0])
        self.segments = _road_segments(cfg, self.driven_road, self.ts)
        tables = None
        if cfg.xi_table:
            tables = _Tables(self.model, cfg, self.plant, self.factory, self.setup.notes, self.segments,
                             len(self.ref), self.ts)
            self.curves_used = tables.used
        if cfg.beta2 is None:
            # the loop's energy counted at the curves' battery losses (energy_account.py)
            ocv = self.plant.battery.ocv_table
            account = EnergyAccount(ocv.soc, ocv.volts, soc_ref=estimate_soc(self.curves.soc), soc_min=self.plant.soc_min)
            settings = SupervisorSettings(profile=self.profile, required_m=self.required_m, initial_soc=cfg.initial_soc,
                                          sample_time_s=self.ts, road_forecast=cfg.road_forecast,
                                          road_category=cfg.road_category, calibrate_curve=cfg.calibrate_curve,
                                          energy_account=cfg.energy_account, xi_table=cfg.xi_table)
            self.outer = EnergySupervisor(settings, style=self.style, driven_road=self.driven_road, segments=self.segments,
                                          curve_source=self.curves, controller=csec, account=account,
                                          remaining_energy_ws=self.plant.remaining_energy_ws, soc_min=self.plant.soc_min,
                                          forecast_source=tables)
        else:
            curve = None
            if cfg.estimate_autonomy and tables is not None:
                fc = tables.forecast(self.profile, grid=(float(cfg.beta2),))
                if fc is not None:   # the expected autonomy: the usable energy spent down the road ahead
                    usable = self.plant.usable_energy_ws
                    curve = XiCurve(fc.beta2, usable / fc.distance_on(0.0, usable, soc=cfg.initial_soc,
                                                                      temps_c=tables_temps(tables)),
                                    profile=self.profile)
            elif cfg.estimate_autonomy:
                curve = self.curves(self.profile, grid=(float(cfg.beta2),), required=False)
            self.outer = FixedBeta2(cfg.beta2, curve, self.plant.remaining_energy_ws)


    # -- the loop ------------------------------------------------------------------------------
    def run(self) -> TripResult:
        plant, ctrl, ref, n_ref, ts = self.plant, self.ctrl, self.ref, len(self.ref), self.ts
        rows: list[tuple] = []
        solve_times: list[float] = []
        failures = fallbacks = 0
        # the reference repeated past its end: the preview from step k is one slice (values of
        # ref[(k + 1 ... k + n) % n_ref])
        ref_ext = np.tile(ref, self.n // n_ref + 2)
        n = self.n
        # the pack's capacity follows its temperature (sim/plant.py): the energy the NMPC may still
        # draw is re-read from the plant at every step, not fixed at the start
        follow_budget = hasattr(ctrl, "energy_budget_ws")
        k = 0
        reported_m = 0.0
        outcome_stop = None
        while True:
            s = plant.state
            v_seen = s.speed_mps + self.speed_noise.make_step(s.time_s)
            estimate = self.style.make_step(s.time_s, v_seen)
            if estimate is not None:
                self.outer.observe_window(estimate)
            beta2 = self.outer.make_step(s)
            if follow_budget:
                ctrl.energy_budget_ws = s.energy_drawn_ws + plant.remaining_energy_ws()
            j = k % n_ref + 1
            preview = ref_ext[j:j + n].copy()
            grade = self._grade_preview(s)
            step = ctrl.make_step(np.array([s.distance_m, v_seen, s.energy_drawn_ws]), preview, beta2, grade)
            solve_times.append(float(getattr(step, "solve_time_s", 0.0)))
            failures += int(not getattr(step, "success", True))
            fallbacks += int(getattr(step, "fallback", False))
            cmd = float(step.torque_nm)
            noise_t = self.torque_noise.make_step(s.time_s)
            new = plant.make_step(cmd + noise_t, ts)
            k += 1
            if k == 1:   # the summary's expected autonomy at the start
                self._xi_first = self.outer.xi_estimate(beta2)
            if self.keep_trace:
                rows.append(self._row(new, ref[k % n_ref], v_seen, cmd, beta2, estimate, bool(getattr(step, "fallback", False))))
            else:   # the columns the summary reads
                temps = new.temperatures_c
                rows.append((new.speed_mps, ref[k % n_ref], beta2, temps["battery"], temps["inverter"]))
            if self.progress is not None and (new.distance_m - reported_m >= 250.0 or new.depleted):
                self.progress((new.distance_m - reported_m) / 1000.0)
                reported_m = new.distance_m
            if new.depleted:
                break
            if not self.config.run_to_empty and new.distance_m > self.required_m * (1 + 2 * self.config.tolerance_pct / 100):
                outcome_stop = "surplus"
                break
            if new.time_s >= self.setup.max_time_s:
                outcome_stop = "time limit"
                break
        return self._result(rows, solve_times, failures, fallbacks, outcome_stop)

    def _grade_preview(self, s):
        if self.setup.route is None:
            return self.config.grade_pct
        d_ahead = s.distance_m + np.maximum(s.speed_mps, 0.0) * self.ts * np.arange(self.n)
        return self.setup.route.grade_at(d_ahead, repeat=True)

    def _row(self, s, v_ref, v_seen, cmd, beta2, estimate, fallback) -> tuple:
        xi = s.energy_drawn_ws / s.distance_m if s.distance_m > 1.0 else float("nan")
        xi_est = self.outer.xi_estimate(beta2)
        expected = self._expected_m(s, xi_est)
        latest = self.style.latest
        return (s.time_s, s.distance_m, s.speed_mps, v_seen, v_ref, cmd, s.torque_nm, s.battery_power_w, s.soc,
                s.energy_drawn_ws, s.temperatures_c["battery"], s.temperatures_c["inverter"], s.grade_pct, beta2,
                xi, xi_est, expected, latest.style if latest else "", fallback,
                *(s.energy_by_component_ws[name] / 3600.0 for name in LOSS_COMPONENTS))

    # -- results -------------------------------------------------------------------------------
    def _expected_m(self, s, xi_est: float) -> float:
        """Distance covered plus what the energy left covers at the estimate's ``xi_est`` (the
        trace's ``expected_autonomy_m``)."""
        return s.distance_m + self.outer.remaining_ws(s.soc) / xi_est if xi_est > 0 else float("nan")

    def _result(self, rows, solve_times, failures, fallbacks, outcome_stop) -> TripResult:
        trace = pd.DataFrame(rows, columns=TRACE_COLUMNS if self.keep_trace else SUMMARY_COLUMNS)
        # the first step's xi estimate, and the expected autonomy at the last step's beta2 (the
        # plant is still at that step's state)
        ends = ((self._xi_first, self._expected_m(self.plant.state, self.outer.xi_estimate(float(trace["beta2"].iloc[-1]))))
                if len(trace) else (float("nan"), float("nan")))
        info = _summarise(self, trace, solve_times, failures, fallbacks, outcome_stop, *ends)
        history = list(self.outer.loop.history) if self.outer.loop is not None else []
        styles = [{"time_s": e.time_s, "style": e.style, "road": e.road, "profile": e.profile,
                   "mean_speed_mps": e.mean_speed_mps, "max_accel_mps2": e.max_accel_mps2,
                   "road_fallback": e.road_fallback} for e in self.style.estimates]
        return TripResult(trace, info, self.config, history, styles)


TRACE_COLUMNS = ["time_s", "distance_m", "speed_mps", "speed_measured_mps", "speed_ref_mps", "torque_cmd_nm",
                 "torque_nm", "battery_power_w", "soc", "energy_drawn_ws", "temperature_battery_c",
                 "temperature_inverter_c", "grade_pct", "beta2", "xi_ws_per_m", "xi_estimate_ws_per_m",
                 "expected_autonomy_m", "style", "nmpc_fallback",
                 *(f"{name}_loss_wh" for name in LOSS_COMPONENTS)]
#: the trace columns the summary reads (``run_trip(trace=False)``)
SUMMARY_COLUMNS = ["speed_mps", "speed_ref_mps", "beta2", "temperature_battery_c", "temperature_inverter_c"]


def _summarise(run: _TripLoop, trace: pd.DataFrame, solve_times, failures, fallbacks, outcome_stop,
               xi_est0: float, expected_final_m: float) -> dict:
    plant, cfg = run.plant, run.config
    s = plant.state
    required_m = run.required_m
    extrapolated = not s.depleted
    if s.depleted:
        obtained_m = float(s.depletion_distance_m)
        travel_s = float(s.depletion_time_s)
    else:
        xi_now = s.energy_drawn_ws / s.distance_m if s.distance_m > 0 else float("inf")
        obtained_m = s.distance_m + plant.remaining_energy_ws() / xi_now
        travel_s = s.time_s
    error = (obtained_m - required_m) / required_m
    tol = cfg.tolerance_pct / 100.0
    completed = abs(error) <= tol
    outcome = "completed" if completed else ("short" if error < 0 else "surplus")
    e = s.energy_by_component_ws
    drawn = s.energy_drawn_ws
    losses = {k: e[k] for k in LOSS_COMPONENTS}
    expected_start = plant.usable_energy_ws / xi_est0 if xi_est0 > 0 else float("nan")
    times = np.asarray(solve_times, dtype=float)
    notes = list(run.setup.notes)
    if outcome_stop == "surplus":
        notes.append("stopped once the required distance was passed with energy left; autonomy extrapolated "
                     "from the measured xi (run_to_empty=True drives on)")
    if outcome_stop == "time limit":
        notes.append(f"stopped at the time limit {run.setup.max_time_s:g} s before the energy ran out; autonomy extrapolated")
    if plant.limited_s > 0:
        notes.append(f"the pack's power/current limit reduced the torque for {plant.limited_s:.1f} s")
    for name, (t, lo, hi, margin) in plant.beyond_tables.items():
        notes.append(f"the trip reached {t:.1f} C, beyond the lookup '{name}' ({lo:g} to {hi:g} C, margin "
                     f"{margin:g} K): its end value was held there (the parameter set has no data beyond it, and "
                     "ecobench models no BMS derating)")
    if run.outer.curve is not None and getattr(run.outer.curve, "repaired", False):
        notes.append(f"xi(beta2) of '{run.outer.curve.profile}' was not monotone in open loop; repaired by a running minimum")
    return {
        "cycle": str(cfg.cycle), "driven_cycle": str(cfg.driven_cycle or cfg.cycle),
        "reference_capped_s": run.setup.reference_capped_s,
        "route": run.setup.route.name if run.setup.route is not None else None, "grade_pct": cfg.grade_pct,
        "initial_soc": cfg.initial_soc, "final_soc": float(plant.soc_min if s.depleted else s.soc),
        "required_km": required_m / 1000.0, "obtained_km": obtained_m / 1000.0,
        "distance_error_pct": 100.0 * error, "tolerance_pct": cfg.tolerance_pct,
        "completed": bool(completed), "outcome": outcome,
        "shortfall_km": max(required_m - obtained_m, 0.0) / 1000.0, "autonomy_extrapolated": bool(extrapolated),
        "expected_autonomy_km": expected_start / 1000.0,
        "expected_autonomy_final_km": expected_final_m / 1000.0,
        "travel_time_s": travel_s, "mean_speed_kmh": 3.6 * s.distance_m / s.time_s if s.time_s > 0 else 0.0,
        "rms_tracking_mps": float(np.sqrt(np.mean((trace["speed_mps"] - trace["speed_ref_mps"]) ** 2))) if len(trace) else 0.0,
        "beta2_mode": "fixed" if cfg.beta2 is not None else "energy loop",
        "beta2_mean": float(trace["beta2"].mean()) if len(trace) else float("nan"),
        "xi_ws_per_m": drawn / s.distance_m if s.distance_m > 0 else float("nan"),
        "usable_energy_wh": plant.usable_energy_ws / 3600.0,
        "energy": _energy_table(drawn, e["traction"], losses, plant),
        "temperatures_c": {"battery_max": float(trace["temperature_battery_c"].max()) if len(trace) else float("nan"),
                           "inverter_max": float(trace["temperature_inverter_c"].max()) if len(trace) else float("nan")},
        "style_counts": dict(Counter(e.style for e in run.style.estimates)),
        "road_fallback": bool(run.style.road_fallback),
        "xi_curves": run.curves_used,
        "xi_curve_calibration": list(run.outer.calibrations),
        "energy_account": ({"soc_ref": run.outer.account.soc_ref, "battery_loss_share": run.outer.account.loss_share}
                           if run.outer.account is not None and cfg.energy_account else None),
        # failures: solves that did not converge (the NMPC then applies its feasible plan, or falls
        # back to the shifted previous plan, counted in fallbacks)
        "nmpc": {"steps": len(solve_times), "failures": int(failures), "fallbacks": int(fallbacks),
                 **{k: float(v) for k, v in _solve_stats(times).items()}},
        "notes": notes,
    }


def _solve_stats(times: np.ndarray) -> dict:
    if not times.size:
        return dict.fromkeys(TIMING_KEYS, 0.0)
    return dict(zip(TIMING_KEYS, (np.median(times), np.percentile(times, 99), times.max())))


def without_timing(summary: dict) -> dict:
    """A summary without the wall-clock figures (equal for equal inputs and seed)."""
    out = dict(summary)
    out["nmpc"] = {k: v for k, v in summary["nmpc"].items() if k not in TIMING_KEYS}
    return out


def _energy_table(drawn: float, traction: float, losses: dict, plant: Plant) -> dict:
    """Energy drawn and its split (Wh and % of drawn), the shape of thesis Table 3.6."""
    wh = 1 / 3600.0
    share = (lambda x: 100.0 * x / drawn) if drawn > 0 else (lambda x: float("nan"))
    out = {"drawn_wh": drawn * wh, "traction_wh": traction * wh,
           "balance_error_pct": share(drawn - traction - sum(losses.values())) if drawn > 0 else 0.0,
           "regen_wheel_wh": plant.regen_wheel_ws * wh, "regen_battery_wh": plant.regen_battery_ws * wh}
    for name, value in losses.items():
        out[f"{name}_loss_wh"] = value * wh
        out[f"{name}_loss_pct"] = share(value)
    return out
