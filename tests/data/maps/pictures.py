"""Efficiency-map pictures for the picture-reading tests, drawn WITHOUT ``ecobench.synth.map_image``.

Every picture is drawn here with matplotlib's own calls (``pcolormesh`` with flat cells,
``contourf`` over even or uneven levels with matplotlib's default colour bar, ``contour`` lines in
chosen colours, ``imshow``), in colour maps, styles, fonts, resolutions and encodings the
project's generator does not use (Pillow JPEG instead of OpenCV, ``extend`` triangles, grey
grids, black grids, iso-power lines...). The underlying tables are either a loss model of a hub
motor (:func:`loss_model_map`) or real NREL ADVISOR motor maps copied into ``advisor/`` (see
``README.md`` there for provenance and licence).

Each drawing function returns a :class:`Picture`: the file, what to tell the reader (ranges,
levels, line colour) and the table the picture was drawn from, so a test can compare the fit
from the picture with the fit of the table over the values the picture can show
(:meth:`Picture.reference_samples`).

Everything is deterministic (no random element); regenerate any picture by calling its function.

>>> Picture.__name__
'Picture'
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib import colormaps, rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure
from scipy.interpolate import RegularGridInterpolator

HERE = Path(__file__).resolve().parent
ADVISOR = HERE / "advisor"
RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)

#: a parula-like map from its published anchor colours (MATLAB's default since R2014b)
PARULA_ANCHORS = [(0.2422, 0.1504, 0.6603), (0.2810, 0.3228, 0.9579), (0.1786, 0.5289, 0.9682),
                  (0.0689, 0.6948, 0.8394), (0.2161, 0.7843, 0.5923), (0.6720, 0.7793, 0.2227),
                  (0.9970, 0.7659, 0.2199), (0.9769, 0.9839, 0.0805)]


def parula_like() -> LinearSegmentedColormap:
    return LinearSegmentedColormap.from_list("parula_anchors", PARULA_ANCHORS, N=256)


def cmap(name: str):
    return parula_like() if name == "parula" else colormaps[name]


# ---------------------------------------------------------------------------------------------
# underlying maps


@dataclass(frozen=True)
class LossModelMap:
    """Hub-motor efficiency from a loss model: ``eta = P / (P + a T^2 + b w^1.5 + c w^3 + d)``.

    Not a paraboloid: efficiency falls steeply towards zero speed and zero torque (censored at
    the bottom of a 40-96 % colour bar) and slowly at high torque. Torque limit ``min(Tmax, Pmax / w)``.
    """

    copper_w_per_nm2: float = 0.02
    iron_w: float = 0.03  # times w^1.5 (w in rad/s)
    windage_w: float = 0.001  # times w^3 (a loss rising faster than w^2 puts the peak inside the map)
    constant_w: float = 20.0
    torque_max_nm: float = 180.0
    power_max_w: float = 9000.0

    def efficiency_pct(self, speed_rpm, torque_nm):
        w = np.maximum(np.asarray(speed_rpm, float), 1e-6) / RPM_PER_RAD_S
        t = np.maximum(np.asarray(torque_nm, float), 1e-6)
        p = t * w
        loss = self.copper_w_per_nm2 * t**2 + self.iron_w * w**1.5 + self.windage_w * w**3 + self.constant_w
        return 100.0 * p / (p + loss)

    def torque_limit_nm(self, speed_rpm):
        w = np.maximum(np.asarray(speed_rpm, float), 1e-6) / RPM_PER_RAD_S
        return np.minimum(self.torque_max_nm, self.power_max_w / w)


@dataclass(frozen=True, eq=False)
class AdvisorMap:
    """A real ADVISOR motor map (motoring half), bilinear between its grid points, and its
    continuous torque limit scaled by ``limit_factor``."""

    name: str
    speed_rpm: np.ndarray
    torque_nm: np.ndarray
    grid_pct: np.ndarray  # [torque, speed]
    limit_speed_rpm: np.ndarray
    limit_torque_nm: np.ndarray

    def efficiency_pct(self, speed_rpm, torque_nm):
        n = np.clip(np.asarray(speed_rpm, float), self.speed_rpm[0], self.speed_rpm[-1])
        t = np.clip(np.asarray(torque_nm, float), self.torque_nm[0], self.torque_nm[-1])
        f = RegularGridInterpolator((self.torque_nm, self.speed_rpm), self.grid_pct)
        return f(np.stack([t, n], axis=-1))

    def torque_limit_nm(self, speed_rpm):
        return np.interp(np.asarray(speed_rpm, float), self.limit_speed_rpm, self.limit_torque_nm)


def advisor_map(name: str, limit_factor: float = 1.0) -> AdvisorMap:
    """``MC_<name>`` from ``advisor/``: speed rows in rad/s, torque columns in Nm, efficiency a
    fraction; the zero-speed row and zero/negative torque columns (ADVISOR placeholders and the
    generating half) are left out."""
    raw = pd.read_csv(ADVISOR / f"MC_{name}_eff_map.csv")
    speed = raw.iloc[:, 0].to_numpy(float) * RPM_PER_RAD_S
    torque = np.array([float(c) for c in raw.columns[1:]])
    eff = raw.iloc[:, 1:].to_numpy(float) * 100.0
    rows, cols = speed > 0, torque > 0
    lim = pd.read_csv(ADVISOR / f"MC_{name}_max_torque.csv")
    return AdvisorMap(name, speed[rows], torque[cols], eff[np.ix_(rows, cols)].T,
                      lim["speed_rad_s"].to_numpy(float) * RPM_PER_RAD_S, lim["max_trq_Nm"].to_numpy(float) * limit_factor)


# ---------------------------------------------------------------------------------------------
# what a picture is, and what its reference fit is


@dataclass
class Picture:
    """A drawn picture, the options to read it, and the table it was drawn from."""

    path: Path
    kind: str  # "continuous" | "banded" | "lines"
    speed_range: tuple[float, float]
    torque_range: tuple[float, float]
    colorbar_range: tuple[float, float] | None = None
    #: band edges as drawn (banded pictures)
    band_edges: list[float] | None = None
    #: iso-efficiency levels as drawn (line pictures)
    line_levels: list[float] | None = None
    line_colour: str | None = None
    #: the table drawn: speed_rpm, torque_nm, efficiency_pct of the feasible points, uniform in
    #: speed and torque (so each point stands for the same picture area)
    table: pd.DataFrame = field(default_factory=pd.DataFrame, repr=False)

    def options(self, **overrides) -> dict:
        """Keyword arguments of :class:`ecobench.data.map_image.ImageOptions` to read the picture."""
        opts = {"speed_range": self.speed_range, "torque_range": self.torque_range}
        if self.kind == "lines":
            opts["levels"] = list(self.line_levels)
            if self.line_colour is not None:
                opts["line_colour"] = self.line_colour
        else:
            opts["colorbar_range"] = self.colorbar_range
            if self.band_edges is not None:
                opts["colorbar_levels"] = list(self.band_edges)
        return opts | overrides

    def cli_args(self, levels: bool = True) -> list[str]:
        """``ecobench fit-efficiency`` options that read the picture."""
        args = ["--speed-range", *(f"{v:g}" for v in self.speed_range),
                "--torque-range", *(f"{v:g}" for v in self.torque_range)]
        if self.kind == "lines":
            args += ["--levels", ",".join(f"{v:g}" for v in self.line_levels)]
            if self.line_colour is not None:
                args += ["--line-colour", self.line_colour]
        else:
            args += ["--colorbar-range", *(f"{v:g}" for v in self.colorbar_range)]
            if levels and self.band_edges is not None:
                args += ["--colorbar-levels", ",".join(f"{v:g}" for v in self.band_edges)]
        return args

    def censoring_bounds(self) -> tuple[float, float]:
        """Below the first / above the second value the picture only says "at or beyond"."""
        if self.kind == "lines":
            return self.line_levels[0], self.line_levels[-1]
        if self.kind == "banded":
            return self.band_edges[1], self.band_edges[-2]
        return self.colorbar_range

    def reference_samples(self) -> pd.DataFrame:
        """The table over what the picture can show: values at or beyond the censoring bounds
        become censored at the bound (``censored`` -1 / +1), others stay exact."""
        lo, hi = self.censoring_bounds()
        eta = self.table["efficiency_pct"].to_numpy(float)
        cens = np.where(eta <= lo, -1, np.where(eta >= hi, 1, 0))
        return self.table.assign(efficiency_pct=np.clip(eta, lo, hi), censored=cens)


def _table(known, speed_range, torque_range, n_speed=161, n_torque=121, drawn=None) -> pd.DataFrame:
    n, t = np.meshgrid(np.linspace(*speed_range, n_speed), np.linspace(*torque_range, n_torque))
    ok = (t <= known.torque_limit_nm(n)) & (n > 0) & (t > 0)
    eta = known.efficiency_pct(n, t)
    if drawn is not None:
        ok &= drawn(eta)
    return pd.DataFrame({"speed_rpm": n[ok], "torque_nm": t[ok], "efficiency_pct": eta[ok]})


def _save(fig: Figure, path: Path, dpi: float, quality: int | None = None) -> None:
    FigureCanvasAgg(fig)
    kwargs = {"pil_kwargs": {"quality": quality}} if quality is not None else {}
    fig.savefig(path, dpi=dpi, **kwargs)


# ---------------------------------------------------------------------------------------------
# (1) continuous pcolormesh


def pcolormesh_picture(path, known=None, *, cmap_name="jet", cell=(10.0, 2.5), speed_range=(0.0, 800.0),
                       torque_range=(0.0, 190.0), bar=(40.0, 96.0), size_in=(8.0, 6.0), dpi=100,
                       quality=None, grid_colour=None, style="default") -> Picture:
    """Flat ``pcolormesh`` cells (one colour each: long uniform strips where the map changes
    slowly), masked (white) above the torque limit, values beyond the bar drawn in its end
    colours (``vmin``/``vmax``), matplotlib's default colour bar."""
    known = known or LossModelMap()
    path = Path(path)
    edges_n = np.arange(speed_range[0], speed_range[1] + 1e-9, cell[0])
    edges_t = np.arange(torque_range[0], torque_range[1] + 1e-9, cell[1])
    cn, ct = 0.5 * (edges_n[1:] + edges_n[:-1]), 0.5 * (edges_t[1:] + edges_t[:-1])
    nn, tt = np.meshgrid(cn, ct)
    eta = known.efficiency_pct(nn, tt)
    feasible = tt <= known.torque_limit_nm(nn)
    with rc_context({"font.family": "serif", "font.size": 9} if style == "default" else {}):
        fig = Figure(figsize=size_in)
        ax = fig.add_subplot(111)
        mesh = ax.pcolormesh(edges_n, edges_t, np.ma.masked_where(~feasible, eta), cmap=cmap(cmap_name),
                             vmin=bar[0], vmax=bar[1], shading="flat")
        if grid_colour is not None:
            ax.grid(True, color=grid_colour, linewidth=0.7)
        ax.set_xlim(*speed_range)
        ax.set_ylim(*torque_range)
        ax.set_xlabel("Motor speed [rpm]")
        ax.set_ylabel("Shaft torque [N m]")
        ax.set_title("Efficiency (pcolormesh)")
        fig.colorbar(mesh, ax=ax, label="efficiency [%]")
        _save(fig, path, dpi, quality)
    table = pd.DataFrame({"speed_rpm": nn[feasible], "torque_nm": tt[feasible], "efficiency_pct": eta[feasible]})
    return Picture(path, "continuous", speed_range, torque_range, bar, table=table)


