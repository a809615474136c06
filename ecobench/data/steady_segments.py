"""Steady segments of a bench time series: where the load is held and the speed has settled
(thesis §5.2.4's rotor-blocking test, and a throttle staircase), each reduced to one point.

:func:`find_steady_segments` finds the stretches where neither speed nor load drifts beyond the
noise between the two halves of a sliding window (the noise of that drift is measured, so filtered
sensors with coloured noise work too), splits a stretch where a step too small for the window
shows in its means, drops the transients (and, unless asked, the rotor at rest), and reduces each
segment to one (speed, torque) point with its spread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ecobench.data.rotor_blocking import RotorBlockingLog, SteadyPoints

#: steady segments slower than this fraction of the top speed are the rotor at rest, not a limit point
STANDSTILL_FRACTION = 0.02


@dataclass
class SteadyDetection:
    """Steady segments of a log: the reduced points and which samples they came from.

    ``speed_noise_mps`` and ``torque_noise_nm`` are the per-sample deviations of white noise
    that would scatter the window means as much as measured (larger than the sensor's own
    deviation when its noise is coloured or transients dominate the log).
    """

    points: SteadyPoints
    segments: list[tuple[int, int]]  # [start, end) sample indices actually averaged
    steady_mask: np.ndarray
    speed_noise_mps: float
    torque_noise_nm: float
    n_dropped_short: int = 0
    stats: dict = field(default_factory=dict)


def robust_noise(x: np.ndarray) -> float:
    """White-noise standard deviation from first differences (median absolute deviation).

    Steps and transients are a minority of the differences, so they barely move the median.
    """
    d = np.diff(x)
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2))


def _window_drift(x: np.ndarray, h: int) -> np.ndarray:
    """Mean of the next ``h`` samples minus the mean of the previous ``h`` (inf near the ends)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    drift = np.full(x.size, np.inf)
    i = np.arange(h, x.size - h + 1)
    drift[i] = (c[i + h] - c[i]) / h - (c[i] - c[i - h]) / h
    return drift


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def find_steady_segments(
    log: RotorBlockingLog,
    *,
    window_s: float = 2.0,
    min_duration_s: float = 3.0,
    z: float = 4.0,
    trim_fraction: float = 0.2,
    keep_standstill: bool = False,
) -> SteadyDetection:
    """Find the held-load, settled-speed segments of a log and reduce each to one point.

    A sample is steady when neither speed nor torque drifts, between the halves of a window of
    ``window_s`` centred on it, by more than ``z`` standard errors of that difference (noise from
    :func:`robust_noise`) plus 0.1 % of the signal's range. Runs of steady samples shorter than
    ``min_duration_s`` are dropped; a run is split at a gap in time (over 5 sample periods) and
    where its mean speed or torque changes by more than ``z + 1`` standard errors (a load step
    too small for the window test, binary segmentation); the first ``trim_fraction`` of each run
    is left out (the tail of the speed transient); adjacent runs at the same level are merged;
    segments with the rotor at rest (under 2 % of the top speed) are left out unless
    ``keep_standstill`` (a throttle series, whose points at rest locate the dead band).

    Returns
    -------
    SteadyDetection
        ``points`` are ordered by time; ``steady_mask`` marks the samples used.
    """
    t, v, T = log.time_s, log.speed_mps, log.torque_nm
    dt = float(np.median(np.diff(t)))
    h = max(3, int(round(window_s / 2 / dt)))
    drift_v, drift_T = _window_drift(v, h), _window_drift(T, h)
    s_v = _drift_noise(drift_v, robust_noise(v) * math.sqrt(2 / h), z)
    s_T = _drift_noise(drift_T, robust_noise(T) * math.sqrt(2 / h), z)
    abs_v, abs_T = 1e-3 * float(np.ptp(v)), 1e-3 * float(np.ptp(T))
    tol_v, tol_T = z * s_v + abs_v, z * s_T + abs_T
    steady = (np.abs(drift_v) <= tol_v) & (np.abs(drift_T) <= tol_T)
    gaps = np.flatnonzero(np.diff(t) > 5 * dt) + 1
    steady[gaps] = False  # a run never spans a gap in the record
    # per-sample deviation equivalent to the drift spread (white or coloured noise alike)
    series = ((v, max(s_v * math.sqrt(h / 2), abs_v)), (T, max(s_T * math.sqrt(h / 2), abs_T)))
    runs, dropped = [], 0
    for a, b in true_runs(steady):
        for a2, b2 in _split_run(a, b, series, h, z + 1.0):
            if t[b2 - 1] - t[a2] < min_duration_s:
                dropped += 1
                continue
            runs.append((a2 + int(trim_fraction * (b2 - a2)), b2))
    runs = _merge_runs(runs, v, T, z, h, s_v, s_T, abs_v, abs_T)
    # a rotor at rest (before the throttle, after the test) is steady but not on the limit curve
    moving = [(a, b) for a, b in runs if keep_standstill or v[a:b].mean() > STANDSTILL_FRACTION * float(v.max())]
    standstill = len(runs) - len(moving)
    runs = moving
    mask = np.zeros(v.size, dtype=bool)
    for a, b in runs:
        mask[a:b] = True
    points = _reduce(runs, t, v, T, log.where)
    stats = {"n_samples": int(v.size), "n_steady_samples": int(mask.sum()), "n_transient_samples": int(v.size - mask.sum()),
             "n_segments": len(runs), "n_segments_dropped_short": dropped, "n_segments_standstill": standstill,
             "window_samples": 2 * h}
    return SteadyDetection(points, runs, mask, s_v * math.sqrt(h / 2), s_T * math.sqrt(h / 2), dropped, stats)


