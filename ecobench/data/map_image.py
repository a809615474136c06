"""Efficiency-map pictures -> (speed, torque, efficiency) samples (SPEC §3, issue 4).

A datasheet figure or an FEA screenshot of a motor efficiency map is read in five steps:

1. **frame**: the axes frame is found as the largest rectangle of long, thin, dark, straight lines
   (morphological opening of the dark-pixel mask with long line kernels);
2. **colour bar**: a tall (or wide) thin filled strip outside the frame; its central column gives
   the palette (colour -> value, linearly between the two ends of the bar);
3. **axes**: pixel -> speed/torque from the ranges at the frame edges or from two reference pixels;
4. **colours**: every pixel inside the frame is compared with the palette in CIE Lab (perceptual
   distances); pixels far from every palette colour are not data (white background and the blank
   region above the torque limit, black contour lines, text), nor are straight grid lines and the
   anti-aliased rim around all of those;
5. **samples**: kept pixels on a regular stride, plus the centre of the highest-efficiency island
   (the thesis takes the paraboloid centre "from image analysis").

Maps drawn only as iso-efficiency lines (no colour bar) are read with ``levels``: the lines cut
the plot into regions, the regions are counted outwards from the innermost one, and each line
pixel gets the level between its two regions (see :func:`_extract_levels`).

Limits: the colour bar must be linear in efficiency between the two values given; palette colours
within matching distance of white or black are dropped (they cannot be told from the background
and the lines), so a map whose colours end in white loses that end; iso-line maps must have
lines that split the plot into regions (ended by the frame or a drawn torque-limit line) and one
efficiency maximum.

Example
-------
>>> from ecobench.data.map_image import ImageOptions, extract_map_samples  # doctest: +SKIP
>>> ext = extract_map_samples("map.png", ImageOptions(speed_range=(0, 800), torque_range=(0, 190),
...                                                   colorbar_range=(40, 96)))  # doctest: +SKIP
>>> ext.samples.head()  # doctest: +SKIP
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pandas as pd
from scipy.ndimage import median_filter
from scipy.spatial import cKDTree

from ecobench.errors import InputError
from ecobench.models.efficiency import RAD_S_PER_RPM

#: smallest picture accepted (width, height in pixels)
MIN_IMAGE_PX = (120, 100)
#: a pixel farther than this from every colour-bar colour (CIE76 Delta E) is not data
REJECT_DELTA_E = 10.0
#: colour-bar entries closer than this to each other belong to one band of a banded bar
BAND_DELTA_E = 3.0
#: pixels this close to a rejected pixel are dropped too (anti-aliasing, JPEG ringing)
RIM_PX = 2
#: default number of samples returned (a regular stride is chosen to stay near it)
MAX_SAMPLES = 5000
SPEED_UNITS = {"rpm": 1.0, "rad_s": 1.0 / RAD_S_PER_RPM}
REASONS = ("background", "dark", "grid", "rim", "other")

Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class ImageOptions:
    """How to read an efficiency-map picture.

    Parameters
    ----------
    speed_range, torque_range
        Axis values at the plot frame's left/right (speed) and bottom/top (torque) edges.
    colorbar_range
        Efficiency (%) at the low and high ends of the colour bar.
    plot_box, colorbar_box
        ``x0, y0, x1, y1`` pixels overriding detection: the frame lines, or the first and last
        coloured pixels of the colour bar (inclusive).
    speed_ref, torque_ref
        ``px1, value1, px2, value2``: two reference pixels per axis (x pixels for speed, y
        pixels for torque), instead of the ranges, for frames that are not the axis range.
    levels
        Efficiency levels (%) of an iso-line map without a colour bar.
    speed_unit
        ``"rpm"`` or ``"rad_s"``: the unit of the speed axis (samples are always in rpm).
    max_samples
        About how many samples to return (regular pixel stride).
    """

    speed_range: tuple[float, float] | None = None
    torque_range: tuple[float, float] | None = None
    colorbar_range: tuple[float, float] | None = None
    plot_box: tuple[int, int, int, int] | None = None
    colorbar_box: tuple[int, int, int, int] | None = None
    speed_ref: tuple[float, float, float, float] | None = None
    torque_ref: tuple[float, float, float, float] | None = None
    levels: list[float] | None = None
    speed_unit: str = "rpm"
    max_samples: int = MAX_SAMPLES


@dataclass(frozen=True)
class AxisMap:
    """Linear pixel <-> value map of one axis: ``value = value1 + (px - px1) * scale``."""

    px1: float
    value1: float
    scale: float

    def value(self, px):
        return self.value1 + (np.asarray(px, dtype=float) - self.px1) * self.scale

    def pixel(self, value):
        return self.px1 + (np.asarray(value, dtype=float) - self.value1) / self.scale


@dataclass
class Palette:
    """Colour-bar colours (Lab) from the low end to the high end, with the value of each."""

    lab: np.ndarray
    values_pct: np.ndarray
    banded: bool
    band_width_pct: float | None


@dataclass
class MapImageExtraction:
    """What was read from an efficiency-map picture.

    Attributes
    ----------
    samples
        Tidy table with columns ``speed_rpm``, ``torque_nm``, ``efficiency_pct``.
    """

    samples: pd.DataFrame
    path: str
    image_bgr: np.ndarray = field(repr=False)
    plot_box: Box
    colorbar_box: Box | None
    detection: dict[str, str]
    speed_axis: AxisMap
    torque_axis: AxisMap
    #: per pixel of the frame interior: -1 kept, else index into REASONS
    pixel_class: np.ndarray = field(repr=False)
    interior: Box
    stride_px: int
    island: dict[str, Any]
    palette: Palette | None = field(default=None, repr=False)
    levels: list[float] | None = None
    warnings: list[str] = field(default_factory=list)

    def pixel_counts(self) -> dict[str, Any]:
        """Pixels of the frame interior kept and rejected (by reason)."""
        cls = self.pixel_class
        by = {name: int(np.count_nonzero(cls == i)) for i, name in enumerate(REASONS)}
        return {"plot": int(cls.size), "kept": int(np.count_nonzero(cls < 0)),
                "rejected": int(np.count_nonzero(cls >= 0)), "rejected_by_reason": by}

    def summary(self) -> dict[str, Any]:
        """JSON-ready description of the extraction."""
        h, w = self.image_bgr.shape[:2]
        eff = self.samples["efficiency_pct"]
        out = {
            "image": self.path,
            "image_size_px": [w, h],
            "plot_box": list(self.plot_box),
            "colorbar_box": None if self.colorbar_box is None else list(self.colorbar_box),
            "detection": dict(self.detection),
            "pixels": self.pixel_counts(),
            "samples": int(len(self.samples)),
            "sample_stride_px": self.stride_px,
            "speed_range_rpm": [float(self.speed_axis.value(self.plot_box[0])), float(self.speed_axis.value(self.plot_box[2]))],
            "torque_range_nm": [float(self.torque_axis.value(self.plot_box[3])), float(self.torque_axis.value(self.plot_box[1]))],
            "efficiency_range_pct": [float(eff.min()), float(eff.max())],
            "island_center": dict(self.island),
            "warnings": list(self.warnings),
        }
        if self.palette is not None:
            out["colorbar"] = {"banded": self.palette.banded, "band_width_pct": self.palette.band_width_pct,
                               "entries": int(len(self.palette.values_pct))}
        if self.levels is not None:
            out["levels_pct"] = list(self.levels)
        return _plain(out)

    def overlay_png(self, eta_model: Callable | None = None) -> bytes:
        """The picture with what was detected drawn over it, as PNG bytes.

        Frame (green), colour bar (magenta), rejected pixels tinted red, the sample points,
        the island centre (cross) and, with ``eta_model(speed_rpm, torque_nm) -> %``, that
        model's contours at the colour-bar levels.
        """
        return _overlay(self, eta_model)


# --------------------------------------------------------------------------------------------
# public entry point


def extract_map_samples(path: str | os.PathLike, options: ImageOptions) -> MapImageExtraction:
    """Read (speed, torque, efficiency) samples from an efficiency-map picture.

    Parameters
    ----------
    path
        PNG or JPEG (anything OpenCV decodes).
    options
        Axis ranges or reference pixels, colour-bar range (or iso-line levels), overrides.

    Returns
    -------
    MapImageExtraction

    Raises
    ------
    InputError
        Not an image, tiny image, invalid ranges, no detectable frame or colour bar (the message
        names ``--plot-box`` / ``--colorbar-box``), greyscale picture with a colour colour-bar,
        too few pixels matching the colour bar.
    """
    name = str(path)
    _check_options(name, options)
    bgr = read_image(path)
    h, w = bgr.shape[:2]
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    lab = bgr_to_lab(bgr)
    detection: dict[str, str] = {}
    if options.plot_box is not None:
        plot_box = _check_box(name, options.plot_box, (w, h), "--plot-box")
        detection["plot_box"] = "override"
    else:
        plot_box = detect_plot_box(gray, lab)
        if plot_box is None:
            raise InputError(f"{name}: no plot frame detected (no rectangle of long dark lines); "
                             "give --plot-box X0 Y0 X1 Y1 (pixels of the frame lines)")
        detection["plot_box"] = "frame-lines"
    speed_axis, torque_axis = _axes(name, options, plot_box)
    interior = _interior(name, plot_box)
    if options.levels is not None:
        return _extract_levels(name, bgr, lab, plot_box, interior, detection, speed_axis, torque_axis, options)
    if options.colorbar_box is not None:
        cbar_box = _check_box(name, options.colorbar_box, (w, h), "--colorbar-box")
        detection["colorbar_box"] = "override"
    else:
        cbar_box = detect_colorbar(lab, plot_box)
        if cbar_box is None:
            raise InputError(f"{name}: no colour bar detected beside the plot; give --colorbar-box X0 Y0 X1 Y1 "
                             "(first and last coloured pixels), or --levels for an iso-line map")
        detection["colorbar_box"] = "strip"
    palette = colorbar_palette(lab, cbar_box, options.colorbar_range)
    spread = float(np.linalg.norm(palette.lab - palette.lab[0], axis=1).max())
    if spread < 15.0:
        raise InputError(f"{name}: the colour bar at {' '.join(map(str, cbar_box))} has no colour gradient "
                         f"(Delta E {spread:.1f}); give --colorbar-box X0 Y0 X1 Y1 of the coloured strip")
    detection["colorbar_orientation"] = _orientation(cbar_box)
    return _extract_colours(name, bgr, lab, plot_box, interior, cbar_box, palette, detection,
                            speed_axis, torque_axis, options)


# --------------------------------------------------------------------------------------------
# reading and validation


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Decode a picture as 8-bit BGR (alpha composited on white, grey expanded, 16-bit scaled)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: file not found")
    raw = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED) if raw.size else None
    if img is None:
        raise InputError(f"{p}: not an image OpenCV can read (expected PNG or JPEG)")
    if img.dtype == np.uint16:
        img = (img / 257.0 + 0.5).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise InputError(f"{p}: unsupported pixel type {img.dtype} (expected 8- or 16-bit PNG/JPEG)")
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        alpha = img[:, :, 3:4].astype(np.float32) / 255.0
        img = (img[:, :, :3] * alpha + 255.0 * (1.0 - alpha) + 0.5).astype(np.uint8)
    h, w = img.shape[:2]
    if w < MIN_IMAGE_PX[0] or h < MIN_IMAGE_PX[1]:
        raise InputError(f"{p}: image is {w}x{h} pixels, too small to read a map from "
                         f"(at least {MIN_IMAGE_PX[0]}x{MIN_IMAGE_PX[1]})")
    return np.ascontiguousarray(img)


def bgr_to_lab(bgr: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (L 0-100) of 8-bit BGR pixels, float32."""
    return cv2.cvtColor(bgr.astype(np.float32) / 255.0, cv2.COLOR_BGR2Lab)


