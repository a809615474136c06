"""The simulated vehicle: longitudinal dynamics with the full loss chain (docs/method.md §1-§2).

:class:`Plant` is the stepping object of the closed loop: ``make_step(torque_cmd_nm, dt_s)``
holds the commanded wheel torque for one control step and integrates it in substeps of
``substep_s`` (0.1 s by default, ten per 1 s control step). Each substep:

1. clips the torque to ``[torque_min_nm, min(torque_max_nm, T_limit(v))]`` (``[torque_limit]``
   when the parameter set has it) and stops traction at ``speed_max_mps``;
2. integrates speed (explicit Euler, speed kept >= 0) and distance (trapezoid) on the grade of
   the route at the current distance (repeated when shorter than the trip) or a fixed grade;
3. runs the loss chain of :mod:`ecobench.models.powertrain`: wheel work, motor electrical power
   (``/eta`` motoring, ``*eta`` generating), inverter losses at the current from the previous
   substep's terminal voltage, battery current from the Thevenin model, SoC and RC update.
   When the pack cannot deliver the power (``OCV^2/(4 R0)``) or the current exceeds
   ``current_max_a``, the torque is scaled down until it can, and the time is counted.

Energy bookkeeping is exact per substep, so ``energy_drawn_ws`` (chemical energy, ``OCV i dt``)
equals traction + motor + inverter + battery losses to rounding.

Temperatures: with a ``[thermal.battery]`` / ``[thermal.inverter]`` network the losses of the
control step heat it (:class:`ecobench.models.thermal.ThermalNetwork`, stepped once per control
step: the networks' time constants are many seconds) and the temperature-dependent parameters
(battery R0/R1 factor, MOSFET R_ds_on from Table 3.4) are re-read once per control step. Without a
network the section's ``temperature_c`` (or ``ambient_c``) holds. The capacity factor is taken at
the starting temperature and fixes the usable energy of the trip, unless ``[battery]
capacity_follows_temperature``: then it scales the charge one unit of SoC stands for
(``dSoC = -i dt / (3600 Q f(T))``), a cold pack that warms getting back the charge the cold hid
(docs/method.md §5), and ``remaining_energy_ws`` is at the present temperature.

The substep loop runs as compiled C (:mod:`ecobench.sim.plant_compiled`) where a C compiler is
found, else as scalar Python (``math``, no numpy allocation per substep); both give the same bits.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

from ecobench.errors import InputError
from ecobench.models import lookup
from ecobench.models import powertrain as pt
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.models.vehicle import grade_sin_cos
from ecobench.params.schema import ParameterSet

#: tables and keys the plant cannot run without, for the error message
REQUIRED = {"vehicle": (), "battery": ("ocv_table",), "efficiency": (), "inverter": ()}


@dataclass(slots=True)
class PlantState:
    """The plant after a step (SI units; energies in Ws)."""

    time_s: float
    distance_m: float
    speed_mps: float
    soc: float
    energy_drawn_ws: float
    energy_by_component_ws: dict = field(default_factory=dict)
    temperatures_c: dict = field(default_factory=dict)
    battery_power_w: float = 0.0
    torque_nm: float = 0.0
    grade_pct: float = 0.0
    depleted: bool = False
    depletion_distance_m: float | None = None
    depletion_time_s: float | None = None


def check_plant_params(params: ParameterSet) -> None:
    """Refuse a parameter set that lacks what the plant needs, naming the tables and keys.

    Raises
    ------
    InputError
        ``parameter set lacks what the trip plant needs: [battery].ocv_table, [inverter]``.
    """
    missing = []
    for section, keys in REQUIRED.items():
        table = getattr(params, section, None)
        if table is None:
            missing.append(f"[{section}]")
            continue
        missing += [f"[{section}].{k}" for k in keys if getattr(table, k, None) is None]
    if missing:
        raise InputError("parameter set lacks what the trip plant needs: " + ", ".join(missing)
                         + " (start from a preset: see `ecobench params preset` and its list)")


class _Temperature:
    """A component temperature: a thermal network when the parameter set has one, else constant."""

    def __init__(self, params: ParameterSet, name: str, constant_c: float, ambient_c: float | None) -> None:
        section = params.thermal.get(name)
        self.network = None
        if section is not None:
            from ecobench.models.thermal import ThermalNetwork

            self.network = ThermalNetwork.from_section(section, ambient_c=ambient_c)
            self.value_c = self.network.temperature_c
        else:
            self.value_c = float(constant_c if ambient_c is None else ambient_c)

    def step(self, power_w: float, dt_s: float) -> float:
        if self.network is not None and dt_s > 0:
            self.value_c = self.network.step(power_w, dt_s)
        return self.value_c


class Plant:
    """Vehicle + powertrain stepping object (see the module docstring).

    Parameters
    ----------
    params
        Parameter set with ``[vehicle]``, ``[battery]`` (with ``ocv_table``), ``[efficiency]``,
        ``[inverter]``; ``[torque_limit]`` and ``[thermal.battery]``/``[thermal.inverter]`` optional.
    initial_soc
        State of charge at the start, in (0, 1].
    route
        Grade over distance (:class:`ecobench.data.cycles.Route`), repeated when the trip is longer.
    grade_pct
        Constant grade when no route is given.
    substep_s
        Integration step inside a control step.
    ambient_c
        Ambient temperature; overrides the sections' ``temperature_c`` and the networks' ambient.
    compiled
        Run the substep loop compiled (:mod:`ecobench.sim.plant_compiled`; the same results, ~4x
        faster). ``None`` (default): when a C compiler is found, ``ECOBENCH_NMPC_COMPILE`` is not
        ``0`` and there is no route (a route's grade is looked up per substep in Python).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> plant = Plant(load_preset("forest-litio"), initial_soc=0.5)
    >>> s = plant.make_step(60.0, 1.0)
    >>> round(s.speed_mps, 3), s.energy_drawn_ws > 0
    (0.611, True)
    """

    def __init__(self, params: ParameterSet, *, initial_soc: float, route=None, grade_pct: float = 0.0,
                 substep_s: float = 0.1, ambient_c: float | None = None, compiled: bool | None = None) -> None:
        check_plant_params(params)
        if not 0.0 < initial_soc <= 1.0:
            raise InputError(f"initial SoC {initial_soc:g}: must be in (0, 1]")
        if substep_s <= 0:
            raise InputError(f"substep_s {substep_s:g}: must be > 0")
        self.params = params
        self.vehicle, self.battery, self.eff, self.inv = params.vehicle, params.battery, params.efficiency, params.inverter
        self.substep_s = float(substep_s)
        self._init_road(route, grade_pct)
        self._init_limits(params)
        self._init_constants()
        self._t_batt = _Temperature(params, "battery", self.battery.temperature_c, ambient_c)
        self._t_inv = _Temperature(params, "inverter", self.inv.temperature_c, ambient_c)
        self.capacity_ah = self.battery.capacity_ah * lookup.battery_capacity_factor(self.battery, self._t_batt.value_c)
        self.soc_min = float(self.battery.soc_min)
        if initial_soc <= self.soc_min:
            raise InputError(f"initial SoC {initial_soc:g} is not above the battery's soc_min {self.soc_min:g}")
        self.usable_energy_ws = pt.ocv_energy_ws(initial_soc, self.soc_min, self.battery, self.capacity_ah)
        self._u1 = 0.0
        self._u_term = pt.ocv_v(initial_soc, self.battery)
        self._e = {"traction": 0.0, "motor": 0.0, "inverter": 0.0, "battery": 0.0}
        self.regen_wheel_ws = 0.0       # mechanical energy the wheel gave back (braking)
        self.regen_battery_ws = 0.0     # chemical energy returned to the pack
        self.limited_s = 0.0            # time the pack's power/current limit reduced the torque
        #: Table 3.4 lookup -> (the temperature furthest beyond its range and margin the trip
        #: reached, the range's ends, the margin); the table's end value was held there
        self.beyond_tables: dict[str, tuple[float, float, float, float]] = {}
        self.state = PlantState(0.0, 0.0, 0.0, float(initial_soc), 0.0, dict(self._e), self._temps(), 0.0, 0.0,
                                self._grade(0.0))
        self._temps_used: tuple[float, float] | None = None
        self._lookup_tables: tuple | None = None
        self._fast = None                # the compiled substep loop (plant_compiled), set up at the first step
        self._fast_state = None          # the state its last step produced (its inputs are then current)
        # a subclass with its own loss chain (the constant-efficiency plant) steps through its methods
        self._written_out = all(getattr(type(self), name) is getattr(Plant, name)
                                for name in ("_chain", "_limited_chain", "_refresh_temperature_params"))
        self._fast_wanted = self._written_out and route is None and (compiled is None or bool(compiled))
        self._refresh_temperature_params()

    # -- set-up ------------------------------------------------------------------------------
    def _init_road(self, route, grade_pct: float) -> None:
        self.route = route
        self.grade_pct = float(grade_pct)
        if route is not None:
            self._route_d = [float(x) for x in route.distance_m]
            self._route_g = [float(x) for x in route.grade_pct]
            self._route_len = self._route_d[-1] - self._route_d[0]

    def _init_limits(self, params: ParameterSet) -> None:
        vh = self.vehicle
        self.torque_min_nm = float(vh.torque_min_nm)
        self.torque_max_nm = float(vh.torque_max_nm)
        self.speed_max_mps = float(vh.speed_max_mps)
        self._lines = None
        tl = params.torque_limit
        if tl is not None:
            self.torque_max_nm = min(self.torque_max_nm, float(tl.torque_max_nm))
            self.speed_max_mps = min(self.speed_max_mps, float(tl.speed_max_mps))
            self._lines = [(ln.slope_nm_per_mps, ln.intercept_nm) for ln in tl.lines] or None
        self.current_max_a = self.battery.current_max_a or math.inf

    def _refresh_temperature_params(self) -> None:
        """Re-read the Table 3.4 lookups when a temperature moved by more than 0.01 C."""
        temps = (self._t_batt.value_c, self._t_inv.value_c)
        used = self._temps_used
        if used is not None and abs(temps[0] - used[0]) < 0.01 and abs(temps[1] - used[1]) < 0.01:
            return
        self._temps_used = temps
        b = self.battery
        tables = self._lookup_tables
        if tables is None:   # the tables read once into lists (lookup.ScalarTable: np.interp's numbers)
            def reader(table, name, constant):
                return (lambda t: float(constant)) if table is None else self._held_reader(lookup.ScalarTable(table, name))
            tables = self._lookup_tables = (
                reader(b.resistance_factor_table, "battery.resistance_factor_table", 1.0),
                reader(self.inv.rds_on_table, "inverter.rds_on_table", self.inv.rds_on_ohm),
                reader(b.capacity_factor_table, "battery.capacity_factor_table", 1.0))
        rf = tables[0](temps[0])
        self._r0 = b.r0_ohm * rf
        self._r1 = b.r1_ohm * rf
        tau = self._r1 * b.c1_f
        self._decay = math.exp(-self.substep_s / tau) if tau > 0 else 0.0
        self._rds = tables[1](temps[1])
        if b.capacity_follows_temperature:
            self.capacity_ah = b.capacity_ah * tables[2](temps[0])
        if self._fast is not None:
            self._fast_temperature_constants()

    def _held_reader(self, table):
        """``table`` read at a temperature the trip itself reached: beyond the table's range and
        margin (a pack heated past its characterised range) its end value is held, as np.interp
        holds it within the margin, and the hottest such temperature is kept for the trip's note
        (:attr:`beyond_tables`); a NaN is still refused."""
        def read(t: float) -> float:
            if table.low <= t <= table.high:
                return lookup.interp_like_numpy(float(t), table.xs, table.ys)   # ScalarTable's own read
            if t != t:
                return table(t)   # raises
            peak = self.beyond_tables.get(table.label)
            if peak is None or abs(t - 0.5 * (table.low + table.high)) > abs(peak[0] - 0.5 * (table.low + table.high)):
                self.beyond_tables[table.label] = (float(t), float(table.xs[0]), float(table.xs[-1]), float(table.margin))
            return table(min(max(t, table.low), table.high))
        return read

    def _temps(self) -> dict:
        return {"battery": self._t_batt.value_c, "inverter": self._t_inv.value_c}

    # -- pieces of a substep -----------------------------------------------------------------
    def _grade(self, distance_m: float) -> float:
        if self.route is None:
            return self.grade_pct
        d0 = self._route_d[0]
        d = d0 + (distance_m - d0) % self._route_len if self._route_len > 0 else d0
        return pt.interp_scalar(d, self._route_d, self._route_g)

    def torque_max_at(self, speed_mps: float) -> float:
        """Largest motoring torque (Nm) at a speed: vehicle bound and the ``[torque_limit]`` envelope."""
        if self._lines is None:
            return self.torque_max_nm
        upper = max(m * speed_mps + b for m, b in self._lines)
        return min(self.torque_max_nm, max(0.0, upper))

    def _init_constants(self) -> None:
        """Numbers the substep uses, read once from the tables (the hot path is plain floats)."""
        vh, eff = self.vehicle, self.eff
        self._k_aero = 0.5 * vh.air_density_kg_m3 * vh.drag_coefficient * vh.frontal_area_m2
        self._v_wind = vh.wind_speed_mps * math.cos(vh.wind_angle_rad)
        self._weight = vh.mass_kg * vh.gravity_mps2
        self._mu = (vh.rolling_mu0, vh.rolling_mu1_s2_per_m2)
        self._rw, self._mass = vh.wheel_radius_m, vh.mass_kg
        self._rpm_per_mps = 1.0 / (vh.wheel_radius_m * RAD_S_PER_RPM)
        self._eff = (eff.b0_pct, eff.b1_per_rpm2, eff.b2_per_nm2, eff.speed_center_rpm, eff.torque_center_nm, eff.floor_pct)
        self._ocv = (list(self.battery.ocv_table.soc), list(self.battery.ocv_table.volts))
        self._ocv_cum: list[float] | None = None      # integral of the OCV table at its knots
        self._ocv_min_integral: float | None = None
        self._remaining_memo = (math.nan, 0.0, math.nan)   # (soc, remaining_energy_ws, capacity_ah) of the last call
        self._grade_cache = (None, 0.0, 1.0)
        inv = self.inv
        # pt.inverter_loss_w's switching terms (the same expressions) and diode constants
        self._inverter_constants = (
            inv.devices * (inv.switching_energy_on_j + inv.switching_energy_off_j) * inv.switching_frequency_hz / 3.0,
            inv.devices * inv.switching_energy_on_j * inv.switching_frequency_hz / 3.0,
            inv.diode_voltage_v, inv.diode_resistance_ohm)

    def _road_force(self, v: float, grade: float) -> float:
        """Aero + rolling + grade force (N): :func:`ecobench.models.vehicle.road_load_force_n` in floats."""
        g, sin_t, cos_t = self._grade_cache
        if grade != g:
            sin_t, cos_t = grade_sin_cos(grade)
            self._grade_cache = (grade, sin_t, cos_t)
        v_rel = v + self._v_wind
        mu0, mu1 = self._mu
        return self._k_aero * v_rel * abs(v_rel) + (mu0 + mu1 * v * v) * self._weight * cos_t + self._weight * sin_t

    def _efficiency(self, speed_rpm: float, torque: float) -> float:
        """:func:`ecobench.models.powertrain.motor_efficiency` with the constants unpacked."""
        b0, b1, b2, nc, tc, floor = self._eff
        dn = speed_rpm - nc
        dt = (torque if torque >= 0.0 else -torque) - tc
        eta = b0 - b1 * dn * dn - b2 * dt * dt
        return (floor if eta < floor else (b0 if eta > b0 else eta)) * 0.01

    def _dynamics(self, torque: float, v: float, grade: float) -> tuple[float, float, float, float]:
        """One substep of the longitudinal dynamics for a held torque: (torque applied, new speed,
        distance, mechanical power at the wheel); every loss chain starts from it."""
        h, rw = self.substep_s, self._rw
        force = self._road_force(v, grade)
        if v >= self.speed_max_mps and torque > 0.0:  # no traction beyond the top speed
            torque = min(torque, max(force, 0.0) * rw)
        v_new = v + (torque / rw - force) / self._mass * h
        if v_new < 0.0:
            v_new = 0.0
        elif v_new > self.speed_max_mps and v_new > v:
            v_new = max(self.speed_max_mps, v)
        dd = 0.5 * (v + v_new) * h
        return torque, v_new, dd, torque * dd / (rw * h)

    def _chain(self, torque: float, v: float, grade: float, soc: float):
        """One substep of dynamics + losses for a held torque; returns the quantities to book."""
        h = self.substep_s
        torque, v_new, dd, p_mech = self._dynamics(torque, v, grade)
        if p_mech == 0.0:
            p_motor = 0.0
        else:
            eta = self._efficiency(dd / h * self._rpm_per_mps, torque)
            p_motor = p_mech / eta if p_mech > 0.0 else p_mech * eta
        i_bridge = p_motor / self._u_term if p_motor != 0.0 else 0.0
        p_inv = pt.inverter_loss_w(i_bridge, self._rds, self.inv)
        p_term = p_motor + p_inv
        ocv = pt.interp_scalar(soc, *self._ocv)
        i, limited = pt.battery_current_a(p_term, ocv - self._u1, self._r0)
        limited = limited or abs(i) > self.current_max_a
        return torque, v_new, dd, p_mech, p_motor, p_inv, p_term, ocv, i, limited

    def _limited_chain(self, torque: float, v: float, grade: float, soc: float):
        """Scale the torque down (bisection) until the pack can deliver the power and current."""
        lo, hi = 0.0, 1.0
        best = self._chain(0.0, v, grade, soc)
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            out = self._chain(torque * mid, v, grade, soc)
            if out[-1]:
                hi = mid
            else:
                lo, best = mid, out
        return best

    # -- the compiled substep loop -------------------------------------------------------------
    def _fast_setup(self, n_sub: int) -> None:
        """Bind the compiled loop (:mod:`ecobench.sim.plant_compiled`) for ``n_sub`` substeps, or
        give it up for this plant (no compiler: the Python loop)."""
        from ecobench.sim import plant_compiled

        self._fast_wanted = False
        if not plant_compiled.wanted():
            return
        n_lines = len(self._lines or ())
        lib = plant_compiled.library(n_sub, len(self._ocv[0]), n_lines)
        if lib is None:
            return
        fast = plant_compiled.CompiledSubsteps(lib, n_sub, len(self._ocv[0]), n_lines)
        if n_lines:
            fast.lines[:] = [x for line in self._lines for x in line]
        fast.ocv_x[:], fast.ocv_y[:] = self._ocv
        self._fast, self._fast_n_sub = fast, n_sub
        self._fast_constants()

    def _fast_constants(self) -> None:
        """The compiled loop's constants: the same numbers the Python loop reads."""
        from ecobench.sim import plant_compiled

        h = self.substep_s
        sin_t, cos_t = grade_sin_cos(self.grade_pct)
        b0, b1, b2, nc, tc, floor = self._eff
        sw_forward, sw_reverse, diode_v, diode_r = self._inverter_constants
        values = {"h": h, "h_den": h, "rw": self._rw, "mass": self._mass, "rw_h": self._rw * h, "k_aero": self._k_aero,
                  "v_wind": self._v_wind, "weight": self._weight, "mu0": self._mu[0], "mu1": self._mu[1],
                  "v_max": self.speed_max_mps, "t_min": self.torque_min_nm, "t_max": self.torque_max_nm,
                  "rpm_per_mps": self._rpm_per_mps, "b0": b0, "b1": b1, "b2": b2, "nc": nc, "tc": tc, "floor": floor,
                  "sw_forward": sw_forward, "sw_reverse": sw_reverse, "diode_v": diode_v, "diode_r": diode_r,
                  "devices": pt.CONDUCTING_DEVICES, "rds": self._rds, "r0": self._r0, "r1": self._r1,
                  "decay": self._decay, "current_max": self.current_max_a, "soc_min": self.soc_min,
                  "q_ws_per_soc": 3600.0 * self.capacity_ah, "sin_t": sin_t, "cos_t": cos_t, "time0": 0.0}
        self._fast.constants[:] = [values[name] for name in plant_compiled.CONSTANTS]
        self._fast_time0 = plant_compiled.CONSTANTS.index("time0")

    def _fast_temperature_constants(self) -> None:
        """The compiled loop's constants that follow the temperatures (the others do not move)."""
        c, at = self._fast.constants, self._fast.index
        c[at["rds"]], c[at["r0"]], c[at["r1"]], c[at["decay"]] = self._rds, self._r0, self._r1, self._decay
        c[at["q_ws_per_soc"]] = 3600.0 * self.capacity_ah

    def _fast_step(self, s: PlantState, torque_cmd_nm: float) -> PlantState | None:
        """The control step through the compiled loop; None when a substep reached the pack's
        limit or the usable energy ran out (the Python loop then takes the step)."""
        fast, e = self._fast, self._e
        if s is self._fast_state:   # the state the compiled loop left: its outputs are already the inputs
            fast.inputs[12] = torque_cmd_nm
        else:
            fast.inputs[:13] = (s.time_s, s.distance_m, s.speed_mps, s.soc, self._u1, self._u_term, e["traction"],
                                e["motor"], e["inverter"], e["battery"], self.regen_wheel_ws, self.regen_battery_ws,
                                float(torque_cmd_nm))
        fast.constants[self._fast_time0] = s.time_s
        fast.run()
        (t, d, v, soc, u1, u_term, e_traction, e_motor, e_inverter, e_battery, regen_wheel, regen_battery,
         torque_sum, inv_sum, bat_sum, chem_sum, limited, depleted) = fast.out.tolist()
        if limited or depleted:
            return None
        fast.inputs[:12] = fast.out[:12]
        self._u1, self._u_term = u1, u_term
        e["traction"], e["motor"], e["inverter"], e["battery"] = e_traction, e_motor, e_inverter, e_battery
        self.regen_wheel_ws, self.regen_battery_ws = regen_wheel, regen_battery
        done = self._fast_n_sub
        span = done * self.substep_s
        self._t_batt.step(bat_sum / span, span)
        self._t_inv.step(inv_sum / span, span)
        self._refresh_temperature_params()
        self.state = self._fast_state = PlantState(t, d, v, soc, s.energy_drawn_ws + chem_sum, dict(e), self._temps(),
                                                   chem_sum / span, torque_sum / done, self.grade_pct, False, None, None)
        return self.state

    # -- the step ----------------------------------------------------------------------------
    def make_step(self, torque_cmd_nm: float, dt_s: float) -> PlantState:
        """Hold ``torque_cmd_nm`` (clipped to the limits) for ``dt_s`` seconds; return the new state.

        After the pack has reached ``soc_min`` (``state.depleted``) further steps change nothing.

        The substep loop is :meth:`_chain` written out with the constants in local names (the
        closed loop runs it ten times per control step; the calls and attribute reads cost more
        than the arithmetic): the same operations in the same order, so the same bits
        (``tests/unit/test_plant.py`` compares it with :meth:`_chain` step by step). A substep at
        the pack's limit goes through :meth:`_limited_chain`. A subclass that replaces the substep
        methods (:class:`ecobench.sim.constant_efficiency.ConstantEfficiencyPlant`) steps through
        them (:meth:`_step_by_methods`), never through the written-out or compiled loop.
        """
        s = self.state
        if s.depleted:
            return s
        h = self.substep_s
        n_sub = max(1, int(round(dt_s / h)))
        if self._fast_wanted:
            self._fast_setup(n_sub)
        if self._fast is not None and n_sub == self._fast_n_sub:
            fast = self._fast_step(s, torque_cmd_nm)
            if fast is not None:
                return fast
        if not self._written_out:
            return self._step_by_methods(torque_cmd_nm, n_sub)
        t, d, v, soc = s.time_s, s.distance_m, s.speed_mps, s.soc
        e = self._e
        q_ws_per_soc = 3600.0 * self.capacity_ah
        torque_sum = inv_sum = bat_sum = chem_sum = 0.0
        e_traction, e_motor, e_inverter, e_battery = e["traction"], e["motor"], e["inverter"], e["battery"]
        regen_wheel, regen_battery = self.regen_wheel_ws, self.regen_battery_ws
        grade = s.grade_pct
        depleted, dep_d, dep_t = False, None, None
        done = 0
        cmd = float(torque_cmd_nm)
        # the substep's constants
        rw, mass, rw_h = self._rw, self._mass, self._rw * h
        k_aero, v_wind, weight = self._k_aero, self._v_wind, self._weight
        mu0, mu1 = self._mu
        v_max, t_min, t_max, lines = self.speed_max_mps, self.torque_min_nm, self.torque_max_nm, self._lines
        rpm_per_mps = self._rpm_per_mps
        b0, b1, b2, nc, tc, floor = self._eff
        sw_forward, sw_reverse, diode_v, diode_r = self._inverter_constants
        rds, r0, r1, decay, u1, u_term = self._rds, self._r0, self._r1, self._decay, self._u1, self._u_term
        current_max, soc_min = self.current_max_a, self.soc_min
        ocv_x, ocv_y = self._ocv
        ocv_first, ocv_last = ocv_x[0], ocv_x[-1]
        route = self.route is not None
        devices, sqrt, bisect = pt.CONDUCTING_DEVICES, math.sqrt, bisect_right
        if not route:
            grade = self.grade_pct
        g_cached, sin_t, cos_t = self._grade_cache
        for _ in range(n_sub):
            if route:
                grade = self._grade(d)
            if grade != g_cached:
                sin_t, cos_t = grade_sin_cos(grade)
                g_cached = grade
            if lines is None:
                limit = t_max
            else:
                upper = max(m * v + b for m, b in lines)
                limit = min(t_max, max(0.0, upper))
            torque = t_min if t_min > cmd else cmd     # min(max(cmd, t_min), limit), the same bits
            torque = limit if limit < torque else torque
            # --- _chain(torque, v, grade, soc)
            v_rel = v + v_wind
            force = k_aero * v_rel * abs(v_rel) + (mu0 + mu1 * v * v) * weight * cos_t + weight * sin_t
            applied = torque
            if v >= v_max and applied > 0.0:  # no traction beyond the top speed
                applied = min(applied, max(force, 0.0) * rw)
            v_new = v + (applied / rw - force) / mass * h
            if v_new < 0.0:
                v_new = 0.0
            elif v_new > v_max and v_new > v:
                v_new = max(v_max, v)
            dd = 0.5 * (v + v_new) * h
            p_mech = applied * dd / rw_h
            if p_mech == 0.0:
                p_motor = 0.0
            else:
                dn = dd / h * rpm_per_mps - nc
                dt = (applied if applied >= 0.0 else -applied) - tc
                eta = b0 - b1 * dn * dn - b2 * dt * dt
                eta = (floor if eta < floor else (b0 if eta > b0 else eta)) * 0.01
                p_motor = p_mech / eta if p_mech > 0.0 else p_mech * eta
            i_bridge = p_motor / u_term if p_motor != 0.0 else 0.0
            if i_bridge == 0.0:
                p_inv = 0.0
            elif i_bridge > 0.0:
                p_inv = devices * rds * i_bridge * i_bridge + sw_forward
            else:
                i_rev = -i_bridge
                p_inv = devices * (diode_v * i_rev + diode_r * i_rev * i_rev) + sw_reverse
            p_term = p_motor + p_inv
            if soc <= ocv_first:
                ocv = float(ocv_y[0])
            elif soc >= ocv_last:
                ocv = float(ocv_y[-1])
            else:
                j = bisect(ocv_x, soc)
                x0 = ocv_x[j - 1]
                ocv = ocv_y[j - 1] + (ocv_y[j] - ocv_y[j - 1]) * (soc - x0) / (ocv_x[j] - x0)
            open_v = ocv - u1
            limited = False
            if r0 <= 0.0:
                i = p_term / open_v
            else:
                disc = open_v * open_v - 4.0 * r0 * p_term
                if disc < 0.0:
                    i, limited = open_v / (2.0 * r0), True
                else:
                    i = 2.0 * p_term / (open_v + sqrt(disc))
            if limited or abs(i) > current_max:
                self._u1, self._u_term = u1, u_term
                applied, v_new, dd, p_mech, p_motor, p_inv, p_term, ocv, i, _ = self._limited_chain(torque, v, grade, soc)
                self.limited_s += h
            # --- book the substep
            bat_loss = r0 * i * i + u1 * i
            soc_new = soc - i * h / q_ws_per_soc
            if soc_new <= soc_min < soc:  # usable energy runs out inside this substep
                frac = (soc - soc_min) / (soc - soc_new)
                depleted, dep_d, dep_t = True, d + frac * dd, t + frac * h
            e_traction += p_mech * h
            e_motor += (p_motor - p_mech) * h
            e_inverter += p_inv * h
            e_battery += bat_loss * h
            chem_sum += ocv * i * h
            if p_mech < 0.0:
                regen_wheel -= p_mech * h
            if i < 0.0:
                regen_battery -= ocv * i * h
            u1 = u1 * decay + r1 * i * (1.0 - decay)
            u_term = ocv - u1 - r0 * i
            torque_sum += applied
            inv_sum += p_inv * h
            bat_sum += bat_loss * h
            done += 1
            t, d, v, soc = s.time_s + done * h, d + dd, v_new, soc_new
            if depleted:
                break
        self._u1, self._u_term = u1, u_term
        self._grade_cache = (g_cached, sin_t, cos_t)
        e["traction"], e["motor"], e["inverter"], e["battery"] = e_traction, e_motor, e_inverter, e_battery
        self.regen_wheel_ws, self.regen_battery_ws = regen_wheel, regen_battery
        span = done * h
        self._t_batt.step(bat_sum / span, span)
        self._t_inv.step(inv_sum / span, span)
        self._refresh_temperature_params()
        self.state = PlantState(t, d, v, soc, s.energy_drawn_ws + chem_sum, dict(e), self._temps(),
                                chem_sum / span, torque_sum / done, grade, depleted, dep_d, dep_t)
        return self.state

    def _step_by_methods(self, torque_cmd_nm: float, n_sub: int) -> PlantState:
        """The control step through :meth:`_chain` and :meth:`_limited_chain` per substep: the
        definition the written-out loop reproduces, and the loop of a subclass that replaces them."""
        s = self.state
        h = self.substep_s
        t, d, v, soc = s.time_s, s.distance_m, s.speed_mps, s.soc
        e = self._e
        q_ws_per_soc = 3600.0 * self.capacity_ah
        torque_sum = inv_sum = bat_sum = chem_sum = 0.0
        grade = s.grade_pct
        depleted, dep_d, dep_t = False, None, None
        done = 0
        for _ in range(n_sub):
            grade = self._grade(d)
            torque = min(max(float(torque_cmd_nm), self.torque_min_nm), self.torque_max_at(v))
            out = self._chain(torque, v, grade, soc)
            if out[-1]:
                out = self._limited_chain(torque, v, grade, soc)
                self.limited_s += h
            torque, v_new, dd, p_mech, p_motor, p_inv, p_term, ocv, i, _ = out
            bat_loss = self._r0 * i * i + self._u1 * i
            soc_new = soc - i * h / q_ws_per_soc
            if soc_new <= self.soc_min < soc:  # usable energy runs out inside this substep
                frac = (soc - self.soc_min) / (soc - soc_new)
                depleted, dep_d, dep_t = True, d + frac * dd, t + frac * h
            e["traction"] += p_mech * h
            e["motor"] += (p_motor - p_mech) * h
            e["inverter"] += p_inv * h
            e["battery"] += bat_loss * h
            chem_sum += ocv * i * h
            if p_mech < 0.0:
                self.regen_wheel_ws -= p_mech * h
            if i < 0.0:
                self.regen_battery_ws -= ocv * i * h
            self._u1 = pt.rc_update_v(self._u1, i, self._r1, self._decay)
            self._u_term = ocv - self._u1 - self._r0 * i
            torque_sum += torque
            inv_sum += p_inv * h
            bat_sum += bat_loss * h
            done += 1
            t, d, v, soc = s.time_s + done * h, d + dd, v_new, soc_new
            if depleted:
                break
        span = done * h
        self._t_batt.step(bat_sum / span, span)
        self._t_inv.step(inv_sum / span, span)
        self._refresh_temperature_params()
        self.state = PlantState(t, d, v, soc, s.energy_drawn_ws + chem_sum, dict(e), self._temps(), chem_sum / span,
                                torque_sum / done, grade, depleted, dep_d, dep_t)
        return self.state

    def remaining_energy_ws(self) -> float:
        """Usable chemical energy left (Ws): from the present SoC down to ``soc_min``.

        Same value as :func:`ecobench.models.powertrain.ocv_energy_ws`, from the integral of the
        OCV table precomputed at its knots (called twice per control step by the trip loop).
        """
        soc = self.state.soc
        if soc <= self.soc_min:
            return 0.0
        memo = self._remaining_memo
        if memo[0] != soc or memo[2] != self.capacity_ah:   # the capacity moves when it follows the temperature
            if self._ocv_min_integral is None:
                self._ocv_min_integral = self._ocv_integral(self.soc_min)
            memo = self._remaining_memo = (soc, (self._ocv_integral(soc) - self._ocv_min_integral) * 3600.0
                                           * self.capacity_ah, self.capacity_ah)
        return memo[1]

    def _ocv_integral(self, soc: float) -> float:
        """integral_0^soc OCV ds (V), exact for the piecewise-linear table (ends held)."""
        xs, ys = self._ocv
        if self._ocv_cum is None:
            cum = [xs[0] * ys[0]]
            for j in range(1, len(xs)):
                cum.append(cum[-1] + 0.5 * (ys[j] + ys[j - 1]) * (xs[j] - xs[j - 1]))
            self._ocv_cum = cum
        if soc <= xs[0]:
            return soc * ys[0]
        if soc >= xs[-1]:
            return self._ocv_cum[-1] + (soc - xs[-1]) * ys[-1]
        j = bisect_right(xs, soc)
        v = pt.interp_scalar(soc, xs, ys)
        return self._ocv_cum[j - 1] + 0.5 * (ys[j - 1] + v) * (soc - xs[j - 1])
