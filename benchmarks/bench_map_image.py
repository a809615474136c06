"""Benchmark of efficiency-map pictures (issue 4): speed and accuracy of extraction and fit.

Run: ``/work/venv/bin/python benchmarks/bench_map_image.py [--seeds N] [--repeats N]``

For each picture configuration (1000x800 unless said, drawn by ``ecobench.synth.map_image``
from seeded known maps) it prints:

1. time of ``extract_map_samples`` (median and max of repeats; target < 2 s at 1000x800);
2. median absolute error of the samples against the known map clipped to the colour-bar range
   (target <= 1 point continuous, <= half a band banded);
3. the paraboloid fitted from the picture against the one fitted from the underlying data
   (target: B0 within 1 point, centres within 2 % of the axis span);
4. the island centre against the maximum of the known map (iso-line maps: the centroid of the
   region inside the highest line, which is not the maximum when the map is skewed);
5. the same figures on real NREL ADVISOR maps (``../shared/data``) drawn as pictures.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ecobench.data.efficiency_map import load_efficiency_map
from ecobench.data.map_image import ImageOptions, extract_map_samples
from ecobench.fit.efficiency import fit_efficiency
from ecobench.synth.map_image import GridMap, MapImageSpec, render_map_image

ADVISOR = Path(__file__).resolve().parents[2] / "shared" / "data" / "motor_maps_advisor"
REAL_MAPS = ("MC_PM8", "MC_PM32", "MC_AC59", "MC_PM100_UQM", "MC_INSIGHT_draft", "MC_PRIUS_JPN")

CONFIGS = {
    "jet continuous PNG": MapImageSpec(cmap="jet"),
    "viridis continuous JPEG q75": MapImageSpec(cmap="viridis", fmt="jpg"),
    "parula-like continuous JPEG q75": MapImageSpec(cmap="parula", fmt="jpg"),
    "greys continuous PNG": MapImageSpec(cmap="greys"),
    "jet banded 4 % PNG": MapImageSpec(cmap="jet", style="banded"),
    "viridis banded 4 % JPEG q75": MapImageSpec(cmap="viridis", style="banded", fmt="jpg"),
    "greys banded 4 % JPEG q75": MapImageSpec(cmap="greys", style="banded", fmt="jpg"),
    "parula-like banded 7 % JPEG 640x480": MapImageSpec(cmap="parula", style="banded", fmt="jpg", width_px=640,
                                                        height_px=480, band_step_pct=7.0),
    "jet continuous JPEG 480x384": MapImageSpec(cmap="jet", fmt="jpg", width_px=480, height_px=384),
    "viridis horizontal bar PNG": MapImageSpec(cmap="viridis", colorbar_orientation="horizontal"),
    "iso-lines only (--levels) JPEG q75": MapImageSpec(style="lines", fmt="jpg"),
}


def _truth(truth, speed, torque):
    """What the picture can show: clipped to the colour bar (iso-line maps: the map itself)."""
    if truth.spec.style == "lines":
        return truth.known.efficiency_pct(speed, torque)
    return truth.clipped_truth(speed, torque)


def _truth_fit(truth):
    table = truth.known.table(np.linspace(0, 800, 81), np.linspace(0, 190, 77))
    table = table.assign(efficiency_pct=_truth(truth, table["speed_rpm"], table["torque_nm"]))
    return fit_efficiency(table).values


def _truth_peak(truth):
    n, t = np.meshgrid(np.linspace(0, 800, 401), np.linspace(0, 190, 381))
    ok = t <= truth.known.torque_limit_nm(n)
    eta = np.where(ok, truth.known.efficiency_pct(n, t), -np.inf)
    i = np.unravel_index(np.argmax(eta), eta.shape)
    return n[i], t[i]


def run(seeds: int, repeats: int) -> None:
    folder = Path(tempfile.mkdtemp(prefix="bench_map_image_"))
    print(f"{'configuration':38s} {'time med/max s':>15s} {'medAE':>6s} {'p95AE':>6s} {'dB0':>5s} "
          f"{'dNc %':>6s} {'dTc %':>6s} {'island dN/dT % span':>20s}")
    for name, spec in CONFIGS.items():
        times, med, p95, db0, dnc, dtc, isl = [], [], [], [], [], [], []
        for seed in range(seeds):
            truth = render_map_image(folder / f"m{seed}.{spec.fmt}", spec, seed=1000 + seed)
            if spec.style == "lines":
                opts = ImageOptions(speed_range=spec.speed_range, torque_range=spec.torque_range,
                                    levels=list(spec.line_levels))
            else:
                opts = ImageOptions(speed_range=spec.speed_range, torque_range=spec.torque_range,
                                    colorbar_range=spec.colorbar_range)
            for _ in range(repeats):
                t0 = time.perf_counter()
                ext = extract_map_samples(truth.path, opts)
                times.append(time.perf_counter() - t0)
            s = ext.samples
            err = np.abs(s["efficiency_pct"] - _truth(truth, s["speed_rpm"], s["torque_nm"]))
            med.append(float(np.median(err)))
            p95.append(float(np.percentile(err, 95)))
            ref, got = _truth_fit(truth), fit_efficiency(s).values
            db0.append(abs(got["b0_pct"] - ref["b0_pct"]))
            dnc.append(100 * abs(got["speed_center_rpm"] - ref["speed_center_rpm"]) / 800)
            dtc.append(100 * abs(got["torque_center_nm"] - ref["torque_center_nm"]) / 190)
            pn, pt = _truth_peak(truth)
            isl.append((100 * abs(ext.island["speed_rpm"] - pn) / 800, 100 * abs(ext.island["torque_nm"] - pt) / 190))
        size = f"{spec.width_px}x{spec.height_px}"
        print(f"{name:38s} {statistics.median(times):6.3f}/{max(times):6.3f}  {max(med):6.2f} {max(p95):6.2f} "
              f"{max(db0):5.2f} {max(dnc):6.2f} {max(dtc):6.2f} {max(i[0] for i in isl):9.2f}/{max(i[1] for i in isl):5.2f}"
              f"   ({size}, worst of {seeds} seeds)")


def _advisor_grid_map(name: str) -> GridMap:
    """A real NREL ADVISOR map (motoring region) with its torque envelope scaled to the grid's top."""
    emap = load_efficiency_map(ADVISOR / f"{name}_eff_map.csv")
    grid, trq = emap.grid_pct(), emap.torque_axis_nm
    keep = trq > 0
    lim = pd.read_csv(ADVISOR / f"{name}_max_torque.csv")
    lim_speed = lim.iloc[:, 0].to_numpy() * 60 / (2 * np.pi)
    lim_torque = lim.iloc[:, 1].to_numpy()
    lim_torque = lim_torque * trq[keep].max() / lim_torque.max()
    return GridMap(emap.speed_axis_rpm, trq[keep], grid[keep], lim_speed, lim_torque)