def _range(name: str, value, flag: str, unit: str) -> tuple[float, float] | None:
    if value is None:
        return None
    lo, hi = (float(v) for v in value)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise InputError(f"{name}: {flag} {lo:g} {hi:g}: values must be finite")
    if hi <= lo:
        what = "zero-width" if hi == lo else "reversed"
        raise InputError(f"{name}: {flag} {lo:g} {hi:g} is {what}; give LOW HIGH with LOW < HIGH ({unit})")
    return lo, hi


def _check_options(name: str, opt: ImageOptions) -> None:
    if opt.speed_unit not in SPEED_UNITS:
        raise InputError(f"{name}: speed unit {opt.speed_unit!r} unknown; use one of {', '.join(SPEED_UNITS)}")
    _range(name, opt.speed_range, "--speed-range", opt.speed_unit)
    _range(name, opt.torque_range, "--torque-range", "Nm")
    cb = _range(name, opt.colorbar_range, "--colorbar-range", "%")
    if cb is not None and (cb[0] < 0 or cb[1] > 100):
        raise InputError(f"{name}: --colorbar-range {cb[0]:g} {cb[1]:g} is outside 0-100 (efficiency in percent)")
    if opt.levels is not None:
        lv = [float(v) for v in opt.levels]
        if len(lv) < 2 or any(b <= a for a, b in zip(lv, lv[1:])) or lv[0] < 0 or lv[-1] > 100:
            raise InputError(f"{name}: --levels {','.join(f'{v:g}' for v in lv)}: give at least two increasing "
                             "efficiency levels within 0-100")
    elif cb is None:
        raise InputError(f"{name}: give --colorbar-range LOW HIGH (efficiency % at the colour bar's ends), "
                         "or --levels for an iso-line map")
    for ref, flag in ((opt.speed_ref, "--speed-ref"), (opt.torque_ref, "--torque-ref")):
        if ref is not None:
            px1, v1, px2, v2 = (float(v) for v in ref)
            if px1 == px2 or v1 == v2 or not np.all(np.isfinite([px1, v1, px2, v2])):
                raise InputError(f"{name}: {flag} {px1:g} {v1:g} {px2:g} {v2:g}: the two reference pixels "
                                 "and their values must differ")
    if opt.speed_ref is None and opt.speed_range is None:
        raise InputError(f"{name}: give --speed-range LOW HIGH (at the frame's left/right edges) or --speed-ref PX VALUE PX VALUE")
    if opt.torque_ref is None and opt.torque_range is None:
        raise InputError(f"{name}: give --torque-range LOW HIGH (at the frame's bottom/top edges) or --torque-ref PX VALUE PX VALUE")
    if opt.max_samples < 10:
        raise InputError(f"{name}: max_samples {opt.max_samples} is too small (at least 10)")


