"""Open-loop studies on a parameter set: the xi(beta2) curve of a profile, beta2 sweeps.

The energy loop (SPEC §8, thesis §4.5.2) needs, for the estimated speed profile, the energy
coefficient xi (Ws/m) the controller reaches at each beta2. :func:`xi_curve` computes it as the
thesis does, by open-loop runs: the NMPC drives the nominal plant (flat road) over passes of the
profile for every beta2 of a grid, and xi = energy drawn / distance covered. The passes carry the
trip's disturbances (SPEC §8, the estimator's own seeds, ``[controller] xi_estimate_noise_s`` of
driving per point) and the curve is anchored at the noise-free value at beta2_min (see :func:`_anchored`).

Curves are cached in memory, keyed by the parameter set's hash, the profile, the grid, the SoC
and the substep, so a trip (or many trials in one process) computes each profile once. They are
also kept on disk (``$ECOBENCH_CACHE_DIR``, default ``~/.cache/ecobench``, folder ``xi/``; set
``ECOBENCH_XI_CACHE=0`` to turn it off), keyed in addition by a fingerprint of the code that
computes them (the plant, the loss chain and the controller sources, the ecobench, numpy and
CasADi versions), so an edited controller never reuses stale curves. The open-loop runs are
deterministic and the file stores the raw xi values with full float precision (``repr``), so a
curve read from the cache is bit-identical to a recomputed one: the cache never changes a result.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ecobench.control.energy_loop import XiCurve
from ecobench.data.cycles import Cycle, load_cycle
from ecobench.errors import InputError
from ecobench.params.schema import Controller, ParameterSet
from ecobench.sim.disturbances import params_noises
from ecobench.sim.plant import Plant

#: modules whose source decides an open-loop xi (fingerprinted into the disk-cache key)
CODE_MODULES = ("ecobench.sim.plant", "ecobench.sim.studies", "ecobench.models.powertrain", "ecobench.models.vehicle",
                "ecobench.models.efficiency", "ecobench.models.torque_limit", "ecobench.models.lookup",
                "ecobench.models.thermal", "ecobench.control.nmpc", "ecobench.control.prediction_model")

#: beta2 grid as fractions of [beta2_min, beta2_max]: denser at low beta2 where xi falls fastest
GRID_FRACTIONS = (0.0, 0.1, 0.25, 0.5, 1.0)
#: share of a profile's distance an open-loop run must cover for its xi to count. High beta2 is
#: meant to drive slower than the rider asks (travel time grows with it, thesis Table 4.6), so only a
#: run that hardly moves is refused: at beta2 = 5 the NMPC covers ~60 % of WLTC class 1.
MIN_COVERAGE = 0.25
#: SoC granularity of the cache key (battery losses, hence xi, move ~1 % per 10 % of SoC)
SOC_STEP = 0.1

#: first noise seed of the xi estimate's passes (far from the small seeds trips use)
ESTIMATE_SEED_BASE = 1 << 40

_CACHE: dict[tuple, XiCurve] = {}


def params_hash(params: ParameterSet) -> str:
    """SHA-256 of the parameter set's canonical JSON (provenance excluded: it does not change physics)."""
    data = params.model_dump_json(exclude={"meta"})
    return hashlib.sha256(data.encode()).hexdigest()


def controller_section(params: ParameterSet) -> Controller:
    """The ``[controller]`` table, or its defaults."""
    return params.controller or Controller()


def default_beta2_grid(params: ParameterSet) -> tuple[float, ...]:
    """The beta2 grid of the xi curve: :data:`GRID_FRACTIONS` of ``[beta2_min, beta2_max]``."""
    c = controller_section(params)
    lo, hi = c.beta2_min, c.beta2_max
    return tuple(sorted({round(lo + f * (hi - lo), 6) for f in GRID_FRACTIONS}))


def load_profile(profile: str | Cycle) -> Cycle:
    """A profile name (``"wltc-class-1"``, ``"wltc-class-1:urban"``, a CSV) as a cycle."""
    if isinstance(profile, Cycle):
        return profile
    from ecobench.control.style_estimator import split_profile

    name, road = split_profile(profile)
    cycle = load_cycle(name)
    return cycle.part(road) if road else cycle


