"""Efficiency-map pictures -> (speed, torque, efficiency) samples that check themselves.

The thesis takes the paraboloid ``eta = B0 - B1 (n - n_c)^2 - B2 (T - T_c)^2`` from a picture of
the motor's efficiency map (thesis §4.2, §5.2.4). A datasheet figure or an FEA screenshot is read
in these steps (``docs/method.md``, "Efficiency-map pictures"):

1. **size**: width and height come from the file's header (PNG ``IHDR``, JPEG ``SOF``) and a
   picture above ``max_pixels`` is refused before anything is decoded; pictures above
   :data:`WORK_PIXELS` are read at a reduced (area-averaged) resolution;
2. **frame**: the axes frame is the largest rectangle of long, thin, dark, straight lines;
3. **colour bar**: a tall (or wide) thin filled strip outside the frame; its central column gives
   the palette. A continuous bar is linear between the two values of ``colorbar_range``. A banded
   bar (``contourf``) is a run of flat bands, each mapped to the midpoint of its value interval:
   the intervals are the band edges of ``colorbar_levels`` when given, else equal slices of the
   range (with a warning: matplotlib draws every band the same height whatever its value span);
4. **axes**: pixel -> speed/torque from the ranges at the frame edges or two reference pixels;
5. **colours**: every pixel inside the frame is matched to the palette in CIE Lab. Pixels far
   from every palette colour are not data (background and the blank region above the torque
   limit, black lines, text), nor are grid lines: thin straight lines that differ from the data
   on *both* sides (a uniform strip of a bar colour, however long, is data). Pixels at the end
   colours of a continuous bar, or in the colours of a bar's extension triangles, are
   **censored**: their value is at or beyond that end of the bar;
6. **samples**: kept pixels on a regular stride, with a ``censored`` column (-1: at or below the
   value given, +1: at or above it, 0: the value itself), and the centre of the
   highest-efficiency island (the thesis takes the paraboloid centre "from image analysis");
7. **checks**: :attr:`MapImageExtraction.checks` (usable share of the plot, colour match,
   censored share, island centre, band spacing) and, once a surface is fitted,
   :meth:`MapImageExtraction.check_fit`: the surface rendered back through the picture's own
   colour bar and compared pixel by pixel with the picture (the round trip).

Maps drawn as iso-efficiency lines (no colour bar) are read with ``levels``: the lines cut the
plot into regions, counted outwards from the innermost one (see :func:`_extract_levels`); with
``line_colour`` only lines of that colour count (iso-power lines of another colour and the grid
are ignored). Levels whose lines end at the frame are reported as open, and so is an island
inside an open level.

Limits: palette colours within matching distance of white or black are dropped (they cannot be
told from the background and the lines); a banded bar's bands must be told apart (Delta E above
:data:`BAND_DELTA_E`); iso-line maps need lines that split the plot into regions (ended by the
frame or a drawn torque-limit line) and one efficiency maximum.

Example
-------
>>> from ecobench.data.map_image import ImageOptions, extract_map_samples  # doctest: +SKIP
>>> ext = extract_map_samples("map.png", ImageOptions(speed_range=(0, 800), torque_range=(0, 190),
...                                                   colorbar_range=(40, 96)))  # doctest: +SKIP
>>> ext.samples.head(), [c.name for c in ext.checks]  # doctest: +SKIP
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pandas as pd
from scipy.ndimage import binary_fill_holes, median_filter
from scipy.spatial import cKDTree

from ecobench.checks import Check, at_least, at_most, holds
from ecobench.errors import InputError
from ecobench.models.efficiency import RAD_S_PER_RPM

#: smallest picture accepted (width, height in pixels)
MIN_IMAGE_PX = (120, 100)
#: largest picture decoded, in pixels (``max_pixels`` overrides): a 300 dpi A4 page is 8.7
#: megapixels, so 40 leaves room for any honest figure while a decompression bomb (a 30000 x
#: 30000 PNG of 170 kB is 900 megapixels) is refused from its header, before decoding
MAX_PIXELS = 40_000_000
#: pictures above this many pixels are read at a reduced, area-averaged resolution (about 2300 x
#: 1700): the reading holds a few float copies of the picture, which stays near 0.5 GB here
WORK_PIXELS = 4_000_000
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

# limits of the self-checks (docs/method.md, "Efficiency-map pictures", lists why)
#: least share of the non-blank plot area that must be read as data (a busy but legible picture,
#: banded JPEG q75 with black iso-lines, labels and a grid, keeps 0.45-0.6; a wrong palette or a
#: recoloured plot keeps under 0.1)
MIN_USABLE_FRACTION = 0.3
#: iso-line maps: least share of the non-blank plot that lies on a levelled line or between two
#: levelled lines (the rest is beyond the end levels, where only a bound is known)
MIN_USABLE_FRACTION_LINES = 0.3
#: largest median Delta E between a kept pixel and its palette colour (clean PNG: < 1, JPEG q75:
#: 1-3; above this the plot's colours are not the bar's: colour-managed, re-encoded or recoloured)
MAX_MEDIAN_DELTA_E = 5.0
#: largest share of kept pixels at or beyond the bar's ends (censored): above it the bar does not
#: cover the map and the fit would rest on the minority of the picture
MAX_CENSORED_FRACTION = 0.5
#: the island centre must lie within this many pixels of one of the island's own pixels
ISLAND_INSIDE_PX = 2.0
#: ... and farther than this share of the plot's width/height from the frame
ISLAND_FRAME_MARGIN = 0.01
#: round trip: largest mean |surface rendered through the colour bar - picture| over the kept
#: pixels, as a share of the bar's (or the levels') span. A paraboloid fitted to a legible picture
#: of a real map stays within 5-9 % of the span (it is no exact model of a motor), a reading whose
#: values contradict each other (wrong nesting of iso-lines, a wrong palette) goes above 20 %
MAX_ROUND_TRIP_SHARE = 0.15
#: a banded bar read linearly (equal band heights, no ``colorbar_levels``): the fitted surface
#: must reach to within this many bands of the highest band the picture shows (0.5 % of its
#: pixels or more). Least-squares paraboloids of evenly banded real maps reach to within 0.5 band;
#: a linear reading of unequal steps stretches the top bands out of the surface's reach
MAX_PEAK_GAP_BANDS = 1.0

Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class ImageOptions:
    """How to read an efficiency-map picture.

    Parameters
    ----------
    speed_range, torque_range
        Axis values at the plot frame's left/right (speed) and bottom/top (torque) edges.
    colorbar_range
        Efficiency (%) at the low and high ends of the colour bar (optional with
        ``colorbar_levels``, whose ends it must equal).
    colorbar_levels
        Band edges of a banded colour bar, ascending ``L0, L1, ..., Lk`` (%): band ``j`` is
        ``[L_j, L_j+1]``. Needed when the bands do not span equal values (matplotlib's default
        colour bar draws every band the same height); the bar must show ``k`` bands.
    plot_box, colorbar_box
        ``x0, y0, x1, y1`` pixels overriding detection: the frame lines, or the first and last
        coloured pixels of the colour bar (inclusive).
    speed_ref, torque_ref
        ``px1, value1, px2, value2``: two reference pixels per axis (x pixels for speed, y
        pixels for torque), instead of the ranges, for frames that are not the axis range.
    levels
        Efficiency levels (%) of an iso-line map without a colour bar.
    line_colour
        Iso-line maps: colour of the iso-efficiency lines (a matplotlib colour name such as
        ``"tab:blue"`` or ``"red"``, ``"#1f77b4"``, or ``"R,G,B"`` 0-255); lines of other
        colours (iso-power lines) and the grid are ignored. Default: dark lines.
    speed_unit
        ``"rpm"`` or ``"rad_s"``: the unit of the speed axis (samples are always in rpm).
    max_samples
        About how many samples to return (regular pixel stride).
    max_pixels
        Largest picture decoded (width x height, from the file's header).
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
    colorbar_levels: list[float] | None = None
    line_colour: str | None = None
    max_pixels: int = MAX_PIXELS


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
    """Colour-bar colours (Lab) from the low end to the high end, with the value of each.

    ``censored`` is -1 / +1 for colours that mean "at or below / above the value" (the end
    colours of a continuous bar, the extension triangles of a banded one), else 0. A banded bar
    has ``edges`` (``L0..Lk``, given or equal slices) and each entry's ``band`` index (-1 / k for
    the triangles).
    """

    lab: np.ndarray
    values_pct: np.ndarray
    banded: bool
    band_width_pct: float | None
    censored: np.ndarray | None = None
    edges: np.ndarray | None = None
    band: np.ndarray | None = None
    #: "linear" (equal slices of the range) or "levels" (``colorbar_levels``)
    mapping: str = "linear"
    n_bands: int = 0
    band_heights_px: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.censored is None:
            self.censored = np.zeros(len(self.values_pct), dtype=np.int8)

    @property
    def value_range(self) -> tuple[float, float]:
        if self.edges is not None:
            return float(self.edges[0]), float(self.edges[-1])
        return float(self.values_pct.min()), float(self.values_pct.max())

    def render(self, value_pct: np.ndarray) -> np.ndarray:
        """Values as this bar shows them: clipped to its range, banded bars at band midpoints."""
        lo, hi = self.value_range
        v = np.clip(np.asarray(value_pct, dtype=float), lo, hi)
        if self.edges is None:
            return v
        j = np.clip(np.searchsorted(self.edges, v, side="right") - 1, 0, len(self.edges) - 2)
        return 0.5 * (self.edges[j] + self.edges[j + 1])


@dataclass
class MapImageExtraction:
    """What was read from an efficiency-map picture.

    Attributes
    ----------
    samples
        Tidy table with columns ``speed_rpm``, ``torque_nm``, ``efficiency_pct``, ``censored``
        (-1: the efficiency is at or below ``efficiency_pct``, +1: at or above it, 0: equal).
    checks
        Self-checks of the reading (:class:`ecobench.checks.Check`); :meth:`check_fit` adds the
        round trip of a fitted surface.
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
    #: per pixel of the interior: the value read (NaN where nothing is known) and its censoring
    pixel_value: np.ndarray | None = field(default=None, repr=False)
    pixel_censored: np.ndarray | None = field(default=None, repr=False)
    checks: list[Check] = field(default_factory=list)
    #: original picture size (the picture is read at ``work_scale`` of it)
    image_size_px: tuple[int, int] | None = None
    work_scale: float = 1.0
    #: iso-line maps: levels whose line ends at the frame or the blank region
    open_levels: list[float] | None = None
    round_trip: dict[str, Any] | None = None

    def pixel_counts(self) -> dict[str, Any]:
        """Pixels of the frame interior kept and rejected (by reason), censored among the kept."""
        cls = self.pixel_class
        by = {name: int(np.count_nonzero(cls == i)) for i, name in enumerate(REASONS)}
        out = {"plot": int(cls.size), "kept": int(np.count_nonzero(cls < 0)),
               "rejected": int(np.count_nonzero(cls >= 0)), "rejected_by_reason": by}
        if self.pixel_censored is not None and self.levels is None:
            kept = cls < 0
            out["censored_low"] = int(np.count_nonzero(kept & (self.pixel_censored < 0)))
            out["censored_high"] = int(np.count_nonzero(kept & (self.pixel_censored > 0)))
        return out

    def censoring(self) -> dict[str, Any]:
        """How many samples are censored and what that means for the fit."""
        c = self.samples["censored"].to_numpy()
        lo = self.samples["efficiency_pct"][c < 0]
        hi = self.samples["efficiency_pct"][c > 0]
        return {"n_samples": int(c.size), "n_low": int((c < 0).sum()), "n_high": int((c > 0).sum()),
                "low_bound_pct": float(lo.max()) if lo.size else None,
                "high_bound_pct": float(hi.min()) if hi.size else None,
                "meaning": "censored samples say only 'at or beyond' their value (the bar's end colours, "
                           "its extension triangles, or the regions beyond an iso-line map's end levels)"}

    def summary(self) -> dict[str, Any]:
        """JSON-ready description of the extraction."""
        h, w = self.image_bgr.shape[:2]
        eff = self.samples["efficiency_pct"]
        out = {
            "image": self.path,
            "image_size_px": list(self.image_size_px or (w, h)),
            "work_size_px": [w, h],
            "plot_box": list(self.plot_box),
            "colorbar_box": None if self.colorbar_box is None else list(self.colorbar_box),
            "detection": dict(self.detection),
            "pixels": self.pixel_counts(),
            "samples": int(len(self.samples)),
            "sample_stride_px": self.stride_px,
            "speed_range_rpm": [float(self.speed_axis.value(self.plot_box[0])), float(self.speed_axis.value(self.plot_box[2]))],
            "torque_range_nm": [float(self.torque_axis.value(self.plot_box[3])), float(self.torque_axis.value(self.plot_box[1]))],
            "efficiency_range_pct": [float(eff.min()), float(eff.max())],
            "censored": self.censoring(),
            "island_center": dict(self.island),
            "warnings": list(self.warnings),
            "checks": [c.summary() for c in self.checks],
        }
        if self.palette is not None:
            p = self.palette
            out["colorbar"] = {"banded": p.banded, "band_width_pct": p.band_width_pct,
                               "entries": int(len(p.values_pct)), "mapping": p.mapping if p.banded else "linear",
                               "bands": p.n_bands if p.banded else None,
                               "band_edges_pct": None if p.edges is None else [float(v) for v in p.edges]}
        if self.levels is not None:
            out["levels_pct"] = list(self.levels)
            out["open_levels_pct"] = list(self.open_levels or [])
        if self.round_trip is not None:
            out["round_trip"] = dict(self.round_trip)
        return _plain(out)

    def check_fit(self, eta_model: Callable) -> list[Check]:
        """The reading's checks plus the round trip of a fitted surface.

        ``eta_model(speed_rpm, torque_nm) -> %`` (the surface as fitted) is rendered through the
        picture's own colour bar (clipped to its range, banded bars at their band midpoints;
        iso-line maps: the interval between levels) and compared pixel by pixel with what the
        picture shows over the kept pixels. The figures are kept in :attr:`round_trip` (and the
        summary, and drawn in the overlay); the check is the mean absolute difference against
        :data:`MAX_ROUND_TRIP_SHARE` of the bar's span (and,
        for a banded bar read as equal steps, the peak gap against :data:`MAX_PEAK_GAP_BANDS`).
        """
        self.round_trip = _round_trip(self, eta_model)
        rt = self.round_trip
        new = [at_most("round_trip_mean_abs_pct", rt["mean_abs_pct"], rt["limit_pct"],
                       "the fitted surface drawn through the picture's colour bar differs from the picture by "
                       f"{rt['mean_abs_pct']:.2f} points on average: the picture was misread (check the overlay: "
                       "`colorbar_range`/`colorbar_levels`, `levels`/`line_colour`, `plot_box`) or the map is no "
                       "paraboloid there (try `min_efficiency` or `speed_window`/`torque_window`)")]
        if rt.get("peak_gap_bands") is not None:
            gap = rt["peak_gap_bands"]
            new.append(at_most("band_spacing", gap, MAX_PEAK_GAP_BANDS,
                               f"the fitted surface peaks {gap:.1f} bands below the highest band the picture shows: the "
                               "banded colour bar was read as equal steps but its bands are probably not (matplotlib draws "
                               "every band the same height); give the band edges with `colorbar_levels` L0,L1,..."))
        names = {c.name for c in new}
        self.checks = [c for c in self.checks if c.name not in names] + new
        return list(self.checks)

    def overlay_png(self, eta_model: Callable | None = None) -> bytes:
        """The picture with what was detected drawn over it, as PNG bytes.

        Frame (green), colour bar (magenta), rejected pixels tinted red, censored pixels hatched
        (blue: low end, yellow: high end), the sample points, the island centre (cross) and,
        with ``eta_model(speed_rpm, torque_nm) -> %``, that model's contours at the colour-bar
        levels and the round-trip figure.
        """
        return _overlay(self, eta_model)


# --------------------------------------------------------------------------------------------
# public entry point


def extract_map_samples(path: str | os.PathLike, options: ImageOptions) -> MapImageExtraction:
    """Read (speed, torque, efficiency) samples from an efficiency-map picture.

    Parameters
    ----------
    path
        PNG or JPEG.
    options
        Axis ranges or reference pixels, colour-bar range and levels (or iso-line levels and
        line colour), overrides, size limit.

    Returns
    -------
    MapImageExtraction
        With :attr:`~MapImageExtraction.checks` (a failed one means the reading cannot be
        vouched for: the command exits 1).

    Raises
    ------
    InputError
        Not a PNG/JPEG, above ``max_pixels``, tiny image, invalid ranges or levels, no
        detectable frame or colour bar (the message names ``plot_box`` / ``colorbar_box``),
        greyscale picture with a colour colour-bar, band count not matching
        ``colorbar_levels``, iso-lines in several colours without ``line_colour``, too few
        pixels matching the colour bar.
    """
    name = str(path)
    _check_options(name, options)
    bgr, size, scale = read_image_scaled(path, options.max_pixels)
    h, w = bgr.shape[:2]
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    lab = bgr_to_lab(bgr)
    detection: dict[str, str] = {}
    if options.plot_box is not None:
        plot_box = _check_box(name, _scaled(options.plot_box, scale), (w, h), "`plot_box`")
        detection["plot_box"] = "override"
    else:
        plot_box = detect_plot_box(gray, lab)
        if plot_box is None:
            raise InputError(f"{name}: no plot frame detected (no rectangle of long dark lines); "
                             "give `plot_box` X0 Y0 X1 Y1 (pixels of the frame lines)")
        detection["plot_box"] = "frame-lines"
    speed_axis, torque_axis = _axes(name, options, plot_box, scale)
    interior = _interior(name, plot_box)
    common = dict(image_size_px=size, work_scale=scale)
    if options.levels is not None:
        ext = _extract_levels(name, bgr, lab, plot_box, interior, detection, speed_axis, torque_axis, options)
    else:
        if options.colorbar_box is not None:
            cbar_box = _check_box(name, _scaled(options.colorbar_box, scale), (w, h), "`colorbar_box`")
            detection["colorbar_box"] = "override"
        else:
            cbar_box = detect_colorbar(lab, plot_box)
            if cbar_box is None:
                raise InputError(f"{name}: no colour bar detected beside the plot; give `colorbar_box` X0 Y0 X1 Y1 "
                                 "(first and last coloured pixels), or `levels` for an iso-line map")
            detection["colorbar_box"] = "strip"
        palette = colorbar_palette(lab, cbar_box, _bar_range(options), options.colorbar_levels, name=name)
        spread = float(np.linalg.norm(palette.lab - palette.lab[0], axis=1).max()) if len(palette.lab) else 0.0
        if spread < 15.0:
            raise InputError(f"{name}: the colour bar at {' '.join(map(str, cbar_box))} has no colour gradient "
                             f"(Delta E {spread:.1f}); give `colorbar_box` X0 Y0 X1 Y1 of the coloured strip")
        detection["colorbar_orientation"] = _orientation(cbar_box)
        ext = _extract_colours(name, bgr, lab, plot_box, interior, cbar_box, palette, detection,
                               speed_axis, torque_axis, options)
    ext.image_size_px, ext.work_scale = common["image_size_px"], common["work_scale"]
    if scale != 1.0:
        ext.warnings.append(f"the picture ({size[0]}x{size[1]} px) was read at {scale:.3g} of its size "
                            f"({w}x{h} px); pixel coordinates in the summary are of that reduced picture")
    return ext


# --------------------------------------------------------------------------------------------
# reading and validation


def image_header(path: str | os.PathLike) -> tuple[str, int, int]:
    """``(format, width, height)`` of a PNG or JPEG from its header, without decoding it.

    PNG: the ``IHDR`` chunk that must follow the signature. JPEG: the first start-of-frame
    marker (``SOF0``-``SOF15`` but ``DHT``/``JPG``/``DAC``), reached by skipping the segments
    before it by their lengths.

    Raises
    ------
    InputError
        Neither a PNG nor a JPEG, or a header that ends early.
    """
    p = Path(path)
    with open(p, "rb") as f:
        head = f.read(32)
        if head[:8] == b"\x89PNG\r\n\x1a\n":
            if len(head) < 24 or head[12:16] != b"IHDR":
                raise InputError(f"{p}: PNG without an IHDR header chunk (truncated or damaged file)")
            w, h = struct.unpack(">II", head[16:24])
            return "png", int(w), int(h)
        if head[:2] == b"\xff\xd8":
            f.seek(2)
            while True:
                byte = f.read(1)
                if not byte:
                    break
                if byte != b"\xff":
                    continue
                marker = f.read(1)
                while marker == b"\xff":  # fill bytes
                    marker = f.read(1)
                if not marker:
                    break
                m = marker[0]
                if m in (0x01, 0xD8) or 0xD0 <= m <= 0xD7:  # markers without a length
                    continue
                if m in (0xD9, 0xDA):  # end of image / start of scan before any frame header
                    break
                raw = f.read(2)
                if len(raw) < 2:
                    break
                length = struct.unpack(">H", raw)[0]
                if 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC):
                    sof = f.read(5)
                    if len(sof) < 5:
                        break
                    h, w = struct.unpack(">HH", sof[1:5])
                    if h == 0:
                        raise InputError(f"{p}: JPEG whose height is given after the first scan (DNL marker): "
                                         "not supported; re-save the picture")
                    return "jpeg", int(w), int(h)
                f.seek(length - 2, os.SEEK_CUR)
            raise InputError(f"{p}: JPEG without a frame header (truncated or damaged file)")
    raise InputError(f"{p}: not an image ecobench reads (expected PNG or JPEG)")


def read_image(path: str | os.PathLike, max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """Decode a picture as 8-bit BGR (alpha composited on white, grey expanded, 16-bit scaled),
    at the resolution it is read at (see :func:`read_image_scaled`)."""
    return read_image_scaled(path, max_pixels)[0]


def read_image_scaled(path: str | os.PathLike, max_pixels: int = MAX_PIXELS) -> tuple[np.ndarray, tuple[int, int], float]:
    """Decode a PNG/JPEG after checking its size from the header.

    Returns the 8-bit BGR picture (reduced by area averaging to at most :data:`WORK_PIXELS`),
    the original ``(width, height)`` and the scale of the returned picture.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: file not found")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: not an image ecobench reads (empty file; expected PNG or JPEG)")
    _, w0, h0 = image_header(p)
    if w0 * h0 > max_pixels:
        raise InputError(f"{p}: picture is {w0}x{h0} pixels ({w0 * h0 / 1e6:.0f} megapixels), above the limit of "
                         f"{max_pixels / 1e6:g} megapixels; give a smaller picture or raise `max_pixels`")
    if w0 < MIN_IMAGE_PX[0] or h0 < MIN_IMAGE_PX[1]:
        raise InputError(f"{p}: image is {w0}x{h0} pixels, too small to read a map from "
                         f"(at least {MIN_IMAGE_PX[0]}x{MIN_IMAGE_PX[1]})")
    raw = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
    del raw
    if img is None:
        raise InputError(f"{p}: not an image OpenCV can decode (damaged PNG or JPEG)")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise InputError(f"{p}: unsupported pixel type {img.dtype} (expected 8- or 16-bit PNG/JPEG)")
    h, w = img.shape[:2]
    scale = 1.0
    if w * h > WORK_PIXELS:
        scale = float(np.sqrt(WORK_PIXELS / (w * h)))
        img = cv2.resize(img, (max(1, int(w * scale)), max(1, int(h * scale))), interpolation=cv2.INTER_AREA)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        alpha = img[:, :, 3:4].astype(np.float32) / 255.0
        img = (img[:, :, :3] * alpha + 255.0 * (1.0 - alpha) + 0.5).astype(np.uint8)
    return np.ascontiguousarray(img), (int(w), int(h)), scale