def imshow_picture(path, known=None, *, cmap_name="turbo", speed_range=(0.0, 800.0), torque_range=(0.0, 190.0),
                   bar=(40.0, 96.0), size_in=(7.0, 5.0), dpi=110, quality=None) -> Picture:
    """``imshow`` of a fine grid (bilinear resampling by matplotlib), NaN above the limit."""
    known = known or LossModelMap()
    path = Path(path)
    n = np.linspace(*speed_range, 321)
    t = np.linspace(*torque_range, 241)
    nn, tt = np.meshgrid(n, t)
    eta = np.where(tt <= known.torque_limit_nm(nn), known.efficiency_pct(nn, tt), np.nan)
    fig = Figure(figsize=size_in)
    ax = fig.add_subplot(111)
    im = ax.imshow(eta, origin="lower", extent=(*speed_range, *torque_range), aspect="auto",
                   cmap=cmap(cmap_name), vmin=bar[0], vmax=bar[1], interpolation="nearest")
    ax.set_xlabel("speed (rpm)")
    ax.set_ylabel("torque (Nm)")
    fig.colorbar(im, ax=ax)
    _save(fig, path, dpi, quality)
    ok = np.isfinite(eta) & (nn > 0) & (tt > 0)
    table = pd.DataFrame({"speed_rpm": nn[ok], "torque_nm": tt[ok], "efficiency_pct": eta[ok]})
    return Picture(path, "continuous", speed_range, torque_range, bar, table=table)


