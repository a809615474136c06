"""Synthetic throttle sweeps: steady-state (voltage, speed) points on a known line."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ecobench.models.throttle import throttle_speed

#: thesis eq. 5.1 and §5.2.3
THESIS_LINE = {"volts_per_mps": 1 / 9.23, "offset_v": 12.4 / 9.23, "dead_band_v": 1.35, "saturation_v": 2.65}


def throttle_sweep(
    seed: int,
    *,
    v_start: float = 0.8,
    v_stop: float = 3.2,
    step_v: float = 0.05,
    noise_mps: float = 0.08,
    line: dict | None = None,
) -> pd.DataFrame:
    """A voltage staircase with the steady speed measured at each step.

    Parameters
    ----------
    seed
        Random seed for the speed-sensor noise (Gaussian, ``noise_mps`` standard deviation,
        applied only when the wheel turns: a stopped encoder reads zero).
    line
        Line parameters (defaults to the thesis's eq. 5.1 with the 1.35 V / 2.65 V limits).
    """
    rng = np.random.default_rng(seed)
    p = dict(THESIS_LINE if line is None else line)
    volts = np.round(np.arange(v_start, v_stop + 1e-9, step_v), 4)
    speed = throttle_speed(volts, **p)
    moving = speed > 0
    speed = speed + moving * rng.normal(0.0, noise_mps, volts.size)
    return pd.DataFrame({"voltage_v": volts, "speed_mps": np.round(np.maximum(speed, 0.0), 4)})
