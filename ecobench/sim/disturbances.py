"""Seeded disturbances of the closed-loop trial (docs/method.md §8, thesis §4.5.1).

Actuator (torque) and speed-sensor noise are *integrated uniform random signals*: every
``hold_s`` seconds a new rate is drawn uniformly so that the signal can move by at most
``amplitude`` over one hold period; the signal integrates that rate (piecewise linear in time)
and is reflected at ``+-amplitude`` so it stays bounded. The thesis uses 15 % of T_max for the
torque and 5 % of v_max for the speed, updated every 10 s.
"""

from __future__ import annotations

import numpy as np

#: docs/method.md §8 amplitudes as fractions of the bounds
TORQUE_NOISE_FRACTION = 0.15
SPEED_NOISE_FRACTION = 0.05
HOLD_S = 10.0


class IntegratedUniformNoise:
    """Bounded integrated uniform random signal, stepped with monotone time.

    Parameters
    ----------
    amplitude
        Bound of the signal (same unit as the signal); 0 gives a zero signal.
    hold_s
        Period after which a new uniform rate is drawn.
    seed
        Seed or generator; the same seed gives the same signal.

    Example
    -------
    >>> noise = IntegratedUniformNoise(1.0, seed=3)
    >>> values = [noise.make_step(float(t)) for t in range(100)]
    >>> max(abs(x) for x in values) <= 1.0
    True
    """

    def __init__(self, amplitude: float, hold_s: float = HOLD_S, seed: int | np.random.Generator = 0) -> None:
        if amplitude < 0 or hold_s <= 0:
            raise ValueError("amplitude must be >= 0 and hold_s > 0")
        self.amplitude = float(amplitude)
        self.hold_s = float(hold_s)
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._value = 0.0
        self._time = 0.0
        self._next_draw = 0.0
        self._rate = 0.0

    def make_step(self, time_s: float) -> float:
        """The signal at ``time_s`` (not before the previous call's time)."""
        if self.amplitude == 0.0:
            return 0.0
        while self._time < time_s:
            if self._time >= self._next_draw:
                self._rate = float(self.rng.uniform(-1.0, 1.0)) * self.amplitude / self.hold_s
                self._next_draw += self.hold_s
            span = min(time_s, self._next_draw) - self._time
            self._value = self._reflect(self._value + self._rate * span)
            self._time += span
        return self._value

    def _reflect(self, x: float) -> float:
        a = self.amplitude
        if x > a:
            self._rate = -self._rate
            return 2 * a - x
        if x < -a:
            self._rate = -self._rate
            return -2 * a - x
        return x


def params_noises(params, seed: int, enabled: bool = True):
    """:func:`trip_noises` of a parameter set: its vehicle's bounds and ``[controller]`` amplitudes."""
    from ecobench.params.schema import Controller

    c = params.controller or Controller()
    vh = params.vehicle
    return trip_noises(vh.torque_max_nm, vh.speed_max_mps, seed, enabled,
                       torque_fraction=c.torque_noise_fraction, speed_fraction=c.speed_noise_fraction)


def trip_noises(torque_max_nm: float, speed_max_mps: float, seed: int, enabled: bool = True, *,
                torque_fraction: float = TORQUE_NOISE_FRACTION, speed_fraction: float = SPEED_NOISE_FRACTION):
    """The actuator and speed-sensor noise of docs/method.md §8 from one seed (independent streams), with
    amplitudes ``torque_fraction * torque_max_nm`` and ``speed_fraction * speed_max_mps``.

    Returns
    -------
    tuple of IntegratedUniformNoise
        ``(torque_noise, speed_noise)``; zero signals when ``enabled`` is False.
    """
    torque_rng, speed_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    k = 1.0 if enabled else 0.0
    return (IntegratedUniformNoise(k * torque_fraction * torque_max_nm, seed=torque_rng),
            IntegratedUniformNoise(k * speed_fraction * speed_max_mps, seed=speed_rng))
