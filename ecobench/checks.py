"""Checks: how a result vouches for itself, and how a threshold a user asked for is judged.

Every fit and trip carries a list of :class:`Check`. A *self* check is the result testing its own
credibility (a parameter on a bound, a singular covariance, a sign convention, a physical range, a
picture mostly unreadable...); a *threshold* check is a limit the user asked for (a largest RMS
error, a distance error). A result whose checks do not all pass is not an estimate the tool can
stand behind: the command exits 1, names the first failed check and what to try, and writes no
parameter set. Every the JSON document document lists the checks as ``{"name", "value", "limit",
"passed"}`` rows (plus the ``kind`` and, for a failed check, the ``message``).

Example
-------
>>> c = at_most("rms_error_pct", 2.5, 3.0, "fit quality over the map")
>>> c.passed, c.summary()["limit"]
(True, 3.0)
>>> first_failure([c, at_least("n_points", 3, 5, "too few points: give a longer log")]).name
'n_points'
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

#: the kinds of check
SELF = "self"
THRESHOLD = "threshold"


@dataclass(frozen=True)
class Check:
    """One check of a result.

    Attributes
    ----------
    name
        Short identifier (``"rms_error_pct"``, ``"b2_per_nm2_on_bound"``...), stable for pipelines.
    value, limit
        What was measured and the limit it was held to (a number, or a short text for checks
        that are not numeric, e.g. a sign convention).
    passed
        Whether the result passes this check.
    message
        For a failed check: what is wrong and what to try, one line. For a passed one: what was
        checked (optional).
    kind
        :data:`SELF` (the result's own credibility) or :data:`THRESHOLD` (asked for by the user).
    """

    name: str
    value: Any
    limit: Any
    passed: bool
    message: str = ""
    kind: str = SELF

    def summary(self) -> dict[str, Any]:
        """The JSON row of the check."""
        value = self.value
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        return {"name": self.name, "value": value, "limit": self.limit, "passed": bool(self.passed),
                "kind": self.kind, "message": self.message}


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def at_most(name: str, value: float, limit: float, message: str = "", kind: str = SELF) -> Check:
    """Passes when ``value <= limit`` (a non-finite value never passes)."""
    return Check(name, value, limit, _finite(value) and value <= limit, message, kind)


def at_least(name: str, value: float, limit: float, message: str = "", kind: str = SELF) -> Check:
    """Passes when ``value >= limit`` (a non-finite value never passes)."""
    return Check(name, value, limit, _finite(value) and value >= limit, message, kind)


def within(name: str, value: float, low: float, high: float, message: str = "", kind: str = SELF) -> Check:
    """Passes when ``low <= value <= high``; the limit is reported as ``[low, high]``."""
    return Check(name, value, [low, high], _finite(value) and low <= value <= high, message, kind)


def holds(name: str, passed: bool, value: Any = None, limit: Any = None, message: str = "", kind: str = SELF) -> Check:
    """A check that is not a comparison of numbers (a sign convention, a closed contour...)."""
    return Check(name, value, limit, bool(passed), message, kind)


def first_failure(checks: Iterable[Check]) -> Check | None:
    """The first check that did not pass, or ``None``."""
    return next((c for c in checks if not c.passed), None)


def all_passed(checks: Iterable[Check]) -> bool:
    """Whether every check passed (true for no checks)."""
    return first_failure(checks) is None


def failure_line(check: Check) -> str:
    """One line naming a failed check: ``check NAME failed (value V, limit L): message``."""
    value = f"{check.value:.4g}" if isinstance(check.value, float) else str(check.value)
    return f"check {check.name} failed (value {value}, limit {check.limit}): {check.message}".rstrip(": ")
