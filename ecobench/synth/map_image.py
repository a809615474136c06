"""Synthetic efficiency-map pictures drawn with matplotlib from a known map (thesis §4.2).

A :class:`KnownMap` is a paraboloid (thesis §4.2, eq. of ``paraboloid_pct``) with a seeded, mild non-paraboloid distortion and a
floor, limited by a constant-power torque curve. :func:`render_map_image` draws it as a datasheet
would: continuous (``pcolormesh``) or banded (``contourf``) colours in one of several colour maps,
black labelled contour lines, a grid, the blank infeasible region above the torque limit, a
colour bar with ticks and labels; saved as PNG or JPEG. The returned :class:`MapImageTruth` holds
the pixel boxes matplotlib used, so tests can check detection as well as values. Tests of the
reading also draw pictures another way (``tests/data/maps/pictures.py``), so that the reader is
not only tried on this generator's style.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from matplotlib.colors import Colormap, LinearSegmentedColormap
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ecobench.data.files import atomic_write_bytes
from ecobench.models.efficiency import RAD_S_PER_RPM, paraboloid_pct

#: anchors of a parula-like map (dark blue -> blue -> teal -> green -> orange -> yellow)
_PARULA_LIKE = [(0.21, 0.17, 0.53), (0.01, 0.39, 0.88), (0.08, 0.52, 0.83), (0.02, 0.62, 0.79),
                (0.15, 0.70, 0.67), (0.42, 0.75, 0.45), (0.73, 0.74, 0.29), (0.99, 0.73, 0.24),
                (0.98, 0.92, 0.08)]
CMAPS = ("jet", "viridis", "parula", "greys")


def colormap(name: str) -> Colormap:
    """One of :data:`CMAPS` as a matplotlib colour map.

    ``greys`` runs from light grey (low) to dark grey (high), stopping short of white and black so
    that the background and the black lines stay distinguishable from data. Other matplotlib
    names (``hot``, ``turbo``...) are passed through.
    """
    if name == "parula":
        return LinearSegmentedColormap.from_list("parula_like", _PARULA_LIKE)
    if name == "greys":
        return LinearSegmentedColormap.from_list("greys_mid", [(0.82, 0.82, 0.82), (0.25, 0.25, 0.25)])
    from matplotlib import colormaps

    if name in colormaps:  # jet, viridis, and any other matplotlib map (hot, turbo...)
        return colormaps[name]
    raise ValueError(f"unknown colour map {name!r}; use one of {', '.join(CMAPS)} or a matplotlib name")


@dataclass(frozen=True)
class KnownMap:
    """The efficiency map a picture is drawn from (percent; speed in rpm, torque in Nm)."""

    b0_pct: float = 95.79
    b1_per_rpm2: float = 1.3149e-4
    b2_per_nm2: float = 0.0013
    speed_center_rpm: float = 157.65
    torque_center_nm: float = 73.2
    #: cubic distortion along speed (percent at one speed-span from the centre) and a cross term
    skew_pct: float = 0.0
    cross_pct: float = 0.0
    floor_pct: float = 40.0
    torque_max_nm: float = 185.0
    power_max_w: float = 3000.0
    speed_span_rpm: float = 800.0
    torque_span_nm: float = 190.0

    def efficiency_pct(self, speed_rpm, torque_nm) -> np.ndarray:
        """The map, clipped below at ``floor_pct`` (NaN where infeasible is not applied here)."""
        n = np.asarray(speed_rpm, dtype=float)
        t = np.asarray(torque_nm, dtype=float)
        eta = paraboloid_pct(n, t, self.b0_pct, self.b1_per_rpm2, self.b2_per_nm2,
                             self.speed_center_rpm, self.torque_center_nm)
        dn = (n - self.speed_center_rpm) / self.speed_span_rpm
        dt = (t - self.torque_center_nm) / self.torque_span_nm
        eta = eta + self.skew_pct * dn ** 3 + self.cross_pct * dn * dt
        return np.maximum(eta, self.floor_pct)

    def torque_limit_nm(self, speed_rpm) -> np.ndarray:
        """Constant torque up to the base speed, then constant power."""
        n = np.maximum(np.asarray(speed_rpm, dtype=float), 1e-9)
        return np.minimum(self.torque_max_nm, self.power_max_w / (n * RAD_S_PER_RPM))

    def table(self, speed_rpm, torque_nm) -> pd.DataFrame:
        """Tidy table (speed_rpm, torque_nm, efficiency_pct) of the feasible grid points."""
        n, t = np.meshgrid(np.asarray(speed_rpm, float), np.asarray(torque_nm, float))
        ok = t <= self.torque_limit_nm(n)
        return pd.DataFrame({"speed_rpm": n[ok], "torque_nm": t[ok],
                             "efficiency_pct": self.efficiency_pct(n[ok], t[ok])})


@dataclass(frozen=True, eq=False)
class GridMap:
    """A tabulated map (e.g. a real one) with the interface of :class:`KnownMap`, for drawing.

    ``efficiency_grid_pct[i, j]`` is the efficiency at ``torque_axis_nm[i]``, ``speed_axis_rpm[j]``
    (bilinear in between, the edge value held outside); the torque limit is interpolated in
    ``limit_speed_rpm`` / ``limit_torque_nm``.
    """

    speed_axis_rpm: np.ndarray
    torque_axis_nm: np.ndarray
    efficiency_grid_pct: np.ndarray
    limit_speed_rpm: np.ndarray
    limit_torque_nm: np.ndarray

    def efficiency_pct(self, speed_rpm, torque_nm) -> np.ndarray:
        from scipy.interpolate import RegularGridInterpolator

        n = np.clip(np.asarray(speed_rpm, float), self.speed_axis_rpm[0], self.speed_axis_rpm[-1])
        t = np.clip(np.asarray(torque_nm, float), self.torque_axis_nm[0], self.torque_axis_nm[-1])
        f = RegularGridInterpolator((self.torque_axis_nm, self.speed_axis_rpm), self.efficiency_grid_pct)
        return f(np.stack([t, n], axis=-1))

    def torque_limit_nm(self, speed_rpm) -> np.ndarray:
        return np.interp(np.asarray(speed_rpm, float), self.limit_speed_rpm, self.limit_torque_nm)

    def table(self, speed_rpm, torque_nm) -> pd.DataFrame:
        return KnownMap.table(self, speed_rpm, torque_nm)  # same rule: feasible grid points


def known_map(seed: int, **overrides) -> KnownMap:
    """A seeded variant of the thesis's FEA map (Table 4.2): centre, curvatures and distortion jittered."""
    rng = np.random.default_rng(seed)
    base = KnownMap(
        b0_pct=float(rng.uniform(92.5, 95.0)),
        b1_per_rpm2=float(1.3149e-4 * rng.uniform(0.8, 1.1)),
        b2_per_nm2=float(0.0013 * rng.uniform(0.8, 1.2)),
        speed_center_rpm=float(rng.uniform(200.0, 320.0)),
        torque_center_nm=float(rng.uniform(55.0, 90.0)),
        skew_pct=float(rng.uniform(-3.0, 3.0)),
        cross_pct=float(rng.uniform(-3.0, 3.0)),
    )
    return replace(base, **overrides)


