"""Synthetic temperature logs from known Foster networks (seeded).

Two kinds of profile per network: :func:`training_log` (power steps: a long heat-up, a cool-down,
short pulses for the fast stage, medium steps) and :func:`validation_log` (a different, random
piecewise-constant profile). The temperature is the exact zero-order-hold response of the
network plus Gaussian sensor noise (0.1 K by default); ``irregular=True`` jitters the sample
interval by +/-50 %. Logs start at ambient.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ecobench.models.thermal import simulate_foster

#: inverter-like network: time constants over three decades (3 s .. 3000 s), 0.85 K/W in all
INVERTER_TRUTH = {
    "resistances_k_per_w": [0.12, 0.28, 0.45], "taus_s": [3.0, 90.0, 3000.0],
    "dt_s": 1.5, "n_samples": 7000, "power_w": 40.0,
}
#: battery-pack-like network: slow (15 s .. 12000 s, lithium's large heat capacity), 0.175 K/W
BATTERY_TRUTH = {
    "resistances_k_per_w": [0.015, 0.04, 0.12], "taus_s": [15.0, 400.0, 12000.0],
    "dt_s": 5.0, "n_samples": 8000, "power_w": 150.0,
}


def sample_times(n_samples: int, dt_s: float, rng: np.random.Generator | None = None) -> np.ndarray:
    """Regular sample times, or intervals jittered uniformly in [0.5, 1.5] dt when ``rng`` is given."""
    if rng is None:
        return np.arange(n_samples) * dt_s
    return np.concatenate([[0.0], np.cumsum(dt_s * rng.uniform(0.5, 1.5, n_samples - 1))])


def step_schedule(truth: dict) -> list[tuple[float, float]]:
    """Training power steps as (duration_s, level as a fraction of ``power_w``)."""
    tau1, tau2, tau3 = truth["taus_s"][0], truth["taus_s"][len(truth["taus_s"]) // 2], truth["taus_s"][-1]
    pulses = [(5 * tau1, 1.5), (5 * tau1, 0.2)] * 12
    return [(20 * truth["dt_s"], 0.0), (1.3 * tau3, 1.0), (0.6 * tau3, 0.0), *pulses,
            (2 * tau2, 0.6), (2 * tau2, 1.2), (3 * tau2, 0.3), (10 * tau3, 0.8)]


def _piecewise(time_s: np.ndarray, schedule: list[tuple[float, float]], power_w: float) -> np.ndarray:
    edges = np.cumsum([d for d, _ in schedule])
    idx = np.minimum(np.searchsorted(edges, time_s - time_s[0], side="right"), len(schedule) - 1)
    return power_w * np.array([lvl for _, lvl in schedule])[idx]


def _log(truth: dict, time_s: np.ndarray, power: np.ndarray, rng: np.random.Generator, noise_k: float, ambient_c: float) -> pd.DataFrame:
    temp = simulate_foster(time_s, power, truth["resistances_k_per_w"], truth["taus_s"], ambient_c)
    temp = temp + rng.normal(0.0, noise_k, time_s.size)
    return pd.DataFrame({
        "time_s": np.round(time_s, 3), "power_w": np.round(power, 4),
        "temperature_c": np.round(temp, 4), "ambient_c": np.full(time_s.size, float(ambient_c)),
    })


def training_log(
    truth: dict, seed: int, *, irregular: bool = False, noise_k: float = 0.1, ambient_c: float = 25.0,
    n_samples: int | None = None,
) -> pd.DataFrame:
    """Power-step log of a known network (columns time_s, power_w, temperature_c, ambient_c).

    Parameters
    ----------
    truth
        ``resistances_k_per_w``, ``taus_s``, ``dt_s``, ``n_samples``, ``power_w`` (see
        :data:`INVERTER_TRUTH`).
    seed
        Seed of the sensor noise (and of the sample jitter when ``irregular``).
    """
    rng = np.random.default_rng(seed)
    n = truth["n_samples"] if n_samples is None else n_samples
    t = sample_times(n, truth["dt_s"], rng if irregular else None)
    return _log(truth, t, _piecewise(t, step_schedule(truth), truth["power_w"]), rng, noise_k, ambient_c)


def validation_log(
    truth: dict, seed: int, *, irregular: bool = False, noise_k: float = 0.1, ambient_c: float = 25.0,
    n_samples: int | None = None,
) -> pd.DataFrame:
    """A different profile: random levels (0..1.3 x power_w) held for log-uniform durations."""
    rng = np.random.default_rng(seed)
    n = truth["n_samples"] if n_samples is None else n_samples
    t = sample_times(n, truth["dt_s"], rng if irregular else None)
    lo, hi = np.log(truth["taus_s"][0]), np.log(truth["taus_s"][-1] / 3)
    schedule, total = [], 0.0
    while total < t[-1] - t[0]:
        d = float(np.exp(rng.uniform(lo, hi)))
        schedule.append((d, float(rng.uniform(0.0, 1.3))))
        total += d
    return _log(truth, t, _piecewise(t, schedule, truth["power_w"]), rng, noise_k, ambient_c)