@dataclass(frozen=True)
class OpenLoopRun:
    """One open-loop pass of a profile at a fixed beta2."""

    beta2: float
    xi_ws_per_m: float
    distance_m: float
    energy_ws: float
    duration_s: float
    rms_tracking_mps: float
    #: plant energy breakdown (traction, motor, inverter, battery) and mechanical energy regenerated
    energy_by_component_ws: dict = field(default_factory=dict)
    regen_wheel_ws: float = 0.0

    @property
    def mean_speed_mps(self) -> float:
        return self.distance_m / self.duration_s if self.duration_s > 0 else 0.0

    @property
    def motor_efficiency_pct(self) -> float:
        """Energy-weighted motor efficiency over the run, both directions: mechanical energy through
        the motor / (that + motor losses)."""
        mech = self.energy_by_component_ws.get("traction", 0.0) + 2.0 * self.regen_wheel_ws
        loss = self.energy_by_component_ws.get("motor", 0.0)
        return 100.0 * mech / (mech + loss) if mech + loss > 0 else float("nan")


def open_loop_run(params: ParameterSet, profile: str | Cycle, beta2: float, *, initial_soc: float = 0.6,
                  substep_s: float = 0.1, controller_factory: Callable | None = None,
                  noise_seed: int | None = None) -> OpenLoopRun:
    """Drive one pass of ``profile`` with the NMPC at a fixed ``beta2`` on the nominal plant.

    Flat road, the cycle's own speed as reference (previewed over the horizon). No noise, or with
    ``noise_seed`` the actuator and speed-sensor disturbances of a trip (SPEC §8) from that seed.
    """
    cycle = load_profile(profile)
    ctrl = _make_controller(params, controller_factory)
    ts = controller_section(params).sample_time_s
    ref = reference_period(cycle, ts)
    plant = Plant(params, initial_soc=initial_soc, substep_s=substep_s)
    if hasattr(ctrl, "energy_budget_ws"):
        ctrl.energy_budget_ws = plant.usable_energy_ws
    torque_noise, speed_noise = params_noises(params, noise_seed or 0, noise_seed is not None)
    n = getattr(ctrl, "horizon_steps", 10)
    steps = len(ref)
    sq = 0.0
    for k in range(steps):
        s = plant.state
        preview = ref[(k + 1 + np.arange(n)) % steps]
        v_seen = s.speed_mps + speed_noise.make_step(s.time_s)
        step = ctrl.make_step(np.array([s.distance_m, v_seen, s.energy_drawn_ws]), preview, beta2)
        s = plant.make_step(step.torque_nm + torque_noise.make_step(s.time_s), ts)
        sq += (s.speed_mps - ref[(k + 1) % steps]) ** 2
        if s.depleted:
            break
    s = plant.state
    xi = s.energy_drawn_ws / s.distance_m if s.distance_m > 0 else float("inf")
    return OpenLoopRun(float(beta2), float(xi), s.distance_m, s.energy_drawn_ws, s.time_s, float(np.sqrt(sq / max(k + 1, 1))),
                       dict(s.energy_by_component_ws), float(plant.regen_wheel_ws))


def reference_period(cycle: Cycle, sample_time_s: float) -> np.ndarray:
    """One period of the cycle's speed sampled every ``sample_time_s`` (repeats end to end)."""
    t = np.arange(0.0, cycle.duration_s, sample_time_s)
    return np.asarray(cycle.speed_at(t + cycle.time_s[0]), dtype=float)


def estimate_seeds(params: ParameterSet, cycle: Cycle, noise: bool = True) -> tuple[int | None, ...]:
    """Noise seeds of the open-loop passes behind each xi estimate: ``(None,)`` (one noise-free pass)
    without noise, else enough passes of the profile for ``[controller] xi_estimate_noise_s`` of
    noisy driving. The seeds are the estimator's own (far from any trip's), the same for every beta2
    (common random numbers keep the curve smooth in beta2)."""
    total_s = controller_section(params).xi_estimate_noise_s if noise else 0.0
    if total_s <= 0:
        return (None,)
    passes = max(1, int(np.ceil(total_s / max(cycle.duration_s, 1.0))))
    return tuple(ESTIMATE_SEED_BASE + j for j in range(passes))