def _check_box(name: str, box, size: tuple[int, int], flag: str) -> Box:
    x0, y0, x1, y1 = (int(round(float(v))) for v in box)
    w, h = size
    if not (0 <= x0 < x1 < w and 0 <= y0 < y1 < h):
        raise InputError(f"{name}: {flag} {x0} {y0} {x1} {y1} must satisfy 0 <= X0 < X1 < {w} and 0 <= Y0 < Y1 < {h}")
    if max(x1 - x0, y1 - y0) < 10:
        raise InputError(f"{name}: {flag} {x0} {y0} {x1} {y1} is smaller than 10 pixels")
    return x0, y0, x1, y1


def _axes(name: str, opt: ImageOptions, plot_box: Box) -> tuple[AxisMap, AxisMap]:
    x0, y0, x1, y1 = plot_box
    to_rpm = SPEED_UNITS[opt.speed_unit]
    if opt.speed_ref is not None:
        px1, v1, px2, v2 = (float(v) for v in opt.speed_ref)
    else:
        (v1, v2), px1, px2 = opt.speed_range, x0, x1
    speed = AxisMap(px1, v1 * to_rpm, (v2 - v1) * to_rpm / (px2 - px1))
    if opt.torque_ref is not None:
        py1, t1, py2, t2 = (float(v) for v in opt.torque_ref)
    else:
        (t1, t2), py1, py2 = opt.torque_range, y1, y0
    torque = AxisMap(py1, t1, (t2 - t1) / (py2 - py1))
    if speed.scale <= 0 or torque.scale >= 0:
        raise InputError(f"{name}: the reference pixels make speed decrease to the right or torque decrease "
                         "upwards; check --speed-ref / --torque-ref")
    return speed, torque


def _interior(name: str, plot_box: Box) -> Box:
    x0, y0, x1, y1 = plot_box
    m = 3
    if x1 - x0 < 40 or y1 - y0 < 30:
        raise InputError(f"{name}: the plot frame {x0} {y0} {x1} {y1} is too small to read "
                         "(at least 40x30 pixels); check --plot-box")
    return x0 + m, y0 + m, x1 - m + 1, y1 - m + 1


def _orientation(box: Box) -> str:
    return "vertical" if box[3] - box[1] >= box[2] - box[0] else "horizontal"


# --------------------------------------------------------------------------------------------
# detection


