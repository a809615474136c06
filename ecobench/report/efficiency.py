"""Figure of an efficiency-map fit (thesis §4.2.1): the map and the fitted paraboloid with labelled
iso-efficiency contours of both, and the error.

Built on :class:`matplotlib.figure.Figure` with its own Agg canvas: importing this module picks no
backend (the file's suffix picks the writer when the figure is saved). Maps read from pictures
are scattered samples: they are drawn as points over a hatched "no data" background, so the parts
of the picture that were not read (lines, labels, grid, the blank region above the torque limit)
show as such instead of as white holes, and censored samples (at or beyond the colour bar's ends)
are marked.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.tri import Triangulation

from ecobench.data.efficiency_map import EfficiencyMap
from ecobench.fit.efficiency import model_pct, region_torque
from ecobench.fit.result import FitResult
from ecobench.models.efficiency import paraboloid_pct

NO_DATA = {"facecolor": "0.93", "hatch": "////", "edgecolor": "0.75"}


def _region_points(emap: EfficiencyMap, region: str):
    in_region, torque_fit = region_torque(emap.torque_nm, region)
    m = in_region & emap.feasible
    cens = np.zeros(int(m.sum()), dtype=np.int8) if emap.censored is None else emap.censored[m]
    return emap.speed_rpm[m], torque_fit[m], emap.efficiency_pct[m], cens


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
    if region != "motoring" or emap.speed_axis_rpm is None or emap.speed_axis_rpm.size < 2 or emap.format == "image":
        return None
    axis_t = emap.torque_axis_nm[emap.torque_axis_nm >= 0]
    if axis_t.size < 2:
        return None
    return emap.speed_axis_rpm, axis_t, (np.searchsorted(axis_t, torque), np.searchsorted(emap.speed_axis_rpm, speed))


def _on_grid(grid, values):
    axis_s, axis_t, index = grid
    z = np.full((axis_t.size, axis_s.size), np.nan)
    z[index] = values
    return axis_s, axis_t, np.ma.masked_invalid(z)


def _levels(lo: float, hi: float) -> np.ndarray:
    span = max(hi - lo, 1e-6)
    step = next(s for s in (0.5, 1, 2, 2.5, 5, 10, 20) if span / s <= 12)
    return np.arange(np.floor(lo / step) * step, hi + step, step)


def _contours(ax, speed, torque, values, levels, grid, **style):
    """Labelled iso-lines of values at points (on the grid, or triangulated)."""
    try:
        if grid is not None:
            cs = ax.contour(*_on_grid(grid, values), levels=levels, **style)
        elif speed.size >= 3 and np.unique(speed).size >= 2 and np.unique(torque).size >= 2:
            cs = ax.tricontour(_triangulation(speed, torque), values, levels=levels, **style)
        else:
            return None
    except ValueError:  # too few distinct values for a contour
        return None
    ax.clabel(cs, fmt="%g", fontsize=7, inline=True)
    return cs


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
) -> Figure:
    """Three panels: the map with its labelled iso-efficiency contours, the fitted paraboloid
    (clipped to ``[floor, B0]`` as the simulator uses it) with its own labelled contours over the
    map's (dashed), and the error (surface as fitted - map); operating points over the first two.

    Returns
    -------
    matplotlib.figure.Figure
        With an Agg canvas attached (``fig.savefig`` works without pyplot).
    """
    region = result.extra["region"]
    speed, torque, eta, cens = _region_points(emap, region)
    exact = cens == 0
    error = paraboloid_pct(speed[exact], torque[exact], **result.values) - eta[exact]  # as fitted
    torque_label = "torque [Nm]" if region == "motoring" else "|torque| [Nm]"
    v = result.values
    ns = np.linspace(speed.min(), speed.max(), 161)
    ts = np.linspace(torque.min(), torque.max(), 121)
    nn, tt = np.meshgrid(ns, ts)
    surface = model_pct(result, nn, tt)
    lo = float(np.floor(min(eta.min(), np.percentile(surface, 5))))
    levels = _levels(lo, max(float(eta.max()), float(v["b0_pct"])))
    fill = np.linspace(levels[0], levels[-1], 4 * (len(levels) - 1) + 1)
    fig = Figure(figsize=(16, 5), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3, sharex=True, sharey=True)
    grid = _grid_index(emap, region, speed, torque)

    ax = axes[0]
    if grid is not None:
        mappable = ax.contourf(*_on_grid(grid, eta), levels=fill, cmap="viridis", extend="both")
    else:
        # points over a "no data" background: what the picture did not give shows as hatched
        _background(ax, ns, ts)
        mappable = ax.scatter(speed[exact], torque[exact], c=eta[exact], cmap="viridis", vmin=fill[0], vmax=fill[-1],
                              s=7, marker="s", linewidths=0)
        for side, marker, label in ((-1, "v", "at or below the bar's low end"), (1, "^", "at or above the high end")):
            m = cens == side
            if m.any():
                ax.scatter(speed[m], torque[m], c=eta[m], cmap="viridis", vmin=fill[0], vmax=fill[-1], s=10,
                           marker=marker, linewidths=0.3, edgecolors="k", label=f"censored: {label} ({int(m.sum())})")
    _contours(ax, speed[exact], torque[exact], eta[exact], levels,
              None if grid is None else _grid_index(emap, region, speed[exact], torque[exact]), colors="k", linewidths=0.7)
    fig.colorbar(mappable, ax=axes[:2], label="efficiency [%]", shrink=0.9)

    ax = axes[1]
    ax.contourf(nn, tt, surface, levels=fill, cmap="viridis", extend="both")
    fit_cs = ax.contour(nn, tt, surface, levels=levels, colors="k", linewidths=0.8)
    ax.clabel(fit_cs, fmt="%g", fontsize=7, inline=True)
    _contours(ax, speed[exact], torque[exact], eta[exact], levels,
              None if grid is None else _grid_index(emap, region, speed[exact], torque[exact]),
              colors="w", linewidths=0.8, linestyles="--")
    for a in axes[:2]:
        a.plot(v["speed_center_rpm"], v["torque_center_nm"], marker="+", color="red", ms=14, mew=2, ls="none", zorder=5)

    ax = axes[2]
    span = float(max(np.abs(error).max(), 1e-6)) if error.size else 1.0
    norm = TwoSlopeNorm(0.0, -span, span)
    if grid is not None:
        es = ax.contourf(*_on_grid(_grid_index(emap, region, speed[exact], torque[exact]), error),
                         levels=np.linspace(-span, span, 21), cmap="RdBu_r", norm=norm)
    else:
        _background(ax, ns, ts)
        es = ax.scatter(speed[exact], torque[exact], c=error, cmap="RdBu_r", norm=norm, s=7, marker="s", linewidths=0)
    fig.colorbar(es, ax=axes[2], label="surface - map [percentage points]", shrink=0.9)

    points = {"cycle": cycle_points, "operating points": trace_points}
    for a in axes[:2]:
        _operating_points(a, points, region)
    handles, labels = axes[0].get_legend_handles_labels()
    if grid is None:
        handles.append(Patch(**NO_DATA, label="no data (not read from the picture, or infeasible)"))
        labels.append(handles[-1].get_label())
    if handles:
        axes[0].legend(handles, labels, fontsize=7, loc="upper right")
    if any(p is not None and len(p) for p in points.values()):
        axes[1].legend(fontsize=8, loc="upper right")
    q = result.quality
    n_cens = int((cens != 0).sum())
    axes[0].set_title(f"map: {int(exact.sum())} points" + (f", {n_cens} censored" if n_cens else ""), fontsize=9)
    axes[1].set_title(f"fit: B0 {v['b0_pct']:.2f} %, centre {v['speed_center_rpm']:.0f} rpm / "
                      f"{v['torque_center_nm']:.1f} Nm (map dashed)", fontsize=9)
    axes[2].set_title(f"error: RMS {q['rms_error_pct']:.2f}, mean {q['mean_error_pct']:.2f}, "
                      f"[{q['min_error_pct']:.1f}, {q['max_error_pct']:.1f}]", fontsize=9)
    for a in axes:
        a.set_xlabel("speed [rpm]")
        a.set_xlim(ns[0], ns[-1])
        a.set_ylim(ts[0], ts[-1])
    axes[0].set_ylabel(torque_label)
    return fig


def _background(ax, ns: np.ndarray, ts: np.ndarray):
    """A hatched rectangle under the data: every part of the axes without a point is "no data"."""
    from matplotlib.patches import Rectangle

    patch = Rectangle((ns[0], ts[0]), ns[-1] - ns[0], ts[-1] - ts[0], zorder=0, **NO_DATA)
    ax.add_patch(patch)
    return patch