@dataclass(frozen=True)
class MapImageSpec:
    """How to draw the picture."""

    cmap: str = "jet"
    style: str = "continuous"  # "continuous" (pcolormesh) | "banded" (contourf) | "lines" (contour only)
    width_px: int = 1000
    height_px: int = 800
    dpi: int = 100
    fmt: str = "png"  # "png" | "jpg"
    jpeg_quality: int = 75
    speed_range: tuple[float, float] = (0.0, 800.0)
    torque_range: tuple[float, float] = (0.0, 190.0)
    colorbar_range: tuple[float, float] = (40.0, 96.0)
    band_step_pct: float = 4.0
    #: iso-efficiency levels drawn by the "lines" style
    line_levels: tuple[float, ...] = (70.0, 78.0, 84.0, 88.0, 91.0)
    contour_lines: bool = True
    grid: bool = True
    limit_line: bool = True
    colorbar_orientation: str = "vertical"
    #: banded style: "neither" or "both" (triangular ends on the colour bar)
    colorbar_extend: str = "neither"
    #: draw only the left and bottom sides of the frame
    open_frame: bool = False
    #: speed axis unit drawn on the picture ("rpm" or "rad_s")
    speed_unit: str = "rpm"
    title: str = "Motor efficiency map (synthetic)"


