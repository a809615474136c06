"""Regenerate the synthetic bench logs in ``datasets/bench/`` from the thesis's published parameters.

The thesis publishes parameters, not its raw bench logs, so these files are SYNTHETIC: each is made
by a seeded generator in ``ecobench.synth`` from the numbers of thesis chapter 5. Rerun with
``python datasets/generate_bench.py``; the same seeds give the same files bit for bit.

Each generator function below writes its file(s) and returns one manifest entry per file
(``file``, ``description``, ``generator``, ``seed``, ``parameters``). ``main()`` writes them, with
their SHA-256, to ``datasets/bench/manifest.toml`` (read by ``ecobench datasets list``);
``datasets/bench/README.md`` is the human-readable table.
"""

from __future__ import annotations

from pathlib import Path

import tomli_w

from ecobench.data.files import atomic_write_text, file_sha256

HERE = Path(__file__).resolve().parent / "bench"


def throttle_sweep() -> list[dict]:
    """Throttle staircase 0.8-3.2 V on the eq. 5.1 line (1.35 V dead band, 2.65 V saturation)."""
    from ecobench.synth.throttle import throttle_sweep as make

    seed, noise = 51, 0.08
    atomic_write_text(HERE / "throttle_sweep.csv", make(seed=seed, noise_mps=noise).to_csv(index=False))
    return [{
        "file": "throttle_sweep.csv", "description": "steady (voltage_v, speed_mps) points of a throttle staircase",
        "generator": "ecobench.synth.throttle.throttle_sweep", "seed": seed,
        "parameters": f"eq. 5.1 line, dead band 1.35 V, saturation 2.65 V, 0.8-3.2 V by 0.05 V, speed noise {noise} m/s",
    }]


def thermal_logs() -> list[dict]:
    """Foster-network temperature logs: power-step training and random-profile validation."""
    from ecobench.synth.thermal import BATTERY_TRUTH, INVERTER_TRUTH, training_log, validation_log

    entries = []
    for name, truth, seeds in (("inverter", INVERTER_TRUTH, (61, 62)), ("battery", BATTERY_TRUTH, (63, 64))):
        net = (f"3-stage Foster R = {truth['resistances_k_per_w']} K/W, tau = {truth['taus_s']} s, "
               f"{truth['n_samples']} samples every {truth['dt_s']} s, ambient 25 C, noise 0.1 K")
        for suffix, make, seed, what in (("", training_log, seeds[0], "power steps (training)"),
                                         ("_validation", validation_log, seeds[1], "random power levels (validation)")):
            file = f"{name}_temperature{suffix}.csv"
            atomic_write_text(HERE / file, make(truth, seed=seed).to_csv(index=False))
            entries.append({
                "file": file, "description": f"{name} temperature log, {what}",
                "generator": f"ecobench.synth.thermal.{make.__name__}", "seed": seed,
                "parameters": f"{net}, up to {truth['power_w']:g} W nominal",
            })
    return entries


def rotor_blocking() -> list[dict]:
    """Rotor-blocking log: full throttle, brake-load staircase, on the Table 5.2 envelope."""
    from ecobench.synth.torque_limit import rotor_blocking_log

    seed = 55
    atomic_write_text(HERE / "rotor_blocking.csv", rotor_blocking_log(seed=seed).to_csv(index=False))
    return [{
        "file": "rotor_blocking.csv", "description": "rotor-blocking log: time_s, speed_mps, torque_nm (brake load staircase)",
        "generator": "ecobench.synth.torque_limit.rotor_blocking_log", "seed": seed,
        "parameters": "Table 5.2 lines, T_max 98 Nm, spin-up 8 s, 22 load steps of 15 s from 1.5 Nm to the load at 31% of "
                      "the 14.0 m/s zero-torque speed, speed tau 1.2 s (+/-20% per step), load tau 0.2 s, 10 Hz, "
                      "noise 0.03 m/s and 0.4 Nm",
    }]


#: the test-bench preset's wheel (rpm axis <-> Table 5.2 m/s lines): 0.21 m from §5.2.6
#: (4.5 m/s = 204.6 rpm) and Table 5.1
BENCH_WHEEL_RADIUS_M = 0.21
#: base speed of the field-weakening loss: the knee of the Table 5.2 envelope, where line 5 meets
#: the 98 Nm limit (3.55 m/s = 161.4 rpm with the 0.21 m wheel); above it the 36 V drive is
#: voltage limited and the torque falls
BENCH_BASE_SPEED_RPM = 161.4
#: copper / iron / friction / field-weakening losses of the 1.2 kW bench motor (chosen, not
#: published): solved so that the map's efficiency maximum is Table 5.3's B0 = 92.6 % at its
#: centre (225 rpm, 32.6 Nm), which §5.2.4 says the representation was displaced to agree with
#: (friction fixed at 0.02 W/rpm; copper = speed losses and d/dn = 0 there give the other two)
BENCH_MOTOR_LOSSES = {"copper_w_per_nm2": 0.0289, "iron_w_per_rpm1p5": 0.00683, "friction_w_per_rpm": 0.02,
                      "field_weakening_w_per_rpm2": 7.8e-4, "base_speed_rpm": BENCH_BASE_SPEED_RPM,
                      "power_max_w": 1.0e9, "torque_max_nm": 98.0}
#: map speed axis: past the envelope's zero-torque speed (13.99 m/s = 636 rpm)
BENCH_MAP_SPEED_MAX_RPM = 650.0


