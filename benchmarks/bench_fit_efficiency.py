"""Benchmark of fit-efficiency: speed on a 30,000-point map, accuracy on seeded maps, real maps.

Run: ``python benchmarks/bench_fit_efficiency.py [--seeds N] [--repeats N]``

Prints (figures in ``benchmarks/RESULTS.md``):

1. time to fit a 30,000-point map (200 speeds x 150 torques, exact paraboloid + 0.5 % noise):
   nonlinear five-parameter fit (target < 0.3 s), centroid method, and the full
   ``fit_efficiency_map`` with the error analysis along a drive cycle; median and max of repeats;
2. parameter recovery on exact paraboloids with noise over seeds (target: within 2 %, centres
   within 1 % of the axis span);
3. RMS on physical loss-model maps against an independent unbounded Levenberg-Marquardt optimum
   (target: equal within 2 %), and the error along two cycles driven by the Forest-Litio preset;
4. the RMS error of both methods on the real NREL ADVISOR maps (when ../shared/data is present).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ecobench.data.cycles import load_cycle
from ecobench.data.efficiency_map import load_efficiency_map, map_from_samples
from ecobench.fit.efficiency import FitOptions, fit_efficiency, fit_efficiency_map
from ecobench.models.operating_points import cycle_operating_points
from ecobench.params.presets import load_preset
from ecobench.synth.efficiency_map import THESIS_PARABOLOID, loss_model_map, paraboloid_map

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "motor_maps_advisor"
SPANS = {"speed_center_rpm": 800.0, "torque_center_nm": 185.0}


def _timed(fn, repeats: int) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), max(times)


def speed(repeats: int) -> None:
    frame = paraboloid_map(1, n_speed=200, n_torque=150, noise_pct=0.5)
    emap = map_from_samples(frame, source="30k")
    points = cycle_operating_points(load_cycle("wmtc"), load_preset("forest-litio").vehicle)
    print(f"1. speed, {len(frame)}-point map, {repeats} repeats (median / max, s)")
    for label, fn in (
        ("nonlinear fit_efficiency", lambda: fit_efficiency(frame)),
        ("centroid fit_efficiency", lambda: fit_efficiency(frame, options=FitOptions(method="centroid"))),
        ("fit_efficiency_map + map and WMTC error analysis", lambda: fit_efficiency_map(emap, cycle_points=points)),
    ):
        fn()  # warm up imports and caches
        med, worst = _timed(fn, repeats)
        print(f"   {label:<52s} {med:.4f} / {worst:.4f}")


def recovery(seeds: int) -> None:
    worst = {name: 0.0 for name in THESIS_PARABOLOID}
    for seed in range(seeds):
        res = fit_efficiency(paraboloid_map(seed, noise_pct=0.5))
        for name, true in THESIS_PARABOLOID.items():
            if name in SPANS:
                err = abs(res.values[name] - true) / SPANS[name] * 100
            else:
                err = abs(res.values[name] / true - 1) * 100
            worst[name] = max(worst[name], err)
    print(f"2. recovery, exact paraboloid + 0.5 % noise, 41 x 38 grid, {seeds} seeds: worst error")
    for name, err in worst.items():
        unit = "% of span" if name in SPANS else "%"
        print(f"   {name:<18s} {err:.3f} {unit}")


def _independent_rms(emap) -> float:
    s = emap.samples()
    n, t, e = (s[c].to_numpy() for c in ("speed_rpm", "torque_nm", "efficiency_pct"))
    m = t >= 0
    n, t, e = n[m], t[m], e[m]

    def resid(p):
        return p[0] - p[1] * 1e-4 * (n - p[3]) ** 2 - p[2] * 1e-3 * (t - p[4]) ** 2 - e

    out = least_squares(resid, [90.0, 1.0, 1.0, float(np.median(n)), float(np.median(t))], method="lm", xtol=1e-12, ftol=1e-12)
    return float(np.sqrt(np.mean(out.fun**2)))


def loss_maps(seeds: int) -> None:
    print(f"3. physical loss-model maps, {seeds} seeds: RMS ecobench / independent LM optimum")
    ratios = []
    for seed in range(seeds):
        for kwargs in ({}, {"noise_pct": 1.0}, {"speed_max_rpm": 1200.0}):
            emap = map_from_samples(loss_model_map(seed, **kwargs), source="loss")
            ours = fit_efficiency_map(emap).quality["rms_error_pct"]
            ratios.append(ours / _independent_rms(emap))
    print(f"   {len(ratios)} maps: ratio min {min(ratios):.5f}, max {max(ratios):.5f}")
    emap = map_from_samples(loss_model_map(0), source="loss")
    res = fit_efficiency_map(emap)
    print(f"   seed 0 default map: RMS {res.quality['rms_error_pct']:.3f} % over {res.quality['n_fitted']} points "
          "(thesis FEA map: 6.26)")
    vehicle = load_preset("forest-litio").vehicle
    for cycle in ("manhattan", "wmtc"):
        stats = fit_efficiency_map(emap, cycle_points=cycle_operating_points(load_cycle(cycle), vehicle)).extra["error_analysis"]["cycle"]
        print(f"   along {cycle:<9s} (forest-litio): mean {stats['mean_error_pct']:.2f}, RMS {stats['rms_error_pct']:.2f}, "
              f"min {stats['min_error_pct']:.2f}, max {stats['max_error_pct']:.2f} over {stats['n_points']} points "
              f"({stats['n_outside_map']} off the map)")
    print("   (thesis, its FEA map along NREL class 6: mean 1.76, RMS 6.84, min -6.87, max 24.19)")


def advisor() -> None:
    if not SHARED.is_dir():
        print(f"4. ADVISOR maps: {SHARED} not present, skipped")
        return
    print("4. ADVISOR maps (motoring region, placeholders dropped): RMS error over the map, %")
    print(f"   {'map':<22s} {'points':>6s} {'nonlinear':>9s} {'centroid':>9s}  B0   centre rpm / Nm")
    for path in sorted(SHARED.glob("MC_*_eff_map.csv")):
        emap = load_efficiency_map(path)
        full = fit_efficiency_map(emap)
        cen = fit_efficiency_map(emap, FitOptions(method="centroid"))
        cen_rms = f"{cen.quality['rms_error_pct']:9.2f}" if cen else "   failed"
        v = full.values
        print(f"   {path.name[:-12]:<22s} {full.quality['n_fitted']:6d} {full.quality['rms_error_pct']:9.2f} {cen_rms}  "
              f"{v['b0_pct']:.1f} {v['speed_center_rpm']:.0f} / {v['torque_center_nm']:.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    speed(args.repeats)
    recovery(args.seeds)
    loss_maps(max(args.seeds // 4, 1))
    advisor()


if __name__ == "__main__":
    main()
