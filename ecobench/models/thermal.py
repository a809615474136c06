"""Thermal networks: Foster impedance, exact simulation, Cauer ladder, networks from geometry (docs/method.md §5).

A Foster network of ``n`` stages (``R_i`` in K/W, ``C_i`` in J/K, ``tau_i = R_i C_i``) has the
step impedance ``Z_th(t) = sum_i R_i (1 - exp(-t / tau_i))``. Driven by a dissipated power ``P(t)``
the temperature above ambient is ``sum_i x_i`` with ``tau_i dx_i/dt = R_i P - x_i``.

Simulation is exact for a power held constant between samples (zero-order hold): over a step of
``dt`` each stage obeys ``x <- a x + R (1 - a) P`` with ``a = exp(-dt / tau)``, for any (also
irregular) sampling. :func:`simulate_foster` evaluates that recurrence without a Python loop over
samples (see :func:`_zoh_stage`), which is what makes fitting long logs fast.

The physical multi-node networks of the thesis (battery, inverter, motor; §3.3, Table 3.3) are
built from masses, specific heats, areas and conduction/convection coefficients by
:func:`node_network` and the three structure functions; they give node temperatures with physical
meaning, and their junction impedance can be fitted by a Foster network like any log.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import lfilter

from ecobench.errors import InputError

#: largest exponent used inside one block of the vectorised recurrence (exp(300) ~ 1e130)
_BLOCK_EXPONENT = 300.0


# --------------------------------------------------------------------------------------------
# Foster impedance and exact simulation
# --------------------------------------------------------------------------------------------

def foster_impedance(time_s: ArrayLike, resistances_k_per_w: ArrayLike, taus_s: ArrayLike) -> np.ndarray:
    """Step thermal impedance ``Z_th(t) = sum_i R_i (1 - exp(-t / tau_i))`` in K/W.

    Example
    -------
    >>> round(float(foster_impedance(1e9, [0.2, 0.3], [1.0, 10.0])), 6)
    0.5
    """
    t = np.asarray(time_s, dtype=float)[..., None]
    r = np.asarray(resistances_k_per_w, dtype=float)
    tau = np.asarray(taus_s, dtype=float)
    return np.sum(r * -np.expm1(-t / tau), axis=-1)


def _zoh_stage(time_s: np.ndarray, power_w: np.ndarray, r: float, tau: float, x0: float) -> np.ndarray:
    """State of one Foster stage at every sample, exact under zero-order hold.

    Dividing the recurrence ``x_{k+1} = a_k x_k + b_k`` by ``A_{k+1} = exp(-(t_{k+1} - t_s) / tau)``
    turns it into a cumulative sum; blocks spanning at most ``300 tau`` keep the scale factors
    finite, so the only Python loop is over blocks (a single one for slow stages).
    """
    n = time_s.size
    out = np.empty(n)
    out[0] = x0
    if n == 1:
        return out
    dt = np.diff(time_s)
    if np.ptp(dt) <= 1e-9 * dt[0]:  # regular sampling: a first-order IIR filter does it in C
        a = float(np.exp(-dt[0] / tau))
        out[1:] = lfilter([r * (1.0 - a), 0.0], [1.0, -a], power_w[:-1], zi=[a * x0])[0]
        return out
    drive = r * -np.expm1(-dt / tau) * power_w[:-1]  # b_k
    span = _BLOCK_EXPONENT * tau
    edges = np.searchsorted(time_s, np.arange(time_s[0], time_s[-1], span)[1:], side="right") - 1
    edges = np.unique(np.concatenate([[0], edges, [n - 1]]))
    x = x0
    for s, e in zip(edges[:-1], edges[1:]):
        if e <= s:
            continue
        # first step of the block directly, so a long gap before it does not enter the scale
        x = np.exp(-dt[s] / tau) * x + drive[s]
        out[s + 1] = x
        if e > s + 1:
            scale = np.exp((time_s[s + 2:e + 1] - time_s[s + 1]) / tau)
            out[s + 2:e + 1] = (x + np.cumsum(drive[s + 1:e] * scale)) / scale
            x = out[e]
    return out


def steady_split(resistances_k_per_w: ArrayLike, rise_k: float) -> np.ndarray:
    """Stage states of a network at steady state ``rise_k`` above ambient (split as the R_i)."""
    r = np.asarray(resistances_k_per_w, dtype=float)
    return rise_k * r / r.sum()


def simulate_foster(
    time_s: ArrayLike,
    power_w: ArrayLike,
    resistances_k_per_w: ArrayLike,
    taus_s: ArrayLike,
    ambient_c: ArrayLike = 25.0,
    initial_rise_k: float | ArrayLike = 0.0,
) -> np.ndarray:
    """Temperature (C) of a Foster network driven by a sampled power profile.

    Parameters
    ----------
    time_s
        Sample times, strictly increasing (irregular spacing allowed).
    power_w
        Dissipated power at each sample, held until the next sample (zero-order hold).
    resistances_k_per_w, taus_s
        Stage resistances and time constants.
    ambient_c
        Ambient temperature, scalar or one value per sample.
    initial_rise_k
        Initial temperature above ambient: a scalar (stages at the matching steady state) or
        one state per stage.

    Returns
    -------
    numpy.ndarray
        ``ambient_c + sum_i x_i`` at every sample.

    Example
    -------
    >>> t = np.arange(0.0, 1e4, 10.0)
    >>> T = simulate_foster(t, np.full(t.size, 10.0), [0.5, 1.0], [5.0, 500.0], 25.0)
    >>> round(float(T[-1]), 3)
    40.0
    """
    t = np.asarray(time_s, dtype=float)
    p = np.broadcast_to(np.asarray(power_w, dtype=float), t.shape)
    r = np.atleast_1d(np.asarray(resistances_k_per_w, dtype=float))
    tau = np.atleast_1d(np.asarray(taus_s, dtype=float))
    x0 = np.asarray(initial_rise_k, dtype=float)
    x0 = steady_split(r, float(x0)) if x0.ndim == 0 else x0
    rise = np.zeros(t.size)
    for ri, ti, xi in zip(r, tau, x0):
        rise += _zoh_stage(t, p, float(ri), float(ti), float(xi))
    return np.asarray(ambient_c, dtype=float) + rise


def constant_power_response(
    power_w: float, resistances_k_per_w: ArrayLike, taus_s: ArrayLike, ambient_c: float, duration_s: float
) -> dict[str, float | None]:
    """The datasheet check of §3.3.4: constant power from ambient.

    Returns
    -------
    dict
        ``steady_c`` (final temperature), ``peak_c`` (temperature after ``duration_s``; the
        response to a constant power from rest rises monotonically, so this is the transient
        peak), ``time_to_95pct_s``.
    """
    r = np.asarray(resistances_k_per_w, dtype=float)
    grid = np.geomspace(1e-3 * float(np.min(taus_s)), max(duration_s, 20 * float(np.max(taus_s))), 4000)
    z = foster_impedance(grid, r, taus_s)
    t95 = float(np.interp(0.95 * r.sum(), z, grid))
    return {
        "steady_c": float(ambient_c + power_w * r.sum()),
        "peak_c": float(ambient_c + power_w * foster_impedance(duration_s, r, taus_s)),
        "time_to_95pct_s": t95,
    }


# --------------------------------------------------------------------------------------------
# Stepping object for the trip plant
# --------------------------------------------------------------------------------------------

class ThermalNetwork:
    """A Foster network that is stepped in time, for the closed-loop plant.

    Parameters
    ----------
    resistances_k_per_w, capacitances_j_per_k
        Stage values (the stored truth of a ``[thermal.NAME]`` table).
    ambient_c
        Default ambient temperature for :meth:`step`.
    initial_c
        Starting temperature (stages at the matching steady state); ambient when ``None``.

    Example
    -------
    >>> net = ThermalNetwork([0.5], [20.0], ambient_c=25.0)
    >>> round(net.step(10.0, 1e4), 3)
    30.0
    """

    def __init__(
        self,
        resistances_k_per_w: Sequence[float],
        capacitances_j_per_k: Sequence[float],
        ambient_c: float = 25.0,
        initial_c: float | None = None,
    ) -> None:
        self.r = np.asarray(resistances_k_per_w, dtype=float)
        self.tau = self.r * np.asarray(capacitances_j_per_k, dtype=float)
        if self.r.size == 0 or self.r.size != self.tau.size or (self.r <= 0).any() or (self.tau <= 0).any():
            raise InputError("a thermal network needs matching, positive stage resistances and capacitances")
        self.ambient_c = float(ambient_c)
        self._ambient_now = self.ambient_c
        rise = 0.0 if initial_c is None else float(initial_c) - self.ambient_c
        self._step_dt_s = self._step_a = self._step_drive = None
        self.state_k = steady_split(self.r, rise)

    @property
    def state_k(self) -> np.ndarray:
        """Stage temperatures above ambient (K)."""
        return np.array(self._x) if self._x is not None else self._state

    @state_k.setter
    def state_k(self, value: ArrayLike) -> None:
        # one or two stages (the presets' networks) step as Python floats: the same operations
        # as numpy's element by element, and numpy's sum of two values is their sum
        state = np.array(value, dtype=float).reshape(-1)
        self._x = state.tolist() if state.size <= 2 else None
        self._state = state

    @classmethod
    def from_section(cls, section, ambient_c: float | None = None) -> ThermalNetwork:
        """Build from a :class:`ecobench.params.schema.Thermal` table (or its dict)."""
        data = section if isinstance(section, Mapping) else section.model_dump()
        stages = data["stages"]
        amb = data.get("ambient_c", 25.0) if ambient_c is None else ambient_c
        return cls([s["resistance_k_per_w"] for s in stages], [s["capacitance_j_per_k"] for s in stages],
                   ambient_c=amb, initial_c=data.get("initial_c"))

    @property
    def temperature_c(self) -> float:
        """Junction (input node) temperature now."""
        x = self._x
        if x is None:
            return float(self._ambient_now + np.add.reduce(self._state))   # ndarray.sum's reduction, without its wrapper
        return self._ambient_now + (x[0] if len(x) == 1 else x[0] + x[1])

    def step(self, power_w: float, dt_s: float, ambient_c: float | None = None) -> float:
        """Advance ``dt_s`` with ``power_w`` held; return the junction temperature (C) after it."""
        if dt_s < 0:
            raise InputError(f"thermal step dt_s={dt_s:g}: must be >= 0")
        if dt_s != self._step_dt_s:   # a closed loop steps with one dt: its factors once
            a = np.exp(-dt_s / self.tau)
            self._step_dt_s, self._step_a, self._step_drive = dt_s, a, self.r * (1.0 - a)
            self._step_lists = list(zip(a.tolist(), self._step_drive.tolist()))
        p = float(power_w)
        if self._x is not None:
            self._x = [a * x + d * p for (a, d), x in zip(self._step_lists, self._x)]
        else:
            self._state = self._step_a * self._state + self._step_drive * p
        if ambient_c is not None:
            self._ambient_now = float(ambient_c)
        return self.temperature_c


# --------------------------------------------------------------------------------------------
# Foster -> Cauer
# --------------------------------------------------------------------------------------------

def foster_to_cauer(resistances_k_per_w: ArrayLike, capacitances_j_per_k: ArrayLike) -> list[dict[str, float]]:
    """Equivalent Cauer ladder of a Foster network (same impedance at every frequency).

    The ladder is ``C_1`` from the input node to ambient, ``R_1`` to node 2, ``C_2`` ... ``R_n``
    to ambient; its nodes are physical temperatures (unlike Foster nodes). Computed by the
    continued-fraction expansion of ``Y(s) = 1 / Z(s)`` about ``s = infinity`` in a time scale
    normalised by the geometric mean time constant (keeps the polynomials well conditioned).

    Returns
    -------
    list of dict
        ``[{"capacitance_j_per_k": C_k, "resistance_k_per_w": R_k}, ...]`` from the input node.

    Raises
    ------
    InputError
        The expansion breaks down (a non-positive element), which only happens for nearly
        coincident time constants.
    """
    r = np.asarray(resistances_k_per_w, dtype=float)
    tau = r * np.asarray(capacitances_j_per_k, dtype=float)
    scale = float(np.exp(np.mean(np.log(tau))))
    taun = tau / scale
    # Z(s) = N(s) / D(s), coefficients highest power first, s in units of 1/scale
    den = np.array([1.0])
    for t in taun:
        den = np.polymul(den, [t, 1.0])
    num = np.zeros(1)
    for i, ri in enumerate(r):
        part = np.array([ri])
        for j, t in enumerate(taun):
            if j != i:
                part = np.polymul(part, [t, 1.0])
        num = np.polyadd(num, part)
    num = np.trim_zeros(num, "f")
    ladder = []
    for _ in range(r.size):
        c = den[0] / num[0]                       # Y = s C + Y'
        den = np.polysub(den, np.polymul([c, 0.0], num))[1:]
        rk = num[0] / den[0]                      # Z' = R + Z''
        num = np.polysub(num, rk * den)[1:] if num.size > 1 else np.zeros(0)
        if not (c > 0 and rk > 0):
            raise InputError("Foster -> Cauer expansion failed (time constants too close together)")
        ladder.append({"capacitance_j_per_k": float(c * scale), "resistance_k_per_w": float(rk)})
        if num.size == 0 or np.allclose(num, 0.0, atol=1e-14 * max(1.0, float(np.abs(den).max()))):
            break
    return ladder


def cauer_impedance_s(ladder: Sequence[Mapping[str, float]], s: ArrayLike) -> np.ndarray:
    """Complex impedance ``Z(s)`` of a Cauer ladder (for checks against the Foster form)."""
    s = np.asarray(s, dtype=complex)
    z = np.zeros_like(s)
    for stage in reversed(ladder):
        z = 1.0 / (s * stage["capacitance_j_per_k"] + 1.0 / (stage["resistance_k_per_w"] + z))
    return z


def foster_impedance_s(resistances_k_per_w: ArrayLike, taus_s: ArrayLike, s: ArrayLike) -> np.ndarray:
    """Complex impedance ``Z(s) = sum_i R_i / (1 + s tau_i)`` of a Foster network."""
    s = np.asarray(s, dtype=complex)[..., None]
    return np.sum(np.asarray(resistances_k_per_w) / (1.0 + s * np.asarray(taus_s)), axis=-1)


# --------------------------------------------------------------------------------------------
# Multi-node networks from materials and geometry (Table 3.3)
# --------------------------------------------------------------------------------------------

#: Table 3.3 as printed: specific heat "C_b [J/Kg C]" (the values are those of kJ/(kg K): lithium
#: 3.56, aluminium 0.92), "K" (conductivity, W/(m K)) and "h" (printed 0.026 for air, which is the
#: thermal conductivity of air in W/(m K)).
TABLE_3_3 = {
    "lithium": {"specific_heat_printed": 3.56, "conductivity_printed": 301.2},
    "aluminium": {"specific_heat_printed": 0.92, "conductivity_printed": 209.3},
    "air": {"specific_heat_printed": 0.001, "convection_printed": 0.026},
}

#: SI material values used by the structure functions. Lithium and aluminium: Table 3.3 read in
#: kJ/(kg K) and W/(m K). Air: 1005 J/(kg K) (textbook; the printed 0.001 is not an SI value) and
#: conductivity 0.026 W/(m K) (Table 3.3). Copper and steel (winding, stator, core; not in Table
#: 3.3): textbook values.
MATERIALS = {
    "lithium": {"specific_heat_j_per_kg_k": 3560.0, "conductivity_w_per_m_k": 301.2},
    "aluminium": {"specific_heat_j_per_kg_k": 920.0, "conductivity_w_per_m_k": 209.3},
    "air": {"specific_heat_j_per_kg_k": 1005.0, "conductivity_w_per_m_k": 0.026},
    "copper": {"specific_heat_j_per_kg_k": 385.0, "conductivity_w_per_m_k": 400.0},
    "steel": {"specific_heat_j_per_kg_k": 460.0, "conductivity_w_per_m_k": 45.0},
    "silicon": {"specific_heat_j_per_kg_k": 700.0, "conductivity_w_per_m_k": 150.0},
}


@dataclass(frozen=True)
class ThermalLink:
    """A heat path between two nodes (or a node and ``"ambient"``).

    Exactly one of: ``conductivity_w_per_m_k`` with ``length_m`` (conduction, ``R = L / (k A)``),
    ``convection_w_per_m2_k`` (``R = 1 / (h A)``), or ``resistance_k_per_w`` directly.
    """

    a: str
    b: str
    area_m2: float = 1.0
    conductivity_w_per_m_k: float | None = None
    length_m: float | None = None
    convection_w_per_m2_k: float | None = None
    resistance_k_per_w: float | None = None

    def resistance(self) -> float:
        """Thermal resistance of the link (K/W)."""
        if self.resistance_k_per_w is not None:
            r = self.resistance_k_per_w
        elif self.convection_w_per_m2_k is not None:
            r = 1.0 / (self.convection_w_per_m2_k * self.area_m2)
        elif self.conductivity_w_per_m_k is not None and self.length_m is not None:
            r = self.length_m / (self.conductivity_w_per_m_k * self.area_m2)
        else:
            raise InputError(f"thermal link {self.a}-{self.b}: give a resistance, a convection coefficient, or a conductivity and length")
        if not r > 0:
            raise InputError(f"thermal link {self.a}-{self.b}: resistance {r:g} K/W must be > 0")
        return float(r)


@dataclass
class NodeNetwork:
    """A physical network ``C dT/dt = P - G (T - T_amb)`` of named nodes.

    ``conductance`` is the symmetric conductance matrix including the links to ambient on its
    diagonal; ``inputs`` maps node name -> share of the component's dissipated power.
    """

    names: list[str]
    capacitance_j_per_k: np.ndarray
    conductance_w_per_k: np.ndarray
    inputs: dict[str, float] = field(default_factory=dict)

    def input_vector(self) -> np.ndarray:
        return np.array([self.inputs.get(n, 0.0) for n in self.names])

    def steady_rise_k(self, power_w: float, extra_w: Mapping[str, float] | None = None) -> dict[str, float]:
        """Steady temperature rise of every node for a constant power (plus e.g. solar input)."""
        q = power_w * self.input_vector() + np.array([(extra_w or {}).get(n, 0.0) for n in self.names])
        return dict(zip(self.names, np.linalg.solve(self.conductance_w_per_k, q).tolist()))

    def simulate(
        self, time_s: ArrayLike, power_w: ArrayLike, ambient_c: float = 25.0, extra_w: Mapping[str, float] | None = None
    ) -> dict[str, np.ndarray]:
        """Node temperatures (C) for a sampled power (zero-order hold), starting at ambient.

        Exact: the network is diagonalised once (``C^-1/2 G C^-1/2`` is symmetric), each mode is
        a first-order stage simulated like a Foster stage.
        """
        t = np.asarray(time_s, dtype=float)
        p = np.broadcast_to(np.asarray(power_w, dtype=float), t.shape)
        half = 1.0 / np.sqrt(self.capacitance_j_per_k)
        lam, vec = np.linalg.eigh(half[:, None] * self.conductance_w_per_k * half[None, :])
        b = vec.T @ (half * self.input_vector())
        e = vec.T @ (half * np.array([(extra_w or {}).get(n, 0.0) for n in self.names]))
        modes = np.zeros((lam.size, t.size))
        for m in range(lam.size):
            # mode m: dz/dt = -lam z + b P + e  ->  Foster stage with tau = 1/lam, gain 1/lam
            modes[m] = _zoh_stage(t, b[m] * p + e[m], 1.0 / lam[m], 1.0 / lam[m], 0.0)
        temps = ambient_c + (half[:, None] * (vec @ modes))
        return dict(zip(self.names, temps))

    def foster_of(self, node: str) -> tuple[np.ndarray, np.ndarray]:
        """Exact Foster stages (R_i, tau_i) of the impedance from the power input to ``node``.

        Modes whose contribution is below 1e-9 of the total are dropped; a non-input node can
        have negative modal resistances (its response is not a pure Foster impedance).
        """
        half = 1.0 / np.sqrt(self.capacitance_j_per_k)
        lam, vec = np.linalg.eigh(half[:, None] * self.conductance_w_per_k * half[None, :])
        k = self.names.index(node)
        gain = half[k] * vec[k] * (vec.T @ (half * self.input_vector())) / lam
        tau = 1.0 / lam
        keep = np.abs(gain) > 1e-9 * np.abs(gain).sum()
        order = np.argsort(tau[keep])
        return gain[keep][order], tau[keep][order]


def node_network(
    nodes: Mapping[str, tuple[float, str | float]],
    links: Sequence[ThermalLink],
    inputs: Mapping[str, float],
) -> NodeNetwork:
    """Build a :class:`NodeNetwork` from masses, materials and links (thesis eqs. 3.15-3.17).

    Parameters
    ----------
    nodes
        name -> (mass_kg, material name from :data:`MATERIALS` or a specific heat in J/(kg K));
        ``C = m c_p``.
    links
        Heat paths; ``"ambient"`` is the fixed-temperature source.
    inputs
        name -> share of the dissipated power entering that node (shares sum to 1).

    Example
    -------
    >>> net = node_network({"body": (1.0, "aluminium")},
    ...                    [ThermalLink("body", "ambient", area_m2=0.1, convection_w_per_m2_k=10.0)], {"body": 1.0})
    >>> round(net.steady_rise_k(10.0)["body"], 6)
    10.0
    """
    names = list(nodes)
    cap = []
    for name, (mass, material) in nodes.items():
        cp = MATERIALS[material]["specific_heat_j_per_kg_k"] if isinstance(material, str) else float(material)
        if not (mass > 0 and cp > 0):
            raise InputError(f"thermal node {name}: mass and specific heat must be > 0")
        cap.append(mass * cp)
    g = np.zeros((len(names), len(names)))
    for link in links:
        gk = 1.0 / link.resistance()
        idx = [names.index(n) if n != "ambient" else None for n in (link.a, link.b)]
        for i in idx:
            if i is not None:
                g[i, i] += gk
        if None not in idx:
            g[idx[0], idx[1]] -= gk
            g[idx[1], idx[0]] -= gk
    if not any("ambient" in (link.a, link.b) for link in links):
        raise InputError("a thermal network needs at least one link to 'ambient'")
    unknown = set(inputs) - set(names)
    if unknown:
        raise InputError(f"thermal inputs name unknown node(s): {', '.join(sorted(unknown))}")
    return NodeNetwork(names, np.array(cap), g, dict(inputs))


def battery_structure(
    cell_mass_kg: float = 15.0,
    case_mass_kg: float = 3.0,
    air_mass_kg: float = 0.05,
    cell_area_m2: float = 0.5,
    case_area_m2: float = 0.6,
    case_thickness_m: float = 0.003,
    inner_convection_w_per_m2_k: float = 5.0,
    outer_convection_w_per_m2_k: float = 10.0,
) -> NodeNetwork:
    """Battery pack network of Figure 3.11: cells, inner air, aluminium case, ambient.

    The cells touch the case over 82 % of their surface and the locked air over 15 % (§3.3.1);
    the remaining 3 % is ignored as in the thesis. Masses and areas default to assumed values
    for a 45 Ah 72 V pack of LIR18650 cells (about 15 kg of cells; the thesis gives no geometry).
    """
    contact = 0.82 * cell_area_m2
    return node_network(
        {"cells": (cell_mass_kg, "lithium"), "inner_air": (air_mass_kg, "air"), "case": (case_mass_kg, "aluminium")},
        [
            ThermalLink("cells", "case", area_m2=contact, conductivity_w_per_m_k=MATERIALS["aluminium"]["conductivity_w_per_m_k"], length_m=case_thickness_m),
            ThermalLink("cells", "inner_air", area_m2=0.15 * cell_area_m2, convection_w_per_m2_k=inner_convection_w_per_m2_k),
            ThermalLink("inner_air", "case", area_m2=0.15 * cell_area_m2, convection_w_per_m2_k=inner_convection_w_per_m2_k),
            ThermalLink("case", "ambient", area_m2=case_area_m2, convection_w_per_m2_k=outer_convection_w_per_m2_k),
        ],
        {"cells": 1.0},
    )


def inverter_structure(
    die_mass_kg: float = 0.012,
    heatsink_mass_kg: float = 0.4,
    case_mass_kg: float = 0.6,
    air_mass_kg: float = 0.001,
    junction_heatsink_k_per_w: float = 0.4,
    heatsink_area_m2: float = 0.05,
    case_area_m2: float = 0.08,
    inner_convection_w_per_m2_k: float = 8.0,
    outer_convection_w_per_m2_k: float = 15.0,
) -> NodeNetwork:
    """Inverter network of Figure 3.12: MOSFET drain, heatsink, inner air, aluminium case, ambient.

    Six STP75NF75 dies (about 2 g of copper tab and silicon each) on an aluminium heatsink bolted
    to the case of a Sabvoton 72200 controller; geometry assumed (not published). The
    junction-to-heatsink resistance defaults to the datasheet-order 0.4 K/W of the six devices in
    parallel plus pad.
    """
    return node_network(
        {"drain": (die_mass_kg, "copper"), "heatsink": (heatsink_mass_kg, "aluminium"),
         "inner_air": (air_mass_kg, "air"), "case": (case_mass_kg, "aluminium")},
        [
            ThermalLink("drain", "heatsink", resistance_k_per_w=junction_heatsink_k_per_w),
            ThermalLink("heatsink", "case", area_m2=heatsink_area_m2, conductivity_w_per_m_k=MATERIALS["aluminium"]["conductivity_w_per_m_k"], length_m=0.005),
            ThermalLink("heatsink", "inner_air", area_m2=heatsink_area_m2, convection_w_per_m2_k=inner_convection_w_per_m2_k),
            ThermalLink("inner_air", "case", area_m2=case_area_m2, convection_w_per_m2_k=inner_convection_w_per_m2_k),
            ThermalLink("case", "ambient", area_m2=case_area_m2, convection_w_per_m2_k=outer_convection_w_per_m2_k),
        ],
        {"drain": 1.0},
    )


def motor_structure(
    winding_mass_kg: float = 1.5,
    stator_mass_kg: float = 3.0,
    air_mass_kg: float = 0.002,
    core_mass_kg: float = 2.0,
    case_mass_kg: float = 2.5,
    winding_stator_k_per_w: float = 0.15,
    gap_area_m2: float = 0.08,
    gap_convection_w_per_m2_k: float = 40.0,
    case_area_m2: float = 0.25,
    outer_convection_w_per_m2_k: float = 20.0,
) -> NodeNetwork:
    """Hub-motor network of Figure 3.13: winding, stator, air gap, core (rotor), case, ambient.

    The Joule losses enter the winding (§3.3.3). Geometry assumed for a 3-4 kW outer-rotor hub
    motor (not published).
    """
    return node_network(
        {"winding": (winding_mass_kg, "copper"), "stator": (stator_mass_kg, "steel"), "air_gap": (air_mass_kg, "air"),
         "core": (core_mass_kg, "steel"), "case": (case_mass_kg, "aluminium")},
        [
            ThermalLink("winding", "stator", resistance_k_per_w=winding_stator_k_per_w),
            ThermalLink("stator", "air_gap", area_m2=gap_area_m2, convection_w_per_m2_k=gap_convection_w_per_m2_k),
            ThermalLink("air_gap", "core", area_m2=gap_area_m2, convection_w_per_m2_k=gap_convection_w_per_m2_k),
            ThermalLink("core", "case", area_m2=case_area_m2, conductivity_w_per_m_k=MATERIALS["aluminium"]["conductivity_w_per_m_k"], length_m=0.01),
            ThermalLink("case", "ambient", area_m2=case_area_m2, convection_w_per_m2_k=outer_convection_w_per_m2_k),
        ],
        {"winding": 1.0},
    )


def cauer_network(ladder: Sequence[Mapping[str, float]]) -> NodeNetwork:
    """The Cauer ladder as a :class:`NodeNetwork` (nodes ``node1`` = input .. ``nodeN``).

    Simulating it gives the ladder's node temperatures; ``node1`` matches the Foster network the
    ladder came from.
    """
    names = [f"node{k}" for k in range(1, len(ladder) + 1)]
    links = [ThermalLink(a, b, resistance_k_per_w=stage["resistance_k_per_w"])
             for a, b, stage in zip(names, [*names[1:], "ambient"], ladder)]
    return node_network({n: (1.0, stage["capacitance_j_per_k"]) for n, stage in zip(names, ladder)}, links, {"node1": 1.0})


STRUCTURES = {"battery": battery_structure, "inverter": inverter_structure, "motor": motor_structure}
