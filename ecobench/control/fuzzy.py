"""Mamdani fuzzy inference on discretised universes, written with numpy only.

>>> import numpy as np
>>> speed = FuzzyVariable("speed", (0.0, 30.0), {"low": trapezoid(0, 0, 2, 4), "high": trapezoid(2, 4, 30, 30)})
>>> out = FuzzyVariable("score", (0.0, 1.0), {"slow": triangle(0, 0, 1), "fast": triangle(0, 1, 1)})
>>> system = MamdaniSystem([speed], out, [Rule(("low",), "slow"), Rule(("high",), "fast")])
>>> round(system.infer([1.0]).crisp, 3)
0.333

The machinery is the textbook one (min for AND and for implication, max aggregation, centroid
defuzzification on a grid of the output universe). Unlike scikit-fuzzy, which raises "crisp output
cannot be calculated" when no rule fires (an input outside every membership function's support),
:meth:`MamdaniSystem.infer` always answers: it then fires the rule whose antecedent lies nearest to
the input (distances measured in units of each input's universe width) at full strength, and says
so in :attr:`Inference.fallback`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ecobench.errors import InputError

Membership = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Shape:
    """A trapezoidal membership function ``a <= b <= c <= d`` (a triangle when ``b == c``).

    ``a == b`` gives a vertical left shoulder (membership 1 from ``a``), ``c == d`` a right one.
    Outside ``[a, d]`` the membership is 0.
    """

    a: float
    b: float
    c: float
    d: float

    def __post_init__(self) -> None:
        if not (self.a <= self.b <= self.c <= self.d):
            raise InputError(f"membership corners must satisfy a <= b <= c <= d, got {self.a, self.b, self.c, self.d}")

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        rise = np.ones_like(x) if self.b == self.a else (x - self.a) / (self.b - self.a)
        fall = np.ones_like(x) if self.d == self.c else (self.d - x) / (self.d - self.c)
        mu = np.clip(np.minimum(rise, fall), 0.0, 1.0)
        return np.where((x < self.a) | (x > self.d), 0.0, mu)

    def distance(self, x: float) -> float:
        """How far ``x`` lies from the core ``[b, c]`` (0 inside it)."""
        return float(max(self.b - x, x - self.c, 0.0))


def trapezoid(a: float, b: float, c: float, d: float) -> Shape:
    """Trapezoidal membership function rising on ``[a, b]``, 1 on ``[b, c]``, falling on ``[c, d]``."""
    return Shape(float(a), float(b), float(c), float(d))


def triangle(a: float, b: float, c: float) -> Shape:
    """Triangular membership function with feet ``a``, ``c`` and peak ``b``."""
    return Shape(float(a), float(b), float(b), float(c))


@dataclass(frozen=True)
class FuzzyVariable:
    """A linguistic variable: a universe ``(low, high)`` and named membership functions on it."""

    name: str
    universe: tuple[float, float]
    terms: dict[str, Shape]
    resolution: int = 501

    def __post_init__(self) -> None:
        lo, hi = self.universe
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise InputError(f"fuzzy variable '{self.name}': universe must be finite with high > low, got {self.universe}")
        if not self.terms:
            raise InputError(f"fuzzy variable '{self.name}' has no terms")

    @property
    def grid(self) -> np.ndarray:
        """The discretised universe used for aggregation and defuzzification."""
        return np.linspace(self.universe[0], self.universe[1], self.resolution)

    @property
    def width(self) -> float:
        return float(self.universe[1] - self.universe[0])

    def fuzzify(self, x: float) -> dict[str, float]:
        """Membership degree of the crisp value ``x`` in every term."""
        return {name: float(shape(x)) for name, shape in self.terms.items()}


@dataclass(frozen=True)
class Rule:
    """``IF input_1 is antecedent[0] AND input_2 is antecedent[1] ... THEN output is consequent``."""

    antecedent: tuple[str, ...]
    consequent: str


@dataclass(frozen=True)
class Inference:
    """The outcome of one inference: the crisp value and how it was reached."""

    crisp: float
    strengths: dict[str, float]      # firing strength per output term (max over its rules)
    fallback: bool                   # True when no rule fired and the nearest rule was used
    rule_strengths: tuple[float, ...] = field(default=())


class MamdaniSystem:
    """Mamdani inference: min AND, min implication, max aggregation, centroid defuzzification."""

    def __init__(self, inputs: Sequence[FuzzyVariable], output: FuzzyVariable, rules: Sequence[Rule]) -> None:
        self.inputs = tuple(inputs)
        self.output = output
        self.rules = tuple(rules)
        if not self.rules:
            raise InputError("a fuzzy system needs at least one rule")
        for rule in self.rules:
            self._check_rule(rule)
        self._grid = output.grid
        self._consequent_mu = {name: shape(self._grid) for name, shape in output.terms.items()}

    def _check_rule(self, rule: Rule) -> None:
        if len(rule.antecedent) != len(self.inputs):
            raise InputError(f"rule {rule} has {len(rule.antecedent)} antecedents for {len(self.inputs)} inputs")
        for var, term in zip(self.inputs, rule.antecedent):
            if term not in var.terms:
                raise InputError(f"rule {rule}: '{term}' is not a term of '{var.name}' ({', '.join(var.terms)})")
        if rule.consequent not in self.output.terms:
            raise InputError(f"rule {rule}: '{rule.consequent}' is not a term of '{self.output.name}'")

    def infer(self, values: Sequence[float]) -> Inference:
        """Crisp output for crisp inputs; never fails for finite or infinite inputs (NaN is refused)."""
        x = np.asarray(values, dtype=float)
        if x.shape != (len(self.inputs),):
            raise InputError(f"expected {len(self.inputs)} inputs ({', '.join(v.name for v in self.inputs)}), got {x.shape}")
        if np.isnan(x).any():
            names = [v.name for v, xi in zip(self.inputs, x) if np.isnan(xi)]
            raise InputError(f"fuzzy inference input {', '.join(names)} is NaN; a measurement is needed")
        fuzzified = [var.fuzzify(xi) for var, xi in zip(self.inputs, x)]
        fired = np.array([min(f[t] for f, t in zip(fuzzified, rule.antecedent)) for rule in self.rules])
        fallback = not bool((fired > 0).any())
        if fallback:
            fired = np.zeros(len(self.rules))
            fired[self._nearest_rule(x)] = 1.0
        aggregated, strengths = self._aggregate(fired)
        return Inference(self._centroid(aggregated), strengths, fallback, tuple(float(s) for s in fired))

    def _aggregate(self, fired: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        aggregated = np.zeros_like(self._grid)
        strengths = {name: 0.0 for name in self.output.terms}
        for rule, w in zip(self.rules, fired):
            if w > 0:
                aggregated = np.maximum(aggregated, np.minimum(w, self._consequent_mu[rule.consequent]))
                strengths[rule.consequent] = max(strengths[rule.consequent], float(w))
        return aggregated, strengths

    def _centroid(self, mu: np.ndarray) -> float:
        area = np.trapezoid(mu, self._grid)
        if area > 0:
            return float(np.trapezoid(mu * self._grid, self._grid) / area)
        # a consequent set with zero area on the grid (a spike): take its peak position
        return float(self._grid[int(np.argmax(mu))]) if mu.max() > 0 else float(np.mean(self.output.universe))

    def _nearest_rule(self, x: np.ndarray) -> int:
        """Index of the rule whose antecedent cores lie nearest to ``x`` (universe-normalised)."""
        def distance(rule: Rule) -> float:
            total = 0.0
            for var, term, xi in zip(self.inputs, rule.antecedent, x):
                xc = float(np.clip(xi, var.universe[0] - var.width, var.universe[1] + var.width))
                total += (var.terms[term].distance(xc) / var.width) ** 2
            return total

        return int(np.argmin([distance(rule) for rule in self.rules]))