def estimate_soc(initial_soc: float) -> float:
    """SoC the open-loop runs of :func:`xi_curve` start at: ``initial_soc`` to :data:`SOC_STEP`.

    >>> estimate_soc(0.1), estimate_soc(0.26), estimate_soc(0.01)
    (0.1, 0.3, 0.1)
    """
    return round(min(1.0, max(SOC_STEP, round(initial_soc / SOC_STEP) * SOC_STEP)), 4)


def xi_curve(params: ParameterSet, profile: str, grid: Sequence[float] | None = None, *, initial_soc: float = 0.6,
             substep_s: float = 0.1, controller_factory: Callable | None = None, noise: bool = True) -> XiCurve:
    """xi(beta2) of ``profile`` by open-loop runs, cached in memory (see the module docstring).

    Parameters
    ----------
    params
        Parameter set (plant and controller).
    profile
        Profile name as the style estimator gives it (``"wltc-class-1:urban"``) or a cycle name.
    grid
        beta2 values; :func:`default_beta2_grid` when ``None``.
    initial_soc
        SoC of the open-loop runs (rounded to :data:`SOC_STEP`); the trip passes the middle of
        its SoC range so battery losses match the trip on average.
    noise
        Estimate what the controller reaches under the trip's disturbances (SPEC §8): each point
        is the energy-weighted average of the noisy passes of :func:`estimate_seeds`. ``False``: one
        noise-free pass per point (the thesis's plain estimate; a trip without noise uses it).

    Returns
    -------
    XiCurve
        Monotone non-increasing (repaired, and flagged, if an open-loop run broke that), with the
        mean speed at each beta2.
    """
    grid = tuple(float(b) for b in (grid if grid is not None else default_beta2_grid(params)))
    soc = estimate_soc(initial_soc)
    cycle = load_profile(profile)
    seeds = estimate_seeds(params, cycle, noise)

    def run(beta2: float, seed: int | None) -> OpenLoopRun:
        return open_loop_run(params, cycle, beta2, initial_soc=soc, substep_s=substep_s,
                             controller_factory=controller_factory, noise_seed=seed)

    def compute() -> list[tuple[float, float, float]]:
        points = [_point([run(b, seed) for seed in seeds], cycle) for b in grid]
        if seeds != (None,):
            # anchored at the noise-free point at beta2_min (pure tracking): see :func:`_anchored`
            anchor = controller_section(params).beta2_min
            noisy = points[grid.index(anchor)][0] if anchor in grid else _point([run(anchor, s) for s in seeds], cycle)[0]
            points = _anchored(points, noisy, _point([run(anchor, None)], cycle)[0])
        return points

    if controller_factory is not None:  # a caller's controller: never cached
        return _curve_from_points(grid, compute(), str(profile))
    key = (params_hash(params), str(profile), grid, soc, float(substep_s), seeds)
    cached = _CACHE.get(key)
    if cached is not None:
        return cached
    path = _disk_path(key)
    points = _read_disk(path, grid)
    if points is None:
        points = compute()
        _write_disk(path, key, points)
    curve = _curve_from_points(grid, points, str(profile))
    _CACHE[key] = curve
    return curve


def _point(runs: Sequence[OpenLoopRun], cycle: Cycle) -> tuple[float, float, float]:
    """(xi, share of the profile's distance covered, mean speed) of the passes behind one estimate."""
    distance = sum(r.distance_m for r in runs)
    energy = sum(r.energy_ws for r in runs)
    duration = sum(r.duration_s for r in runs)
    xi = energy / distance if distance > 0 else float("inf")
    return xi, distance / (len(runs) * cycle.distance_m), distance / duration if duration > 0 else 0.0