def bgr_to_lab(bgr: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (L 0-100) of 8-bit BGR pixels, float32."""
    return cv2.cvtColor(bgr.astype(np.float32) / 255.0, cv2.COLOR_BGR2Lab)


def parse_colour(text: str, flag: str = "`line_colour`") -> np.ndarray:
    """Lab of a colour given as a matplotlib name (``tab:blue``, ``red``, ``C0``, ``0.5``), a hex
    code (``#1f77b4``) or ``R,G,B`` (0-255)."""
    from matplotlib.colors import to_rgb

    s = str(text).strip()
    try:
        if "," in s:
            parts = [float(v) for v in s.split(",")]
            if len(parts) != 3 or not all(0 <= v <= 255 for v in parts):
                raise ValueError
            rgb = np.array(parts) / 255.0
        else:
            rgb = np.array(to_rgb(s))
    except ValueError:
        raise InputError(f"{flag} {text!r}: not a colour; give a name (tab:blue, red), a hex code (#1f77b4) "
                         "or R,G,B (0-255)") from None
    bgr = np.round(rgb[::-1] * 255).astype(np.uint8)[None, None, :]
    return bgr_to_lab(bgr)[0, 0]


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


def _ascending_levels(name: str, values, flag: str) -> list[float]:
    lv = [float(v) for v in values]
    if len(lv) < 2 or any(b <= a for a, b in zip(lv, lv[1:])) or lv[0] < 0 or lv[-1] > 100 \
            or not np.all(np.isfinite(lv)):
        raise InputError(f"{name}: {flag} {','.join(f'{v:g}' for v in lv)}: give at least two increasing "
                         "efficiency levels within 0-100")
    return lv


def _bar_range(opt: ImageOptions) -> tuple[float, float]:
    if opt.colorbar_levels is not None:
        return float(opt.colorbar_levels[0]), float(opt.colorbar_levels[-1])
    return tuple(float(v) for v in opt.colorbar_range)  # type: ignore[return-value]


def _check_options(name: str, opt: ImageOptions) -> None:
    if opt.speed_unit not in SPEED_UNITS:
        raise InputError(f"{name}: speed unit {opt.speed_unit!r} unknown; use one of {', '.join(SPEED_UNITS)}")
    _range(name, opt.speed_range, "`speed_range`", opt.speed_unit)
    _range(name, opt.torque_range, "`torque_range`", "Nm")
    cb = _range(name, opt.colorbar_range, "`colorbar_range`", "%")
    if cb is not None and (cb[0] < 0 or cb[1] > 100):
        raise InputError(f"{name}: `colorbar_range` {cb[0]:g} {cb[1]:g} is outside 0-100 (efficiency in percent)")
    if opt.colorbar_levels is not None:
        lv = _ascending_levels(name, opt.colorbar_levels, "`colorbar_levels`")
        if cb is not None and (abs(cb[0] - lv[0]) > 1e-9 or abs(cb[1] - lv[-1]) > 1e-9):
            raise InputError(f"{name}: `colorbar_levels` run from {lv[0]:g} to {lv[-1]:g} but `colorbar_range` is "
                             f"{cb[0]:g} {cb[1]:g}; the levels' ends are the bar's ends (give one or make them agree)")
        if opt.levels is not None:
            raise InputError(f"{name}: `colorbar_levels` is for a colour bar, `levels` for an iso-line map; give one")
    if opt.line_colour is not None:
        if opt.levels is None:
            raise InputError(f"{name}: `line_colour` selects the lines of an iso-line map; give `levels` too")
        parse_colour(opt.line_colour)
    if opt.levels is not None:
        _ascending_levels(name, opt.levels, "`levels`")
    elif cb is None and opt.colorbar_levels is None:
        raise InputError(f"{name}: give `colorbar_range` LOW HIGH (efficiency % at the colour bar's ends), "
                         "or `levels` for an iso-line map")
    for ref, flag in ((opt.speed_ref, "`speed_ref`"), (opt.torque_ref, "`torque_ref`")):
        if ref is not None:
            px1, v1, px2, v2 = (float(v) for v in ref)
            if px1 == px2 or v1 == v2 or not np.all(np.isfinite([px1, v1, px2, v2])):
                raise InputError(f"{name}: {flag} {px1:g} {v1:g} {px2:g} {v2:g}: the two reference pixels "
                                 "and their values must differ")
    if opt.speed_ref is None and opt.speed_range is None:
        raise InputError(f"{name}: give `speed_range` LOW HIGH (at the frame's left/right edges) or `speed_ref` PX VALUE PX VALUE")
    if opt.torque_ref is None and opt.torque_range is None:
        raise InputError(f"{name}: give `torque_range` LOW HIGH (at the frame's bottom/top edges) or `torque_ref` PX VALUE PX VALUE")
    if opt.max_samples < 10:
        raise InputError(f"{name}: max_samples {opt.max_samples} is too small (at least 10)")
    if not opt.max_pixels >= MIN_IMAGE_PX[0] * MIN_IMAGE_PX[1]:
        raise InputError(f"{name}: `max_pixels` {opt.max_pixels} is below the smallest picture read "
                         f"({MIN_IMAGE_PX[0]}x{MIN_IMAGE_PX[1]})")


def _scaled(box, scale: float):
    return box if scale == 1.0 else tuple(float(v) * scale for v in box)


def _check_box(name: str, box, size: tuple[int, int], flag: str) -> Box:
    x0, y0, x1, y1 = (int(round(float(v))) for v in box)
    w, h = size
    if not (0 <= x0 < x1 < w and 0 <= y0 < y1 < h):
        raise InputError(f"{name}: {flag} {x0} {y0} {x1} {y1} must satisfy 0 <= X0 < X1 < {w} and 0 <= Y0 < Y1 < {h}")
    if max(x1 - x0, y1 - y0) < 10:
        raise InputError(f"{name}: {flag} {x0} {y0} {x1} {y1} is smaller than 10 pixels")
    return x0, y0, x1, y1


def _axes(name: str, opt: ImageOptions, plot_box: Box, scale: float = 1.0) -> tuple[AxisMap, AxisMap]:
    x0, y0, x1, y1 = plot_box
    to_rpm = SPEED_UNITS[opt.speed_unit]
    if opt.speed_ref is not None:
        px1, v1, px2, v2 = (float(v) for v in opt.speed_ref)
        px1, px2 = px1 * scale, px2 * scale
    else:
        (v1, v2), px1, px2 = opt.speed_range, x0, x1
    speed = AxisMap(px1, v1 * to_rpm, (v2 - v1) * to_rpm / (px2 - px1))
    if opt.torque_ref is not None:
        py1, t1, py2, t2 = (float(v) for v in opt.torque_ref)
        py1, py2 = py1 * scale, py2 * scale
    else:
        (t1, t2), py1, py2 = opt.torque_range, y1, y0
    torque = AxisMap(py1, t1, (t2 - t1) / (py2 - py1))
    if speed.scale <= 0 or torque.scale >= 0:
        raise InputError(f"{name}: the reference pixels make speed decrease to the right or torque decrease "
                         "upwards; check `speed_ref` / `torque_ref`")
    return speed, torque


def _interior(name: str, plot_box: Box) -> Box:
    x0, y0, x1, y1 = plot_box
    m = 3
    if x1 - x0 < 40 or y1 - y0 < 30:
        raise InputError(f"{name}: the plot frame {x0} {y0} {x1} {y1} is too small to read "
                         "(at least 40x30 pixels); check `plot_box`")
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


def colorbar_palette(lab: np.ndarray, box: Box, value_range: tuple[float, float],
                     levels: list[float] | None = None, *, name: str = "") -> Palette:
    """Colours of the colour bar from its low to its high end, with their values.

    The bar's central part is median-filtered across and along its length (JPEG noise, thin
    edge lines). Each entry belongs to the run of near-identical colours around it; a bar made
    of long runs is *banded*. Continuous bar: each entry's value is its position, linear in
    ``value_range``, and the runs touching the two ends are censored (the end colours stand for
    everything at or beyond the ends: ``vmin``/``vmax`` clipping). Banded bar: each band is one
    entry valued at the midpoint of its interval, the intervals being ``levels`` when given
    (the band count must match) or the bands' own extents read linearly; the colours of
    extension triangles beyond the bar's ends are censored entries.

    Raises
    ------
    InputError
        ``levels`` given and the bar shows a different number of bands (or none).
    """
    x0, y0, x1, y1 = box
    strip = lab[y0:y1 + 1, x0:x1 + 1]
    vertical = _orientation(box) == "vertical"
    if vertical:
        c = strip.shape[1]
        prof = np.median(strip[:, c // 5: max(c // 5 + 1, c - c // 5)], axis=1)[::-1]  # bottom (low) first
    else:
        r = strip.shape[0]
        prof = np.median(strip[r // 5: max(r // 5 + 1, r - r // 5)], axis=0)
    prof = median_filter(prof, size=(5, 1), mode="nearest")
    n = len(prof)
    lo, hi = value_range
    pos = lo + (np.arange(n) + 0.5) / n * (hi - lo)
    left, right = np.empty(n, dtype=int), np.empty(n, dtype=int)
    for i in range(n):
        near = np.linalg.norm(prof - prof[i], axis=1) < BAND_DELTA_E
        left[i] = i - (np.flatnonzero(~near[:i][::-1])[:1].tolist() or [i])[0]
        right[i] = i + (np.flatnonzero(~near[i + 1:])[:1].tolist() or [n - 1 - i])[0]
    values = 0.5 * (pos[left] + pos[right])
    # banded: long runs of entries share one value (a continuous bar's values change every pixel
    # or every few pixels where the bar is quantised)
    edges_i = np.flatnonzero(np.diff(values) != 0) + 1
    starts = np.concatenate([[0], edges_i])
    runs = np.diff(np.concatenate([starts, [n]]))
    min_run = max(6, n // 40)
    banded = bool(runs[runs >= min_run].sum() > 0.6 * n)
    keep = _palette_keep(prof)
    if not banded:
        if levels is not None:
            raise InputError(f"{name}: `colorbar_levels` given but the colour bar is continuous (no flat bands "
                             "found); leave `colorbar_levels` out, or check `colorbar_box`")
        # the end colours: the run of near-identical colours around the third entry from each end
        # (the first two can be mixed with the bar's outline by the median filter)
        a, b = min(2, n - 1), max(n - 3, 0)
        near_lo = np.linalg.norm(prof - prof[a], axis=1) < BAND_DELTA_E
        near_hi = np.linalg.norm(prof - prof[b], axis=1) < BAND_DELTA_E
        idx = np.arange(n)
        end_lo = a + (np.flatnonzero(~near_lo[a:])[:1].tolist() or [n - a])[0]  # first index past the run
        start_hi = b - (np.flatnonzero(~near_hi[:b + 1][::-1])[:1].tolist() or [b + 1])[0]
        censored = np.where(idx < end_lo, -1, np.where(idx > start_hi, 1, 0)).astype(np.int8)
        values = np.where(censored < 0, lo, np.where(censored > 0, hi, values))
        return Palette(prof[keep].astype(np.float32), values[keep], False, None, censored[keep])
    return _banded_palette(lab, box, prof, keep, starts, runs, min_run, value_range, levels, name)


def _banded_palette(lab, box, prof, keep, starts, runs, min_run, value_range, levels, name) -> Palette:
    """One entry per band (median colour of its run), valued at its interval's midpoint; runs
    shorter than a band are the blended pixels between bands and are left out."""
    n = len(prof)
    lo, hi = value_range
    bands = [(int(s), int(r)) for s, r in zip(starts, runs) if r >= min(min_run, 0.4 * np.median(runs[runs >= min_run]))]
    # a few rows of an extension triangle's base can survive at the bar's ends: a short end run
    # whose colour the triangle beyond it repeats is the triangle, not a band
    ext = _extension_colours(lab, box)
    med = float(np.median([r for _, r in bands]))
    for end, side in ((0, -1), (-1, 1)):
        if bands and ext.get(side) is not None and bands[end][1] < 0.5 * med:
            s, r = bands[end]
            if np.linalg.norm(np.median(prof[s:s + r], axis=0) - ext[side]) < 2 * BAND_DELTA_E:
                bands.pop(end)
    colours = np.array([np.median(prof[s:s + r][keep[s:s + r]] if keep[s:s + r].any() else prof[s:s + r], axis=0)
                        for s, r in bands], dtype=np.float32)
    k = len(bands)
    # band boundaries halfway across the blended pixels between two bands, the bar's ends outside
    cuts = [0.0] + [0.5 * (s0 + r0 + s1) for (s0, r0), (s1, _) in zip(bands, bands[1:])] + [float(n)]
    heights = [int(round(b - a)) for a, b in zip(cuts, cuts[1:])]
    if levels is not None:
        if k != len(levels) - 1:
            raise InputError(f"{name}: the colour bar shows {k} bands but `colorbar_levels` gives {len(levels) - 1} "
                             f"({len(levels)} edges); give one edge more than there are bands, low to high, or check "
                             "`colorbar_box`")
        edges = np.asarray(levels, dtype=float)
        mapping = "levels"
    else:
        # the bands' own extents, linear in the range (right for a proportional bar, and for equal
        # steps on matplotlib's default bar)
        edges = lo + (np.asarray(cuts, dtype=float) / n) * (hi - lo)
        edges[0], edges[-1] = lo, hi
        mapping = "linear"
    values = 0.5 * (edges[:-1] + edges[1:])
    censored = np.zeros(k, dtype=np.int8)
    band = np.arange(k)
    keep_band = np.linalg.norm(colours - np.array([100.0, 0, 0]), axis=1) > REJECT_DELTA_E + 2
    keep_band &= np.linalg.norm(colours, axis=1) > REJECT_DELTA_E + 2
    lab_out, val_out, cen_out, band_out = [colours[keep_band]], [values[keep_band]], [censored[keep_band]], [band[keep_band]]
    for side, value, idx in ((-1, edges[0], -1), (1, edges[-1], k)):
        c = ext.get(side)
        if c is not None and np.min(np.linalg.norm(colours - c, axis=1)) > BAND_DELTA_E:
            lab_out.append(c[None, :].astype(np.float32))
            val_out.append(np.array([value]))
            cen_out.append(np.array([side], dtype=np.int8))
            band_out.append(np.array([idx]))
    width = float(np.median(np.diff(edges)))
    return Palette(np.concatenate(lab_out), np.concatenate(val_out), True, width, np.concatenate(cen_out), edges,
                   np.concatenate(band_out), mapping, k, heights)


def _extension_colours(lab: np.ndarray, box: Box) -> dict[int, np.ndarray | None]:
    """Colours of extension triangles (``extend="min"/"max"/"both"``) just beyond the bar's ends:
    the bar's centre line continued outwards until background or outline, when at least 3 px
    long and neither white nor black. ``{-1: low end, +1: high end}``."""
    x0, y0, x1, y1 = box
    h, w = lab.shape[:2]
    vertical = _orientation(box) == "vertical"
    length = (y1 - y0) if vertical else (x1 - x0)
    reach = max(4, int(0.12 * length))
    out: dict[int, np.ndarray | None] = {-1: None, 1: None}
    mid = (x0 + x1) // 2 if vertical else (y0 + y1) // 2
    for side in (-1, 1):
        # the low end is the bottom of a vertical bar, the left of a horizontal one
        if vertical:
            start, step = (y1 + 1, 1) if side < 0 else (y0 - 1, -1)
        else:
            start, step = (x0 - 1, -1) if side < 0 else (x1 + 1, 1)
        picked = []
        for d in range(reach):
            q = start + step * d
            if not (0 <= q < (h if vertical else w)):
                break
            px = lab[q, max(mid - 1, 0):mid + 2] if vertical else lab[max(mid - 1, 0):mid + 2, q]
            c = np.median(px, axis=0)
            white = np.linalg.norm(c - np.array([100.0, 0, 0])) < REJECT_DELTA_E + 2
            black = np.linalg.norm(c) < REJECT_DELTA_E + 2 or (c[0] < 30 and np.hypot(c[1], c[2]) < 10)
            if white or black:
                break
            picked.append(c)
        if len(picked) >= 3:
            out[side] = np.median(np.array(picked), axis=0).astype(np.float32)
    return out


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
    return dist[inverse].reshape(shape).astype(np.float32), idx[inverse].reshape(shape)


def _ridges(lab: np.ndarray, axis: int, strong: bool) -> np.ndarray:
    """Pixels that differ from the pixels 2-3 px to both sides across ``axis`` and do not lie
    between them: a thin line. A step between two flat areas (a pcolormesh cell edge, a band
    edge) is never one: each of its pixels equals one side or lies between the two."""
    a = np.moveaxis(lab, axis, 0)
    out = np.zeros(a.shape[:2], dtype=bool)
    side, excess = (4.0, 6.0) if strong else (3.0, 4.0)
    for k in (2, 3):
        if a.shape[0] <= 2 * k:
            continue
        c, lft, rgt = a[k:-k], a[:-2 * k], a[2 * k:]
        dl = np.linalg.norm(c - lft, axis=2)
        dr = np.linalg.norm(c - rgt, axis=2)
        dlr = np.linalg.norm(lft - rgt, axis=2)
        out[k:-k] |= (np.minimum(dl, dr) > side) & (dl + dr > dlr + excess)
    return out if axis == 0 else out.T


def _grid_mask(lab: np.ndarray) -> np.ndarray:
    """Pixels of grid lines: rows (columns) where a quarter or more of the pixels are thin lines
    (:func:`_ridges`), and on those rows the pixels that are line. Uniform strips of any colour,
    however long, are not lines."""
    mask = np.zeros(lab.shape[:2], dtype=bool)
    for axis in (0, 1):
        strong = _ridges(lab, axis, True)
        share = strong.mean(axis=1) if axis == 0 else strong.mean(axis=0)
        lines = share > 0.25
        lines = lines | np.roll(lines, 1) | np.roll(lines, -1)
        loose = _ridges(lab, axis, False)
        mask |= (lines[:, None] if axis == 0 else lines[None, :]) & loose
    return mask


def _classify(bgr_in: np.ndarray, lab_in: np.ndarray, dist: np.ndarray, tol: float,
              rim_tol: float = 0.0) -> np.ndarray:
    """-1 for kept pixels, else the index of the rejection reason in :data:`REASONS`.

    Kept pixels within :data:`RIM_PX` of a rejected one are dropped (anti-aliasing and JPEG
    ringing mix a line into them, and on a continuous bar a mix of a colour with black can be
    another bar colour) unless they match a palette colour within ``rim_tol``: on a banded bar
    an unmixed band colour beside a line is data.
    """
    L, chroma = lab_in[:, :, 0], np.hypot(lab_in[:, :, 1], lab_in[:, :, 2])
    far = dist > tol
    cls = np.full(dist.shape, -1, dtype=np.int8)
    cls[far] = REASONS.index("other")
    cls[far & (L > 90) & (chroma < 8)] = REASONS.index("background")
    cls[far & (L < 45) & (chroma < 15)] = REASONS.index("dark")
    grid = _grid_mask(lab_in) & (cls != REASONS.index("background")) & (cls != REASONS.index("dark"))
    cls[grid] = REASONS.index("grid")
    bad = (cls >= 0).astype(np.uint8)
    k = 2 * RIM_PX + 1
    rim = (cv2.dilate(bad, np.ones((k, k), np.uint8)) > 0) & (cls < 0) & (dist > rim_tol)
    cls[rim] = REASONS.index("rim")
    return cls


def _extract_colours(name, bgr, lab, plot_box, interior, cbar_box, palette, detection,
                     speed_axis, torque_axis, options) -> MapImageExtraction:
    ix0, iy0, ix1, iy1 = interior
    bgr_in, lab_in = bgr[iy0:iy1, ix0:ix1], lab[iy0:iy1, ix0:ix1]
    _refuse_grey_plot(name, lab_in, palette)
    dist, idx = _nearest(bgr_in, palette)
    cls = _classify(bgr_in, lab_in, dist, REJECT_DELTA_E, BAND_DELTA_E if palette.banded else 0.0)
    kept_mask = cls < 0
    value = np.where(kept_mask, palette.values_pct[idx], np.nan)
    censored = np.where(kept_mask, palette.censored[idx], 0).astype(np.int8)
    kept = int(np.count_nonzero(kept_mask))
    if kept < max(200, 0.03 * cls.size):
        raise InputError(f"{name}: only {kept} of {cls.size} plot pixels match a colour-bar colour; "
                         "check the colour bar (give `colorbar_box` X0 Y0 X1 Y1) and the plot frame (`plot_box`)")
    samples, stride = _sample(value, censored, interior, speed_axis, torque_axis, options.max_samples)
    blank = cls == REASONS.index("background")
    island = _island(value, blank, interior, speed_axis, torque_axis, palette)
    warnings = []
    if palette.banded and palette.mapping == "linear":
        heights = np.asarray(palette.band_heights_px[1:-1] or palette.band_heights_px, dtype=float)
        equal = heights.max() <= 1.25 * heights.min() + 2
        warnings.append(f"banded colour bar ({palette.n_bands} bands) read linearly between "
                        f"{palette.edges[0]:g} and {palette.edges[-1]:g} %"
                        + (" with bands of equal height: matplotlib draws every band that high whatever its value "
                           "span, so if the band edges are not equal steps give them with `colorbar_levels` L0,L1,..."
                           if equal else "; give `colorbar_levels` L0,L1,... if the bar's bands are not to scale"))
    if island.get("touches_edge"):
        warnings.append("the highest-efficiency island touches the frame or a blank region (open): its centroid "
                        "is biased and is not the map's centre")
    ext = MapImageExtraction(samples, name, bgr, plot_box, cbar_box, detection, speed_axis, torque_axis, cls,
                             interior, stride, island, palette=palette, warnings=warnings,
                             pixel_value=value.astype(np.float32), pixel_censored=censored)
    ext.checks = _colour_checks(ext, dist)
    return ext


def _refuse_grey_plot(name: str, lab_in: np.ndarray, palette: Palette) -> None:
    """Refuse pictures whose colours cannot be matched: a colour bar in colour over a grey plot,
    or a grey bar whose lightness goes up and down (a colour map printed in grey)."""
    pal_chroma = np.hypot(palette.lab[:, 1], palette.lab[:, 2])
    if np.median(pal_chroma) < 5:
        d = np.diff(median_filter(palette.lab[:, 0], size=min(9, len(palette.lab)), mode="nearest"))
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


def _sample(value: np.ndarray, censored: np.ndarray, interior: Box, speed_axis: AxisMap, torque_axis: AxisMap,
            max_samples: int, offset: int | None = None) -> tuple[pd.DataFrame, int]:
    """Pixels with a value on a regular stride (about ``max_samples`` of them)."""
    ok = np.isfinite(value)
    stride = max(1, int(np.sqrt(np.count_nonzero(ok) / max_samples)))
    off = stride // 2 if offset is None else offset % stride
    sub = value[off::stride, off::stride]
    rows, cols = np.nonzero(np.isfinite(sub))
    py = interior[1] + off + rows * stride
    px = interior[0] + off + cols * stride
    frame = pd.DataFrame({
        "speed_rpm": speed_axis.value(px),
        "torque_nm": torque_axis.value(py),
        "efficiency_pct": sub[rows, cols].astype(float),
        "censored": censored[off::stride, off::stride][rows, cols].astype(np.int8),
    })
    frame = frame.sort_values(["speed_rpm", "torque_nm"], kind="stable").reset_index(drop=True)
    return frame, stride


# --------------------------------------------------------------------------------------------
# the highest-efficiency island (the thesis's centroid)


def _island(value: np.ndarray, blank: np.ndarray, interior: Box, speed_axis: AxisMap, torque_axis: AxisMap,
            palette: Palette | None, band: float | None = None) -> dict[str, Any]:
    """Centroid of the largest connected region of the highest efficiencies in the picture.

    ``blank`` marks background pixels: an island bordering them (or the frame) is cut off by
    the torque limit or the axis range (open), and its centroid is not the map's centre.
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
        span = float(palette.values_pct.max() - palette.values_pct.min()) if palette is not None else 10.0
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
        "closed": not bool(at_frame or touches_blank),
        "inside_px": _distance_to_mask(comp & ok, cx, cy, known=ok),
        "frame_margin": float(min(cx, cy, w - 1 - cx, h - 1 - cy) / max(min(w, h), 1)),
    }


def _distance_to_mask(mask: np.ndarray, cx: float, cy: float, known: np.ndarray | None = None) -> float:
    """Pixels from ``(cx, cy)`` to the nearest pixel of ``mask`` with its holes filled (a label
    or a line inside the island is inside it), 0 on it. Holes made mostly of ``known`` pixels
    (data below the island's level: a ring-shaped top) stay holes."""
    filled = binary_fill_holes(mask)
    if known is not None:
        holes = filled & ~mask
        n, labels = cv2.connectedComponents(holes.astype(np.uint8), connectivity=4)
        for k in range(1, n):
            hole = labels == k
            if np.mean(known[hole]) > 0.5:
                filled &= ~hole
    ys, xs = np.nonzero(filled)
    if xs.size == 0:
        return float("inf")
    return float(np.sqrt(np.min((xs - cx) ** 2 + (ys - cy) ** 2)))


# --------------------------------------------------------------------------------------------
# self-checks of the reading


def _island_check(island: dict[str, Any]) -> Check:
    inside, margin = island["inside_px"], island["frame_margin"]
    ok = inside <= ISLAND_INSIDE_PX and margin >= ISLAND_FRAME_MARGIN
    return holds("island_centre", ok, value={"inside_px": inside, "frame_margin": margin},
                 limit={"inside_px": ISLAND_INSIDE_PX, "frame_margin": ISLAND_FRAME_MARGIN},
                 message="" if ok else ("the highest-efficiency island's centroid lies off the island (a ring or more "
                                        "than one maximum) or on the frame (the maximum is outside the picture): "
                                        "the picture has no usable island centre; check the overlay"))


def _colour_checks(ext: MapImageExtraction, dist: np.ndarray) -> list[Check]:
    cls = ext.pixel_class
    kept = cls < 0
    blank = cls == REASONS.index("background")
    usable = float(kept.sum() / max(cls.size - blank.sum(), 1))
    median_de = float(np.median(dist[kept])) if kept.any() else float("inf")
    cens = ext.pixel_censored[kept]
    censored = float(np.mean(cens != 0)) if cens.size else 0.0
    return [
        at_least("usable_fraction", usable, MIN_USABLE_FRACTION,
                 f"only {100 * usable:.0f} % of the non-blank plot area matches the colour bar: check the overlay, "
                 "`colorbar_box` and `plot_box`"),
        at_most("colour_match_delta_e", median_de, MAX_MEDIAN_DELTA_E,
                f"the plot's colours are {median_de:.1f} Delta E from the colour bar's (median): the picture was "
                "recoloured, colour-managed or heavily compressed; use the original picture or check `colorbar_box`"),
        at_most("censored_fraction", censored, MAX_CENSORED_FRACTION,
                f"{100 * censored:.0f} % of the map is at or beyond the colour bar's ends: the bar does not cover "
                "the map; check `colorbar_range` and `colorbar_box`"),
        _island_check(ext.island),
    ]

# --------------------------------------------------------------------------------------------
# iso-line maps (no colour bar): the regions between the lines, ordered from the innermost one

#: half-width (px) by which lines are thickened to close the gaps left for inline labels
LABEL_GAP_PX = 4
#: a pixel belongs to lines of a chromatic colour when its hue is within LINE_HUE_DEG of that
#: colour's and its chroma at least LINE_CHROMA_SHARE of it (anti-aliasing mixes the line with the
#: background and JPEG halves the chroma of thin lines, but neither turns the hue); an achromatic
#: line colour (black, grey) matches by lightness within LINE_LIGHTNESS
LINE_HUE_DEG = 30.0
LINE_CHROMA_SHARE = 0.2
LINE_LIGHTNESS = 20.0
#: a second colour of lines counts when it has this share of the line pixels
LINE_FAMILY_SHARE = 0.12


def _extract_levels(name, bgr, lab, plot_box, interior, detection, speed_axis, torque_axis,
                    options) -> MapImageExtraction:
    """Samples on the iso-efficiency lines of a map drawn without colours.

    The lines cut the plot into regions; thickened by :data:`LABEL_GAP_PX` they also close the
    gaps left for the labels. The lines are the pixels of ``options.line_colour`` (and dark
    lines that are not grid lines, such as the torque-limit curve, as barriers only) or, without
    it, dark and coloured pixels, refused when they come in more than one colour. Grid lines
    (straight lines across the whole plot) are never lines. The innermost region (enclosed,
    bordering one other region) holds the highest efficiencies; each region's depth from it
    (crossing one line per step) says between which levels it lies, and a line pixel between
    depths d and d+1 has level ``levels[-1 - d]``. The blank region above the torque limit (the
    one holding the frame's top-right corner, bordering many regions) is left out. This assumes
    one efficiency maximum.

    Samples are the levelled line pixels; the regions (between two levels, or beyond the end
    levels: at or above the highest, at or below the lowest) are kept per pixel for the round
    trip and the usable share.
    """
    levels = sorted(float(v) for v in options.levels)
    ix0, iy0, ix1, iy1 = interior
    lab_in = lab[iy0:iy1, ix0:ix1]
    line, barrier_only = _iso_line_mask(name, lab_in, options.line_colour)
    k = 2 * LABEL_GAP_PX + 1
    barrier = cv2.dilate((line | barrier_only).astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    n, labels, stats, _ = cv2.connectedComponentsWithStats((~barrier).astype(np.uint8), connectivity=4)
    h, w = line.shape
    big = np.zeros(n, dtype=bool)
    # small regions are label interiors and slivers between a label and its line
    big[1:] = stats[1:, cv2.CC_STAT_AREA] >= max(100, 0.002 * h * w)
    labels = np.where(big[labels], labels, 0)
    all_pairs = _adjacent_regions(labels, LABEL_GAP_PX + 3)
    blank = _blank_region(labels, all_pairs)
    pairs = {p: c for p, c in all_pairs.items() if blank not in p} if blank else all_pairs
    low_edges = np.zeros_like(line)
    band = max(3, w // 20)
    low_edges[:, :band] = True
    if torque_axis.value(iy1) >= -1e-9:  # the torque axis starts at zero or above: its bottom is low too
        low_edges[-max(3, h // 20):, :] = True
    island_label, depth = _region_depths(labels, pairs, blank, line, levels, low_edges)
    max_depth = max(depth.values()) if depth else 0
    if island_label is None or max_depth not in (len(levels) - 1, len(levels)):
        raise InputError(f"{name}: found {max_depth + 1 if depth else 0} nested iso-efficiency lines for "
                         f"{len(levels)} `levels`; check `levels` (every drawn line, low to high), `line_colour` and "
                         "`plot_box` (the lines must split the plot into regions, ended by the frame or a drawn "
                         "torque-limit line)")
    value = _line_values(labels, depth, line, levels)
    cls = np.where(np.isfinite(value), -1, REASONS.index("background")).astype(np.int8)
    cls[line & ~np.isfinite(value)] = REASONS.index("dark")
    if np.count_nonzero(cls < 0) < 50:
        raise InputError(f"{name}: no iso-efficiency line could be given a level; check `levels` and `plot_box`")
    region_value, region_censored = _region_values(labels, depth, levels)
    open_levels, open_regions = _open_levels(labels, depth, levels, blank, all_pairs)
    # the fit gets the lines (exact values); the regions, bounds only beyond the end levels, are
    # for the round trip (inside an open top level a one-sided bound would let the surface rise
    # without limit)
    samples, stride = _sample(value, np.zeros(value.shape, np.int8), interior, speed_axis, torque_axis,
                              options.max_samples)
    blank_mask = labels == blank if blank else np.zeros_like(line)
    island = _region_island(labels == island_label, blank_mask, interior, speed_axis, torque_axis, levels[-1],
                            closed=island_label not in open_regions)
    detection = dict(detection, colorbar_box="none (iso-line levels)",
                     lines=f"colour {options.line_colour}" if options.line_colour else "dark and coloured lines")
    warnings = [] if max_depth == len(levels) else [
        "no region below the lowest level was found: the lowest line may be missing or cut by the frame"]
    if open_levels:
        warnings.append(f"iso-efficiency level(s) {', '.join(f'{v:g}' for v in open_levels)} % end at the frame or "
                        "the blank region (open)" + ("; the island inside the highest level is open: its centroid is "
                                                     "not the map's centre" if levels[-1] in open_levels else ""))
    ext = MapImageExtraction(samples, name, bgr, plot_box, None, detection, speed_axis, torque_axis, cls,
                             interior, stride, island, levels=levels, warnings=warnings,
                             pixel_value=region_value.astype(np.float32), pixel_censored=region_censored,
                             open_levels=open_levels)
    in_regions = (labels > 0) & (labels != blank)
    closed_share = float(np.mean((region_censored[in_regions] == 0))) if in_regions.any() else 0.0
    ext.checks = [
        at_least("usable_fraction", closed_share, MIN_USABLE_FRACTION_LINES,
                 f"only {100 * closed_share:.0f} % of the plot lies between two levelled iso-lines (the rest is "
                 "beyond the end levels, where the picture gives only a bound): too little of the map to fit; "
                 "give more `levels` or a picture that shows more of the map"),
        _island_check(island),
    ]
    return ext


def _iso_line_mask(name: str, lab_in: np.ndarray, colour: str | None) -> tuple[np.ndarray, np.ndarray]:
    """``(line, barrier_only)``: the iso-efficiency line pixels, and other pixels that close
    regions without carrying a level (dark curves such as the torque limit, with a line colour)."""
    L, chroma = lab_in[:, :, 0], np.hypot(lab_in[:, :, 1], lab_in[:, :, 2])
    # grid lines are found among all greys darker than the background (a thin black line is
    # drawn grey where it falls between pixel columns), then left out of the dark curves
    grid = _straight_lines((L < 85) & (chroma < 20))
    dark = (L < 60) & (chroma < 20) & ~grid
    if colour is not None:
        target = parse_colour(colour)
        t_chroma = float(np.hypot(target[1], target[2]))
        if t_chroma >= 15.0:
            dot = (lab_in[:, :, 1] * target[1] + lab_in[:, :, 2] * target[2]) / np.maximum(chroma * t_chroma, 1e-6)
            line = (chroma >= max(10.0, LINE_CHROMA_SHARE * t_chroma)) & (dot >= np.cos(np.radians(LINE_HUE_DEG)))
        else:
            line = (np.abs(L - target[0]) < LINE_LIGHTNESS) & (chroma < 15.0)
        line &= ~_straight_lines(line)
        if np.count_nonzero(line) < 50:
            raise InputError(f"{name}: no line of colour {colour} in the plot; check `line_colour` (the colour of the "
                             "iso-efficiency lines)")
        return line, _limit_curves(_long_curves(dark & ~line), line)
    # light dotted grid lines stay out by lightness; straight lines across the plot are the grid
    coloured = (chroma > 30) & (L < 85)
    line = ((L < 70) & (chroma <= 30) & ~grid) | coloured
    line &= ~_straight_lines(line)
    families = _line_families(lab_in, line)
    if len(families) > 1:
        raise InputError(f"{name}: the plot has lines in {len(families)} colours ({', '.join(families)}): iso-efficiency "
                         "lines and other lines (iso-power, torque limit) cannot be told apart; give `line_colour` "
                         "COLOUR, the colour of the iso-efficiency lines")
    return line, np.zeros_like(line)


def _long_curves(mask: np.ndarray) -> np.ndarray:
    """The connected pieces of ``mask`` that reach across a fifteenth of the plot's diagonal and
    40 px or more: a torque-limit curve, even cut into pieces where grid lines cross it; not
    dashes, dots or text."""
    # pieces 4 px apart or less are one curve (cut by a grid line or a line drawn over it)
    joined = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(joined, connectivity=8)
    h, w = mask.shape
    reach = np.hypot(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]) >= max(40.0, np.hypot(h, w) / 15)
    reach[0] = False
    return reach[labels] & mask


def _limit_curves(curves: np.ndarray, line: np.ndarray) -> np.ndarray:
    """The pieces of ``curves`` with (almost) no iso-efficiency line above them: a torque limit
    ends the lines, an iso-power curve of the same darkness has lines on both sides and must
    not close regions."""
    joined = cv2.dilate(curves.astype(np.uint8), np.ones((5, 5), np.uint8))
    n, labels = cv2.connectedComponents(joined, connectivity=8)
    keep = np.zeros(n, dtype=bool)
    ly, lx = np.nonzero(line)
    for k in range(1, n):
        ys, xs = np.nonzero(labels == k)
        top = np.full(line.shape[1], -1)
        np.maximum.at(top, xs, line.shape[0] - ys)  # highest pixel of the curve per column (flipped)
        top = np.where(top >= 0, line.shape[0] - top, -1)
        span = top[lx] >= 0
        above = np.count_nonzero(span & (ly < top[lx] - 2 * LABEL_GAP_PX - 2))
        keep[k] = above <= 0.03 * max(ly.size, 1)
    return keep[labels] & curves


def _straight_lines(mask: np.ndarray) -> np.ndarray:
    """Pixels of ``mask`` on rows or columns that it covers for half their length or more, from
    within a tenth of one end of the plot to within a tenth of the other: grid lines, not curves
    (a torque limit's flat part starts at one side and ends inside)."""
    out = np.zeros_like(mask)
    for axis in (0, 1):
        m = mask if axis == 0 else mask.T
        n = m.shape[1]
        cover = m.mean(axis=1)
        first = np.argmax(m, axis=1)
        last = n - 1 - np.argmax(m[:, ::-1], axis=1)
        rows = (cover >= 0.5) & (first <= 0.1 * n) & (last >= 0.9 * n)
        rows = rows | np.roll(rows, 1) | np.roll(rows, -1)
        hit = rows[:, None] & m
        out |= hit if axis == 0 else hit.T
    return out


def _line_families(lab_in: np.ndarray, line: np.ndarray) -> list[str]:
    """Colour families among the line pixels (``dark`` and hue sectors), each with at least
    :data:`LINE_FAMILY_SHARE` of them."""
    px = lab_in[line]
    if px.shape[0] < 50:
        return []
    chroma = np.hypot(px[:, 1], px[:, 2])
    hue = (np.degrees(np.arctan2(px[:, 2], px[:, 1])) + 360.0) % 360.0
    # CIE Lab hue angles: red near 40 degrees, yellow 90, green 135-180, cyan 220, blue 270-300
    names = ("pink", "red", "yellow", "green", "teal", "cyan", "blue", "purple")
    sector = ((hue + 22.5) // 45).astype(int) % 8
    out = []
    total = px.shape[0]
    if np.mean(chroma < 20) >= LINE_FAMILY_SHARE:
        out.append("dark")
    counts = np.bincount(sector[chroma >= 20], minlength=8)
    # a line's anti-aliased rim spreads into the neighbouring hue sector: sectors merge with a
    # larger neighbour
    for s in np.argsort(-counts):
        if counts[s] >= LINE_FAMILY_SHARE * total and counts[(s - 1) % 8] <= counts[s] >= counts[(s + 1) % 8]:
            out.append(names[s])
    return out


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


def _region_depths(labels, pairs, blank, line, levels, low_edges=None) -> tuple[int | None, dict[int, int]]:
    """The innermost region and each region's number of line crossings from it.

    Any region could be the innermost one: it must give between ``len(levels) - 1`` and
    ``len(levels)`` crossings to the farthest region. Of those, an enclosed root (bordering one
    region, the blank one aside: an island) wins, then one that nests every level. Lines that run
    close together merge where they converge (low torque), which can join the regions into a ring
    with no enclosed region, and both ends of a chain of open levels are enclosed; there the
    motor's efficiency falling towards zero speed and zero torque decides: the root whose regions
    along ``low_edges`` (the low-speed edge, and the zero-torque edge when the axis starts at
    zero) are the deepest wins. Last, the root whose levelled lines a quadratic surface in speed
    and torque fits best (a wrong choice gives the lines levels that rise and fall across the map).
    """
    neighbours: dict[int, set[int]] = {}
    for a, b in pairs:
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    edge_regions = labels[low_edges] if low_edges is not None else np.empty(0, labels.dtype)
    edge_regions = edge_regions[(edge_regions > 0) & (edge_regions != blank)]
    best, best_key = (None, {}), (False, False, -np.inf, -np.inf)
    for r in sorted(neighbours):
        if r == blank:
            continue
        depth = _bfs(neighbours, r)
        top = max(depth.values())
        if top not in (len(levels) - 1, len(levels)):
            continue
        if edge_regions.size:
            table = np.zeros(labels.max() + 1)
            for q, d in depth.items():
                table[q] = d
            low = round(float(table[edge_regions].mean()) - top, 1)  # 0: the edges are the deepest
        else:
            low = 0.0
        key = (len(neighbours[r]) == 1, top == len(levels), low, -_quadratic_rms(_line_values(labels, depth, line, levels)))
        if key > best_key:
            best, best_key = (r, depth), key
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
                   torque_axis: AxisMap, level: float, closed: bool = True) -> dict[str, Any]:
    ys, xs = np.nonzero(mask)
    cx, cy = xs.mean(), ys.mean()
    px, py = interior[0] + cx, interior[1] + cy
    h, w = mask.shape
    return {
        "speed_rpm": float(speed_axis.value(px)),
        "torque_nm": float(torque_axis.value(py)),
        "efficiency_pct": float(level),
        "threshold_pct": float(level),
        "area_px": int(xs.size),
        "pixel": [float(px), float(py)],
        "method": "centroid of the region inside the innermost (highest-level) iso-line"
                  + ("" if closed else " (open: the line ends at the frame or the blank region)"),
        "touches_edge": not closed,
        "closed": bool(closed),
        "inside_px": _distance_to_mask(mask, cx, cy),
        "frame_margin": float(min(cx, cy, w - 1 - cx, h - 1 - cy) / max(min(w, h), 1)),
    }


def _region_values(labels, depth, levels) -> tuple[np.ndarray, np.ndarray]:
    """What each region says: between two levels (their midpoint), inside the highest level (at
    or above it, censored +1), outside the lowest (at or below it, censored -1)."""
    k = len(levels)
    table = np.full(labels.max() + 1, np.nan)
    cens = np.zeros(labels.max() + 1, dtype=np.int8)
    for r, d in depth.items():
        if d == 0:
            table[r], cens[r] = levels[-1], 1
        elif d >= k:
            table[r], cens[r] = levels[0], -1
        else:
            table[r] = 0.5 * (levels[k - 1 - d] + levels[k - d])
    table[0] = np.nan
    cens[0] = 0
    return table[labels], cens[labels]


def _open_levels(labels, depth, levels, blank, pairs) -> tuple[list[float], set[int]]:
    """Levels whose line ends at the frame or the blank region: the regions inside the level
    (depth <= d) touch the plot's edge or border the blank region. Also the open regions."""
    h, w = labels.shape
    m = LABEL_GAP_PX + 3
    edge = np.zeros_like(labels, dtype=bool)
    edge[:m], edge[-m:], edge[:, :m], edge[:, -m:] = True, True, True, True
    at_edge = set(int(v) for v in np.unique(labels[edge]) if v > 0 and v != blank)
    by_blank = {a if b == blank else b for a, b in pairs if blank and blank in (a, b)}
    open_regions = at_edge | by_blank
    out = []
    k = len(levels)
    for d in range(min(k, max(depth.values()) + 1)):
        inside = {r for r, dd in depth.items() if dd <= d}
        if inside & open_regions:
            out.append(levels[k - 1 - d])
    return sorted(out), open_regions


# --------------------------------------------------------------------------------------------
# round trip: the fitted surface drawn back through the picture's colour bar


def _render(ext: MapImageExtraction, model: np.ndarray) -> np.ndarray:
    """Model values as the picture would show them: through the colour bar's palette (clipped to
    its range, banded bars at band midpoints or at a triangle's end value), or for an iso-line
    map as the interval between levels (midpoint; the end level beyond the ends)."""
    if ext.levels is not None:
        lv = np.asarray(ext.levels, dtype=float)
        j = np.clip(np.searchsorted(lv, model, side="right") - 1, 0, len(lv) - 2)
        mid = 0.5 * (lv[j] + lv[j + 1])
        return np.where(model < lv[0], lv[0], np.where(model >= lv[-1], lv[-1], mid))
    p = ext.palette
    out = p.render(model)
    if p.banded:
        lo, hi = p.value_range
        if np.any(p.censored < 0):
            out = np.where(model < lo, lo, out)
        if np.any(p.censored > 0):
            out = np.where(model > hi, hi, out)
    return out


def _intervals(ext: MapImageExtraction, values: np.ndarray, censored: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What each pixel says as an interval ``[low, high]``: its value (continuous bar), its band
    (banded bar, iso-line regions), one-sided where censored."""
    low, high = values.astype(float).copy(), values.astype(float).copy()
    edges = np.asarray(ext.levels, dtype=float) if ext.levels is not None else ext.palette.edges
    if edges is not None:
        mids = 0.5 * (edges[1:] + edges[:-1])
        j = np.clip(np.searchsorted(mids, values - 1e-3), 0, len(mids) - 1)
        inside = np.abs(mids[j] - values) < 1e-3
        low = np.where(inside, edges[j], low)
        high = np.where(inside, edges[j + 1], high)
    low = np.where(censored < 0, -np.inf, low)
    high = np.where(censored > 0, np.inf, high)
    return low, high


def _round_trip(ext: MapImageExtraction, eta_model: Callable) -> dict[str, Any]:
    """Pixel-by-pixel comparison of the surface drawn through the picture's colour bar with what
    the picture shows.

    Over every pixel with a value (kept pixels; iso-line maps: the regions between and beyond
    the lines), every second row and column, the surface clipped to the bar's range is compared
    with the pixel's interval (a continuous bar's value, a band's edges, one-sided where
    censored): the mean and 90th percentile of the distance outside it (percentage points), the
    share of pixels drawn in their own band (banded bars, iso-line maps) and, for colour bars,
    the median Delta E between the colour the bar gives the surface and the pixel's colour.
    """
    ix0, iy0 = ext.interior[:2]
    v = ext.pixel_value
    ok = np.isfinite(v)
    ok[1::2, :] = False
    ok[:, 1::2] = False
    ys, xs = np.nonzero(ok)
    if ext.levels is not None:
        span = float(ext.levels[-1] - ext.levels[0])
    else:
        lo, hi = ext.palette.value_range
        span = float(hi - lo)
    out: dict[str, Any] = {"n_pixels": int(xs.size), "limit_pct": MAX_ROUND_TRIP_SHARE * span}
    if xs.size == 0:
        return out | {"mean_abs_pct": float("inf"), "p90_abs_pct": None, "band_match_share": None,
                      "median_delta_e": None, "peak_gap_bands": None}
    model = np.asarray(eta_model(ext.speed_axis.value(ix0 + xs), ext.torque_axis.value(iy0 + ys)), dtype=float)
    shown = model if ext.levels is not None else np.clip(model, *ext.palette.value_range)
    low, high = _intervals(ext, v[ys, xs], ext.pixel_censored[ys, xs])
    diff = np.maximum(np.maximum(low - shown, shown - high), 0.0)
    out["mean_abs_pct"] = float(diff.mean())
    out["p90_abs_pct"] = float(np.percentile(diff, 90))
    banded = ext.levels is not None or ext.palette.banded
    out["band_match_share"] = float(np.mean(diff <= 1e-9)) if banded else None
    out["median_delta_e"] = None
    out["peak_gap_bands"] = _peak_gap(ext, v[ys, xs], model) if _equal_steps_assumed(ext) else None
    if ext.palette is not None:
        p = ext.palette
        rendered = _render(ext, model)
        order = np.argsort(p.values_pct, kind="stable")
        pos = np.clip(np.searchsorted(p.values_pct[order], rendered), 0, len(order) - 1)
        colour = p.lab[order][pos]
        lab_px = bgr_to_lab(ext.image_bgr[iy0 + ys, ix0 + xs][None, :, :])[0]
        out["median_delta_e"] = float(np.median(np.linalg.norm(lab_px - colour, axis=1)))
    return out


def _equal_steps_assumed(ext: MapImageExtraction) -> bool:
    """A banded bar read linearly whose bands all have the same height (the bar does not show
    whether the steps are equal)."""
    p = ext.palette
    if p is None or not p.banded or p.mapping != "linear" or len(p.band_heights_px) < 3:
        return False
    heights = np.asarray(p.band_heights_px[1:-1], dtype=float)
    return bool(heights.max() <= 1.25 * heights.min() + 2)


def _peak_gap(ext: MapImageExtraction, values: np.ndarray, model: np.ndarray) -> float:
    """How many bands the surface's maximum over the kept pixels stays below the lower edge of
    the highest band holding 0.5 % of them or more (negative: it reaches into it)."""
    edges = ext.palette.edges
    mids = 0.5 * (edges[1:] + edges[:-1])
    counts = np.array([np.count_nonzero(np.abs(values - m) < 1e-3) for m in mids])
    top = int(np.max(np.nonzero(counts >= 0.005 * max(counts.sum(), 1))[0]))
    return float((edges[top] - np.max(model)) / (edges[top + 1] - edges[top]))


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
    if ext.pixel_censored is not None:
        # censored pixels hatched: blue at the low end, yellow at the high end
        h, w = region.shape[:2]
        yy, xx = np.mgrid[0:h, 0:w]
        hatch = ((xx + yy) % 8) < 2
        for side, colour in ((-1, (230, 120, 20)), (1, (20, 220, 240))):
            m = (ext.pixel_censored == side) & hatch & np.isfinite(ext.pixel_value)
            region[m] = colour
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
    lines = [f"kept {counts['kept']} px, rejected {counts['rejected']} px (red); censored hatched (blue low, yellow high); "
             f"{len(ext.samples)} samples (white dots); + island centre ({'closed' if ext.island.get('closed') else 'open'})"]
    if eta_model is not None:
        rt = ext.round_trip if ext.round_trip is not None else _round_trip(ext, eta_model)
        match = rt.get("band_match_share")
        lines.append(f"dark blue: fitted contours; round trip |fit - picture| mean {rt['mean_abs_pct']:.2f} points "
                     f"(limit {rt['limit_pct']:.3g})" + ("" if match is None else f", same band {100 * match:.0f} %"))
    for i, text in enumerate(lines):
        org = (8, 18 + 18 * i)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 3, cv2.LINE_AA)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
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
    elif ext.palette.edges is not None:
        levels = list(ext.palette.edges[1:-1])
    else:
        lo, hi = ext.palette.value_range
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