# ---------------------------------------------------------------------------------------------
# (2) and (3) banded contourf


def contourf_picture(path, known=None, *, levels=None, cmap_name="viridis", speed_range=(0.0, 800.0),
                     torque_range=(0.0, 190.0), extend="both", lines=True, labels=True, grid_colour="0.6",
                     size_in=(8.0, 6.0), dpi=100, quality=None, font="sans-serif", limit_line=True) -> Picture:
    """``contourf`` bands (matplotlib's default colour bar: every band the same height whatever
    its value span), optional black iso-lines with inline labels, a grey grid."""
    known = known or LossModelMap()
    levels = list(levels if levels is not None else np.arange(40.0, 96.1, 4.0))
    path = Path(path)
    n = np.linspace(*speed_range, 241)
    t = np.linspace(*torque_range, 201)
    nn, tt = np.meshgrid(n, t)
    eta = known.efficiency_pct(nn, tt)
    masked = np.ma.masked_where(tt > known.torque_limit_nm(nn), eta)
    with rc_context({"font.family": font, "font.size": 10}):
        fig = Figure(figsize=size_in)
        ax = fig.add_subplot(111)
        cs = ax.contourf(nn, tt, masked, levels=levels, cmap=cmap(cmap_name), extend=extend)
        if lines:
            cl = ax.contour(nn, tt, masked, levels=levels[1:-1], colors="k", linewidths=0.7)
            if labels:
                ax.clabel(cl, fmt="%g", fontsize=7, inline=True)
        if limit_line:
            ax.plot(n, known.torque_limit_nm(n), color="k", linewidth=1.5)
        if grid_colour is not None:
            ax.grid(True, color=grid_colour, linewidth=0.6)
            ax.set_axisbelow(False)
        ax.set_xlim(*speed_range)
        ax.set_ylim(*torque_range)
        ax.set_xlabel("Speed / rpm")
        ax.set_ylabel("Torque / Nm")
        ax.set_title("Motor + inverter efficiency")
        fig.colorbar(cs, ax=ax, label="%")
        _save(fig, path, dpi, quality)
    lo, hi = levels[0], levels[-1]
    drawn = None
    if extend in ("neither", "max"):
        drawn = lambda e: e >= lo  # noqa: E731  (values below the first level are left blank)
    table = _table(known, speed_range, torque_range, drawn=drawn)
    if extend in ("neither", "min"):
        table = table[table["efficiency_pct"] <= hi].reset_index(drop=True)
    return Picture(path, "banded", speed_range, torque_range, (lo, hi), band_edges=levels, table=table)


