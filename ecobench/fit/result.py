"""Result objects shared by the identifications.

A fit returns a :class:`FitResult` (values, standard errors, correlations, residuals, goodness of
fit, ``report()`` for people, ``summary()`` for JSON) or, when no estimate can be made, a falsy
:class:`FailedEstimate` carrying the reason. The CLI turns the latter into one line and exit 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ecobench.checks import Check, all_passed, first_failure
from ecobench.errors import FitFailed, InputError
from ecobench.jsonable import jsonable


@dataclass
class FitResult:
    """Outcome of an identification.

    Attributes
    ----------
    kind
        Which identification (``"throttle"``, ``"efficiency"``...).
    values, stderr
        Fitted parameters (named with units) and their standard errors (``None`` if unknown).
    correlation
        Parameter correlation matrix in the order of ``values`` (or ``None``).
    residuals
        Data minus model at the fitted points.
    quality
        Goodness-of-fit figures (``rms_*``, ``aic``, ``bic``, counts...).
    extra
        Anything else the identification reports (classified points, tables...).
    """

    kind: str
    values: dict[str, float]
    stderr: dict[str, float | None] = field(default_factory=dict)
    correlation: np.ndarray | None = None
    residuals: np.ndarray = field(default_factory=lambda: np.empty(0))
    quality: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    success: bool = True
    message: str = "fit converged"
    warnings: list[str] = field(default_factory=list)
    #: the fit's self-checks (and any threshold checks added by the step), see :mod:`ecobench.checks`
    checks: list[Check] = field(default_factory=list)

    def __bool__(self) -> bool:
        return self.success

    @property
    def passed(self) -> bool:
        """Converged and every check passed: an estimate the tool can stand behind."""
        return self.success and all_passed(self.checks)

    @property
    def failed_check(self) -> Check | None:
        """The first failed check, or ``None``."""
        return first_failure(self.checks)

    def summary(self) -> dict[str, Any]:
        """JSON-ready dict of the result (what the JSON document prints)."""
        return jsonable({
            "kind": self.kind,
            "success": self.success,
            "message": self.message,
            "values": self.values,
            "stderr": self.stderr,
            "correlation": None if self.correlation is None else np.asarray(self.correlation),
            "quality": self.quality,
            "warnings": self.warnings,
            "checks": [c.summary() for c in self.checks],
            **self.extra,
        })

    def report(self) -> str:
        """Plain-text report for people."""
        lines = [f"[{self.kind}] {self.message}"]
        width = max((len(k) for k in self.values), default=0)
        for name, val in self.values.items():
            err = self.stderr.get(name)
            err_txt = f" +/- {err:.4g}" if err is not None and math.isfinite(err) else ""
            lines.append(f"  {name:<{width}} = {val:.6g}{err_txt}")
        for name, val in self.quality.items():
            lines.append(f"  {name} = {val:.4g}" if isinstance(val, float) else f"  {name} = {val}")
        lines += [f"  warning: {w}" for w in self.warnings]
        lines += [f"  check {c.name}: {'passed' if c.passed else 'FAILED'}" + (f" ({c.message})" if c.message and not c.passed else "")
                  for c in self.checks]
        return "\n".join(lines)


@dataclass
class FailedEstimate:
    """A fit that could not produce an estimate. Falsy; ``reason`` says why."""

    kind: str
    reason: str
    #: "data": the input cannot support an estimate (exit 2); "fit": the solver failed (exit 1)
    cause: str = "fit"

    def __bool__(self) -> bool:
        return False

    def summary(self) -> dict[str, Any]:
        return {"kind": self.kind, "success": False, "message": self.reason}

    def report(self) -> str:
        return f"[{self.kind}] estimate failed: {self.reason}"

    def raise_for_failure(self, where: str = "") -> None:
        """Raise the matching error: :class:`InputError` for data problems, else :class:`FitFailed`."""
        prefix = f"{where}: " if where else ""
        if self.cause == "data":
            raise InputError(f"{prefix}{self.reason}")
        raise FitFailed(f"{prefix}{self.kind} fit failed: {self.reason}")


def correlation_from_covariance(covar: np.ndarray | None) -> np.ndarray | None:
    """Correlation matrix of a covariance matrix (``None`` passes through)."""
    if covar is None:
        return None
    sd = np.sqrt(np.clip(np.diag(covar), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = covar / np.outer(sd, sd)
    return np.where(np.isfinite(corr), corr, 0.0)