def _anchored(points: list[tuple[float, float, float]], xi_noisy_anchor: float,
              xi_clean_anchor: float) -> list[tuple[float, float, float]]:
    """Noisy points rescaled by ``xi_clean_anchor / xi_noisy_anchor``, both at ``beta2_min``.

    At the bottom of the range (beta2 = 0, pure tracking) the disturbances change xi little and
    without bias (closed-loop trips at beta2 = 0 averaged 0.6 +- 1 % above the noise-free value),
    while one estimate's noisy passes scatter by 1-3 % (a 433 s rural pass alone by 5 %). The
    ratio of two noisy points driven with the same seeds is far more precise (common random
    numbers), so the curve is ``xi_clean(min) * xi_noisy(beta2) / xi_noisy(min)``: the
    noise-free level, with the efficiency the disturbances take away at larger beta2.
    """
    if not (np.isfinite(xi_noisy_anchor) and xi_noisy_anchor > 0 and np.isfinite(xi_clean_anchor)):
        return points
    return [(xi * xi_clean_anchor / xi_noisy_anchor, coverage, speed) for xi, coverage, speed in points]


def _curve_from_points(grid: tuple, points: list[tuple[float, float, float]], profile: str) -> XiCurve:
    """The curve over the beta2 values up to the first run that did not follow the profile.

    A run that covers less than :data:`MIN_COVERAGE` of the profile's distance (the controller
    trades almost all tracking for efficiency) has no meaningful xi; the curve stops before it,
    so the energy loop never picks such a beta2 (its search is clipped to the grid).
    """
    keep = 0
    for xi, coverage, _ in points:
        if not (np.isfinite(xi) and xi > 0 and coverage >= MIN_COVERAGE):
            break
        keep += 1
    if keep == 0:
        raise InputError(f"the controller does not follow the profile '{profile}' in open loop even at beta2 = "
                         f"{grid[0]:g} (covers {points[0][1]:.0%} of its distance); no xi(beta2) curve")
    return XiCurve(np.array(grid[:keep]), np.array([p[0] for p in points[:keep]]), profile=profile,
                   speed_mps=np.array([p[2] for p in points[:keep]]))


def clear_cache() -> None:
    """Forget every xi curve cached in memory (the disk cache is left alone)."""
    _CACHE.clear()


def cache_dir() -> Path | None:
    """Folder of the on-disk xi cache, or ``None`` when ``ECOBENCH_XI_CACHE=0``."""
    if os.environ.get("ECOBENCH_XI_CACHE", "1").strip().lower() in ("0", "no", "false", "off"):
        return None
    root = os.environ.get("ECOBENCH_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "ecobench")
    return Path(root) / "xi"


_FINGERPRINT: list[str] = []


def code_fingerprint() -> str:
    """Hash of the sources and versions that decide an open-loop xi (computed once per process)."""
    if not _FINGERPRINT:
        import importlib

        import casadi

        from ecobench import __version__

        h = hashlib.sha256(f"{__version__}|{np.__version__}|{casadi.__version__}".encode())
        for name in CODE_MODULES:
            h.update(Path(importlib.import_module(name).__file__).read_bytes())
        _FINGERPRINT.append(h.hexdigest())
    return _FINGERPRINT[0]


def _disk_path(key: tuple) -> Path | None:
    folder = cache_dir()
    if folder is None:
        return None
    digest = hashlib.sha256(repr((key, code_fingerprint())).encode()).hexdigest()[:32]
    return folder / f"{digest}.json"


def _read_disk(path: Path | None, grid: tuple) -> list[tuple[float, float, float]] | None:
    if path is None or not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        xi = [float("inf") if x is None else float(x) for x in data["xi_ws_per_m"]]
        coverage = [float(c) for c in data["coverage"]]
        speed = [float(v) for v in data["speed_mps"]]
        if tuple(float(b) for b in data["beta2"]) != grid or not len(xi) == len(coverage) == len(speed) == len(grid):
            return None
        return list(zip(xi, coverage, speed))
    except (OSError, ValueError, KeyError, TypeError):
        return None   # a damaged cache file is recomputed (and rewritten)


def _write_disk(path: Path | None, key: tuple, points: list[tuple[float, float, float]]) -> None:
    if path is None:
        return
    from ecobench.data.files import atomic_write_text

    xi = [float(x) if np.isfinite(x) else None for x, _, _ in points]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps({"key": repr(key), "beta2": list(key[2]), "xi_ws_per_m": xi,
                                            "coverage": [float(c) for _, c, _ in points],
                                            "speed_mps": [float(v) for _, _, v in points]}))
    except OSError:
        pass      # a read-only home: the cache is an optimisation, never a failure


