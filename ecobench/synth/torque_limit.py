"""Synthetic rotor-blocking logs on a known torque-speed envelope (docs/method.md §4).

The bench procedure: the motor runs at full throttle, the roller brake load is raised step by
step and the rotor settles to the speed where the motor's limit torque equals the load. The log
generated here has

* a spin-up from rest at no load (a transient, never a steady point);
* a load staircase (the brake torque follows its set point with a short first-order lag);
* first-order speed transients towards the settling speed, time constant ``tau_s`` (varied
  +/- 20 % per step, seeded);
* Gaussian sensor noise on speed and on the load reading, and encoder/ADC rounding;
* optionally the brake current (``brake_current_a``) in place of the torque, through the brake
  model ``torque = torque_per_amp * current + friction``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ecobench.models.torque_limit import envelope_nm, zero_torque_speed_mps

#: thesis Table 5.2 lines (m in Nm per m/s, b in Nm) and the bench motor's T_max (Table 5.1)
TABLE_5_2 = ((-2.92, 40.86), (-6.45, 68.96), (-10.81, 94.57), (-37.97, 219.74), (-97.18, 443.03))
TORQUE_MAX_NM = 98.0


def settling_speed_mps(load_nm: np.ndarray, slopes, intercepts, torque_max_nm: float) -> np.ndarray:
    """Speed at which the envelope equals each load (the envelope falls, so this is unique)."""
    v0 = zero_torque_speed_mps(slopes, intercepts)
    grid = np.linspace(0.0, v0, 20001)
    torque = envelope_nm(grid, slopes, intercepts, torque_max_nm)
    # np.interp needs increasing x: interpolate speed on reversed (increasing) torque
    return np.interp(np.asarray(load_nm, dtype=float), torque[::-1], grid[::-1])


def rotor_blocking_log(
    seed: int,
    *,
    lines=TABLE_5_2,
    torque_max_nm: float = TORQUE_MAX_NM,
    n_steps: int = 22,
    load_min_nm: float = 1.5,
    min_speed_fraction: float = 0.31,
    step_duration_s: float = 15.0,
    sample_rate_hz: float = 10.0,
    tau_s: float = 1.2,
    load_tau_s: float = 0.2,
    spin_up_s: float = 8.0,
    speed_noise_mps: float = 0.03,
    torque_noise_nm: float = 0.4,
    sensor_tau_s: float = 0.0,
    brake_current: bool = False,
    torque_per_amp: float = 2.5,
    friction_nm: float = 0.8,
) -> pd.DataFrame:
    """A rotor-blocking log: ``time_s``, ``speed_mps`` and ``torque_nm`` (or ``brake_current_a``).

    Parameters
    ----------
    seed
        Random seed (noise and the per-step time constants).
    lines, torque_max_nm
        The true envelope ``min(T_max, max(0, max_i(m_i v + b_i)))``.
    n_steps, load_min_nm, min_speed_fraction
        The staircase: ``n_steps`` evenly spaced loads from ``load_min_nm`` up to the load that
        holds the rotor at ``min_speed_fraction`` of the zero-torque speed (the test's 30 % rule
        is respected with the default 0.31; pass less to produce a log that breaks it).
    step_duration_s, sample_rate_hz, spin_up_s
        Timing of the log.
    tau_s, load_tau_s
        Speed and brake-load time constants.
    speed_noise_mps, torque_noise_nm
        Sensor noise (standard deviations). With ``brake_current`` the torque noise is applied
        to the current reading (divided by ``torque_per_amp``).
    sensor_tau_s
        When > 0 the noise is coloured: white noise through a first-order filter of this time
        constant (a filtered tachometer or current sensor), rescaled to the same deviations.
    brake_current, torque_per_amp, friction_nm
        Log the brake current instead of the torque, with this brake model.
    """
    rng = np.random.default_rng(seed)
    slopes, intercepts = np.array(lines, dtype=float).T
    v_zero = zero_torque_speed_mps(slopes, intercepts)
    # below the T_max plateau: a load the motor cannot hold would stall the rotor
    load_max = min(float(envelope_nm(min_speed_fraction * v_zero, slopes, intercepts, torque_max_nm)), 0.97 * torque_max_nm)
    loads = np.linspace(load_min_nm, load_max, n_steps)
    dt = 1.0 / sample_rate_hz
    n_spin = int(round(spin_up_s * sample_rate_hz))
    n_step = int(round(step_duration_s * sample_rate_hz))
    setpoint = np.concatenate([np.full(n_spin, loads[0]), np.repeat(loads, n_step)])
    taus = np.concatenate([np.full(n_spin, tau_s), np.repeat(tau_s * rng.uniform(0.8, 1.2, n_steps), n_step)])
    load, speed = _simulate(setpoint, taus, dt, load_tau_s, slopes, intercepts, torque_max_nm, spin_up=n_spin)
    time = np.round(np.arange(setpoint.size) * dt, 6)
    speed_meas = np.round(np.maximum(speed + _noise(rng, speed.size, speed_noise_mps, sensor_tau_s, dt), 0.0), 3)
    frame = {"time_s": time, "speed_mps": speed_meas}
    if brake_current:
        current = (load - friction_nm) / torque_per_amp
        current = current + _noise(rng, current.size, torque_noise_nm / torque_per_amp, sensor_tau_s, dt)
        frame["brake_current_a"] = np.round(np.maximum(current, 0.0), 3)
    else:
        frame["torque_nm"] = np.round(np.maximum(load + _noise(rng, load.size, torque_noise_nm, sensor_tau_s, dt), 0.0), 2)
    return pd.DataFrame(frame)


def _noise(rng: np.random.Generator, n: int, sd: float, tau_s: float, dt: float) -> np.ndarray:
    """Gaussian noise of deviation ``sd``, white or through a first-order filter (``tau_s``)."""
    white = rng.normal(0.0, 1.0, n)
    if tau_s <= 0:
        return sd * white
    a = np.exp(-dt / tau_s)
    out = np.empty(n)
    acc = white[0]
    for k in range(n):
        acc = a * acc + np.sqrt(1 - a * a) * white[k]  # unit stationary variance
        out[k] = acc
    return sd * out


def _simulate(setpoint, taus, dt, load_tau_s, slopes, intercepts, torque_max_nm, *, spin_up: int):
    """Brake load lagging its set point; speed first-order towards the settling speed of the load.

    During the spin-up the speed rises from rest along a first-order curve to the no-load speed.
    """
    n = setpoint.size
    load = np.empty(n)
    a_load = np.exp(-dt / load_tau_s)
    load_now = setpoint[0]
    for k in range(n):
        load_now = setpoint[k] + (load_now - setpoint[k]) * a_load
        load[k] = load_now
    target = settling_speed_mps(load, slopes, intercepts, torque_max_nm)
    speed = np.empty(n)
    a_speed = np.exp(-dt / taus)
    speed_now = 0.0
    for k in range(n):
        speed_now = target[k] + (speed_now - target[k]) * a_speed[k]
        speed[k] = speed_now
    return load, speed


def steady_points(seed: int, *, lines=TABLE_5_2, torque_max_nm: float = TORQUE_MAX_NM, n_points: int = 20,
                  speed_from_fraction: float = 0.31, speed_noise_mps: float = 0.005, torque_noise_nm: float = 0.15) -> pd.DataFrame:
    """Already-reduced steady points on the envelope (evenly spaced loads), with their spread."""
    rng = np.random.default_rng(seed)
    slopes, intercepts = np.array(lines, dtype=float).T
    v_zero = zero_torque_speed_mps(slopes, intercepts)
    load_max = float(envelope_nm(speed_from_fraction * v_zero, slopes, intercepts, torque_max_nm))
    loads = np.linspace(1.5, load_max, n_points)
    speed = settling_speed_mps(loads, slopes, intercepts, torque_max_nm)
    return pd.DataFrame({
        "speed_mps": np.round(speed + rng.normal(0, speed_noise_mps, n_points), 4),
        "torque_nm": np.round(loads + rng.normal(0, torque_noise_nm, n_points), 3),
        "speed_sd_mps": np.full(n_points, speed_noise_mps),
        "torque_sd_nm": np.full(n_points, torque_noise_nm),
    })
