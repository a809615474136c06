"""Powertrain loss chain: motor, inverter, battery (docs/method.md §2, thesis §3.2).

Battery-side power = mechanical power + motor losses + inverter losses + battery losses.

* **Motor** (paraboloid efficiency, docs/method.md §3): motoring ``P_elec = P_mech / eta``; generating
  (``P_mech < 0``) ``P_elec = P_mech * eta``. The thesis's eq. 4.10 divides by eta in both cases,
  which credits regeneration with more energy than the wheel delivered; it is not copied.
* **Inverter** (six MOSFETs, thesis eqs. 3.9-3.10): with the current ``I`` taken from the inverter
  output power and the battery voltage (the thesis ignores the voltage variation inside a step),
  forward current: conduction ``R_ds_on(T) I^2`` per conducting device plus switching
  ``(W_on + W_off) f_sw / 3`` per device; reverse current (regeneration): diode conduction
  ``U_D0 |I| + R_D I^2`` per conducting device plus switching ``W_on f_sw / 3``. Two devices
  conduct at a time (120-degree block commutation of a three-phase bridge).
* **Battery** (Thevenin, one RC pair, eqs. 3.11-3.14): ``U_L = OCV(SoC) - U1 - R0 i``;
  ``C1 dU1/dt + U1/R1 = i``; ``dSoC/dt = -i / (3600 Q)``. The current for a terminal power ``P``
  solves ``R0 i^2 - (OCV - U1) i + P = 0`` (the smaller root); a power above the pack's maximum
  ``(OCV - U1)^2 / (4 R0)`` is clipped to it. Chemical power ``OCV i`` = terminal power + losses
  ``R0 i^2 + U1 i`` (the R1-C1 branch: Joule loss in R1 plus the small energy held in C1).

**Constant-efficiency mode** (thesis Table 3.5, fourth column): each component passes its output
power at a fixed efficiency, ``P_in = P_out / eta`` when the power flows to the wheel and
``P_out * eta`` when it flows back (:func:`constant_efficiency_input_w`); no map, no temperature.

All functions take and return Python floats (the plant's hot path runs them ten times per control
step); OCV and temperature tables are evaluated by :func:`interp_scalar`.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

#: devices conducting at any time in a three-phase bridge with block commutation
CONDUCTING_DEVICES = 2


def interp_scalar(x: float, xp: Sequence[float], fp: Sequence[float]) -> float:
    """Linear interpolation of one value, holding the end values outside ``[xp[0], xp[-1]]``.

    Example
    -------
    >>> interp_scalar(0.25, [0.0, 0.5, 1.0], [3.0, 3.7, 4.2])
    3.35
    """
    if x <= xp[0]:
        return float(fp[0])
    if x >= xp[-1]:
        return float(fp[-1])
    j = bisect_right(xp, x)
    x0, x1 = xp[j - 1], xp[j]
    return fp[j - 1] + (fp[j] - fp[j - 1]) * (x - x0) / (x1 - x0)


# ------------------------------------------------------------------------------------------------
# Motor
# ------------------------------------------------------------------------------------------------

def motor_efficiency(speed_rpm: float, torque_nm: float, eff) -> float:
    """Motor efficiency as a fraction from the ``[efficiency]`` paraboloid, |T| for braking,
    clipped to ``[floor_pct, b0_pct]`` (same as :func:`ecobench.models.efficiency.efficiency_pct`).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> round(motor_efficiency(157.65, -73.2, load_preset("forest-litio").efficiency), 4)
    0.9579
    """
    dn = speed_rpm - eff.speed_center_rpm
    dt = abs(torque_nm) - eff.torque_center_nm
    eta = eff.b0_pct - eff.b1_per_rpm2 * dn * dn - eff.b2_per_nm2 * dt * dt
    eta = min(max(eta, eff.floor_pct), eff.b0_pct)
    return eta / 100.0


def motor_electrical_power_w(mech_power_w: float, efficiency: float) -> float:
    """Electrical power at the motor terminals: ``P/eta`` motoring, ``P*eta`` generating.

    Example
    -------
    >>> motor_electrical_power_w(900.0, 0.9), motor_electrical_power_w(-900.0, 0.9)
    (1000.0, -810.0)
    """
    if mech_power_w >= 0.0:
        return mech_power_w / efficiency
    return mech_power_w * efficiency


# ------------------------------------------------------------------------------------------------
# Inverter
# ------------------------------------------------------------------------------------------------

def inverter_loss_w(current_a: float, rds_on_ohm: float, inv) -> float:
    """Inverter losses (W) for a DC-link current (A): positive motoring, negative regenerating.

    Parameters
    ----------
    current_a
        Current through the bridge; zero means the bridge is idle (no switching losses).
    rds_on_ohm
        MOSFET on-resistance at the device temperature (Table 3.4 lookup, see
        :func:`ecobench.models.lookup.rds_on_ohm`).
    inv
        The ``[inverter]`` table (devices, switching energies, frequency, diode data).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> inv = load_preset("forest-litio").inverter
    >>> round(inverter_loss_w(40.0, 0.010, inv), 3)
    43.2
    """
    if current_a == 0.0:
        return 0.0
    if current_a > 0.0:
        conduction = CONDUCTING_DEVICES * rds_on_ohm * current_a * current_a
        switching = inv.devices * (inv.switching_energy_on_j + inv.switching_energy_off_j) * inv.switching_frequency_hz / 3.0
        return conduction + switching
    i = -current_a
    diode = CONDUCTING_DEVICES * (inv.diode_voltage_v * i + inv.diode_resistance_ohm * i * i)
    switching = inv.devices * inv.switching_energy_on_j * inv.switching_frequency_hz / 3.0
    return diode + switching


# ------------------------------------------------------------------------------------------------
# Battery
# ------------------------------------------------------------------------------------------------

def ocv_v(soc: float, battery) -> float:
    """Open-circuit pack voltage (V) at a state of charge (``ocv_table``, ends held)."""
    table = battery.ocv_table
    return interp_scalar(soc, table.soc, table.volts)


def battery_current_a(power_w: float, open_v: float, r0_ohm: float) -> tuple[float, bool]:
    """Pack current (A) delivering terminal power ``power_w`` through ``R0`` from ``open_v``.

    ``open_v`` is ``OCV - U1``. Returns ``(current, limited)``; ``limited`` is True when the power
    was above the most the pack can deliver, ``open_v^2 / (4 R0)``, and was clipped to it.

    Example
    -------
    >>> i, limited = battery_current_a(720.0, 72.0, 0.35)
    >>> round(i, 4), limited
    (10.54, False)
    """
    if r0_ohm <= 0.0:
        return power_w / open_v, False
    disc = open_v * open_v - 4.0 * r0_ohm * power_w
    if disc < 0.0:
        return open_v / (2.0 * r0_ohm), True
    # smaller root, written to stay accurate for small powers: 2P / (U + sqrt(disc))
    return 2.0 * power_w / (open_v + math.sqrt(disc)), False


def rc_update_v(u1_v: float, current_a: float, r1_ohm: float, decay: float) -> float:
    """RC-pair voltage after one step with the current held: exact ZOH, ``decay = exp(-dt/(R1 C1))``."""
    return u1_v * decay + r1_ohm * current_a * (1.0 - decay)


def ocv_energy_ws(soc_high: float, soc_low: float, battery, capacity_ah: float) -> float:
    """Chemical energy (Ws) between two states of charge: ``3600 Q * integral OCV dSoC``.

    The OCV table is piecewise linear, so the integral is exact (trapezoids between knots).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> b = load_preset("forest-litio").battery
    >>> round(ocv_energy_ws(1.0, 0.0, b, 45.0) / 3.6e6, 3)  # kWh
    3.349
    """
    if soc_high <= soc_low:
        return 0.0
    xs = [soc_low] + [s for s in battery.ocv_table.soc if soc_low < s < soc_high] + [soc_high]
    total = 0.0
    for a, b in zip(xs, xs[1:]):
        total += 0.5 * (ocv_v(a, battery) + ocv_v(b, battery)) * (b - a)
    return total * capacity_ah * 3600.0


# ------------------------------------------------------------------------------------------------
# Constant-efficiency mode
# ------------------------------------------------------------------------------------------------

def constant_efficiency_input_w(output_w: float, efficiency: float) -> float:
    """Input power of a component with a fixed efficiency: ``P/eta`` forward, ``P*eta`` in reverse.

    Example
    -------
    >>> constant_efficiency_input_w(900.0, 0.9), constant_efficiency_input_w(-900.0, 0.9)
    (1000.0, -810.0)
    """
    return output_w / efficiency if output_w >= 0.0 else output_w * efficiency