@dataclass
class MapImageTruth:
    """What the picture was drawn from, and where matplotlib put things (image pixels, y down)."""

    path: Path
    known: KnownMap | GridMap
    spec: MapImageSpec
    plot_box: tuple[float, float, float, float]
    colorbar_box: tuple[float, float, float, float] | None
    levels: list[float] = field(default_factory=list)

    def clipped_truth(self, speed_rpm, torque_nm) -> np.ndarray:
        """The known map clipped to the colour-bar range (what the picture can show)."""
        lo, hi = self.spec.colorbar_range
        return np.clip(self.known.efficiency_pct(speed_rpm, torque_nm), lo, hi)


def render_map_image(path: str | os.PathLike, spec: MapImageSpec = MapImageSpec(), seed: int = 0,
                     known: KnownMap | GridMap | None = None) -> MapImageTruth:
    """Draw the known map (seeded :func:`known_map` unless given) and save it atomically.

    Example
    -------
    >>> truth = render_map_image("map.png", MapImageSpec(cmap="viridis"), seed=1)  # doctest: +SKIP
    """
    known = known if known is not None else known_map(seed)
    fig = Figure(figsize=(spec.width_px / spec.dpi, spec.height_px / spec.dpi), dpi=spec.dpi)
    vertical = spec.colorbar_orientation == "vertical"
    if spec.style == "lines":  # iso-efficiency lines only, no colour bar
        ax, cax = fig.add_axes([0.11, 0.10, 0.84, 0.80]), None
    else:
        ax = fig.add_axes([0.11, 0.10, 0.70, 0.80] if vertical else [0.11, 0.24, 0.84, 0.68])
        cax = fig.add_axes([0.85, 0.10, 0.035, 0.80] if vertical else [0.11, 0.08, 0.84, 0.035])
    levels = _draw_map(ax, cax, known, spec)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    bgr = cv2.cvtColor(rgba[:, :, :3].copy(), cv2.COLOR_RGB2BGR)
    h = bgr.shape[0]
    truth = MapImageTruth(Path(path), known, spec, _box_px(ax, h), None if cax is None else _box_px(cax, h), levels)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(spec.jpeg_quality)] if spec.fmt == "jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 6]
    ok, data = cv2.imencode("." + spec.fmt, bgr, params)
    if not ok:
        raise ValueError(f"could not encode the picture as {spec.fmt}")
    atomic_write_bytes(path, data.tobytes())
    return truth


def _box_px(ax, height_px: int) -> tuple[float, float, float, float]:
    bb = ax.get_window_extent()
    return float(bb.x0), float(height_px - bb.y1), float(bb.x1), float(height_px - bb.y0)


