"""The reduced-scale test bench (thesis chapter 5) in open loop: constant-speed energy coefficients
beside Table 5.4, and the synthetic motor map's maximum and fitted centres beside Table 5.3.

Usage::

    python benchmarks/bench_test_bench.py                               # the test-bench preset
    python benchmarks/bench_test_bench.py --params out/bench/bench.params.toml

The energy coefficient at a constant speed v is the chemical power the pack gives at steady state
(wheel torque = road load x wheel radius, the paraboloid motor efficiency, inverter losses at the
DC-link current, R0 losses) divided by v, at SoC 80 % and 25 C: what the thesis's staircase test
integrates step by step (thesis §5.2.6, "torque region 0-10 Nm").
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import numpy as np

from ecobench.data.efficiency_map import load_efficiency_map
from ecobench.fit.efficiency import FitOptions, fit_efficiency
from ecobench.models import powertrain as pt
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.models.torque_limit import torque_limit_nm
from ecobench.models.vehicle import road_load_force_n
from ecobench.params.io import load_params
from ecobench.params.presets import load_preset

REPO = Path(__file__).resolve().parents[1]
#: Table 5.4: energy coefficient (Ws/m) along constant-speed steps, speed in m/s
TABLE_5_4 = {1: 124.7, 2: 80.1, 3: 70.2, 4: 68.1, 5: 68.3, 6: 69.2, 7: 70.2, 8: 71.4, 9: 73.7, 10: 74.4,
             11: 76.0, 12: 77.6}


def steady_xi_ws_per_m(pset, speed_mps: float, soc: float = 0.8) -> tuple[float, float, float]:
    """(energy coefficient Ws/m, wheel torque Nm, motor efficiency %) at a constant speed."""
    veh = pset.vehicle
    torque = float(road_load_force_n(speed_mps, 0.0, veh)) * veh.wheel_radius_m
    rpm = speed_mps / (veh.wheel_radius_m * RAD_S_PER_RPM)
    eta = pt.motor_efficiency(rpm, torque, pset.efficiency)
    p_motor = pt.motor_electrical_power_w(torque * speed_mps / veh.wheel_radius_m, eta)
    ocv = pt.ocv_v(soc, pset.battery)
    p_term = p_motor + pt.inverter_loss_w(p_motor / ocv, pset.inverter.rds_on_ohm, pset.inverter)
    current, _ = pt.battery_current_a(p_term, ocv, pset.battery.r0_ohm)
    return ocv * current / speed_mps, torque, 100.0 * eta


def table_5_4(pset) -> None:
    print("Table 5.4, constant-speed energy coefficient (Ws/m):")
    print("  v [m/s]  thesis  ecobench  wheel torque [Nm]  motor eta [%]  envelope [Nm]")
    for v, thesis in TABLE_5_4.items():
        xi, torque, eta = steady_xi_ws_per_m(pset, float(v))
        limit = float(torque_limit_nm(float(v), pset.torque_limit))
        print(f"  {v:7d}  {thesis:6.1f}  {xi:8.2f}  {torque:17.2f}  {eta:13.1f}  {limit:13.1f}")
    best = min(np.arange(0.5, 12.01, 0.05), key=lambda v: steady_xi_ws_per_m(pset, float(v))[0])
    rpm = best / (pset.vehicle.wheel_radius_m * RAD_S_PER_RPM)
    print(f"  most efficient constant speed: {best:.2f} m/s = {rpm:.1f} rpm (thesis: ~4.5 m/s = 204.6 rpm)")


def map_centre() -> None:
    spec = importlib.util.spec_from_file_location("generate_bench", REPO / "datasets" / "generate_bench.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    from scipy.optimize import minimize

    from ecobench.synth.efficiency_map import loss_model_efficiency_pct

    res = minimize(lambda x: -float(loss_model_efficiency_pct(x[0], x[1], gen.BENCH_MOTOR_LOSSES)), [200.0, 30.0],
                   method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-9})
    print("Table 5.3 centre 225 rpm, 32.6 Nm, B0 92.6 %:")
    print(f"  synthetic map maximum: {res.x[0]:.1f} rpm, {res.x[1]:.2f} Nm, {-res.fun:.2f} %")
    emap = load_efficiency_map(REPO / "datasets" / "bench" / "efficiency_map_grid.csv")
    for label, options in (("grid, nonlinear, all cells", FitOptions()),
                           ("grid, nonlinear, >= 85 %", FitOptions(min_efficiency_pct=85.0)),
                           ("grid, centroid (thesis)", FitOptions(method="centroid"))):
        v = fit_efficiency(emap, options=options).values
        print(f"  fit {label:<28} B0 {v['b0_pct']:.2f} %, centre {v['speed_center_rpm']:.1f} rpm, "
              f"{v['torque_center_nm']:.2f} Nm, B1 {v['b1_per_rpm2']:.3g}, B2 {v['b2_per_nm2']:.3g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", help="parameter set (default: the test-bench preset)")
    args = ap.parse_args()
    pset = load_params(args.params) if args.params else load_preset("test-bench")
    print(f"wheel radius {pset.vehicle.wheel_radius_m} m: 4.5 m/s = "
          f"{4.5 / (pset.vehicle.wheel_radius_m * RAD_S_PER_RPM):.1f} rpm (thesis §5.2.6: 204.6 rpm)")
    map_centre()
    table_5_4(pset)


if __name__ == "__main__":
    main()