def beta2_sweep(params: ParameterSet, profile: str, grid: Sequence[float], *, initial_soc: float = 0.6,
                substep_s: float = 0.1) -> pd.DataFrame:
    """Open-loop runs of ``profile`` for each beta2: xi, distance, energy, RMS tracking error.

    The ``autonomy_km`` column is the usable energy from ``initial_soc`` divided by xi.
    """
    usable = Plant(params, initial_soc=initial_soc, substep_s=substep_s).usable_energy_ws
    rows = []
    for b in grid:
        r = open_loop_run(params, profile, float(b), initial_soc=initial_soc, substep_s=substep_s)
        rows.append({"beta2": r.beta2, "xi_ws_per_m": r.xi_ws_per_m, "distance_m": r.distance_m,
                     "energy_ws": r.energy_ws, "rms_tracking_mps": r.rms_tracking_mps,
                     "autonomy_km": usable / r.xi_ws_per_m / 1000.0})
    return pd.DataFrame(rows)


def _make_controller(params: ParameterSet, factory: Callable | None):
    if factory is not None:
        return factory(params)
    from ecobench.control.nmpc import NmpcController

    return NmpcController(params, count_iterations=False)


#: part labels of :func:`sweep_table`: a cycle's urban and rural parts, or the whole cycle
PARTS = ("urban", "rural", "whole")


def _sweep_cell(cells: tuple, params: ParameterSet, initial_soc: float, index: int, _seed) -> dict:
    cycle, part, beta2 = cells[index]
    profile = cycle if part == "whole" else f"{cycle}:{part}"
    run = open_loop_run(params, profile, beta2, initial_soc=initial_soc)
    return {"cycle": cycle, "part": part, "beta2": beta2, "xi_ws_per_m": run.xi_ws_per_m,
            "mean_speed_kmh": run.mean_speed_mps * 3.6, "motor_efficiency_pct": run.motor_efficiency_pct,
            "rms_tracking_mps": run.rms_tracking_mps, "distance_per_pass_km": run.distance_m / 1000.0}


def sweep_table(params: ParameterSet, cycles: Sequence[str], grid: Sequence[float], *, parts: Sequence[str] = ("urban", "rural"),
                initial_soc: float = 1.0, distance_km: float | None = None, workers: int | None = 1,
                progress: Callable[[float], None] | None = None) -> pd.DataFrame:
    """Open-loop beta2 sweep (thesis Table 5.5, Figures 4.12-4.15): one row per cycle, part and beta2.

    Columns: energy coefficient, mean speed, energy-weighted motor efficiency, RMS tracking error,
    ``expected_autonomy_km`` (usable energy from ``initial_soc`` / xi), ``autonomy_gain_pct`` against
    the first beta2 of the grid, and, with ``distance_km``, whether that distance is reached. Cells
    run in parallel through :func:`ecobench.sim.sweep.map_seeded` (deterministic for any ``workers``).
    A cycle with no part of a requested road type is skipped for that part.
    """
    from functools import partial

    from ecobench.sim.sweep import map_seeded

    cells = []
    for cycle in cycles:
        c = load_cycle(cycle)
        for part in parts:
            if part != "whole" and not any(p.road == part for p in c.parts):
                continue
            cells += [(cycle, part, float(b)) for b in grid]
    usable = Plant(params, initial_soc=initial_soc).usable_energy_ws
    results = map_seeded(partial(_sweep_cell, tuple(cells), params, initial_soc), len(cells), seed=0,
                         workers=workers, progress=progress)
    table = pd.DataFrame([results[i] for i in range(len(cells))])
    table["expected_autonomy_km"] = usable / table["xi_ws_per_m"] / 1000.0
    first = table.groupby(["cycle", "part"])["expected_autonomy_km"].transform("first")
    table["autonomy_gain_pct"] = 100.0 * (table["expected_autonomy_km"] / first - 1.0)
    if distance_km is not None:
        table["reaches_distance"] = table["expected_autonomy_km"] >= distance_km
    return table