def _line_masks(gray: np.ndarray, lab: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Long thin dark horizontal and vertical lines, and where a pixel differs from both sides."""
    h, w = gray.shape
    dark = (gray < 110).astype(np.uint8)
    # thin: a line pixel has light pixels within 3 px across the line (a filled dark area does not)
    thick_v = cv2.erode(dark, np.ones((7, 1), np.uint8))
    thick_h = cv2.erode(dark, np.ones((1, 7), np.uint8))
    thin_h = dark & (1 - thick_v)
    thin_v = dark & (1 - thick_h)
    # bridge the 1-3 px breaks where a tick mark meets a frame line over dark map colours
    thin_h = cv2.morphologyEx(thin_h, cv2.MORPH_CLOSE, np.ones((1, 5), np.uint8))
    thin_v = cv2.morphologyEx(thin_v, cv2.MORPH_CLOSE, np.ones((5, 1), np.uint8))
    hl = cv2.morphologyEx(thin_h, cv2.MORPH_OPEN, np.ones((1, max(20, w // 8)), np.uint8))
    vl = cv2.morphologyEx(thin_v, cv2.MORPH_OPEN, np.ones((max(20, h // 8), 1), np.uint8))
    # a drawn line differs in colour from what lies on both sides of it (black on white, black on
    # dark blue); the edge of a dark filled area is the colour of the area it bounds
    img = lab if lab is not None else gray[:, :, None].astype(np.float32) * (100.0 / 255.0)
    pv = np.pad(img, ((3, 3), (0, 0), (0, 0)), mode="edge")
    ph = np.pad(img, ((0, 0), (3, 3), (0, 0)), mode="edge")

    def differs(other):
        return np.linalg.norm(other - img, axis=2) > 10.0

    stands_out = (differs(pv[:-6]) & differs(pv[6:])) | (differs(ph[:, :-6]) & differs(ph[:, 6:]))
    return hl, vl, stands_out


def detect_plot_box(gray: np.ndarray, lab: np.ndarray | None = None) -> Box | None:
    """The axes frame: the largest rectangle (or L) of long thin dark lines, or ``None``.

    ``lab`` (the picture in CIE Lab) lets a black frame be told from dark map colours beside it.
    Returns the pixel positions of the frame lines ``(x0, y0, x1, y1)``.
    """
    h, w = gray.shape
    hl, vl, stands_out = _line_masks(gray, lab)
    # joined across small breaks (JPEG, anti-aliased corners) so the four sides make one piece
    joined = cv2.dilate(hl | vl, np.ones((5, 5), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(joined, connectivity=8)
    best, best_area = None, 0
    for k in range(1, n):
        bx, by, bw, bh, _ = stats[k]
        if bw < w / 5 or bh < h / 5 or (bw > 0.97 * w and bh > 0.97 * h) or bw * bh <= best_area:
            continue
        comp = labels[by:by + bh, bx:bx + bw] == k
        rows = (hl[by:by + bh, bx:bx + bw].astype(bool) & comp).sum(axis=1)
        cols = (vl[by:by + bh, bx:bx + bw].astype(bool) & comp).sum(axis=0)
        if rows.max() < 0.6 * bw or cols.max() < 0.6 * bh:
            continue
        # the frame's extent is that of its (undilated) line pixels
        on_line = comp & (hl | vl)[by:by + bh, bx:bx + bw].astype(bool)
        ys, xs = np.nonzero(on_line)
        box = _frame_edges(gray, hl, vl, int(bx + xs.min()), int(by + ys.min()), int(bx + xs.max()), int(by + ys.max()))
        if _frame_stands_out(box, hl, vl, stands_out) < 0.3:
            continue
        best, best_area = box, bw * bh
    return best


def _frame_edges(gray, hl, vl, x0: int, y0: int, x1: int, y1: int) -> Box:
    """Positions of the four frame lines inside the frame's bounding box."""
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    rows = hl[y0:y1 + 1, x0:x1 + 1].astype(bool).sum(axis=1)
    cols = vl[y0:y1 + 1, x0:x1 + 1].astype(bool).sum(axis=0)
    sub = gray[y0:y1 + 1, x0:x1 + 1].astype(np.float32)
    dr, dc = sub.mean(axis=1), sub.mean(axis=0)
    return (x0 + _edge_line(cols, 0.3 * bh, True, dc), y0 + _edge_line(rows, 0.3 * bw, True, dr),
            x0 + _edge_line(cols, 0.3 * bh, False, dc), y0 + _edge_line(rows, 0.3 * bw, False, dr))


def _frame_stands_out(box: Box, hl, vl, stands_out) -> float:
    """Share of the frame lines' pixels that differ from both sides (0 for the edges of a filled
    dark area, which look like lines from outside only)."""
    x0, y0, x1, y1 = box
    h, w = stands_out.shape
    # a line 2-3 px thick over a dark area is found at its middle row: look one pixel either side
    near = cv2.dilate(stands_out.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    sides = [near[y, x0:x1 + 1][hl[y, x0:x1 + 1] > 0] for y in (y0, y1) if 0 <= y < h]
    sides += [near[y0:y1 + 1, x][vl[y0:y1 + 1, x] > 0] for x in (x0, x1) if 0 <= x < w]
    pixels = np.concatenate(sides)
    return float(pixels.mean()) if pixels.size else 0.0


def _edge_line(coverage: np.ndarray, needed: float, first: bool, darkness: np.ndarray | None = None,
               window: int = 16) -> int:
    """Centre of the frame line nearest one end of its bounding box (rows or columns).

    The bounding box may reach past the frame line where a tick mark continues a side of the
    frame, so the line is looked for within ``window`` pixels of the end. Over a dark map the
    rows next to the line look like line too; ``darkness`` (mean grey per row) picks the line.
    """
    n = len(coverage)
    span = np.arange(min(window, n)) if first else np.arange(n - 1, max(n - 1 - window, -1), -1)
    hits = [i for i in span if coverage[i] >= needed]
    if not hits:  # missing side (an L-shaped frame): the bounding box edge is the best guess
        return 0 if first else n - 1
    group = [hits[0]]
    for i in hits[1:]:
        if abs(i - group[-1]) != 1:
            break
        group.append(i)
    if darkness is not None:
        g = darkness[group]
        group = [i for i, v in zip(group, g) if v <= g.min() + 8.0]
    return int(round(float(np.mean(group))))


def detect_colorbar(lab: np.ndarray, plot_box: Box) -> Box | None:
    """The colour bar: a tall (or wide) thin filled strip outside the frame, or ``None``.

    Returns the first and last coloured pixels ``(x0, y0, x1, y1)`` (inclusive), without the
    bar's outline.
    """
    h, w = lab.shape[:2]
    L, chroma = lab[:, :, 0], np.hypot(lab[:, :, 1], lab[:, :, 2])
    content = ((L < 94) | (chroma > 12)).astype(np.uint8)
    x0, y0, x1, y1 = plot_box
    m = 6
    content[max(0, y0 - m):y1 + m + 1, max(0, x0 - m):x1 + m + 1] = 0
    content = cv2.morphologyEx(content, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(content, connectivity=4)
    pw, ph = x1 - x0, y1 - y0
    best, best_area = None, 0
    for k in range(1, n):
        bx, by, bw, bh, area = stats[k]
        vertical = bh >= 3 * bw and bh >= 0.3 * ph and bw >= 4
        horizontal = bw >= 3 * bh and bw >= 0.3 * pw and bh >= 4
        if (vertical or horizontal) and area >= 0.8 * bw * bh and area > best_area:
            best, best_area = k, area
    if best is None:
        return None
    box = _trim_pointed_ends(labels == best, stats[best])
    box = _trim_outline(L, chroma, box)
    return None if box is None else _extend_to_outline(L, chroma, box)


def _trim_pointed_ends(mask: np.ndarray, stat) -> Box:
    """The strip without the triangular ends of an ``extend`` colour bar (rows or columns that
    the strip does not fill across)."""
    bx, by, bw, bh = (int(v) for v in stat[:4])
    sub = mask[by:by + bh, bx:bx + bw]
    vertical = bh >= bw
    fill = sub.mean(axis=1) if vertical else sub.mean(axis=0)
    full = np.flatnonzero(fill >= 0.9 * np.median(fill))  # tick marks widen some rows: not max
    lo, hi = (int(full[0]), int(full[-1])) if full.size else (0, len(fill) - 1)
    if vertical:
        return bx, by + lo, bx + bw - 1, by + hi
    return bx + lo, by, bx + hi, by + bh - 1  # plain ints (from int(v) above)


def _extend_to_outline(L: np.ndarray, chroma: np.ndarray, box: Box) -> Box:
    """Grow the strip along its length over near-white bar colours up to the bar's dark outline.

    A colour map that ends in white (``hot``, ``Greys``) looks like background there; when an
    outline closes the bar within a quarter of its length, the bar reaches that outline.
    """
    x0, y0, x1, y1 = box
    h, w = L.shape
    vertical = y1 - y0 >= x1 - x0
    length = (y1 - y0) if vertical else (x1 - x0)
    dark = (L < 35) & (chroma < 12)
    ends = []
    for step in (-1, 1):
        pos = (y0 if step < 0 else y1) if vertical else (x0 if step < 0 else x1)
        found = pos
        for d in range(1, max(2, length // 4)):
            q = pos + step * d
            if not (0 <= q < (h if vertical else w)):
                break
            line = dark[q, x0:x1 + 1] if vertical else dark[y0:y1 + 1, q]
            if line.mean() > 0.8:
                found = q - step
                break
            light = (L[q, x0:x1 + 1] if vertical else L[y0:y1 + 1, q]).mean()
            if light < 85:  # neither near-white bar colour nor outline: not this bar
                break
        ends.append(found)
    if vertical:
        return x0, ends[0], x1, ends[1]
    return ends[0], y0, ends[1], y1


def _trim_outline(L: np.ndarray, chroma: np.ndarray, box: Box) -> Box | None:
    """Drop the black outline rows/columns at the edges of a detected colour-bar strip."""
    x0, y0, x1, y1 = box
    black = (L < 20) & (chroma < 10)
    for _ in range(4):
        sub = black[y0:y1 + 1, x0:x1 + 1]
        moved = False
        if sub[:, 0].mean() > 0.6:
            x0, moved = x0 + 1, True
        if sub[:, -1].mean() > 0.6:
            x1, moved = x1 - 1, True
        if sub[0, :].mean() > 0.6:
            y0, moved = y0 + 1, True
        if sub[-1, :].mean() > 0.6:
            y1, moved = y1 - 1, True
        if not moved or x1 - x0 < 2 or y1 - y0 < 2:
            break
    return (x0, y0, x1, y1) if x1 - x0 >= 2 and y1 - y0 >= 2 else None


# --------------------------------------------------------------------------------------------
# colour bar -> palette


def colorbar_palette(lab: np.ndarray, box: Box, value_range: tuple[float, float]) -> Palette:
    """Colours of the colour bar from its low to its high end, with their values.

    The bar's central part is median-filtered across and along its length (JPEG noise, thin
    edge lines). Each entry's value is the middle of the run of near-identical colours around it:
    the band centre on a banded bar, the entry's own value on a continuous one.
    """
    x0, y0, x1, y1 = box
    strip = lab[y0:y1 + 1, x0:x1 + 1]
    if _orientation(box) == "vertical":
        c = strip.shape[1]
        prof = np.median(strip[:, c // 5: max(c // 5 + 1, c - c // 5)], axis=1)[::-1]  # bottom (low) first
    else:
        r = strip.shape[0]
        prof = np.median(strip[r // 5: max(r // 5 + 1, r - r // 5)], axis=0)
    prof = median_filter(prof, size=(5, 1), mode="nearest")
    n = len(prof)
    lo, hi = value_range
    pos = lo + (np.arange(n) + 0.5) / n * (hi - lo)
    values = np.empty(n)
    for i in range(n):
        near = np.linalg.norm(prof - prof[i], axis=1) < BAND_DELTA_E
        left = i - (np.flatnonzero(~near[:i][::-1])[:1].tolist() or [i])[0]
        right = i + (np.flatnonzero(~near[i + 1:])[:1].tolist() or [n - 1 - i])[0]
        values[i] = 0.5 * (pos[left] + pos[right])
    # banded: long runs of entries share one value (a continuous bar's values change every pixel
    # or every few pixels where the bar is quantised)
    edges = np.flatnonzero(np.diff(values) != 0) + 1
    runs = np.diff(np.concatenate([[0], edges, [n]]))
    long_runs = runs[runs >= max(6, n // 40)]
    banded = bool(long_runs.sum() > 0.6 * n)
    band_width = float(np.median(long_runs) * (hi - lo) / n) if banded else None
    keep = _palette_keep(prof)
    return Palette(prof[keep].astype(np.float32), values[keep], banded, band_width)


def _palette_keep(prof: np.ndarray) -> np.ndarray:
    """Entries that are bar colours: not the outline or background caught at the bar's ends, and
    never (near) white or black: those are the background and the lines, whatever the bar says."""
    n = len(prof)
    # within matching distance of white or black, a bar colour would take in the background or
    # the lines (colour maps ending in white, like hot, lose their palest end)
    white = np.linalg.norm(prof - np.array([100.0, 0.0, 0.0]), axis=1)
    black = np.linalg.norm(prof, axis=1)
    keep = (white > REJECT_DELTA_E + 2) & (black > REJECT_DELTA_E + 2)
    for ends, inward in ((range(min(3, n)), 4), (range(n - 1, max(n - 4, -1), -1), -4)):
        for j in ends:
            ref = min(max(j + inward, 0), n - 1)
            if np.linalg.norm(prof[j] - prof[ref]) > 10.0:
                keep[j] = False
            else:
                break
    if keep.sum() < 2:
        keep[:] = True
    return keep


# --------------------------------------------------------------------------------------------
# pixel classification


def _nearest(bgr_region: np.ndarray, palette: Palette) -> tuple[np.ndarray, np.ndarray]:
    """Distance (Delta E) to, and index of, the nearest palette colour for every pixel.

    Done once per distinct colour (a flat-coloured map has few), with a KD-tree on the palette.
    """
    flat = bgr_region.reshape(-1, 3).astype(np.int32)
    codes = (flat[:, 0] << 16) | (flat[:, 1] << 8) | flat[:, 2]
    uniq, inverse = np.unique(codes, return_inverse=True)
    colours = np.stack([(uniq >> 16) & 255, (uniq >> 8) & 255, uniq & 255], axis=1).astype(np.uint8)
    lab_u = bgr_to_lab(colours[None, :, :])[0]
    dist, idx = cKDTree(palette.lab).query(lab_u, k=1)
    shape = bgr_region.shape[:2]
    return dist[inverse].reshape(shape), idx[inverse].reshape(shape)


def _grid_mask(lab: np.ndarray) -> np.ndarray:
    """Pixels on straight horizontal or vertical lines that cross much of the plot (grid lines)."""
    mask = np.zeros(lab.shape[:2], dtype=bool)
    for axis in (0, 1):
        a = np.moveaxis(lab, axis, 0)
        d = np.zeros(a.shape[:2], dtype=np.float32)
        # second difference across the line: large on a 1-3 px line, small on smooth colour
        d[2:-2] = np.linalg.norm(a[2:-2] - 0.5 * (a[:-4] + a[4:]), axis=2)
        hot = d > 6.0
        lines = hot.mean(axis=1) > 0.25
        lines = lines | np.roll(lines, 1) | np.roll(lines, -1)
        m = lines[:, None] & (d > 3.0)
        mask |= m if axis == 0 else m.T
    return mask


def _classify(bgr_in: np.ndarray, lab_in: np.ndarray, dist: np.ndarray, tol: float) -> np.ndarray:
    """-1 for kept pixels, else the index of the rejection reason in :data:`REASONS`."""
    L, chroma = lab_in[:, :, 0], np.hypot(lab_in[:, :, 1], lab_in[:, :, 2])
    far = dist > tol
    cls = np.full(dist.shape, -1, dtype=np.int8)
    cls[far] = REASONS.index("other")
    cls[far & (L > 90) & (chroma < 8)] = REASONS.index("background")
    cls[far & (L < 45) & (chroma < 15)] = REASONS.index("dark")
    grid = _grid_mask(lab_in) & ~far
    cls[grid] = REASONS.index("grid")
    bad = (cls >= 0).astype(np.uint8)
    k = 2 * RIM_PX + 1
    rim = (cv2.dilate(bad, np.ones((k, k), np.uint8)) > 0) & (cls < 0)
    cls[rim] = REASONS.index("rim")
    return cls


def _extract_colours(name, bgr, lab, plot_box, interior, cbar_box, palette, detection,
                     speed_axis, torque_axis, options) -> MapImageExtraction:
    ix0, iy0, ix1, iy1 = interior
    bgr_in, lab_in = bgr[iy0:iy1, ix0:ix1], lab[iy0:iy1, ix0:ix1]
    _refuse_grey_plot(name, lab_in, palette)
    dist, idx = _nearest(bgr_in, palette)
    cls = _classify(bgr_in, lab_in, dist, REJECT_DELTA_E)
    value = np.where(cls < 0, palette.values_pct[idx], np.nan)
    kept = int(np.count_nonzero(cls < 0))
    if kept < max(200, 0.03 * cls.size):
        raise InputError(f"{name}: only {kept} of {cls.size} plot pixels match a colour-bar colour; "
                         "check the colour bar (give --colorbar-box X0 Y0 X1 Y1) and the plot frame (--plot-box)")
    samples, stride = _sample(value, interior, speed_axis, torque_axis, options.max_samples)
    warnings = _clip_warnings(samples, options.colorbar_range, palette)
    island = _island(value, cls == REASONS.index("background"), interior, speed_axis, torque_axis, palette)
    if island.get("touches_edge"):
        warnings.append("the highest-efficiency island touches the frame or a blank region: its centre is biased")
    return MapImageExtraction(samples, name, bgr, plot_box, cbar_box, detection, speed_axis, torque_axis, cls,
                              interior, stride, island, palette=palette, warnings=warnings)


def _refuse_grey_plot(name: str, lab_in: np.ndarray, palette: Palette) -> None:
    """Refuse pictures whose colours cannot be matched: a colour bar in colour over a grey plot,
    or a grey bar whose lightness goes up and down (a colour map printed in grey)."""
    pal_chroma = np.hypot(palette.lab[:, 1], palette.lab[:, 2])
    if np.median(pal_chroma) < 5:
        d = np.diff(median_filter(palette.lab[:, 0], size=9, mode="nearest"))
        if min(d[d > 0].sum(), -d[d < 0].sum()) > 8.0:
            raise InputError(f"{name}: the colour bar is grey and its lightness goes up and down (a colour map "
                             "printed in grey): one grey stands for two efficiencies; use the colour picture")
        return
    if np.median(pal_chroma) < 15:
        return
    L, chroma = lab_in[:, :, 0], np.hypot(lab_in[:, :, 1], lab_in[:, :, 2])
    content = (L > 10) & (L < 92)
    if np.count_nonzero(content) > 0.05 * content.size and np.percentile(chroma[content], 95) < 6:
        raise InputError(f"{name}: the plot is greyscale but the colour bar is in colour: colours cannot be "
                         "matched; use the original colour picture")


def _sample(value: np.ndarray, interior: Box, speed_axis: AxisMap, torque_axis: AxisMap,
            max_samples: int) -> tuple[pd.DataFrame, int]:
    """Kept pixels on a regular stride (about ``max_samples`` of them)."""
    ok = np.isfinite(value)
    stride = max(1, int(np.sqrt(np.count_nonzero(ok) / max_samples)))
    off = stride // 2
    sub = value[off::stride, off::stride]
    rows, cols = np.nonzero(np.isfinite(sub))
    py = interior[1] + off + rows * stride
    px = interior[0] + off + cols * stride
    frame = pd.DataFrame({
        "speed_rpm": speed_axis.value(px),
        "torque_nm": torque_axis.value(py),
        "efficiency_pct": sub[rows, cols].astype(float),
    })
    frame = frame.sort_values(["speed_rpm", "torque_nm"], kind="stable").reset_index(drop=True)
    return frame, stride


def _clip_warnings(samples: pd.DataFrame, cb_range, palette: Palette) -> list[str]:
    if palette.banded or cb_range is None:
        return []
    lo, hi = cb_range
    tol = 0.005 * (hi - lo)
    eff = samples["efficiency_pct"]
    out = []
    for frac, end, val in ((np.mean(eff <= palette.values_pct[0] + tol), "low", lo),
                           (np.mean(eff >= palette.values_pct[-1] - tol), "high", hi)):
        if frac > 0.05:
            out.append(f"{100 * frac:.0f}% of the samples sit at the colour bar's {end} end ({val:g} %): "
                       "the map may be clipped there")
    return out


# --------------------------------------------------------------------------------------------
# the highest-efficiency island (the thesis's centroid)


def _island(value: np.ndarray, blank: np.ndarray, interior: Box, speed_axis: AxisMap, torque_axis: AxisMap,
            palette: Palette | None, band: float | None = None) -> dict[str, Any]:
    """Centroid of the largest connected region of the highest efficiencies in the picture.

    ``blank`` marks background pixels: an island bordering them (or the frame) is cut off by
    the torque limit or the axis range, and its centroid is not the map's centre.
    """
    ok = np.isfinite(value)
    # isolated wrong pixels (JPEG ringing beside dark lines matched to a dark palette end) must
    # not make the top: a 5x5 median keeps regions and drops specks and thin streaks
    low = float(np.nanmin(value))
    smooth = cv2.medianBlur(np.where(ok, value, low).astype(np.float32), 5)
    top = float(np.percentile(smooth[ok], 99.5))
    if palette is not None and palette.banded:
        thr = top - 0.5 * palette.band_width_pct
    elif band is not None:
        thr = top - 0.5 * band
    else:
        span = float(palette.values_pct[-1] - palette.values_pct[0]) if palette is not None else 10.0
        thr = top - 0.03 * span
    above = (ok & (value >= thr)).astype(np.uint8)
    # bridge the contour lines, grid lines and labels that cut the island into pieces: close the
    # mask, but only across rejected pixels (never into known pixels below the threshold)
    closed = cv2.morphologyEx(above, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15)))
    mask = (above.astype(bool) | (closed.astype(bool) & ~ok)).astype(np.uint8)
    n, labels, stats, cent = cv2.connectedComponentsWithStats(mask, connectivity=8)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    cx, cy = cent[k]
    comp = labels == k
    vals = value[comp & ok]
    grown = cv2.dilate(comp.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    bx, by, bw, bh = stats[k, :4]
    h, w = value.shape
    at_frame = bx <= 1 or by <= 1 or bx + bw >= w - 1 or by + bh >= h - 1
    ring = grown & ~comp
    touches_blank = bool(np.mean(blank[ring]) > 0.2) if np.any(ring) else False
    px, py = interior[0] + cx, interior[1] + cy
    return {
        "speed_rpm": float(speed_axis.value(px)),
        "torque_nm": float(torque_axis.value(py)),
        "efficiency_pct": float(np.median(vals)) if vals.size else top,
        "threshold_pct": thr,
        "area_px": int(stats[k, cv2.CC_STAT_AREA]),
        "pixel": [float(px), float(py)],
        "method": "centroid of the largest region at or above threshold_pct",
        "touches_edge": bool(at_frame or touches_blank),
    }


# --------------------------------------------------------------------------------------------
# iso-line maps (no colour bar): the regions between the lines, ordered from the innermost one

#: half-width (px) by which lines are thickened to close the gaps left for inline labels
LABEL_GAP_PX = 4


def _extract_levels(name, bgr, lab, plot_box, interior, detection, speed_axis, torque_axis,
                    options) -> MapImageExtraction:
    """Samples on the iso-efficiency lines of a map drawn without colours.

    The lines (dark pixels) cut the plot into regions; thickened by :data:`LABEL_GAP_PX` they
    also close the gaps left for the labels. The innermost region (enclosed, bordering one other
    region) holds the highest efficiencies; each region's depth from it (crossing one line per
    step) says between which levels it lies, and a line pixel between depths d and d+1 has level
    ``levels[-1 - d]``. The blank region above the torque limit (the one holding the frame's
    top-right corner, bordering many regions) is left out. This assumes one efficiency maximum.
    """
    levels = sorted(float(v) for v in options.levels)
    ix0, iy0, ix1, iy1 = interior
    lab_in = lab[iy0:iy1, ix0:ix1]
    L, chroma = lab_in[:, :, 0], np.hypot(lab_in[:, :, 1], lab_in[:, :, 2])
    # light dotted grid lines stay out by lightness; dark grid lines would join the regions
    line = (L < 70) | ((chroma > 30) & (L < 85))
    k = 2 * LABEL_GAP_PX + 1
    barrier = cv2.dilate(line.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~barrier).astype(np.uint8), connectivity=4)
    h, w = line.shape
    big = np.zeros(n, dtype=bool)
    # small regions are label interiors and slivers between a label and its line
    big[1:] = stats[1:, cv2.CC_STAT_AREA] >= max(100, 0.002 * h * w)
    labels = np.where(big[labels], labels, 0)
    pairs = _adjacent_regions(labels, LABEL_GAP_PX + 3)
    blank = _blank_region(labels, pairs)
    if blank:
        pairs = {p: c for p, c in pairs.items() if blank not in p}
    island_label, depth = _region_depths(labels, pairs, blank, line, levels)
    max_depth = max(depth.values()) if depth else 0
    if island_label is None or max_depth not in (len(levels) - 1, len(levels)):
        raise InputError(f"{name}: found {max_depth + 1 if depth else 0} nested iso-efficiency lines for "
                         f"{len(levels)} --levels; check --levels (every drawn line, low to high) and --plot-box "
                         "(the lines must split the plot into regions, ended by the frame or a drawn torque-limit line)")
    value = _line_values(labels, depth, line, levels)
    cls = np.where(np.isfinite(value), -1, REASONS.index("background")).astype(np.int8)
    cls[line & ~np.isfinite(value)] = REASONS.index("dark")
    if np.count_nonzero(cls < 0) < 50:
        raise InputError(f"{name}: no iso-efficiency line could be given a level; check --levels and --plot-box")
    samples, stride = _sample(value, interior, speed_axis, torque_axis, options.max_samples)
    island = _region_island(labels == island_label, labels == blank if blank else np.zeros_like(line),
                            interior, speed_axis, torque_axis, levels[-1])
    detection = dict(detection, colorbar_box="none (iso-line levels)")
    warnings = [] if max_depth == len(levels) else [
        "no region below the lowest level was found: the lowest line may be missing or cut by the frame"]
    return MapImageExtraction(samples, name, bgr, plot_box, None, detection, speed_axis, torque_axis, cls,
                              interior, stride, island, levels=levels, warnings=warnings)


def _adjacent_regions(labels: np.ndarray, radius: int) -> dict[tuple[int, int], int]:
    """Pairs of regions separated by one line, with how many pixels see both."""
    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    big = np.int32(2 ** 30)
    lab32 = labels.astype(np.int32)
    hi = cv2.dilate(lab32.astype(np.float32), k)
    lo = cv2.erode(np.where(lab32 > 0, lab32, big).astype(np.float32), k)
    both = (labels == 0) & (lo < big) & (hi > lo)
    a, b = lo[both].astype(np.int64), hi[both].astype(np.int64)
    codes, counts = np.unique(a * (1 << 31) + b, return_counts=True)
    return {(int(c >> 31), int(c & ((1 << 31) - 1))): int(m) for c, m in zip(codes, counts) if m >= 15}


def _blank_region(labels: np.ndarray, pairs: dict) -> int:
    """The infeasible region: holds the frame's top-right corner and borders two or more regions
    (a corner region bordering one region is the outermost band of a map that fills the frame)."""
    h, w = labels.shape
    corner = labels[: max(3, h // 20), w - max(3, w // 20):]
    found = corner[corner > 0]
    if found.size == 0:
        return 0
    cand = int(np.bincount(found).argmax())
    degree = sum(1 for p in pairs if cand in p)
    return cand if degree >= 2 else 0


def _region_depths(labels, pairs, blank, line, levels) -> tuple[int | None, dict[int, int]]:
    """The innermost region and each region's number of line crossings from it.

    Any region could be the innermost one: it must give between ``len(levels) - 1`` and
    ``len(levels)`` crossings to the farthest region. Of those that do, the one whose levelled
    lines a quadratic surface in speed and torque fits best is taken (a wrong choice gives the
    lines levels that rise and fall across the map).
    """
    neighbours: dict[int, set[int]] = {}
    for a, b in pairs:
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    best, best_rms = (None, {}), np.inf
    for r in sorted(neighbours):
        if r == blank:
            continue
        depth = _bfs(neighbours, r)
        if max(depth.values()) not in (len(levels) - 1, len(levels)):
            continue
        rms = _quadratic_rms(_line_values(labels, depth, line, levels))
        if rms < best_rms:
            best, best_rms = (r, depth), rms
    return best


def _quadratic_rms(value: np.ndarray) -> float:
    """RMS residual of ``value ~ 1 + x + x^2 + y + y^2`` over the levelled pixels (every 3rd)."""
    ys, xs = np.nonzero(np.isfinite(value))
    ys, xs = ys[::3], xs[::3]
    if xs.size < 20:
        return np.inf
    x, y = xs / max(xs.max(), 1), ys / max(ys.max(), 1)
    design = np.stack([np.ones_like(x), x, x * x, y, y * y], axis=1)
    v = value[ys, xs]
    coef, *_ = np.linalg.lstsq(design, v, rcond=None)
    return float(np.sqrt(np.mean((v - design @ coef) ** 2)))


def _bfs(neighbours: dict[int, set[int]], start: int) -> dict[int, int]:
    depth = {start: 0}
    frontier = [start]
    while frontier:
        nxt = []
        for q in frontier:
            for p in neighbours.get(q, ()):
                if p not in depth:
                    depth[p] = depth[q] + 1
                    nxt.append(p)
        frontier = nxt
    return depth


def _line_values(labels, depth, line, levels) -> np.ndarray:
    """Level of each line pixel that lies between regions of depths d and d + 1."""
    table = np.full(labels.max() + 1, -1.0, dtype=np.float32)
    for r, d in depth.items():
        table[r] = d
    dimg = table[labels]
    k = np.ones((2 * LABEL_GAP_PX + 5, 2 * LABEL_GAP_PX + 5), np.uint8)
    dmax = cv2.dilate(dimg, k)
    dmin = cv2.erode(np.where(dimg >= 0, dimg, 1e6).astype(np.float32), k)
    ok = line & (dmin < 1e6) & (dmax == dmin + 1)
    value = np.full(labels.shape, np.nan)
    idx = len(levels) - 1 - dmin[ok].astype(int)
    good = idx >= 0
    rows, cols = np.nonzero(ok)
    value[rows[good], cols[good]] = np.asarray(levels)[idx[good]]
    return value


def _region_island(mask: np.ndarray, blank: np.ndarray, interior: Box, speed_axis: AxisMap,
                   torque_axis: AxisMap, level: float) -> dict[str, Any]:
    ys, xs = np.nonzero(mask)
    px, py = interior[0] + xs.mean(), interior[1] + ys.mean()
    return {
        "speed_rpm": float(speed_axis.value(px)),
        "torque_nm": float(torque_axis.value(py)),
        "efficiency_pct": float(level),
        "threshold_pct": float(level),
        "area_px": int(xs.size),
        "pixel": [float(px), float(py)],
        "method": "centroid of the region inside the innermost (highest-level) iso-line",
        "touches_edge": False,
    }


# --------------------------------------------------------------------------------------------
# overlay


def _overlay(ext: MapImageExtraction, eta_model: Callable | None) -> bytes:
    img = ext.image_bgr.copy()
    ix0, iy0, ix1, iy1 = ext.interior
    region = img[iy0:iy1, ix0:ix1].astype(np.float32)
    red = np.array([40, 40, 230], np.float32)
    # blank background lightly, everything else that was rejected strongly
    for mask, share in ((ext.pixel_class == REASONS.index("background"), 0.15),
                        ((ext.pixel_class >= 0) & (ext.pixel_class != REASONS.index("background")), 0.6)):
        region[mask] = (1 - share) * region[mask] + share * red
    if ext.levels is not None:  # iso-line map: the few kept pixels are the lines, show them
        region[ext.pixel_class < 0] = (0, 170, 0)
    img[iy0:iy1, ix0:ix1] = region.astype(np.uint8)
    x0, y0, x1, y1 = ext.plot_box
    cv2.rectangle(img, (x0, y0), (x1, y1), (40, 200, 40), 2)
    if ext.colorbar_box is not None:
        cx0, cy0, cx1, cy1 = ext.colorbar_box
        cv2.rectangle(img, (cx0 - 2, cy0 - 2), (cx1 + 2, cy1 + 2), (200, 40, 200), 2)
    px = ext.speed_axis.pixel(ext.samples["speed_rpm"].to_numpy())
    py = ext.torque_axis.pixel(ext.samples["torque_nm"].to_numpy())
    img[np.clip(np.round(py).astype(int), 0, img.shape[0] - 1), np.clip(np.round(px).astype(int), 0, img.shape[1] - 1)] = (255, 255, 255)
    if eta_model is not None:
        # the model's contours only over the map, not over the blank infeasible region
        layer = img.copy()
        _draw_model(layer, ext, eta_model)
        on_map = np.zeros(img.shape[:2], dtype=bool)
        on_map[iy0:iy1, ix0:ix1] = ext.pixel_class != REASONS.index("background")
        if ext.levels is not None:
            on_map[iy0:iy1, ix0:ix1] = True
        img[on_map] = layer[on_map]
    cx, cy = (int(round(v)) for v in ext.island["pixel"])
    cv2.drawMarker(img, (cx, cy), (255, 255, 255), cv2.MARKER_CROSS, 22, 4)
    cv2.drawMarker(img, (cx, cy), (0, 0, 0), cv2.MARKER_CROSS, 20, 2)
    counts = ext.pixel_counts()
    text = (f"kept {counts['kept']} px, rejected {counts['rejected']} px (red); {len(ext.samples)} samples (white dots); "
            f"+ island centre" + ("; blue: model contours" if eta_model is not None else ""))
    cv2.putText(img, text, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise InputError(f"{ext.path}: could not encode the overlay as PNG")
    return png.tobytes()


def _draw_model(img: np.ndarray, ext: MapImageExtraction, eta_model: Callable) -> None:
    ix0, iy0, ix1, iy1 = ext.interior
    cols = np.arange(ix0, ix1)
    rows = np.arange(iy0, iy1)
    speed, torque = np.meshgrid(ext.speed_axis.value(cols), ext.torque_axis.value(rows))
    eta = np.asarray(eta_model(speed, torque), dtype=float)
    if ext.levels is not None:
        levels = ext.levels
    else:
        lo, hi = float(ext.palette.values_pct[0]), float(ext.palette.values_pct[-1])
        step = _nice_step((hi - lo) / 8)
        levels = list(np.arange(np.ceil(lo / step) * step, hi + 1e-9, step))
    for level in levels:
        mask = (eta >= level).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE, offset=(ix0, iy0))
        if ext.levels is None:
            cv2.drawContours(img, contours, -1, (255, 255, 255), 3, cv2.LINE_AA)
        cv2.drawContours(img, contours, -1, (120, 30, 30), 1, cv2.LINE_AA)
        for c in contours:
            if len(c) > 20:
                x, y = c[len(c) // 4][0]
                cv2.putText(img, f"{level:g}", (int(x) + 3, int(y) - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (120, 30, 30), 1, cv2.LINE_AA)
                break


def _nice_step(raw: float) -> float:
    mag = 10 ** np.floor(np.log10(max(raw, 1e-9)))
    for m in (1, 2, 2.5, 5, 10):
        if raw <= m * mag:
            return float(m * mag)
    return float(10 * mag)


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
