"""The constant-efficiency plant of thesis Table 3.5 (fourth column, "Eff = cte").

The classic range-estimator representation the thesis compares with: motor, inverter and battery
each pass their power at a fixed efficiency (``[efficiency]``, ``[inverter]``, ``[battery]``
``constant_efficiency``), no efficiency map, no Thevenin battery, no temperature
(docs/method.md §2, §5). The vehicle dynamics, limits, SoC and bookkeeping are the full plant's:
:class:`ConstantEfficiencyPlant` only replaces the loss chain of a substep.

The battery's loss ``P_chem - P_term`` is booked by the plant as ``R0 i^2`` with ``R0`` the
substep's equivalent resistance ``(P_chem - P_term) / i^2`` (so the terminal voltage the inverter
sees is ``P_term / i``), and the RC pair is off.
"""

from __future__ import annotations

from ecobench.errors import InputError
from ecobench.models import powertrain as pt
from ecobench.params.schema import ParameterSet
from ecobench.sim.plant import Plant

#: the plant models a trip can run on
PLANT_MODELS = ("full", "constant-efficiency")


def constant_efficiencies(params: ParameterSet) -> tuple[float, float, float]:
    """(motor, inverter, battery) fixed efficiencies of the parameter set.

    Raises
    ------
    InputError
        A table lacks ``constant_efficiency``, naming the keys.
    """
    tables = {"efficiency": params.efficiency, "inverter": params.inverter, "battery": params.battery}
    missing = [f"[{name}].constant_efficiency" for name, t in tables.items()
               if t is None or getattr(t, "constant_efficiency", None) is None]
    if missing:
        raise InputError("the constant-efficiency plant needs " + ", ".join(missing)
                         + " in the parameter set (the forest-litio preset has them, Table 3.6)")
    return tuple(float(t.constant_efficiency) for t in tables.values())


class ConstantEfficiencyPlant(Plant):
    """:class:`~ecobench.sim.plant.Plant` with fixed component efficiencies (module docstring).

    Example
    -------
    >>> from ecobench.params.presets import load_preset
    >>> plant = ConstantEfficiencyPlant(load_preset("forest-litio"), initial_soc=0.5)
    >>> s = plant.make_step(60.0, 1.0)
    >>> e = s.energy_by_component_ws
    >>> round(e["inverter"] / (e["traction"] + e["motor"] + e["inverter"]), 3)   # 1 - 0.90
    0.1
    """

    def __init__(self, params: ParameterSet, **kwargs) -> None:
        self._eta_motor, self._eta_inv, self._eta_batt = constant_efficiencies(params)
        super().__init__(params, **kwargs)

    def _refresh_temperature_params(self) -> None:
        """No temperature effects; the RC pair is off (its state stays 0)."""
        if self._temps_used is not None:
            return
        self._temps_used = (self._t_batt.value_c, self._t_inv.value_c)
        self._r0, self._r1, self._decay, self._rds = 0.0, 0.0, 0.0, 0.0

    def make_step(self, torque_cmd_nm: float, dt_s: float):
        """As :meth:`Plant.make_step`, with the temperatures held (no losses heat anything)."""
        held_b, held_i = self._t_batt.network, self._t_inv.network
        self._t_batt.network = self._t_inv.network = None
        try:
            return super().make_step(torque_cmd_nm, dt_s)
        finally:
            self._t_batt.network, self._t_inv.network = held_b, held_i

    def _chain(self, torque: float, v: float, grade: float, soc: float):
        torque, v_new, dd, p_mech = self._dynamics(torque, v, grade)
        p_motor = pt.constant_efficiency_input_w(p_mech, self._eta_motor)
        p_term = pt.constant_efficiency_input_w(p_motor, self._eta_inv)
        p_chem = pt.constant_efficiency_input_w(p_term, self._eta_batt)
        ocv = pt.interp_scalar(soc, *self._ocv)
        i = p_chem / ocv
        self._r0 = (p_chem - p_term) / (i * i) if i != 0.0 else 0.0
        limited = abs(i) > self.current_max_a
        return torque, v_new, dd, p_mech, p_motor, p_term - p_motor, p_term, ocv, i, limited

    def _limited_chain(self, torque: float, v: float, grade: float, soc: float):
        best = super()._limited_chain(torque, v, grade, soc)
        return self._chain(best[0], v, grade, soc)  # so the equivalent R0 is the applied torque's


def plant_class(plant_model: str) -> type[Plant]:
    """The plant of a :data:`PLANT_MODELS` name.

    Raises
    ------
    InputError
        An unknown name.
    """
    if plant_model == "full":
        return Plant
    if plant_model == "constant-efficiency":
        return ConstantEfficiencyPlant
    raise InputError(f"plant model '{plant_model}': expected one of {', '.join(PLANT_MODELS)}")
