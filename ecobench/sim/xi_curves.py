"""The xi(beta2) curves of the energy loop: open-loop runs of a profile, averaged and cached.

The energy loop (docs/method.md §8, thesis §4.5.2) needs, for the estimated speed profile, the energy
coefficient xi (Ws/m) the controller reaches at each beta2. :func:`xi_curve` computes it as the
thesis does, by open-loop runs: the NMPC drives the nominal plant (flat road) over passes of the
profile for every beta2 of a grid, and xi = energy drawn / distance covered. The passes carry the
trip's disturbances (docs/method.md §8, the estimator's own seeds, ``[controller] xi_estimate_noise_s`` of
driving per point) and the curve is anchored at the noise-free value at beta2_min (see :func:`_anchored`).

Curves are cached in memory, keyed by the parameter set's hash, the profile, the grid, the SoC
and the substep, so a trip (or many trials in one process) computes each profile once. They are
also kept on disk (folder ``xi/`` of :func:`ecobench.cache.cache_root`; set
``ECOBENCH_XI_CACHE=0`` to turn it off), keyed in addition by the fingerprint of the whole
package's source and the ecobench, NumPy and CasADi versions
(:func:`ecobench.cache.source_fingerprint`), so edited code never reuses stale curves. The open-loop runs are
deterministic and the file stores the raw xi values with full float precision (``repr``), so a
curve read from the cache is bit-identical to a recomputed one: the cache never changes a result.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ecobench.cache import cache_root, source_fingerprint
from ecobench.control.energy_loop import XiCurve
from ecobench.data.cycles import Cycle, load_profile
from ecobench.errors import InputError
from ecobench.params.schema import ParameterSet, controller_section
from ecobench.sim.open_loop import OpenLoopRun, open_loop_run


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


def default_beta2_grid(params: ParameterSet) -> tuple[float, ...]:
    """The beta2 grid of the xi curve: :data:`GRID_FRACTIONS` of ``[beta2_min, beta2_max]``."""
    c = controller_section(params)
    lo, hi = c.beta2_min, c.beta2_max
    return tuple(sorted({round(lo + f * (hi - lo), 6) for f in GRID_FRACTIONS}))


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
        Estimate what the controller reaches under the trip's disturbances (docs/method.md §8): each point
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
    """Folder of the on-disk xi cache (``xi/`` under :func:`ecobench.cache.cache_root`), or ``None``
    when ``ECOBENCH_XI_CACHE=0``."""
    if os.environ.get("ECOBENCH_XI_CACHE", "1").strip().lower() in ("0", "no", "false", "off"):
        return None
    return cache_root() / "xi"


def _disk_path(key: tuple) -> Path | None:
    folder = cache_dir()
    if folder is None:
        return None
    digest = hashlib.sha256(repr((key, source_fingerprint())).encode()).hexdigest()[:32]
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