def _draw_map(ax, cax, known: KnownMap, spec: MapImageSpec) -> list[float]:
    s0, s1 = spec.speed_range
    t0, t1 = spec.torque_range
    to_axis = RAD_S_PER_RPM if spec.speed_unit == "rad_s" else 1.0
    # a 201 x 161 grid: Gouraud shading interpolates linearly between nodes (error < 0.01 point)
    n = np.linspace(s0 / to_axis, s1 / to_axis, 201)
    t = np.linspace(t0, t1, 161)
    nn, tt = np.meshgrid(n, t)
    lo, hi = spec.colorbar_range
    # values beyond the colour bar are drawn at its ends (as a datasheet with vmin/vmax would)
    eta = np.ma.masked_where(tt > known.torque_limit_nm(nn), np.clip(known.efficiency_pct(nn, tt), lo, hi))
    cmap = colormap(spec.cmap).with_extremes(bad=(1, 1, 1, 0))
    levels = list(np.arange(lo, hi + 1e-9, spec.band_step_pct))
    if levels[-1] < hi - 1e-9:
        levels.append(hi)
    x = nn * to_axis
    if spec.style == "lines":
        return _draw_lines(ax, x, tt, eta, n * to_axis, known.torque_limit_nm(n), spec)
    if spec.style == "banded":
        mappable = ax.contourf(x, tt, eta, levels=levels, cmap=cmap, vmin=lo, vmax=hi, extend=spec.colorbar_extend)
    else:
        mappable = ax.pcolormesh(x, tt, eta, cmap=cmap, vmin=lo, vmax=hi, shading="gouraud", rasterized=True)
    if spec.contour_lines:
        line_levels = levels[1::2] if len(levels) > 8 else levels
        cs = ax.contour(x, tt, eta, levels=line_levels, colors="k", linewidths=0.8)
        ax.clabel(cs, fmt="%g", fontsize=8, inline=True)
    if spec.limit_line:
        ax.plot(n * to_axis, known.torque_limit_nm(n), color="k", linewidth=1.4)
    if spec.grid:
        ax.grid(True, color="0.55", linestyle="--", linewidth=0.6, alpha=0.8)
    _decorate(ax, spec)
    # proportional: the bar is linear in efficiency even where a band is narrower than the others
    bar = ax.figure.colorbar(mappable, cax=cax, orientation=spec.colorbar_orientation, spacing="proportional")
    bar.set_label("Efficiency (%)")
    return levels


def _draw_lines(ax, x, tt, eta, limit_x, limit_t, spec: MapImageSpec) -> list[float]:
    """Labelled iso-efficiency lines at ``spec.line_levels`` (no fill, no colour bar)."""
    levels = list(spec.line_levels)
    cs = ax.contour(x, tt, eta, levels=levels, colors="k", linewidths=1.0)
    ax.clabel(cs, fmt="%g", fontsize=8, inline=True)
    if spec.limit_line:
        ax.plot(limit_x, limit_t, color="k", linewidth=1.4)
    if spec.grid:
        ax.grid(True, color="0.7", linestyle=":", linewidth=0.6)
    _decorate(ax, spec)
    return levels


def _decorate(ax, spec: MapImageSpec) -> None:
    if spec.open_frame:
        ax.spines["top"].set_visible(False)
        ax.spines["right"].set_visible(False)
    ax.set_xlim(*spec.speed_range)
    ax.set_ylim(*spec.torque_range)
    unit = "rad/s" if spec.speed_unit == "rad_s" else "rpm"
    ax.set_xlabel(f"Speed ({unit})")
    ax.set_ylabel("Torque (Nm)")
    ax.set_title(spec.title)


#: the example pictures shipped in datasets/maps/ (file name -> seed, spec, known map or None for
#: the seeded :func:`known_map`); regenerate with :func:`write_examples`
EXAMPLES = {
    "fea-map-jet-banded.jpg": (0, MapImageSpec(cmap="jet", style="banded", fmt="jpg", jpeg_quality=75), KnownMap()),
    "datasheet-viridis-continuous.png": (42, MapImageSpec(cmap="viridis", width_px=800, height_px=640), None),
    "screenshot-parula-rad-s.jpg": (7, MapImageSpec(cmap="parula", fmt="jpg", width_px=640, height_px=480,
                                                    speed_unit="rad_s", speed_range=(0.0, 80.0),
                                                    colorbar_range=(50.0, 96.0)), None),
}


def write_examples(folder: str | os.PathLike) -> dict[str, MapImageTruth]:
    """Draw the :data:`EXAMPLES` pictures into ``folder`` (same bytes for the same versions of
    matplotlib and OpenCV)."""
    out = {}
    for name, (seed, spec, known) in EXAMPLES.items():
        out[name] = render_map_image(Path(folder) / name, spec, seed=seed, known=known)
    return out
