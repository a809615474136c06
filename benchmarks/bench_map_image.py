"""Benchmark of efficiency-map pictures: speed and accuracy of extraction and fit (docs/method.md,
"Efficiency-map pictures").

Run: ``python benchmarks/bench_map_image.py [--seeds N] [--repeats N] [--only pictures|limits|synth|real]``

Part 0 (``pictures``): pictures drawn WITHOUT ``ecobench.synth.map_image``, by
``tests/data/maps/pictures.py`` (matplotlib's own pcolormesh / contourf / contour / imshow over a
loss model and real ADVISOR tables): per case the time of ``extract_map_samples``, the fitted B0
and centres against the same fit of the table the picture was drawn from over what the picture
can show (``Picture.reference_samples``), the round trip (mean distance between the surface drawn
through the picture's colour bar and each pixel's interval, and the share of pixels drawn in
their own band) and the checks that failed. Part 0b (``limits``): a 30000 x 30000 PNG refused
from its header, and an 8000 x 8000 PNG read with ``max_pixels`` raised (time, peak memory).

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
REPO = Path(__file__).resolve().parents[1]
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


def _test_pictures():
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location("map_pictures", REPO / "tests" / "data" / "maps" / "pictures.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def run_pictures(repeats: int) -> None:
    """Part 0: the pictures of tests/unit/test_map_image_pictures.py (and harder ones)."""
    from ecobench.fit.efficiency import FitOptions
    from ecobench.models.efficiency import paraboloid_pct

    P = _test_pictures()
    folder = Path(tempfile.mkdtemp(prefix="bench_map_pictures_"))
    uneven = [54.28, 70, 75, 80, 85, 90, 91, 92, 93, 94, 95, 96, 97, 98]
    pm25 = dict(speed_range=(0, 6000), torque_range=(0, 160))
    cases = {
        "(1) pcolormesh jet, loss model, 40-96": lambda: P.pcolormesh_picture(folder / "a.png"),
        "(1) pcolormesh jet, PM25, 60-90": lambda: P.pcolormesh_picture(folder / "b.png", P.advisor_map("PM25"), cell=(100, 2.5), bar=(60, 90), **pm25),
        "(1) pcolormesh jet, PM32ev, JPEG q75": lambda: P.pcolormesh_picture(folder / "c.jpg", P.advisor_map("PM32ev"), cell=(50, 2.5), speed_range=(0, 7500), torque_range=(0, 225), bar=(76, 94), quality=75),
        "(1) imshow turbo, loss model": lambda: P.imshow_picture(folder / "d.png"),
        "(2) contourf viridis+lines+grid, PM25 PNG": lambda: P.contourf_picture(folder / "e.png", P.advisor_map("PM25"), levels=list(range(66, 91, 2)), **pm25),
        "(2) contourf viridis+lines+grid, PM25 JPEG": lambda: P.contourf_picture(folder / "f.jpg", P.advisor_map("PM25"), levels=list(range(66, 91, 2)), quality=75, **pm25),
        "(2) contourf viridis+lines+grid, loss PNG": lambda: P.contourf_picture(folder / "g.png"),
        "(2) contourf viridis+lines+grid, loss JPEG": lambda: P.contourf_picture(folder / "g.jpg", quality=75),
        "(3) contourf turbo uneven, PM49": lambda: P.contourf_picture(folder / "h.png", P.advisor_map("PM49"), levels=uneven, cmap_name="turbo", speed_range=(0, 8500), torque_range=(0, 275), extend="neither", lines=False, grid_colour=None),
        "(3) contourf turbo uneven+lines, PM25": lambda: P.contourf_picture(folder / "h2.png", P.advisor_map("PM25"), levels=[60, 70, 75, 80, 82, 84, 85, 86, 87, 88, 89, 90], cmap_name="turbo", extend="neither", grid_colour="0.7", **pm25),
        "(3) contourf parula uneven, PM32ev JPEG": lambda: P.contourf_picture(folder / "i.jpg", P.advisor_map("PM32ev"), levels=[76, 84, 88, 90, 91, 92, 93, 94], cmap_name="parula", speed_range=(0, 7500), torque_range=(0, 225), extend="neither", quality=75),
        "(4) lines blue/red+black grid, PM25": lambda: P.iso_line_picture(folder / "j.png", P.advisor_map("PM25"), levels=(72, 78, 82, 85, 87, 88, 89), power_kw=(5, 10, 15, 20), **pm25),
        "(4) lines green/grey+grid, PM25 JPEG": lambda: P.iso_line_picture(folder / "k.jpg", P.advisor_map("PM25"), levels=(72, 78, 82, 85, 87, 88, 89), power_kw=(5, 10, 15, 20), quality=75, line_colour="#2ca02c", power_colour="0.5", **pm25),
        "(4) lines blue/red+grid, loss, closed top": lambda: P.iso_line_picture(folder / "l.png", levels=(70, 80, 86, 89, 91, 92.5, 93.3)),
        "(4) lines blue/red+grid, loss, open top": lambda: P.iso_line_picture(folder / "m.png"),
    }
    print(f"{'picture (part 0)':44s} {'read':11s} {'time s':>6s} {'dB0':>6s} {'dNc %':>6s} {'dTc %':>6s} "
          f"{'RT pts':>6s} {'limit':>5s} {'band':>5s}  failed checks / refusal")
    for name, make in cases.items():
        pic = make()
        variants = [("as drawn", {})]
        if pic.band_edges is not None:
            variants.append(("no levels", {"colorbar_levels": None}))
        if pic.line_colour is not None:
            variants.append(("no colour", {"line_colour": None}))
        for label, change in variants:
            fit_opts = [("", None)]
            if "loss" in name and pic.kind != "lines":
                fit_opts.append((" >=70", FitOptions(min_efficiency_pct=70.0)))
            for suffix, fopts in fit_opts:
                opts = ImageOptions(**pic.options(**change))
                times = []
                try:
                    for _ in range(repeats):
                        t0 = time.perf_counter()
                        ext = extract_map_samples(pic.path, opts)
                        times.append(time.perf_counter() - t0)
                except Exception as exc:  # a refusal is a result here
                    print(f"{name:44s} {label:11s} refused: {str(exc).split(': ', 1)[-1][:90]}")
                    break
                got = fit_efficiency(ext.samples, options=fopts).values
                ref = fit_efficiency(pic.reference_samples(), options=fopts).values
                checks = ext.check_fit(lambda n, t, g=got: paraboloid_pct(n, t, **g))
                rt = ext.round_trip
                failed = ", ".join(c.name for c in checks if not c.passed) or "-"
                band = "-" if rt["band_match_share"] is None else f"{rt['band_match_share']:.2f}"
                print(f"{name:44s} {label + suffix:11s} {statistics.median(times):6.3f} {got['b0_pct'] - ref['b0_pct']:+6.2f} "
                      f"{100 * (got['speed_center_rpm'] - ref['speed_center_rpm']) / np.ptp(pic.speed_range):+6.2f} "
                      f"{100 * (got['torque_center_nm'] - ref['torque_center_nm']) / np.ptp(pic.torque_range):+6.2f} "
                      f"{rt['mean_abs_pct']:6.2f} {rt['limit_pct']:5.2f} {band:>5s}  {failed}")


def run_limits() -> None:
    """Part 0b: the size limit is read from the header; large pictures are read reduced."""
    import subprocess
    import sys

    P = _test_pictures()
    folder = Path(tempfile.mkdtemp(prefix="bench_map_limits_"))
    bomb = P.huge_png_header(folder / "bomb.png", 30000, 30000)
    t0 = time.perf_counter()
    try:
        extract_map_samples(bomb, ImageOptions(speed_range=(0, 1), torque_range=(0, 1), colorbar_range=(40, 96)))
    except Exception as exc:
        elapsed = time.perf_counter() - t0
        print(f"\n30000x30000 1-bit PNG ({bomb.stat().st_size / 1e3:.0f} kB): refused in {1e3 * elapsed:.1f} ms: {exc}")
    big = folder / "big.png"
    P.pcolormesh_picture(big, size_in=(80, 80), dpi=100)  # 8000 x 8000 px
    # read in a fresh process, so that its peak memory is the reading's alone
    code = (
        "import time, resource\n"
        "from ecobench.data.map_image import ImageOptions, extract_map_samples\n"
        "t0 = time.perf_counter()\n"
        "ext = extract_map_samples(%r, ImageOptions(speed_range=(0, 800), torque_range=(0, 190), colorbar_range=(40, 96), max_pixels=70_000_000))\n"
        "print(f'8000x8000 PNG read with --max-pixels 70000000: {time.perf_counter() - t0:.2f} s, work size '\n"
        "      f'{ext.image_bgr.shape[1]}x{ext.image_bgr.shape[0]}, peak RSS of the process '\n"
        "      f'{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:.2f} GB, {len(ext.samples)} samples')\n"
    ) % str(big)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    print((out.stdout or out.stderr).strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", choices=("pictures", "limits", "synth", "real"), default=None)
    args = parser.parse_args()
    if args.only in (None, "pictures"):
        run_pictures(args.repeats)
    if args.only in (None, "limits"):
        run_limits()
    if args.only in (None, "synth"):
        run(args.seeds, args.repeats)
    if args.only in (None, "real"):
        run_real_maps()


if __name__ == "__main__":
    main()