class _BenchLossMap:
    """The loss model bounded by the Table 5.2 envelope, in the shape ``render_map_image`` draws
    (``efficiency_pct`` and ``torque_limit_nm`` of speed in rpm)."""

    def efficiency_pct(self, speed_rpm, torque_nm):
        from ecobench.synth.efficiency_map import loss_model_efficiency_pct

        return loss_model_efficiency_pct(speed_rpm, torque_nm, BENCH_MOTOR_LOSSES)

    def torque_limit_nm(self, speed_rpm):
        from ecobench.models.efficiency import RAD_S_PER_RPM
        from ecobench.models.torque_limit import torque_limit_nm
        from ecobench.params.presets import load_preset

        import numpy as np

        speed_mps = np.asarray(speed_rpm, dtype=float) * RAD_S_PER_RPM * BENCH_WHEEL_RADIUS_M
        return torque_limit_nm(speed_mps, load_preset("test-bench").torque_limit)


def efficiency_map() -> list[dict]:
    """ANSYS-like map of the 1.2 kW bench motor: loss model inside the Table 5.2 envelope, as a wide
    grid CSV and as a picture with a colour bar."""
    import numpy as np

    from ecobench.data.efficiency_map import map_from_samples, write_grid_csv
    from ecobench.synth.efficiency_map import loss_model_map
    from ecobench.synth.map_image import MapImageSpec, render_map_image

    seed, noise = 57, 0.2
    n_speed = int(round(BENCH_MAP_SPEED_MAX_RPM / 10.0)) + 1
    frame = loss_model_map(seed, losses=BENCH_MOTOR_LOSSES, speed_max_rpm=BENCH_MAP_SPEED_MAX_RPM, n_speed=n_speed,
                           n_torque=50, noise_pct=noise)
    limit = _BenchLossMap().torque_limit_nm(frame["speed_rpm"].to_numpy())
    frame.loc[frame["torque_nm"].to_numpy() > limit + 1e-9, "efficiency_pct"] = np.nan
    write_grid_csv(map_from_samples(frame, source="synthetic", fmt="grid"), HERE / "efficiency_map_grid.csv", rows="torque")
    spec = MapImageSpec(cmap="jet", style="continuous", width_px=1000, height_px=800, speed_range=(0.0, 700.0),
                        torque_range=(0.0, 100.0), colorbar_range=(40.0, 96.0),
                        title="1.2 kW bench motor efficiency map (synthetic, ANSYS-like)")
    render_map_image(HERE / "efficiency_map.png", spec, seed=seed, known=_BenchLossMap())
    losses = ", ".join(f"{k} {v:g}" for k, v in BENCH_MOTOR_LOSSES.items() if k != "power_max_w")
    model = (f"loss model P_loss = k_cu T^2 + k_fe n^1.5 + k_fr n + k_fw max(0, n - n_b)^2 ({losses}); maximum "
             f"92.6 % at 225 rpm, 32.6 Nm (Table 5.3); cells above the Table 5.2 envelope "
             f"(wheel radius {BENCH_WHEEL_RADIUS_M} m) blank")
    return [
        {"file": "efficiency_map_grid.csv", "description": "bench motor efficiency map, wide grid (torque_nm down, speed_rpm across, percent)",
         "generator": "ecobench.synth.efficiency_map.loss_model_map", "seed": seed,
         "parameters": f"{model}; 10-{BENCH_MAP_SPEED_MAX_RPM:g} rpm by 10, 2-98 Nm by 2, noise {noise} % (1 sigma)"},
        {"file": "efficiency_map.png", "description": "the same loss model drawn as a datasheet picture with a colour bar",
         "generator": "ecobench.synth.map_image.render_map_image", "seed": seed,
         "parameters": f"{model}; jet, continuous, 1000x800 px, axes 0-700 rpm x 0-100 Nm, colour bar 40-96 %, no noise"},
    ]


def bench_cycle() -> list[dict]:
    """WLTC class 1 at half speed: the bench (0-12 m/s, Table 5.2 envelope, 100 kg assumed) cannot
    follow any bundled cycle at full speed; at 0.5 every sample is inside its torque limit."""
    import numpy as np
    import pandas as pd

    from ecobench.data.cycles import load_cycle

    factor = 0.5
    cycle = load_cycle("wltc-class-1").scaled(factor)
    frame = pd.DataFrame({"time_s": cycle.time_s, "speed_mps": np.round(cycle.speed_mps, 6),
                          "road": cycle.road_at(cycle.time_s)})
    atomic_write_text(HERE / "wltc-class-1-bench.csv", frame.to_csv(index=False))
    return [{
        "file": "wltc-class-1-bench.csv", "description": "bench drive cycle: time_s, speed_mps, road (urban/rural parts kept)",
        "generator": "ecobench.data.cycles.Cycle.scaled", "seed": 0,
        "parameters": f"deterministic (no randomness): the bundled WLTC class 1 with every speed x {factor} "
                      f"(max 8.9 m/s); the thesis does not say how it fitted its cycles to the bench",
    }]


#: one entry per generator; append yours
GENERATORS = [throttle_sweep, thermal_logs, rotor_blocking, efficiency_map, bench_cycle]


def main() -> None:
    HERE.mkdir(exist_ok=True)
    manifest: dict[str, dict] = {}
    for generate in GENERATORS:
        for entry in generate():
            name = Path(entry["file"]).stem
            manifest[name] = {"kind": "synthetic", **entry, "sha256": file_sha256(HERE / entry["file"])}
            print(f"wrote {entry['file']}")
    header = "# Generated by datasets/generate_bench.py; every file listed is SYNTHETIC.\n"
    atomic_write_text(HERE / "manifest.toml", header + tomli_w.dumps({"bench": manifest}))


if __name__ == "__main__":
    main()
