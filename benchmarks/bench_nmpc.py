"""Time the NMPC over the whole WLTC class 1 cycle, closed loop, alone or beside other solvers.

The reference problem: Forest-Litio preset, x = [d, v, e], Ts = 1 s, N = 10, the plain paraboloid
efficiency floored at 5 %, P/eta motoring and P*eta generating, stage cost
-beta2 eta + (v - v_ref)^2 + 1e-3 (T/T_max)^2, terminal beta1 beta2 (e_N - e_0)/3600 with
beta1 = beta2 = 1, -220 <= T <= 280 Nm, 0 <= v <= 30 m/s, flat road (``form="reference"`` of
:class:`ecobench.control.nmpc.NmpcController`). The shipped form is the controller ``run-trip``
uses: the loss-based efficiency term, smoothed model, kinetic-energy-net terminal term, energy
budget (module docstring of ``ecobench/control/nmpc.py``).

Plant: the reference model integrated at 0.1 s (RK4 substeps, speed held at >= 0 by the brakes),
with the seeded disturbances of thesis §4.5.1 from :mod:`ecobench.sim.disturbances`: integrated
uniform noise updated every 10 s, 15 % of T_max on the applied torque and 5 % of v_max on the
measured speed.

``--peers`` solves the same closed loop with CasADi + fatrop and CasADi + IPOPT (both ship inside
CasADi; the horizon problem written stage by stage, x_k = [v_k, e_k], so that fatrop's structure
detection finds the stages; warm-started from the shifted previous solution, IPOPT also from its
multipliers; tolerance 1e-6) and with do-mpc when it is installed (a discrete-time model with the
same RK4 step, IPOPT), each on both cost forms, interleaved with ecobench's shipped and reference
forms: several rounds, the order reversed every other round. It prints each solver's solve-time
median and p99 (wall and thread CPU) with the ratios to fatrop on the same cost, the closed-loop
energy and RMS tracking error (the same problem gives the same closed loop, up to which of its
local optima a solver lands in), and a whole trip's CPU per control step
(``ecobench.sim.trip.run_trip``, 20 km at SoC 0.085 with the energy loop, the 1,000-trial
scenario) against fatrop's median solve.

Run::

    python benchmarks/bench_nmpc.py [--form reference|shipped] [--beta2 1] [--seed 0] [--no-noise] [--vm] [--json]
    python benchmarks/bench_nmpc.py --peers [--rounds 3] [--beta2 1] [--seed 0] [--no-do-mpc] [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import time

import casadi as ca
import numpy as np

from ecobench.control.nmpc import N_FIXED_PARAMS, NmpcController
from ecobench.control.prediction_model import PredictionModel
from ecobench.data.cycles import load_cycle
from ecobench.params.presets import load_preset
from ecobench.sim.disturbances import trip_noises

FORMS = ("reference", "shipped")


def plant_function(model: PredictionModel, dt_s: float, substep_s: float) -> ca.Function:
    """``x_next = F(x, T)``: ``dt_s / substep_s`` RK4 substeps, speed floored at 0 after each."""
    x = ca.SX.sym("x", 3)
    t = ca.SX.sym("T")
    d, v, e = x[0], x[1], x[2]
    for _ in range(int(round(dt_s / substep_s))):
        d, v, e = model.step(d, v, e, t, 0.0, substep_s)
        v = ca.fmax(v, 0.0)
    return ca.Function("plant", [x, t], [ca.vertcat(d, v, e)])


# ------------------------------------------------------------------------------------------------
# Controllers of the loop: make_step(state, preview, beta2) -> (torque, wall s, thread CPU s)
# ------------------------------------------------------------------------------------------------

class Ecobench:
    """ecobench's NMPC: the solve time is the controller step's own (bounds, warm start, SQP, retry,
    prediction), measured inside ``make_step``."""

    def __init__(self, params, form: str, **options) -> None:
        self.ctrl = NmpcController(params, form=form, beta1=1.0, **options)
        self.label = f"ecobench, {form} form"

    def make_step(self, state, preview, beta2):
        step = self.ctrl.make_step(state, preview, beta2)
        return step.torque_nm, step.solve_time_s, self.ctrl._history.cpu_times_s[-1]


class ShootingPeer:
    """The horizon problem of an :class:`NmpcController` (same model, cost and constraints),
    written stage by stage for CasADi ``nlpsol``: ``w = [x_0, T_0, x_1, T_1, ..., x_N]`` with
    ``x_k = [v_k, e_k]`` (energy drawn since the measurement), each stage's gap-closing constraint
    followed by its path constraints, as fatrop's structure detection wants them."""

    def __init__(self, ctrl: NmpcController, solver: str) -> None:
        if ctrl.model.torque_limit is not None and ctrl.model.torque_limit_nm(0.0) is not None:
            raise ValueError("the peers do not write the torque-limit rows (Forest-Litio has none)")
        self.solver_name = solver
        self.label = f"CasADi + {'fatrop' if solver == 'fatrop' else 'IPOPT'}, {ctrl.form} cost"
        n, m, veh = ctrl.horizon_steps, ctrl.model, ctrl.model.veh
        self.n, self.veh = n, veh
        p = ca.SX.sym("p", N_FIXED_PARAMS + 2 * n)
        v0, t_prev, beta2, budget = p[0], p[2], p[3], p[4]
        vref, grade = p[N_FIXED_PARAMS:N_FIXED_PARAMS + n], p[N_FIXED_PARAMS + n:]
        xs = [ca.SX.sym(f"x{k}", 2) for k in range(n + 1)]
        us = [ca.SX.sym(f"T{k}") for k in range(n)]
        w, lbw, ubw = [], [], []
        g, lbg, ubg, equality = [], [], [], []
        inf = float("inf")

        def constrain(expr, lo, hi):
            g.append(expr)
            lbg.append(lo)
            ubg.append(hi)
            equality.append(lo == hi)

        n_state = 2 if ctrl.form == "shipped" else 1

        def state_rows(k):
            constrain(xs[k][0], veh.speed_min_mps, veh.speed_max_mps)
            if ctrl.form == "shipped":
                constrain(xs[k][1] / ctrl.energy_scale_ws - budget / ctrl.energy_scale_ws, -inf, 0.0)

        cost = 0
        for k in range(n):
            w += [xs[k], us[k]]
            lbw += [-inf, -inf, veh.torque_min_nm]
            ubw += [inf, inf, veh.torque_max_nm]
            v, e, t = xs[k][0], xs[k][1], us[k]
            _, v_next, e_k = m.step(0.0, v, 0.0, t, grade[k] if ctrl.form == "shipped" else 0.0, ctrl.sample_time_s)
            for i, nxt in enumerate((v_next, e + e_k)):
                constrain(xs[k + 1][i] - nxt, 0.0, 0.0)
            if k == 0:
                constrain(xs[0][0] - v0, 0.0, 0.0)
                constrain(xs[0][1], 0.0, 0.0)
            else:
                state_rows(k)
            cost += beta2 * ctrl._efficiency_cost(v, t) + ctrl.effort_weight * (t / veh.torque_max_nm) ** 2
            if ctrl.rate_weight > 0:
                cost += ctrl.rate_weight * ((t - (t_prev if k == 0 else us[k - 1])) / veh.torque_max_nm) ** 2
            cost += (xs[k + 1][0] - vref[k]) ** 2
        w.append(xs[n])
        lbw += [-inf, -inf]
        ubw += [inf, inf]
        state_rows(n)
        phi1 = xs[n][1]
        if ctrl.form == "shipped":
            phi1 = phi1 - 0.5 * veh.mass_kg * (xs[n][0] ** 2 - v0**2)
        cost += ctrl.beta1 * beta2 * phi1 / ctrl.energy_scale_ws
        nlp = {"x": ca.vertcat(*w), "p": p, "f": cost, "g": ca.vertcat(*g)}
        if solver == "fatrop":
            opts = {"structure_detection": "auto", "equality": equality, "expand": True, "print_time": False,
                    "fatrop": {"print_level": 0, "tol": 1e-6}}
        else:
            opts = {"expand": True, "print_time": False,
                    "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-6, "warm_start_init_point": "yes"}}
        self.solver = ca.nlpsol(f"peer_{solver}", solver, nlp, opts)
        self.lbw, self.ubw, self.lbg, self.ubg = (np.array(a, dtype=float) for a in (lbw, ubw, lbg, ubg))
        self.ctrl = ctrl
        self.state_index = np.array([i for k in range(n + 1) for i in (3 * k, 3 * k + 1)])
        self.control_index = 3 * np.arange(n) + 2
        # rows by stage: [gap, gap, (initial state | state rows)]; the shift maps stage k to k + 1
        starts = [0] + [4 + (k - 1) * (2 + n_state) for k in range(1, n + 1)]
        shift = np.arange(len(g))
        for k in range(n - 1):
            lo, hi = starts[k + 1], starts[k + 1] + 2
            shift[starts[k]:starts[k] + 2] = np.arange(lo, hi)
            if k > 0:
                shift[starts[k] + 2:starts[k] + 2 + n_state] = np.arange(hi, hi + n_state)
        self.lam_shift = shift
        self.x_prev = self.lam_prev = None

    def _guess(self, v0: float):
        n = self.n
        if self.x_prev is None:
            x = np.zeros(3 * n + 2)
            x[0:3 * n:3] = v0
            x[3 * n] = v0
            return x, np.zeros(self.lbg.size)
        old = self.x_prev
        # shift one stage (x_k <- x_{k+1}, T_k <- T_{k+1}, the last ones repeated), the energies
        # re-referenced to the new start; the multipliers stage by stage likewise
        states, controls = old[np.r_[self.state_index]].reshape(n + 1, 2), old[self.control_index]
        states = np.vstack([states[1:], states[-1:]])
        states[:, 1] -= old[4]
        states[0] = (v0, 0.0)
        x = np.empty_like(old)
        x[self.state_index] = states.reshape(-1)
        x[self.control_index] = np.r_[controls[1:], controls[-1:]]
        return x, self.lam_prev[self.lam_shift]

    def make_step(self, state, preview, beta2):
        ctrl, veh = self.ctrl, self.veh
        v0 = min(max(float(state[1]), veh.speed_min_mps), veh.speed_max_mps)
        p = np.zeros(N_FIXED_PARAMS + 2 * self.n)
        last = 0.0 if self.x_prev is None else float(self.x_prev[2])
        p[:N_FIXED_PARAMS] = (v0, float(state[2]), last, beta2, max(ctrl.energy_budget_ws - float(state[2]), 0.0))
        p[N_FIXED_PARAMS:N_FIXED_PARAMS + self.n] = preview
        x0, lam0 = self._guess(v0)
        t0, c0 = time.perf_counter(), time.thread_time()
        res = self.solver(x0=x0, p=p, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg, lam_g0=lam0)
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        self.x_prev = np.asarray(res["x"], dtype=float).reshape(-1)
        self.lam_prev = np.asarray(res["lam_g"], dtype=float).reshape(-1)
        return float(np.clip(self.x_prev[2], veh.torque_min_nm, veh.torque_max_nm)), wall, cpu


class DoMpcPeer:
    """do-mpc (discrete-time model: the controller's RK4 step of x = [v, e], IPOPT) on the same
    horizon problem. do-mpc's stage cost sees x_k, so the tracking of v_{k+1} is written as the
    stage k + 1 term against the reference of step k (the first stage's term is a constant), the
    last one in the terminal cost; the kinetic energy at the start (a constant) is left out."""

    def __init__(self, ctrl: NmpcController) -> None:
        import do_mpc

        n, m, veh = ctrl.horizon_steps, ctrl.model, ctrl.model.veh
        self.label = f"do-mpc (IPOPT), {ctrl.form} cost"
        model = do_mpc.model.Model("discrete")
        v = model.set_variable("_x", "v")
        e = model.set_variable("_x", "e")
        t = model.set_variable("_u", "T")
        vref_prev = model.set_variable("_tvp", "vref_prev")
        beta2 = model.set_variable("_tvp", "beta2")
        budget = model.set_variable("_tvp", "budget")
        _, v_next, e_k = m.step(0.0, v, 0.0, t, 0.0, ctrl.sample_time_s)
        model.set_rhs("v", v_next)
        model.set_rhs("e", e + e_k)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = n
        mpc.settings.t_step = ctrl.sample_time_s
        mpc.settings.n_robust = 0
        mpc.settings.store_full_solution = False
        mpc.settings.supress_ipopt_output()
        mpc.settings.nlpsol_opts.update({"ipopt.tol": 1e-6})
        stage = (beta2 * ctrl._efficiency_cost(v, t) + ctrl.effort_weight * (t / veh.torque_max_nm) ** 2
                 + (v - vref_prev) ** 2)
        phi1 = e if ctrl.form == "reference" else e - 0.5 * veh.mass_kg * v**2
        terminal = (v - vref_prev) ** 2 + ctrl.beta1 * beta2 * phi1 / ctrl.energy_scale_ws
        mpc.set_objective(lterm=stage, mterm=terminal)
        mpc.set_rterm(T=0.0)
        mpc.bounds["lower", "_u", "T"] = veh.torque_min_nm
        mpc.bounds["upper", "_u", "T"] = veh.torque_max_nm
        mpc.bounds["lower", "_x", "v"] = veh.speed_min_mps
        mpc.bounds["upper", "_x", "v"] = veh.speed_max_mps
        if ctrl.form == "shipped":
            mpc.set_nl_cons("budget", (e - budget) / ctrl.energy_scale_ws, ub=0.0)
        template = mpc.get_tvp_template()
        self._now = {"preview": np.zeros(n), "beta2": 0.0, "budget": 0.0}

        def tvp(_t):
            pv = self._now["preview"]
            for k in range(n + 1):
                template["_tvp", k, "vref_prev"] = pv[k - 1] if k > 0 else pv[0]
                template["_tvp", k, "beta2"] = self._now["beta2"]
                template["_tvp", k, "budget"] = self._now["budget"]
            return template

        mpc.set_tvp_fun(tvp)
        mpc.setup()
        self.mpc, self.ctrl, self.veh, self.n, self.started = mpc, ctrl, veh, n, False

    def make_step(self, state, preview, beta2):
        veh = self.veh
        v0 = min(max(float(state[1]), veh.speed_min_mps), veh.speed_max_mps)
        self._now.update(preview=np.asarray(preview, dtype=float), beta2=float(beta2),
                         budget=max(self.ctrl.energy_budget_ws - float(state[2]), 0.0))
        x0 = np.array([[v0], [0.0]])
        if not self.started:
            self.mpc.x0 = x0
            self.mpc.set_initial_guess()
            self.started = True
        else:
            # do-mpc starts from its previous solution as it is; shift it by one stage, as the other
            # solvers are started (else its closed loop follows other local optima of the problem)
            opt, n = self.mpc.opt_x_num, self.n
            xs = np.array([np.asarray(opt["_x", k, 0, 0]).reshape(-1) for k in range(n + 1)])
            us = np.array([np.asarray(opt["_u", k, 0]).reshape(-1) for k in range(n)])
            xs = np.vstack([xs[1:], xs[-1:]])
            xs[:, 1] -= xs[0, 1]
            us = np.vstack([us[1:], us[-1:]])
            for k in range(n + 1):
                opt["_x", k, 0, 0] = xs[k]
            for k in range(n):
                opt["_u", k, 0] = us[k]
        t0, c0 = time.perf_counter(), time.thread_time()
        u0 = self.mpc.make_step(x0)
        return float(np.asarray(u0).reshape(-1)[0]), time.perf_counter() - t0, time.thread_time() - c0


# ------------------------------------------------------------------------------------------------
# The loop
# ------------------------------------------------------------------------------------------------

def closed_loop(controller, beta2: float = 1.0, seed: int = 0, noise: bool = True) -> dict:
    """One WLTC class 1 cycle with ``controller``: solve times, energy, distance, RMS tracking."""
    params = load_preset("forest-litio")
    model = PredictionModel(params, form="reference")
    veh = model.veh
    ts, n = 1.0, 10
    plant = plant_function(model, ts, 0.1)
    cycle = load_cycle("wltc-class-1")
    ref = np.asarray(cycle.speed_at(np.arange(0.0, cycle.duration_s + ts, ts) + cycle.time_s[0]), dtype=float)
    torque_noise, speed_noise = trip_noises(veh.torque_max_nm, veh.speed_max_mps, seed, enabled=noise)
    x = np.array([0.0, float(ref[0]), 0.0])
    speeds, walls, cpus, steps = [], [], [], []
    loop = time.perf_counter()
    for k in range(len(ref) - 1):
        t_now = k * ts
        v_seen = float(x[1] + speed_noise.make_step(t_now))
        preview = ref[np.minimum(k + 1 + np.arange(n), len(ref) - 1)]
        t0 = time.perf_counter()
        torque, wall, cpu = controller.make_step(np.array([x[0], v_seen, x[2]]), preview, beta2)
        steps.append(time.perf_counter() - t0)
        walls.append(wall)
        cpus.append(cpu)
        applied = float(np.clip(torque + torque_noise.make_step(t_now), veh.torque_min_nm, veh.torque_max_nm))
        x = np.asarray(plant(x, applied)).reshape(-1)
        speeds.append(x[1])
    loop = time.perf_counter() - loop
    err = np.asarray(speeds) - ref[1:]
    return {"solve_wall_s": np.asarray(walls), "solve_cpu_s": np.asarray(cpus), "make_step_s": np.asarray(steps),
            "energy_wh": float(x[2] / 3600.0), "distance_km": float(x[0] / 1000.0),
            "rms_tracking_mps": float(np.sqrt(np.mean(err**2))), "loop_wall_s": loop,
            "real_time_factor": (len(ref) - 1) * ts / loop}


def run(form: str = "reference", beta2: float = 1.0, seed: int = 0, noise: bool = True, **options) -> dict:
    """Closed loop over one WLTC class 1 cycle with ecobench's NMPC; ``options`` go to
    :class:`NmpcController`."""
    eco = Ecobench(load_preset("forest-litio"), form, **options)
    ctrl = eco.ctrl
    r = closed_loop(eco, beta2, seed, noise)
    st = ctrl.stats
    return {
        "form": form, "beta2": beta2, "seed": seed, "steps": st["steps"],
        "median_ms": 1e3 * st["solve_time_median_s"], "p90_ms": 1e3 * st["solve_time_p90_s"],
        "p99_ms": 1e3 * st["solve_time_p99_s"], "max_ms": 1e3 * st["solve_time_max_s"],
        "cpu_median_ms": 1e3 * st["solve_cpu_median_s"], "cpu_p90_ms": 1e3 * st["solve_cpu_p90_s"],
        "cpu_p99_ms": 1e3 * st["solve_cpu_p99_s"], "cpu_max_ms": 1e3 * st["solve_cpu_max_s"],
        "make_step_median_ms": 1e3 * float(np.median(r["make_step_s"])),
        "make_step_p99_ms": 1e3 * float(np.percentile(r["make_step_s"], 99)),
        "compiled": ctrl.compiled,
        "share_over_2ms_wall": float(np.mean(r["solve_wall_s"] > 2e-3)),
        "share_over_2ms_cpu": float(np.mean(r["solve_cpu_s"] > 2e-3)),
        "failures": st["failures"], "suboptimal": st["suboptimal"], "fallbacks": st["fallbacks"],
        "iterations_mean": st["iterations_mean"],
        "energy_wh": r["energy_wh"], "distance_km": r["distance_km"], "rms_tracking_mps": r["rms_tracking_mps"],
        "loop_wall_s": r["loop_wall_s"], "real_time_factor": r["real_time_factor"],
    }


def trip_cpu_per_step() -> dict:
    """A whole closed-loop trip (the 1,000-trial scenario's: 20 km at SoC 0.085, energy loop, seeded
    noise, xi curves from the cache): process CPU per control step, set-up included."""
    from ecobench.sim.trip import TripConfig, run_trip

    t0, c0 = time.perf_counter(), time.process_time()
    s = run_trip(load_preset("forest-litio"), TripConfig(initial_soc=0.085, distance_km=20.0, seed=1)).summary()
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    steps = s["nmpc"]["steps"]
    return {"steps": steps, "cpu_per_step_s": cpu / steps, "wall_s": wall, "outcome": s["outcome"],
            "distance_error_pct": s["distance_error_pct"], "failures": s["nmpc"]["failures"]}


def peers(beta2: float = 1.0, seed: int = 0, noise: bool = True, rounds: int = 3, with_do_mpc: bool = True) -> dict:
    """Every solver on both cost forms, interleaved over ``rounds`` (order reversed every other round)."""
    params = load_preset("forest-litio")
    entries: dict[str, dict] = {}
    notes = []
    for form in FORMS:
        entries[f"ecobench {form}"] = {"make": lambda f=form: Ecobench(params, f), "form": form}
        for solver in ("fatrop", "ipopt"):
            entries[f"{solver} {form}"] = {"make": lambda f=form, s=solver: ShootingPeer(
                NmpcController(params, form=f, beta1=1.0, compiled=False), s), "form": form}
        if with_do_mpc:
            if importlib.util.find_spec("do_mpc") is None:
                if form == FORMS[0]:
                    notes.append("do-mpc is not installed: skipped (pip install do-mpc)")
            else:
                entries[f"do-mpc {form}"] = {"make": lambda f=form: DoMpcPeer(
                    NmpcController(params, form=f, beta1=1.0, compiled=False)), "form": form}
    entries["trip"] = {"make": None, "form": None}
    names = list(entries)
    samples: dict[str, dict] = {k: {"wall": [], "cpu": [], "runs": []} for k in names}
    trip_cpu_per_step()   # computes (or reads) the trip's xi curves and compiles: the rounds are warm
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            if name == "trip":
                samples[name]["runs"].append(trip_cpu_per_step())
                continue
            controller = entries[name]["make"]()
            out = closed_loop(controller, beta2, seed, noise)
            samples[name]["label"] = controller.label
            samples[name]["wall"].append(out["solve_wall_s"])
            samples[name]["cpu"].append(out["solve_cpu_s"])
            samples[name]["runs"].append({k: out[k] for k in ("energy_wh", "distance_km", "rms_tracking_mps")})
    table = {}
    for name in names:
        if name == "trip":
            continue
        wall, cpu = np.concatenate(samples[name]["wall"]), np.concatenate(samples[name]["cpu"])
        runs = samples[name]["runs"]
        table[name] = {"label": samples[name]["label"], "form": entries[name]["form"], "solves": int(wall.size),
                       "median_ms": 1e3 * float(np.median(wall)), "p99_ms": 1e3 * float(np.percentile(wall, 99)),
                       "cpu_median_ms": 1e3 * float(np.median(cpu)), "cpu_p99_ms": 1e3 * float(np.percentile(cpu, 99)),
                       "energy_wh": runs[0]["energy_wh"], "rms_tracking_mps": runs[0]["rms_tracking_mps"],
                       "distance_km": runs[0]["distance_km"],
                       "same_closed_loop_every_round": all(x == runs[0] for x in runs)}
    for name, row in table.items():
        ref = table[f"fatrop {row['form']}"]
        for key in ("median_ms", "p99_ms", "cpu_median_ms", "cpu_p99_ms"):
            row[f"{key}_vs_fatrop"] = row[key] / ref[key]
    trips = samples["trip"]["runs"]
    trip = {"cpu_per_step_ms": 1e3 * float(np.median([t["cpu_per_step_s"] for t in trips])),
            "steps": trips[0]["steps"], "outcome": trips[0]["outcome"], "failures": trips[0]["failures"]}
    for form in FORMS:
        trip[f"vs_fatrop_median_{form}"] = trip["cpu_per_step_ms"] / table[f"fatrop {form}"]["median_ms"]
        trip[f"vs_fatrop_cpu_median_{form}"] = trip["cpu_per_step_ms"] / table[f"fatrop {form}"]["cpu_median_ms"]
    return {"beta2": beta2, "seed": seed, "noise": noise, "rounds": rounds, "solvers": table, "trip": trip,
            "notes": notes, "load_average": os.getloadavg()}


def print_peers(out: dict) -> None:
    print(f"WLTC class 1 closed loop, beta2 = {out['beta2']:g}, seed {out['seed']}, {out['rounds']} interleaved rounds "
          f"(load average {out['load_average'][0]:.1f} at the end)")
    for form in FORMS:
        print(f"\n{form} cost:")
        print(f"  {'solver':34s} {'median ms':>9s} {'p99 ms':>8s} {'x fatrop':>17s}   {'CPU median':>10s} {'CPU p99':>8s} "
              f"{'x fatrop':>17s}   {'energy Wh':>9s} {'RMS m/s':>7s}")
        for row in out["solvers"].values():
            if row["form"] != form:
                continue
            print(f"  {row['label']:34s} {row['median_ms']:9.3f} {row['p99_ms']:8.3f} "
                  f"{row['median_ms_vs_fatrop']:8.3f} / {row['p99_ms_vs_fatrop']:6.3f}   "
                  f"{row['cpu_median_ms']:10.3f} {row['cpu_p99_ms']:8.3f} "
                  f"{row['cpu_median_ms_vs_fatrop']:8.3f} / {row['cpu_p99_ms_vs_fatrop']:6.3f}   "
                  f"{row['energy_wh']:9.2f} {row['rms_tracking_mps']:7.3f}"
                  + ("" if row["same_closed_loop_every_round"] else "  (closed loop differed between rounds)"))
    t = out["trip"]
    print(f"\nwhole trip (20 km, SoC 0.085, energy loop; {t['steps']} control steps, {t['outcome']}, {t['failures']} "
          f"NMPC failures): {t['cpu_per_step_ms']:.3f} ms CPU per control step = "
          f"{t['vs_fatrop_median_shipped']:.3f} x fatrop's median solve on the shipped cost "
          f"({t['vs_fatrop_median_reference']:.3f} x on the reference cost)")
    for note in out["notes"]:
        print(f"note: {note}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--form", default="reference", choices=list(FORMS))
    ap.add_argument("--beta2", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-noise", action="store_true")
    ap.add_argument("--vm", action="store_true", help="no C compiler: the numpy step on the CasADi virtual machine")
    ap.add_argument("--peers", action="store_true", help="fatrop, IPOPT and do-mpc beside both ecobench forms")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of --peers")
    ap.add_argument("--no-do-mpc", action="store_true", help="leave do-mpc out of --peers")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.peers:
        out = peers(a.beta2, a.seed, not a.no_noise, a.rounds, not a.no_do_mpc)
        if a.json:
            print(json.dumps(out, indent=2))
        else:
            print_peers(out)
        return
    out = run(a.form, a.beta2, a.seed, noise=not a.no_noise, **({"compiled": False} if a.vm else {}))
    if a.json:
        print(json.dumps(out, indent=2))
        return
    print(f"NMPC {out['form']} form, WLTC class 1 closed loop, beta2 = {out['beta2']:g}, seed {out['seed']}")
    print(f"  solve time  median {out['median_ms']:.3f} ms  p90 {out['p90_ms']:.3f} ms  "
          f"p99 {out['p99_ms']:.3f} ms  max {out['max_ms']:.3f} ms  ({out['steps']} solves, "
          f"{out['iterations_mean']:.2f} SQP iterations mean)")
    print(f"  thread CPU  median {out['cpu_median_ms']:.3f} ms  p90 {out['cpu_p90_ms']:.3f} ms  "
          f"p99 {out['cpu_p99_ms']:.3f} ms  max {out['cpu_max_ms']:.3f} ms  (excludes time the OS gave to other jobs)")
    print(f"  solves over 2 ms: {100 * out['share_over_2ms_wall']:.2f} % wall, "
          f"{100 * out['share_over_2ms_cpu']:.2f} % thread CPU")
    print(f"  whole make_step (bounds, warm start, solve, predictions): median {out['make_step_median_ms']:.3f} ms"
          f"  p99 {out['make_step_p99_ms']:.3f} ms; compiled: {out['compiled']}")
    print(f"  failures {out['failures']} (not converged; {out['suboptimal']} of them applied a feasible "
          f"iterate, {out['fallbacks']} the shifted previous plan)")
    print(f"  energy {out['energy_wh']:.1f} Wh over {out['distance_km']:.2f} km, "
          f"RMS tracking error {out['rms_tracking_mps']:.3f} m/s")
    print(f"  closed loop {out['loop_wall_s']:.2f} s wall = {out['real_time_factor']:.0f}x real time")


if __name__ == "__main__":
    main()