def _split_run(a: int, b: int, series, min_len: int, threshold: float) -> list[tuple[int, int]]:
    """Split [a, b) recursively where a two-sample t statistic of speed or torque is largest."""
    n = b - a
    if n < 2 * min_len:
        return [(a, b)]
    k = np.arange(min_len, n - min_len + 1)
    best_t, best_k = 0.0, 0
    for x, sd in series:
        c = np.concatenate([[0.0], np.cumsum(x[a:b] - x[a])])
        stat = np.abs(c[k] / k - (c[n] - c[k]) / (n - k)) / (sd * np.sqrt(1 / k + 1 / (n - k)))
        i = int(np.argmax(stat))
        if stat[i] > best_t:
            best_t, best_k = float(stat[i]), int(k[i])
    if best_t <= threshold:
        return [(a, b)]
    return _split_run(a, a + best_k, series, min_len, threshold) + _split_run(a + best_k, b, series, min_len, threshold)


def _merge_runs(runs, v, T, z, h, s_v, s_T, abs_v, abs_T) -> list[tuple[int, int]]:
    """Join consecutive runs whose mean speed and torque agree (a noise flicker split one load).

    ``s_v``, ``s_T`` are the spreads of the difference of two ``h``-sample means; the difference
    of two run means of ``n1``, ``n2`` samples spreads ``s * sqrt(h / 2 * (1/n1 + 1/n2))``.
    """
    out: list[tuple[int, int]] = []
    for a, b in runs:
        if out:
            pa, pb = out[-1]
            scale = math.sqrt(h / 2 * (1 / (pb - pa) + 1 / (b - a)))
            same_v = abs(v[a:b].mean() - v[pa:pb].mean()) <= z * s_v * scale + abs_v
            same_T = abs(T[a:b].mean() - T[pa:pb].mean()) <= z * s_T * scale + abs_T
            if same_v and same_T:
                out[-1] = (pa, b)  # the samples in between were only flagged by noise
                continue
        out.append((a, b))
    return out


def _drift_noise(drift: np.ndarray, white: float, z: float) -> float:
    """Standard deviation of the window drift statistic when the signal is steady.

    ``white`` is what white sensor noise would give. Filtered (coloured) sensor noise makes
    window means wander more than that, so the drift's own spread is measured too: the MAD
    about its median (a steady ramp has a constant drift, hence no spread), then again over the
    samples within ``z`` of it, so that transients weigh less. The larger figure is used.
    """
    finite = drift[np.isfinite(drift)]
    if finite.size == 0:
        return white
    centred = np.abs(finite - np.median(finite))
    start = 1.4826 * float(np.median(centred))  # median |x| = 0.6745 sd for a normal x
    calm = finite[centred <= z * max(start, white)]
    measured = 1.4826 * float(np.median(np.abs(calm - np.median(calm)))) if calm.size else start
    return max(white, measured)


def _reduce(runs, t, v, T, where: str) -> SteadyPoints:
    def stat(fn, x):
        return np.array([fn(x[a:b]) for a, b in runs], dtype=float)

    def sd(x):
        return float(np.std(x, ddof=1)) if x.size > 1 else 0.0

    return SteadyPoints(
        stat(np.mean, v), stat(np.mean, T), stat(sd, v), stat(sd, T),
        np.array([b - a for a, b in runs], dtype=float),
        np.array([t[a] for a, _ in runs], dtype=float), np.array([t[b - 1] for _, b in runs], dtype=float), where,
    )
