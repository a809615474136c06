"""The outer energy loop (docs/method.md §8, thesis §4.5.2): pick beta2 so the trip can be finished.

>>> import numpy as np
>>> curve = XiCurve(np.array([0.0, 1.0, 2.0, 5.0]), np.array([60.0, 50.0, 45.0, 40.0]))
>>> curve.smallest_beta2_meeting(47.5)
1.5
>>> loop = EnergyLoop(curve, period_s=1000.0)
>>> loop.make_step(0.0, 0.0, 0.0, energy_remaining_ws=50.0 * 20_000, distance_remaining_m=20_000)
1.0

The energy coefficient xi (Ws/m) is energy used / distance covered (eq. 4.22); the required xi is
remaining usable energy / remaining required distance. Every ``period_s`` the loop measures xi,
compares it with the required one and corrects its target with a proportional gain that is twice
as large when the measured xi exceeds the required one (finishing the trip comes first):

    error      = xi_measured - xi_required
    correction = k * error,   k = 2 * gain if error > 0 else gain
    xi_target  = xi_required - correction

and then takes the smallest beta2 whose predicted xi(beta2) meets the target (xi(beta2) <= target),
a 1-D search on the monotone curve of :class:`XiCurve`, interpolated between its grid points and
clipped to ``[beta2_min, beta2_max]``. Because xi_required is recomputed from what is left, the
loop also integrates: an overspend early in the trip raises the requirement's strictness later.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np

from ecobench.errors import InputError

#: relative tolerance of :meth:`XiCurve.smallest_beta2_meeting` (float rounding of the distance fixed point)
MEET_RTOL = 1e-9

#: below this distance covered, no xi is measured (the first metres say nothing about the trip)
MIN_MEASURED_DISTANCE_M = 1.0

#: updates the loop keeps for the rest of the trip (see :class:`EnergyLoop`, docs/method.md "Update period"):
#: on the tight 20 km trip (WLTC class 1 from 8.5 % SoC) three left the last high-power part, a
#: third of the energy left, to one period, and its noise to no correction
UPDATES_AHEAD = 6.0


@dataclass(frozen=True)
class XiCurve:
    """Energy coefficient (Ws/m) versus beta2 for one estimated profile, monotone non-increasing.

    Raising beta2 never raises xi (Fig. 4.10, Table 5.5). Open-loop runs with noise can break that
    slightly; the curve is then made monotone by a running minimum over increasing beta2 and
    ``repaired`` is set (with the largest violation in ``max_violation_ws_per_m``) so a caller can
    report it.
    """

    beta2: np.ndarray
    xi_ws_per_m: np.ndarray
    profile: str = ""
    #: mean speed of the open-loop run at each beta2 (m/s), when known: the road forecast needs it
    speed_mps: np.ndarray | None = None
    repaired: bool = field(default=False, init=False)
    max_violation_ws_per_m: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        b = np.asarray(self.beta2, dtype=float).ravel()
        xi = np.asarray(self.xi_ws_per_m, dtype=float).ravel()
        if b.size < 1 or b.shape != xi.shape:
            raise InputError(f"xi curve needs matching, non-empty beta2 and xi arrays, got {b.size} and {xi.size}")
        if not (np.isfinite(b).all() and np.isfinite(xi).all()):
            raise InputError(f"xi curve{self._label()}: beta2 and xi must be finite")
        if (xi <= 0).any():
            raise InputError(f"xi curve{self._label()}: xi must be > 0 Ws/m, got min {xi.min():g}")
        order = np.argsort(b, kind="stable")
        b, xi = b[order], xi[order]
        if self.speed_mps is not None:
            speed = np.asarray(self.speed_mps, dtype=float).ravel()
            if speed.shape != b.shape or not (np.isfinite(speed).all() and (speed > 0).all()):
                raise InputError(f"xi curve{self._label()}: speed_mps must be finite, > 0 and match beta2")
            object.__setattr__(self, "speed_mps", speed[order])
        if (np.diff(b) <= 0).any():
            raise InputError(f"xi curve{self._label()}: beta2 values must be distinct")
        monotone = np.minimum.accumulate(xi)
        violation = float(np.max(xi - monotone))
        object.__setattr__(self, "beta2", b)
        object.__setattr__(self, "xi_ws_per_m", monotone)
        object.__setattr__(self, "repaired", violation > 1e-9 * float(np.max(np.abs(xi))))
        object.__setattr__(self, "max_violation_ws_per_m", violation)

    def _label(self) -> str:
        return f" '{self.profile}'" if self.profile else ""

    def xi_at(self, beta2: float) -> float:
        """Predicted xi at ``beta2`` (linear interpolation; held constant beyond the grid)."""
        return float(np.interp(beta2, self.beta2, self.xi_ws_per_m))

    def smallest_beta2_meeting(self, xi_required_ws_per_m: float) -> float:
        """The smallest beta2 with xi(beta2) <= the requirement; the grid ends when none/all do.

        A requirement within rounding (``MEET_RTOL``) of a grid value counts as met there: a trip
        asking exactly for the estimator's beta2 = 0 autonomy starts at beta2 = 0 even where the
        curve is flat after its first point (a flat segment would otherwise move it to the
        segment's far end).
        """
        b, xi, req = self.beta2, self.xi_ws_per_m, float(xi_required_ws_per_m)
        if np.isnan(req):
            raise InputError("required xi is NaN")
        met = req * (1.0 + MEET_RTOL) if np.isfinite(req) else req
        if xi[0] <= met:
            return float(b[0])
        if xi[-1] > met:
            return float(b[-1])
        i = int(np.argmax(xi <= met))           # first grid point meeting it; xi[i-1] > req
        if xi[i] > req:                          # met there only within rounding
            return float(b[i])
        frac = (xi[i - 1] - req) / (xi[i - 1] - xi[i])
        return float(b[i - 1] + frac * (b[i] - b[i - 1]))

    def summary(self) -> dict:
        out = {"profile": self.profile, "beta2": self.beta2.tolist(), "xi_ws_per_m": self.xi_ws_per_m.tolist(),
               "repaired": self.repaired, "max_violation_ws_per_m": self.max_violation_ws_per_m}
        if self.speed_mps is not None:
            out["speed_mps"] = self.speed_mps.tolist()
        return out


class EnergyLoop:
    """Stepping outer loop: call every control step, get the beta2 to use now.

    Parameters
    ----------
    curve
        xi(beta2) for the estimated profile.
    period_s
        Update period (1000 s in the thesis). The first call also updates (no measurement yet).
    gain
        Proportional gain on the xi error (measured so far - required); twice this when the measured
        xi exceeds the required one. Only over-spending moves the target (see ``_update``).
    beta2_min, beta2_max
        Range the chosen beta2 is clipped to.
    min_period_s
        Shortest period (default: ``period_s``, the thesis's fixed period). The next update comes
        after the time the remaining distance takes divided by ``updates_ahead``, within
        ``[min_period_s, period_s]``: a trip of many periods keeps the thesis's period, a short one
        (or a long one's end) is corrected more often; a fixed 1000 s period leaves a trip shorter
        than one period, and the last stretch of every trip, uncorrected. The time left is the
        remaining distance at the trip's mean speed so far, or, at the first update, at the curve's
        mean speed for the chosen beta2.
    updates_ahead
        Updates the loop keeps for the rest of the trip (docs/method.md "Update period").
    """

    def __init__(self, curve: XiCurve, *, period_s: float = 1000.0, gain: float = 1.0,
                 beta2_min: float = 0.0, beta2_max: float = 5.0, min_period_s: float | None = None,
                 updates_ahead: float = UPDATES_AHEAD) -> None:
        if not (np.isfinite(period_s) and period_s > 0):
            raise InputError(f"energy loop period must be > 0 s, got {period_s}")
        if not (np.isfinite(gain) and gain >= 0):
            raise InputError(f"energy loop gain must be >= 0, got {gain}")
        if not (np.isfinite(beta2_min) and np.isfinite(beta2_max) and beta2_min <= beta2_max):
            raise InputError(f"beta2 range must satisfy beta2_min <= beta2_max, got [{beta2_min}, {beta2_max}]")
        self.curve = curve
        self.period_s = float(period_s)
        self.min_period_s = self.period_s if min_period_s is None else min(float(min_period_s), self.period_s)
        if not (np.isfinite(self.min_period_s) and self.min_period_s > 0):
            raise InputError(f"energy loop minimum period must be > 0 s, got {min_period_s}")
        if not (np.isfinite(updates_ahead) and updates_ahead >= 1):
            raise InputError(f"energy loop updates ahead must be >= 1, got {updates_ahead}")
        self.updates_ahead = float(updates_ahead)
        self._last = (0.0, 0.0)  # time and distance at the last update
        self.gain = float(gain)
        self.beta2_min = float(beta2_min)
        self.beta2_max = float(beta2_max)
        self.history: list[dict] = []
        self.beta2: float | None = None
        self._next_update_s: float | None = None

    def set_curve(self, curve: XiCurve) -> None:
        """Use another profile's curve from the next update on (the style estimate changed)."""
        self.curve = curve

    def gain_for(self, error_ws_per_m: float) -> float:
        """The asymmetric gain: doubled when the measured xi exceeds the required one."""
        return 2.0 * self.gain if error_ws_per_m > 0 else self.gain

    def make_step(self, time_s: float, energy_used_ws: float, distance_m: float,
                  energy_remaining_ws: float, distance_remaining_m: float) -> float:
        """The beta2 to use now; recomputed on the first call and then every ``period_s``."""
        values = (time_s, energy_used_ws, distance_m, energy_remaining_ws, distance_remaining_m)
        if any(math.isnan(v) for v in values):
            raise InputError(f"energy loop inputs must not be NaN, got {values}")
        if self._next_update_s is None or time_s >= self._next_update_s - 1e-9:
            self._update(*values)
            start = time_s if self._next_update_s is None else self._next_update_s
            interval = self._interval(time_s, distance_m, distance_remaining_m)
            if interval < self.period_s:
                self._next_update_s = time_s + interval
            else:
                # skip whole periods the caller jumped over, so updates stay on the period grid
                self._next_update_s = start + self.period_s * max(1.0, np.floor((time_s - start) / self.period_s) + 1.0)
            self._last = (time_s, distance_m)
        return float(self.beta2)

    @property
    def next_update_s(self) -> float | None:
        """Time of the next update (``None`` before the first step)."""
        return self._next_update_s

    def _interval(self, time_s: float, distance_m: float, distance_remaining_m: float) -> float:
        """Time to the next update: the time left over ``updates_ahead``, within the period bounds."""
        if self.min_period_s >= self.period_s:
            return self.period_s
        if time_s > 0 and distance_m > 0:
            speed = distance_m / time_s
        elif self.curve.speed_mps is not None:   # nothing driven yet: the forecast's speed at this beta2
            speed = float(np.interp(self.beta2, self.curve.beta2, self.curve.speed_mps))
        else:
            return self.period_s
        if not (np.isfinite(speed) and speed > 0):
            return self.period_s
        time_left_s = distance_remaining_m / speed
        return float(np.clip(time_left_s / self.updates_ahead, self.min_period_s, self.period_s))

    def _update(self, time_s: float, energy_used_ws: float, distance_m: float,
                energy_remaining_ws: float, distance_remaining_m: float) -> None:
        xi_required = required_xi(energy_remaining_ws, distance_remaining_m)
        xi_measured = energy_used_ws / distance_m if distance_m >= MIN_MEASURED_DISTANCE_M else float("nan")
        if np.isfinite(xi_measured) and np.isfinite(xi_required):
            error = xi_measured - xi_required
            # Over-spending so far tightens the target (twice the gain: finishing comes first).
            # Under-spending does not loosen it: the required xi already hands the saved energy to
            # the rest of the trip, so aiming above it would spend that margin twice.
            correction = self.gain_for(error) * error if error > 0 else 0.0
        else:
            correction = 0.0
        xi_target = xi_required - correction
        beta2 = self.curve.smallest_beta2_meeting(xi_target) if np.isfinite(xi_target) else self.curve.beta2[0]
        self.beta2 = float(np.clip(beta2, self.beta2_min, self.beta2_max))
        self.history.append({
            "time_s": float(time_s), "xi_measured": float(xi_measured), "xi_required": float(xi_required),
            "xi_target": float(xi_target), "xi_estimate": self.curve.xi_at(self.beta2),
            "correction": float(correction), "beta2": self.beta2, "profile": self.curve.profile,
        })

    @property
    def xi_estimate(self) -> float:
        """xi the curve predicts at the current beta2 (NaN before the first step)."""
        return self.curve.xi_at(self.beta2) if self.beta2 is not None else float("nan")

    def expected_distance_m(self, energy_remaining_ws: float) -> float:
        """Distance the remaining energy is predicted to cover at the current beta2."""
        xi = self.xi_estimate
        return float(max(energy_remaining_ws, 0.0) / xi) if np.isfinite(xi) and xi > 0 else float("nan")


def required_xi(energy_remaining_ws: float, distance_remaining_m: float) -> float:
    """Remaining usable energy / remaining required distance (inf when the distance is covered)."""
    if distance_remaining_m <= 0:
        return float("inf")
    return max(float(energy_remaining_ws), 0.0) / float(distance_remaining_m)
