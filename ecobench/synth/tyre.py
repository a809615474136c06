"""Synthetic tyre data (docs/method.md §6): magic-formula force-slip points and lateral reference runs.

* :func:`force_slip_data`: a seeded force-slip sweep of one tyre at several loads and cambers
  with Gaussian force noise, from known magic-formula coefficients.
* :func:`reference_run`: a run of the lateral model with MAGIC-FORMULA tyres (the "vehicle-dynamics
  simulator" of thesis §3.4) on the thesis's test road (Figure 3.17): two 50 m radius curves
  banked 30 %, joined as a figure of eight whose crossing is a 2 m crest with 5 degree ramps.
  A rider model steers (curvature feed-forward plus heading feedback plus seeded small corrections),
  leans to balance the curve, and holds a target speed with the wheel torque. The recorded inputs
  (torque, steering, roll, grade, bank) and outputs (vx, vy, yaw) are what
  ``ecobench fit-tyre sensitivity`` replays with linear tyres.

The "true" tyres :data:`TRUE_FRONT` / :data:`TRUE_REAR` are chosen so that their linearisation at
the static axle loads of the ``lateral-study`` preset equals the thesis's tuned Table 3.10
(Cf1 = 37700, Cr1 = 58100, Cf2 = 600, Cr2 = 1300): a sweep on these references should land near
Table 3.10. That is a property of this synthetic truth, not a reproduction of the thesis's
simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ecobench.models.lateral import Drive, LateralVehicle, MagicFormulaTyre, MagicFormulaTyres, State, step
from ecobench.params.presets import load_preset
from ecobench.params.presets.lateral_study import TABLE_3_10

CURVE_RADIUS_M = 50.0
BANK_RAD = float(np.arctan(0.30))
CREST_HEIGHT_M = 2.0
CREST_SLOPE_RAD = float(np.radians(5.0))
#: distance between the two curve centres of the figure of eight (crossing angle 2 x 30 deg)
CENTRE_DISTANCE_M = 200.0
SAMPLE_RATE_HZ = 20.0
CONSTANT_SPEEDS_MPS = (5.0, 10.0, 15.0, 20.0)


def _study_vehicle() -> LateralVehicle:
    return LateralVehicle.from_params(load_preset("lateral-study"))


def _true_tyre(c1: float, c2: float, fz: float, *, c: float, mu: float, e: float) -> MagicFormulaTyre:
    return MagicFormulaTyre(b=c1 / (c * mu * fz), c=c, mu=mu, e=e, camber_per_n=c2 / fz)


_FZ_F, _FZ_R = _study_vehicle().static_loads_n()
TRUE_FRONT = _true_tyre(TABLE_3_10["cf1"], TABLE_3_10["cf2"], _FZ_F, c=1.30, mu=1.10, e=0.30)
TRUE_REAR = _true_tyre(TABLE_3_10["cr1"], TABLE_3_10["cr2"], _FZ_R, c=1.40, mu=1.05, e=0.20)


def force_slip_data(
    seed: int,
    *,
    tyre: MagicFormulaTyre = TRUE_FRONT,
    loads_n: tuple[float, ...] = (600.0, 1000.0, 1400.0, 1800.0),
    cambers_rad: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3),
    slip_max_rad: float = 0.25,
    points_per_sweep: int = 161,
    noise_fraction_of_d: float = 0.02,
) -> pd.DataFrame:
    """Force-slip points ``slip_angle_rad, camber_rad, fz_n, fy_n`` with seeded noise.

    Noise is Gaussian with standard deviation ``noise_fraction_of_d * mu * Fz`` per point.
    """
    rng = np.random.default_rng(seed)
    alpha = np.linspace(-slip_max_rad, slip_max_rad, points_per_sweep)
    rows = []
    for fz in loads_n:
        for gamma in cambers_rad:
            fy = tyre.force_and_slopes(alpha, gamma, fz)[0]
            fy = fy + rng.normal(0.0, noise_fraction_of_d * tyre.mu * fz, alpha.size)
            rows.append(pd.DataFrame({"slip_angle_rad": alpha, "camber_rad": gamma, "fz_n": fz, "fy_n": fy}))
    return pd.concat(rows, ignore_index=True).round(6)


@dataclass(frozen=True)
class TestRoad:
    """Tables along one lap of the test road, sampled every ``ds`` metres."""

    s_m: np.ndarray
    curvature_per_m: np.ndarray
    heading_rad: np.ndarray
    grade_rad: np.ndarray
    vertical_curvature_per_m: np.ndarray
    bank_rad: np.ndarray

    @property
    def lap_m(self) -> float:
        return float(self.s_m[-1])

    def at(self, s: float) -> tuple[float, float, float, float, float, int]:
        """Curvature, heading (unwrapped over laps), grade, vertical curvature, bank at distance s."""
        lap, x = divmod(s, self.lap_m)
        i = lambda table: float(np.interp(x, self.s_m, table))  # noqa: E731
        heading = i(self.heading_rad) + lap * self.heading_rad[-1]
        return i(self.curvature_per_m), heading, i(self.grade_rad), i(self.vertical_curvature_per_m), i(self.bank_rad), int(lap)


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Moving average with wrap-around (the lap is closed)."""
    k = np.ones(window) / window
    pad = np.concatenate([y[-window:], y, y[:window]])
    return np.convolve(pad, k, mode="same")[window:-window]


