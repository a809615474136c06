"""The NMPC's own model of the vehicle, written in CasADi (docs/method.md §1–§3, thesis eq. 4.10/4.24).

State x = [d, v, e] (distance m, speed m/s, battery energy drawn Ws), input T (wheel torque, Nm).
The controller predicts with a simplified loss chain: the motor paraboloid of docs/method.md §3 and nothing
else (the plant adds inverter and battery losses; the energy loop corrects for the gap). With
``[controller] nmpc_pack_losses`` the shipped form also charges the pack's resistive losses,
``r0 (P / V_nom)^2`` on the battery-side power ``P`` at the pack's nominal voltage (docs/method.md §8
"Where xi rises with beta2").

Two forms share this module:

``"reference"``
    the reference problem of benchmarks/bench_nmpc.py, exactly: ``eta = max(B0 - B1 (n - n_c)^2 - B2 (|T| - T_c)^2,
    floor)``, ``P_batt = P_mech / eta`` when ``P_mech >= 0`` and ``P_mech * eta`` otherwise, flat road.
``"shipped"``
    the same physics with the two kinks smoothed (``|T| ~ sqrt(T^2 + (5 Nm)^2)``, the motoring /
    generating switch blended by ``tanh(P / 100 W)``, exact beyond a few hundred watts) so that
    Newton steps see continuous curvature, and the route grade and wind of docs/method.md §1.

Rolling resistance opposes motion through ``tanh(v / 0.1 m/s)``, so a bike at rest with no torque
stays at rest instead of being pushed backwards by a force that only exists while rolling.
Integration over one sample is a single RK4 step (the torque is held over the sample), accurate to
well under 1 % in speed and energy against the 0.1 s plant for the WLTC accelerations.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ecobench.errors import InputError
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.models.torque_limit import smooth_torque_limit_nm
from ecobench.params.schema import ParameterSet

FORMS = ("shipped", "reference")
ROLL_SIGN_SPEED_MPS = 0.1  # width of the tanh that turns rolling resistance on as the wheel turns
ABS_SMOOTH_NM = 5.0  # shipped form: |T| ~ sqrt(T^2 + eps^2); 0.6 Nm off at 20 Nm
SWITCH_SMOOTH_W = 100.0  # width of the motoring/generating blend in the shipped form


@dataclass(frozen=True)
class VehicleNumbers:
    """The numbers the prediction model needs, read once from a parameter set (SI)."""

    mass_kg: float
    frontal_area_m2: float
    drag_coefficient: float
    air_density_kg_m3: float
    wheel_radius_m: float
    rolling_mu0: float
    rolling_mu1_s2_per_m2: float
    gravity_mps2: float
    wind_speed_mps: float
    wind_angle_rad: float
    torque_min_nm: float
    torque_max_nm: float
    speed_min_mps: float
    speed_max_mps: float


def vehicle_numbers(params: ParameterSet) -> VehicleNumbers:
    """Collect the vehicle numbers, the torque bounds narrowed by ``[torque_limit]`` when present."""
    params.require("vehicle", "efficiency")
    veh = params.vehicle
    t_max = veh.torque_max_nm
    v_max = veh.speed_max_mps
    if params.torque_limit is not None:
        t_max = min(t_max, params.torque_limit.torque_max_nm)
        v_max = min(v_max, params.torque_limit.speed_max_mps)
    return VehicleNumbers(
        veh.mass_kg, veh.frontal_area_m2, veh.drag_coefficient, veh.air_density_kg_m3,
        veh.wheel_radius_m, veh.rolling_mu0, veh.rolling_mu1_s2_per_m2, veh.gravity_mps2,
        veh.wind_speed_mps, veh.wind_angle_rad, veh.torque_min_nm, t_max, veh.speed_min_mps, v_max,
    )


class PredictionModel:
    """CasADi expressions of the longitudinal model and the motor paraboloid.

    Parameters
    ----------
    params
        Parameter set with ``[vehicle]`` and ``[efficiency]`` (``[torque_limit]`` optional).
    form
        ``"shipped"`` or ``"reference"`` (see the module docstring).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> model = PredictionModel(load_preset("forest-litio"), form="reference")
    >>> round(float(model.efficiency_pct(9.58, 73.2)), 1)
    95.8
    """

    def __init__(self, params: ParameterSet, form: str = "shipped") -> None:
        if form not in FORMS:
            raise InputError(f"unknown NMPC form '{form}'; expected one of: {', '.join(FORMS)}")
        self.form = form
        self.veh = vehicle_numbers(params)
        self.eff = params.efficiency
        self.torque_limit = params.torque_limit if form == "shipped" else None
        b = params.battery
        charged = form == "shipped" and params.controller is not None and params.controller.nmpc_pack_losses
        #: the pack's resistive loss per W^2 of battery-side power (0: not charged)
        self.pack_loss_per_w2 = float(b.r0_ohm / b.voltage_nominal_v**2) if charged and b is not None else 0.0

    # --- motor -------------------------------------------------------------------------------
    def _abs_torque(self, torque_nm):
        if self.form == "reference":
            return ca.fabs(torque_nm)
        return ca.sqrt(torque_nm * torque_nm + ABS_SMOOTH_NM**2)

    def efficiency_pct(self, speed_mps, torque_nm):
        """Paraboloid efficiency (percent) at wheel speed and torque, floored at ``floor_pct``."""
        e = self.eff
        speed_rpm = speed_mps / self.veh.wheel_radius_m / RAD_S_PER_RPM
        dn = speed_rpm - e.speed_center_rpm
        dt = self._abs_torque(torque_nm) - e.torque_center_nm
        eta = e.b0_pct - e.b1_per_rpm2 * dn * dn - e.b2_per_nm2 * dt * dt
        return ca.fmax(eta, e.floor_pct)

    def motoring_efficiency_pct(self, speed_mps, torque_nm):
        """Efficiency (percent) for a torque known to be >= 0 (no ``|T|`` needed)."""
        e = self.eff
        speed_rpm = speed_mps / self.veh.wheel_radius_m / RAD_S_PER_RPM
        dn = speed_rpm - e.speed_center_rpm
        dt = torque_nm - e.torque_center_nm
        return ca.fmax(e.b0_pct - e.b1_per_rpm2 * dn * dn - e.b2_per_nm2 * dt * dt, e.floor_pct)

    def mechanical_power_w(self, speed_mps, torque_nm):
        return torque_nm * speed_mps / self.veh.wheel_radius_m

    def battery_power_w(self, speed_mps, torque_nm):
        """Battery-side power: ``P/eta`` motoring, ``P*eta`` generating (docs/method.md §2)."""
        p = self.mechanical_power_w(speed_mps, torque_nm)
        eta = self.efficiency_pct(speed_mps, torque_nm) / 100.0
        if self.form == "reference":
            return ca.if_else(p >= 0, p / eta, p * eta)
        motoring = 0.5 * (1.0 + ca.tanh(p / SWITCH_SMOOTH_W))
        q = p * (motoring / eta + (1.0 - motoring) * eta)
        if self.pack_loss_per_w2 > 0.0:   # drawn: the terminals' power and the cells' I^2 R
            q = q + self.pack_loss_per_w2 * q * q
        return q

    def torque_limit_nm(self, speed_mps):
        """Smooth torque-speed envelope (``[torque_limit]``), or ``None`` when there is none."""
        if self.torque_limit is None or not self.torque_limit.lines:
            return None
        return smooth_torque_limit_nm(speed_mps, self.torque_limit, xp=ca)

    # --- vehicle -----------------------------------------------------------------------------
    def acceleration_mps2(self, speed_mps, torque_nm, grade_pct=0.0):
        """dv/dt from wheel torque against aero, rolling and grade forces (docs/method.md §1)."""
        veh = self.veh
        theta = ca.atan(grade_pct / 100.0)
        v_rel = speed_mps + veh.wind_speed_mps * np.cos(veh.wind_angle_rad)
        f_aero = 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * v_rel * ca.fabs(v_rel)
        mg = veh.mass_kg * veh.gravity_mps2
        f_roll = (veh.rolling_mu0 + veh.rolling_mu1_s2_per_m2 * speed_mps**2) * mg * ca.cos(theta)
        f_roll = f_roll * ca.tanh(speed_mps / ROLL_SIGN_SPEED_MPS)
        f_grade = mg * ca.sin(theta)
        return (torque_nm / veh.wheel_radius_m - f_aero - f_roll - f_grade) / veh.mass_kg

    def rates(self, speed_mps, torque_nm, grade_pct=0.0):
        """Continuous-time [dd/dt, dv/dt, de/dt]."""
        return (
            speed_mps,
            self.acceleration_mps2(speed_mps, torque_nm, grade_pct),
            self.battery_power_w(speed_mps, torque_nm),
        )

    def step(self, distance_m, speed_mps, energy_ws, torque_nm, grade_pct, dt_s: float):
        """One RK4 step of length ``dt_s`` with the torque held (CasADi expressions in and out)."""
        k1 = self.rates(speed_mps, torque_nm, grade_pct)
        v2 = speed_mps + 0.5 * dt_s * k1[1]
        k2 = self.rates(v2, torque_nm, grade_pct)
        v3 = speed_mps + 0.5 * dt_s * k2[1]
        k3 = self.rates(v3, torque_nm, grade_pct)
        v4 = speed_mps + dt_s * k3[1]
        k4 = self.rates(v4, torque_nm, grade_pct)
        out = []
        for x, i in ((distance_m, 0), (speed_mps, 1), (energy_ws, 2)):
            out.append(x + dt_s / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]))
        return tuple(out)

    def step_function(self, dt_s: float) -> ca.Function:
        """``F(x[3], T, grade_pct) -> x_next[3]`` as a CasADi Function (used by plants and tests)."""
        x = ca.SX.sym("x", 3)
        t = ca.SX.sym("T")
        g = ca.SX.sym("grade_pct")
        nxt = self.step(x[0], x[1], x[2], t, g, dt_s)
        return ca.Function("step", [x, t, g], [ca.vertcat(*nxt)], ["x", "T", "grade_pct"], ["x_next"])