def run_real_maps() -> None:
    """Real ADVISOR maps drawn as pictures (shapes no seeded paraboloid has)."""
    if not ADVISOR.is_dir():
        print(f"(real maps skipped: {ADVISOR} not present)")
        return
    folder = Path(tempfile.mkdtemp(prefix="bench_map_image_real_"))
    print("\nreal NREL ADVISOR maps drawn as pictures, colour bar 50-100 %, 1000x800:")
    print(f"{'map / picture':44s} {'time s':>6s} {'medAE':>6s} {'p95AE':>6s} {'dB0':>6s} {'dNc %':>6s} {'dTc %':>6s}")
    for name in REAL_MAPS:
        gmap = _advisor_grid_map(name)
        sr = (0.0, float(np.ceil(gmap.speed_axis_rpm[-1] / 100) * 100))
        tr = (0.0, float(np.ceil(gmap.torque_axis_nm[-1] * 1.05)))
        for style, fmt, cmap in (("continuous", "jpg", "jet"), ("banded", "png", "viridis")):
            spec = MapImageSpec(cmap=cmap, style=style, fmt=fmt, speed_range=sr, torque_range=tr,
                                colorbar_range=(50.0, 100.0), band_step_pct=5.0)
            truth = render_map_image(folder / f"{name}_{style}.{fmt}", spec, known=gmap)
            t0 = time.perf_counter()
            ext = extract_map_samples(truth.path, ImageOptions(speed_range=sr, torque_range=tr, colorbar_range=(50, 100)))
            elapsed = time.perf_counter() - t0
            s = ext.samples
            err = np.abs(s["efficiency_pct"] - truth.clipped_truth(s["speed_rpm"], s["torque_nm"]))
            table = gmap.table(np.linspace(*sr, 81), np.linspace(*tr, 77))
            eta = truth.clipped_truth(table["speed_rpm"], table["torque_nm"])
            if style == "banded":  # filled contours leave the region below the lowest level blank
                eta = np.where(gmap.efficiency_pct(table["speed_rpm"], table["torque_nm"]) < 50.0, np.nan, eta)
            ref, got = fit_efficiency(table.assign(efficiency_pct=eta)).values, fit_efficiency(s).values
            print(f"{name + ' ' + style + ' ' + fmt:44s} {elapsed:6.3f} {np.median(err):6.2f} {np.percentile(err, 95):6.2f} "
                  f"{got['b0_pct'] - ref['b0_pct']:6.2f} {100 * (got['speed_center_rpm'] - ref['speed_center_rpm']) / sr[1]:6.2f} "
                  f"{100 * (got['torque_center_nm'] - ref['torque_center_nm']) / tr[1]:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    run(args.seeds, args.repeats)
    run_real_maps()


if __name__ == "__main__":
    main()