def test_road(ds_m: float = 0.5, transition_m: float = 10.0) -> TestRoad:
    """The thesis's test road as a figure of eight (see module docstring)."""
    half_angle = np.arcsin(CURVE_RADIUS_M / (CENTRE_DISTANCE_M / 2))
    straight = 2 * (CENTRE_DISTANCE_M / 2) * np.cos(half_angle)
    arc = CURVE_RADIUS_M * (np.pi + 2 * half_angle)
    lap = 2 * straight + 2 * arc
    s = np.arange(0.0, lap + ds_m / 2, ds_m)
    kappa = np.zeros_like(s)
    bank = np.zeros_like(s)
    left = (s >= straight) & (s < straight + arc)
    right = s >= 2 * straight + arc
    kappa[left], kappa[right] = 1 / CURVE_RADIUS_M, -1 / CURVE_RADIUS_M
    bank[left], bank[right] = BANK_RAD, -BANK_RAD
    w = max(1, int(round(transition_m / ds_m)))
    kappa, bank = _smooth(kappa, w), _smooth(bank, w)
    # crest at the crossing, on the first straight: triangle of 5 deg ramps, rounded over 20 m (vertical radius ~115 m)
    centre = straight / 2
    ramp = CREST_HEIGHT_M / np.tan(CREST_SLOPE_RAD)
    z = np.clip(ramp - np.abs(s - centre), 0.0, None) * np.tan(CREST_SLOPE_RAD)
    z = _smooth(z, max(1, int(round(20.0 / ds_m))))
    z *= CREST_HEIGHT_M / z.max()
    grade = np.arctan(np.gradient(z, ds_m))
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds_m)])
    return TestRoad(s, kappa, heading, grade, np.gradient(grade, ds_m), bank)


def _variable_speed(t: float) -> float:
    return 12.5 - 7.5 * np.cos(2 * np.pi * t / 50.0)


