"""Open-loop runs: the NMPC drives one pass of a profile at a fixed beta2 on the nominal plant.

These are the runs the thesis makes the energy loop's xi(beta2) curves from (§4.5.2, Fig. 4.10):
flat road, the cycle's own speed as the reference (previewed over the horizon), no disturbances
or the trip's seeded ones. :mod:`ecobench.sim.xi_curves` averages them into curves;
:mod:`ecobench.sim.beta2_sweep` tabulates them (Table 5.5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ecobench.data.cycles import Cycle, capped_profile, load_profile
from ecobench.params.schema import ParameterSet, controller_section, speed_limit_mps
from ecobench.sim.disturbances import params_noises
from ecobench.sim.plant import Plant


@dataclass(frozen=True)
class OpenLoopRun:
    """One open-loop pass of a profile at a fixed beta2."""

    beta2: float
    xi_ws_per_m: float
    distance_m: float
    energy_ws: float
    duration_s: float
    rms_tracking_mps: float
    #: plant energy breakdown (traction, motor, inverter, battery) and mechanical energy regenerated
    energy_by_component_ws: dict = field(default_factory=dict)
    regen_wheel_ws: float = 0.0
    #: with ``record=True``: distance (m), chemical energy drawn (Ws), battery and inverter losses
    #: (Ws) at the end of each control step (cumulative from the start of the pass)
    trace: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def mean_speed_mps(self) -> float:
        return self.distance_m / self.duration_s if self.duration_s > 0 else 0.0

    @property
    def motor_efficiency_pct(self) -> float:
        """Energy-weighted motor efficiency over the run, both directions: mechanical energy through
        the motor / (that + motor losses)."""
        mech = self.energy_by_component_ws.get("traction", 0.0) + 2.0 * self.regen_wheel_ws
        loss = self.energy_by_component_ws.get("motor", 0.0)
        return 100.0 * mech / (mech + loss) if mech + loss > 0 else float("nan")


def open_loop_run(params: ParameterSet, profile: str | Cycle, beta2: float, *, initial_soc: float = 0.6,
                  substep_s: float = 0.1, controller_factory: Callable | None = None,
                  noise_seed: int | None = None, record: bool = False) -> OpenLoopRun:
    """Drive one pass of ``profile`` with the NMPC at a fixed ``beta2`` on the nominal plant.

    Flat road, the cycle's own speed as reference (previewed over the horizon). No noise, or with
    ``noise_seed`` the actuator and speed-sensor disturbances of a trip (docs/method.md §8) from that seed.
    ``record`` keeps the cumulative distance, energy and losses of every step (:attr:`OpenLoopRun.trace`).
    """
    cycle, _ = capped_profile(load_profile(profile), speed_limit_mps(params))
    ctrl = make_controller(params, controller_factory)
    ts = controller_section(params).sample_time_s
    ref = reference_period(cycle, ts)
    plant = Plant(params, initial_soc=initial_soc, substep_s=substep_s)
    if hasattr(ctrl, "energy_budget_ws"):
        ctrl.energy_budget_ws = plant.usable_energy_ws
    torque_noise, speed_noise = params_noises(params, noise_seed or 0, noise_seed is not None)
    n = getattr(ctrl, "horizon_steps", 10)
    steps = len(ref)
    sq = 0.0
    trace: list[tuple[float, float, float, float]] = []
    for k in range(steps):
        s = plant.state
        preview = ref[(k + 1 + np.arange(n)) % steps]
        v_seen = s.speed_mps + speed_noise.make_step(s.time_s)
        step = ctrl.make_step(np.array([s.distance_m, v_seen, s.energy_drawn_ws]), preview, beta2)
        s = plant.make_step(step.torque_nm + torque_noise.make_step(s.time_s), ts)
        sq += (s.speed_mps - ref[(k + 1) % steps]) ** 2
        if record:
            e = s.energy_by_component_ws
            trace.append((s.distance_m, s.energy_drawn_ws, e["battery"], e["inverter"]))
        if s.depleted:
            break
    s = plant.state
    xi = s.energy_drawn_ws / s.distance_m if s.distance_m > 0 else float("inf")
    return OpenLoopRun(float(beta2), float(xi), s.distance_m, s.energy_drawn_ws, s.time_s, float(np.sqrt(sq / max(k + 1, 1))),
                       dict(s.energy_by_component_ws), float(plant.regen_wheel_ws),
                       tuple(np.array(x, dtype=float).reshape(-1) for x in zip(*trace)) if record and trace else None)


def reference_period(cycle: Cycle, sample_time_s: float) -> np.ndarray:
    """One period of the cycle's speed sampled every ``sample_time_s`` (repeats end to end)."""
    t = np.arange(0.0, cycle.duration_s, sample_time_s)
    return np.asarray(cycle.speed_at(t + cycle.time_s[0]), dtype=float)


def make_controller(params: ParameterSet, factory: Callable | None):
    if factory is not None:
        return factory(params)
    from ecobench.control.nmpc import NmpcController

    return NmpcController(params, count_iterations=False)
