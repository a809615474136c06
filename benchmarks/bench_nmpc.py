"""Time the NMPC on the reference problem of benchmarks/bench_nmpc.py over the whole WLTC class 1 cycle, closed loop.

Reference problem: Forest-Litio preset, x = [d, v, e], Ts = 1 s, N = 10, the plain
paraboloid efficiency floored at 5 %, P/eta motoring and P*eta generating, stage cost
-beta2 eta + (v - v_ref)^2 + 1e-3 (T/T_max)^2, terminal beta1 beta2 (e_N - e_0)/3600 with
beta1 = beta2 = 1, -220 <= T <= 280 Nm, 0 <= v <= 30 m/s, flat road.

Plant: the same model integrated at 0.1 s (RK4 substeps, speed held at >= 0 by the brakes), with
the seeded disturbances of docs/method.md §8 from :mod:`ecobench.sim.disturbances`: integrated uniform noise
updated every 10 s, 15 % of T_max on the applied torque and 5 % of v_max on the measured speed.

Run::

    python benchmarks/bench_nmpc.py [--form reference|shipped] [--beta2 1] [--seed 0]
        [--no-noise] [--vm] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import casadi as ca
import numpy as np

from ecobench.control.nmpc import NmpcController
from ecobench.control.prediction_model import PredictionModel
from ecobench.data.cycles import load_cycle
from ecobench.params.presets import load_preset
from ecobench.sim.disturbances import trip_noises


def plant_function(model: PredictionModel, dt_s: float, substep_s: float) -> ca.Function:
    """``x_next = F(x, T)``: ``dt_s / substep_s`` RK4 substeps, speed floored at 0 after each."""
    x = ca.SX.sym("x", 3)
    t = ca.SX.sym("T")
    d, v, e = x[0], x[1], x[2]
    for _ in range(int(round(dt_s / substep_s))):
        d, v, e = model.step(d, v, e, t, 0.0, substep_s)
        v = ca.fmax(v, 0.0)
    return ca.Function("plant", [x, t], [ca.vertcat(d, v, e)])


def run(form: str = "reference", beta2: float = 1.0, seed: int = 0, noise: bool = True, **options) -> dict:
    """Closed loop over one WLTC class 1 cycle; ``options`` go to :class:`NmpcController`."""
    params = load_preset("forest-litio")
    ctrl = NmpcController(params, form=form, beta1=1.0, **options)
    model = PredictionModel(params, form="reference")
    veh = model.veh
    plant = plant_function(model, ctrl.sample_time_s, 0.1)
    cycle = load_cycle("wltc-class-1")
    ts = ctrl.sample_time_s
    ref = np.asarray(cycle.speed_at(np.arange(0.0, cycle.duration_s + ts, ts) + cycle.time_s[0]), dtype=float)
    torque_noise, speed_noise = trip_noises(veh.torque_max_nm, veh.speed_max_mps, seed, enabled=noise)
    n = ctrl.horizon_steps
    x = np.array([0.0, float(ref[0]), 0.0])
    speeds, step_times = [], []
    wall = time.perf_counter()
    for k in range(len(ref) - 1):
        t_now = k * ts
        v_seen = float(x[1] + speed_noise.make_step(t_now))
        preview = ref[np.minimum(k + 1 + np.arange(n), len(ref) - 1)]
        t0 = time.perf_counter()
        step = ctrl.make_step(np.array([x[0], v_seen, x[2]]), preview, beta2)
        step_times.append(time.perf_counter() - t0)
        applied = float(np.clip(step.torque_nm + torque_noise.make_step(t_now), veh.torque_min_nm, veh.torque_max_nm))
        x = np.asarray(plant(x, applied)).reshape(-1)
        speeds.append(x[1])
    wall = time.perf_counter() - wall
    st = ctrl.stats
    err = np.asarray(speeds) - ref[1:]
    return {
        "form": form, "beta2": beta2, "seed": seed, "steps": st["steps"],
        "median_ms": 1e3 * st["solve_time_median_s"], "p90_ms": 1e3 * st["solve_time_p90_s"],
        "p99_ms": 1e3 * st["solve_time_p99_s"], "max_ms": 1e3 * st["solve_time_max_s"],
        "cpu_median_ms": 1e3 * st.get("solve_cpu_median_s", 0), "cpu_p90_ms": 1e3 * st.get("solve_cpu_p90_s", 0),
        "cpu_p99_ms": 1e3 * st.get("solve_cpu_p99_s", 0), "cpu_max_ms": 1e3 * st.get("solve_cpu_max_s", 0),
        "make_step_median_ms": 1e3 * float(np.median(step_times)),
        "make_step_p99_ms": 1e3 * float(np.percentile(step_times, 99)),
        "compiled": ctrl.compiled,
        "share_over_2ms_wall": float(np.mean(np.asarray(ctrl._history.solve_times_s) > 2e-3)),
        "share_over_2ms_cpu": float(np.mean(np.asarray(ctrl._history.cpu_times_s) > 2e-3)),
        "failures": st["failures"], "suboptimal": st["suboptimal"], "fallbacks": st["fallbacks"], "iterations_mean": st["iterations_mean"],
        "energy_wh": float(x[2] / 3600.0), "distance_km": float(x[0] / 1000.0),
        "rms_tracking_mps": float(np.sqrt(np.mean(err**2))), "loop_wall_s": wall,
        "real_time_factor": (len(ref) - 1) * ts / wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--form", default="reference", choices=["reference", "shipped"])
    ap.add_argument("--beta2", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-noise", action="store_true")
    ap.add_argument("--vm", action="store_true", help="CasADi virtual machine only (no compiled derivatives)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    out = run(a.form, a.beta2, a.seed, noise=not a.no_noise, **({"compiled": False} if a.vm else {}))
    if a.json:
        print(json.dumps(out, indent=2))
        return
    print(f"NMPC {out['form']} form, WLTC class 1 closed loop, beta2 = {out['beta2']:g}, seed {out['seed']}")
    print(f"  solve time  median {out['median_ms']:.3f} ms  p90 {out['p90_ms']:.3f} ms  "
          f"p99 {out['p99_ms']:.3f} ms  max {out['max_ms']:.3f} ms  ({out['steps']} solves, "
          f"{out['iterations_mean']:.2f} SQP iterations mean)")
    print(f"  thread CPU  median {out['cpu_median_ms']:.3f} ms  p90 {out['cpu_p90_ms']:.3f} ms  "
          f"p99 {out['cpu_p99_ms']:.3f} ms  max {out['cpu_max_ms']:.3f} ms  (excludes time the OS gave to other jobs)")
    print(f"  solves over 2 ms: {100 * out['share_over_2ms_wall']:.2f} % wall, "
          f"{100 * out['share_over_2ms_cpu']:.2f} % thread CPU")
    print(f"  whole make_step (bounds, warm start, solve, predictions): median {out['make_step_median_ms']:.3f} ms"
          f"  p99 {out['make_step_p99_ms']:.3f} ms; compiled derivatives: {out['compiled']}")
    print(f"  failures {out['failures']} (not converged; {out['suboptimal']} of them applied a feasible "
          f"iterate, {out['fallbacks']} the shifted previous plan)")
    print(f"  energy {out['energy_wh']:.1f} Wh over {out['distance_km']:.2f} km, "
          f"RMS tracking error {out['rms_tracking_mps']:.3f} m/s")
    print(f"  closed loop {out['loop_wall_s']:.2f} s wall = {out['real_time_factor']:.0f}x real time")


if __name__ == "__main__":
    main()