def reference_run(
    seed: int,
    *,
    speed_mps: float | None = 10.0,
    duration_s: float = 100.0,
    front: MagicFormulaTyre = TRUE_FRONT,
    rear: MagicFormulaTyre = TRUE_REAR,
    vehicle: LateralVehicle | None = None,
    step_s: float = 0.005,
    steer_noise_rad: float = 0.002,
) -> pd.DataFrame:
    """A reference run with magic-formula tyres, sampled at 20 Hz.

    Parameters
    ----------
    seed
        Seed of the rider's small steering corrections (band-limited Gaussian).
    speed_mps
        Constant target speed; ``None`` for the variable-speed run (5 to 20 m/s, 50 s period).

    Returns
    -------
    pandas.DataFrame
        ``time_s, distance_m, vx_mps, vy_mps, yaw_rate_radps, yaw_rad, torque_nm, steer_rad,
        roll_rad, grade_rad, bank_rad``.
    """
    veh = vehicle or _study_vehicle()
    road = test_road()
    tyres = MagicFormulaTyres(front, rear)
    rng = np.random.default_rng(seed)
    target = (lambda t: speed_mps) if speed_mps is not None else _variable_speed
    n_steps = int(round(duration_s / step_s))
    every = int(round(1.0 / (SAMPLE_RATE_HZ * step_s)))
    # rider corrections: white noise low-passed at ~0.5 Hz, one value per step
    white = rng.normal(0.0, 1.0, n_steps + 1)
    alpha_lp = step_s / (0.3 + step_s)
    corr = np.empty_like(white)
    acc = 0.0
    for k, x in enumerate(white):
        acc += alpha_lp * (x - acc)
        corr[k] = acc
    corr *= steer_noise_rad / max(float(np.std(corr)), 1e-12)

    s = State.initial(1, target(0.0))
    dist, roll_f = 0.0, 0.0
    rows = []

    def drive(t: float, st: State, dist_m: float, k: int, roll_state: float) -> tuple[Drive, float]:
        vx = float(st.vx[0])
        kappa_pre, heading, grade, vcurv, bank, _ = road.at(dist_m + 0.4 * vx)
        _, heading_now, grade, vcurv, bank, _ = road.at(dist_m)
        lean = np.arctan(vx**2 * kappa_pre / veh.gravity_mps2) - bank
        roll = roll_state + step_s / 0.25 * (lean - roll_state)
        steer = veh.wheelbase_m * kappa_pre / np.cos(veh.caster_rad) + 0.4 * (heading_now - float(st.yaw[0])) + corr[k]
        resist = (veh.rolling_mu0 + veh.rolling_mu1_s2_per_m2 * vx**2) * veh.mass_kg * veh.gravity_mps2 + 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * vx**2
        force = veh.mass_kg * 1.0 * (target(t) - vx) + resist + veh.mass_kg * veh.gravity_mps2 * np.sin(grade)
        return Drive(steer_rad=steer, roll_rad=roll, grade_rad=grade, bank_rad=bank, torque_nm=force * veh.wheel_radius_m,
                     vertical_curvature_per_m=vcurv), roll

    u, roll_f = drive(0.0, s, dist, 0, 0.0)
    for k in range(n_steps + 1):
        t = k * step_s
        if k % every == 0:
            rows.append((t, dist, s.vx[0], s.vy[0], s.r[0], s.yaw[0], u.torque_nm, u.steer_rad, u.roll_rad, u.grade_rad, u.bank_rad))
        if k == n_steps:
            break
        s_new_guess = s
        u_next, roll_next = drive(t + step_s, s_new_guess, dist + step_s * float(s.vx[0]), k + 1, roll_f)
        s_new = step(veh, tyres, s, u, u_next, step_s)
        dist += 0.5 * step_s * float(s.vx[0] + s_new.vx[0])
        s, u, roll_f = s_new, u_next, roll_next
    cols = ["time_s", "distance_m", "vx_mps", "vy_mps", "yaw_rate_radps", "yaw_rad", "torque_nm", "steer_rad", "roll_rad", "grade_rad", "bank_rad"]
    return pd.DataFrame(rows, columns=cols).round({"time_s": 4}).round(7)


def reference_suite(seed: int, duration_s: float = 100.0) -> dict[str, pd.DataFrame]:
    """The shipped reference runs: constant 5, 10, 15, 20 m/s and the variable-speed run."""
    runs = {f"reference_{int(v)}mps": reference_run(seed, speed_mps=v, duration_s=duration_s) for v in CONSTANT_SPEEDS_MPS}
    runs["reference_variable"] = reference_run(seed, speed_mps=None, duration_s=duration_s)
    return runs


#: seed of the shipped datasets under datasets/tyre/
DATASET_SEED = 7
FRONT_LOADS_N = (700.0, 1000.0, 1360.0, 1700.0)
REAR_LOADS_N = (500.0, 700.0, 940.0, 1200.0)


def write_datasets(folder, seed: int = DATASET_SEED) -> list:
    """Write the shipped synthetic tyre datasets (force-slip per axle, five reference runs)."""
    from pathlib import Path

    from ecobench.data.files import atomic_write_text

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    tables = {
        "force_slip_front": force_slip_data(seed, tyre=TRUE_FRONT, loads_n=FRONT_LOADS_N),
        "force_slip_rear": force_slip_data(seed + 1, tyre=TRUE_REAR, loads_n=REAR_LOADS_N),
        **{k: v.round(6) for k, v in reference_suite(seed).items()},
    }
    written = []
    for name, frame in tables.items():
        written.append(atomic_write_text(out / f"{name}.csv", frame.to_csv(index=False, lineterminator="\n")))
    return written