# ---------------------------------------------------------------------------------------------
# (4) iso-efficiency lines in one colour over iso-power lines in another


def iso_line_picture(path, known=None, *, levels=(80.0, 84.0, 87.0, 89.0, 91.0), line_colour="tab:blue",
                     power_colour="tab:red", power_kw=(2.0, 4.0, 6.0, 8.0), grid_colour="k",
                     speed_range=(0.0, 800.0), torque_range=(0.0, 190.0), size_in=(8.0, 6.0), dpi=100,
                     quality=None, limit_colour="k") -> Picture:
    """Labelled iso-efficiency lines of one colour, labelled iso-power lines of another, a black
    grid and the torque-limit line; no fill, no colour bar."""
    known = known or LossModelMap()
    path = Path(path)
    n = np.linspace(*speed_range, 321)[1:]
    t = np.linspace(*torque_range, 241)
    nn, tt = np.meshgrid(n, t)
    feasible = tt <= known.torque_limit_nm(nn)
    eta = np.ma.masked_where(~feasible, known.efficiency_pct(nn, tt))
    fig = Figure(figsize=size_in)
    ax = fig.add_subplot(111)
    if grid_colour is not None:
        ax.grid(True, color=grid_colour, linewidth=0.6)
    power = np.ma.masked_where(~feasible, nn / RPM_PER_RAD_S * tt / 1000.0)
    cp = ax.contour(nn, tt, power, levels=list(power_kw), colors=power_colour, linewidths=0.9, linestyles="--")
    ax.clabel(cp, fmt="%g kW", fontsize=7)
    ce = ax.contour(nn, tt, eta, levels=list(levels), colors=line_colour, linewidths=1.3)
    ax.clabel(ce, fmt="%g %%", fontsize=8, inline=True)
    if limit_colour is not None:
        ax.plot(n, known.torque_limit_nm(n), color=limit_colour, linewidth=1.6)
    ax.set_xlim(*speed_range)
    ax.set_ylim(*torque_range)
    ax.set_xlabel("n [rpm]")
    ax.set_ylabel("T [Nm]")
    ax.set_title("Controller efficiency and power")
    _save(fig, path, dpi, quality)
    table = _table(known, speed_range, torque_range)
    return Picture(path, "lines", speed_range, torque_range, line_levels=list(levels), line_colour=line_colour,
                   table=table)


# ---------------------------------------------------------------------------------------------
# hostile input


def huge_png_header(path, width: int, height: int) -> Path:
    """A valid 1-bit greyscale PNG of ``width`` x ``height`` pixels, all white, written row by row
    through zlib (a 30000 x 30000 one is about 170 kB on disk and 900 megapixels decoded)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    row = b"\x00" + b"\xff" * ((width + 7) // 8)
    comp = zlib.compressobj(9)
    parts = [comp.compress(row) for _ in range(height)]
    parts.append(comp.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", b"".join(parts)) + chunk(b"IEND", b"")
    Path(path).write_bytes(data)
    return Path(path)
