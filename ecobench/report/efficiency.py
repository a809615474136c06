"""Figure of an efficiency-map fit: data map and fitted surface side by side, residuals, operating points."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import TwoSlopeNorm  # noqa: E402
from matplotlib.tri import Triangulation  # noqa: E402

from ecobench.data.efficiency_map import EfficiencyMap  # noqa: E402
from ecobench.fit.efficiency import model_pct, region_torque  # noqa: E402
from ecobench.fit.result import FitResult  # noqa: E402
from ecobench.models.efficiency import paraboloid_pct  # noqa: E402


def _region_points(emap: EfficiencyMap, region: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    in_region, torque_fit = region_torque(emap.torque_nm, region)
    m = in_region & emap.feasible
    return emap.speed_rpm[m], torque_fit[m], emap.efficiency_pct[m]


def _filled(ax, speed, torque, values, levels, cmap, norm=None, grid=None):
    """Filled contours: on the map's grid when it has one (blank cells stay blank), else
    triangulated from the scattered points."""
    if grid is not None:
        axis_s, axis_t, index = grid
        z = np.full((axis_t.size, axis_s.size), np.nan)
        z[index] = values
        return ax.contourf(axis_s, axis_t, np.ma.masked_invalid(z), levels=levels, cmap=cmap, norm=norm, extend="both")
    if np.unique(speed).size >= 2 and np.unique(torque).size >= 2 and speed.size >= 3:
        return ax.tricontourf(_triangulation(speed, torque), values, levels=levels, cmap=cmap, norm=norm, extend="both")
    return ax.scatter(speed, torque, c=values, cmap=cmap, norm=norm, s=12)


def _triangulation(speed: np.ndarray, torque: np.ndarray) -> Triangulation:
    """Delaunay triangles of the points without the long ones that bridge a blank (infeasible)
    area, judged on axes scaled to their spans."""
    tri = Triangulation(speed, torque)
    x = (speed - speed.min()) / max(np.ptp(speed), 1e-12)
    y = (torque - torque.min()) / max(np.ptp(torque), 1e-12)
    t = tri.triangles
    edges = np.stack([np.hypot(x[t[:, i]] - x[t[:, (i + 1) % 3]], y[t[:, i]] - y[t[:, (i + 1) % 3]]) for i in range(3)])
    longest = edges.max(axis=0)
    tri.set_mask(longest > 4.0 * np.median(longest))
    return tri


def _grid_index(emap: EfficiencyMap, region: str, speed: np.ndarray, torque: np.ndarray):
    """(speed axis, torque axis, index) to put region points back on the map's grid, or None."""
    if region != "motoring" or emap.speed_axis_rpm is None or emap.speed_axis_rpm.size < 2:
        return None
    axis_t = emap.torque_axis_nm[emap.torque_axis_nm >= 0]
    if axis_t.size < 2:
        return None
    return emap.speed_axis_rpm, axis_t, (np.searchsorted(axis_t, torque), np.searchsorted(emap.speed_axis_rpm, speed))


def _operating_points(ax, points: dict[str, pd.DataFrame], region: str) -> None:
    styles = {"cycle": ("k", "."), "operating points": ("tab:red", "x")}
    for name, frame in points.items():
        if frame is None or len(frame) == 0:
            continue
        torque = np.asarray(frame["torque_nm"], dtype=float)
        use = torque > 0 if region == "motoring" else (torque < 0 if region == "generating" else torque != 0)
        colour, marker = styles.get(name, ("k", "."))
        shown = torque[use] if region == "motoring" else np.abs(torque[use])
        ax.plot(np.asarray(frame["speed_rpm"], dtype=float)[use], shown, marker, color=colour, ms=2.5,
                alpha=0.6, ls="none", label=f"{name} ({int(use.sum())})")


def plot_efficiency(
    emap: EfficiencyMap,
    result: FitResult,
    *,
    cycle_points: pd.DataFrame | None = None,
    trace_points: pd.DataFrame | None = None,
):
    """Three panels: the map, the fitted paraboloid (clipped to ``[floor, B0]``) over the same
    feasible points, and the error (surface as fitted - map); operating points drawn over the
    first two.

    Returns
    -------
    matplotlib.figure.Figure
    """
    region = result.extra["region"]
    speed, torque, eta = _region_points(emap, region)
    model = model_pct(result, speed, torque)  # as the simulator uses it (clipped)
    error = paraboloid_pct(speed, torque, **result.values) - eta  # as fitted, like the error figures
    torque_label = "torque [Nm]" if region == "motoring" else "|torque| [Nm]"
    lo = float(np.floor(min(eta.min(), model.min()) / 5.0) * 5.0)
    levels = np.linspace(lo, 100.0, max(int((100.0 - lo) / 2.5), 4) + 1)
    fig, axes = plt.subplots(1, 3, figsize=(16, 5), sharex=True, sharey=True, constrained_layout=True)
    grid = _grid_index(emap, region, speed, torque)
    cs = _filled(axes[0], speed, torque, eta, levels, "viridis", grid=grid)
    _filled(axes[1], speed, torque, model, levels, "viridis", grid=grid)
    fig.colorbar(cs, ax=axes[:2], label="efficiency [%]", shrink=0.9)
    span = float(max(np.abs(error).max(), 1e-6))
    es = _filled(axes[2], speed, torque, error, np.linspace(-span, span, 21), "RdBu_r", TwoSlopeNorm(0.0, -span, span), grid=grid)
    fig.colorbar(es, ax=axes[2], label="surface - map [percentage points]", shrink=0.9)
    v = result.values
    for ax in axes[:2]:
        ax.plot(v["speed_center_rpm"], v["torque_center_nm"], marker="+", color="red", ms=14, mew=2, ls="none", zorder=5)
    points = {"cycle": cycle_points, "operating points": trace_points}
    for ax in axes[:2]:
        _operating_points(ax, points, region)
    if any(p is not None and len(p) for p in points.values()):
        axes[1].legend(fontsize=8, loc="upper right")
    q = result.quality
    axes[0].set_title(f"map ({emap.n_feasible} feasible points)")
    axes[1].set_title(f"paraboloid B0={v['b0_pct']:.2f} %, centre {v['speed_center_rpm']:.0f} rpm / {v['torque_center_nm']:.1f} Nm")
    axes[2].set_title(f"error: RMS {q['rms_error_pct']:.2f}, mean {q['mean_error_pct']:.2f}, "
                      f"[{q['min_error_pct']:.1f}, {q['max_error_pct']:.1f}]")
    for ax in axes:
        ax.set_xlabel("speed [rpm]")
    axes[0].set_ylabel(torque_label)
    return fig
