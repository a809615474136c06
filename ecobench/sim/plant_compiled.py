"""The plant's control step as compiled C: the substep loop of :meth:`Plant.make_step`, bit for bit.

:meth:`ecobench.sim.plant.Plant.make_step` runs ten substeps of the loss chain per control step in
Python (~1 us each). Here the same loop is written as a CasADi expression graph (:func:`substeps`),
operation for operation in the same order (branches as ``if_else``; the OCV table as the same
piecewise-linear formula per interval; no algebraic simplification CasADi would make, such as
``(y h) / h = y``, is left possible), generated as C and compiled once per (substep count,
OCV knots, torque-limit lines): one call per control step. It covers the common step: a
constant grade (no route), no substep at the pack's power or current limit, no depletion inside
the step. A step that is not common is flagged (``flags``) and the plant discards the C result and
runs its Python loop from the same state, so every result is the Python loop's
(``tests/unit/test_plant.py`` compares the two over limits, regeneration, standstill and depletion).
Without a C compiler the plant runs its Python loop.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from ecobench.cache import built_once, c_compiler

#: state in and out: time, distance, speed, SoC, RC voltage, terminal voltage
STATE = ("t", "d", "v", "soc", "u1", "u_term")
#: running sums in and out (the plant's energy account), then the step's own sums (out only)
CARRIED = ("e_traction", "e_motor", "e_inverter", "e_battery", "regen_wheel", "regen_battery")
STEP_SUMS = ("torque_sum", "inv_sum", "bat_sum", "chem_sum")
#: constants of the substep (the plant's, in this order)
CONSTANTS = ("h", "h_den", "rw", "mass", "rw_h", "k_aero", "v_wind", "weight", "mu0", "mu1", "v_max", "t_min", "t_max",
             "rpm_per_mps", "b0", "b1", "b2", "nc", "tc", "floor", "sw_forward", "sw_reverse", "diode_v", "diode_r",
             "devices", "rds", "r0", "r1", "decay", "current_max", "soc_min", "q_ws_per_soc", "sin_t", "cos_t",
             "time0")
FLAGS = ("limited", "depleted")
GENERATED_FLAGS = ("-O1", "-fPIC", "-shared")
_LIBRARIES: dict[tuple, object] = {}


def substeps(n_sub: int, n_knots: int, n_lines: int) -> ca.Function:
    """The loop of ``Plant.make_step`` over ``n_sub`` substeps as a CasADi function of
    ``(state, carried, cmd, constants, lines, ocv_x, ocv_y)`` (see the module constants) returning
    ``(state, carried, step sums, flags)``; the flags count the substeps the Python loop must take."""
    x = ca.SX.sym("x", len(STATE))
    carried = ca.SX.sym("carried", len(CARRIED))
    cmd = ca.SX.sym("cmd")
    c = ca.SX.sym("c", len(CONSTANTS))
    lines = ca.SX.sym("lines", 2 * max(n_lines, 1))
    ocv_x = ca.SX.sym("ocv_x", n_knots)
    ocv_y = ca.SX.sym("ocv_y", n_knots)
    k = dict(zip(CONSTANTS, (c[i] for i in range(len(CONSTANTS)))))
    h, rw, mass, rw_h = k["h"], k["rw"], k["mass"], k["rw_h"]
    t, d, v, soc, u1, u_term = (x[i] for i in range(len(STATE)))
    e_traction, e_motor, e_inverter, e_battery, regen_wheel, regen_battery = (carried[i] for i in range(len(CARRIED)))
    torque_sum = inv_sum = bat_sum = chem_sum = 0.0
    limited_any = depleted_any = 0.0
    if_else = ca.if_else
    for done in range(1, n_sub + 1):
        if n_lines:
            upper = lines[0] * v + lines[1]
            for j in range(1, n_lines):
                upper = ca.fmax(upper, lines[2 * j] * v + lines[2 * j + 1])
            limit = ca.fmin(k["t_max"], ca.fmax(0.0, upper))
        else:
            limit = k["t_max"]
        torque = if_else(k["t_min"] > cmd, k["t_min"], cmd)
        torque = if_else(limit < torque, limit, torque)
        v_rel = v + k["v_wind"]
        force = k["k_aero"] * v_rel * ca.fabs(v_rel) + (k["mu0"] + k["mu1"] * v * v) * k["weight"] * k["cos_t"] \
            + k["weight"] * k["sin_t"]
        applied = if_else(ca.logic_and(v >= k["v_max"], torque > 0.0), ca.fmin(torque, ca.fmax(force, 0.0) * rw), torque)
        v_new = v + (applied / rw - force) / mass * h
        v_new = if_else(v_new < 0.0, 0.0,
                        if_else(ca.logic_and(v_new > k["v_max"], v_new > v), ca.fmax(k["v_max"], v), v_new))
        dd = 0.5 * (v + v_new) * h
        p_mech = applied * dd / rw_h
        # dd / h with h as another symbol: CasADi would simplify (y * h) / h to y, which is not
        # the same in floating point
        dn = dd / k["h_den"] * k["rpm_per_mps"] - k["nc"]
        dt = if_else(applied >= 0.0, applied, -applied) - k["tc"]
        eta = k["b0"] - k["b1"] * dn * dn - k["b2"] * dt * dt
        eta = if_else(eta < k["floor"], k["floor"], if_else(eta > k["b0"], k["b0"], eta)) * 0.01
        p_motor = if_else(p_mech == 0.0, 0.0, if_else(p_mech > 0.0, p_mech / eta, p_mech * eta))
        i_bridge = if_else(p_motor != 0.0, p_motor / u_term, 0.0)
        i_rev = -i_bridge
        p_inv = if_else(i_bridge == 0.0, 0.0,
                        if_else(i_bridge > 0.0, k["devices"] * k["rds"] * i_bridge * i_bridge + k["sw_forward"],
                                k["devices"] * (k["diode_v"] * i_rev + k["diode_r"] * i_rev * i_rev) + k["sw_reverse"]))
        p_term = p_motor + p_inv
        ocv = ocv_y[n_knots - 1]
        for j in range(n_knots - 1, 0, -1):    # bisect_right: the interval with x_{j-1} <= soc < x_j
            x0 = ocv_x[j - 1]
            inside = ocv_y[j - 1] + (ocv_y[j] - ocv_y[j - 1]) * (soc - x0) / (ocv_x[j] - x0)
            ocv = if_else(soc < ocv_x[j], inside, ocv)
        ocv = if_else(soc <= ocv_x[0], ocv_y[0], if_else(soc >= ocv_x[n_knots - 1], ocv_y[n_knots - 1], ocv))
        open_v = ocv - u1
        r0 = k["r0"]
        disc = open_v * open_v - 4.0 * r0 * p_term
        i = if_else(r0 <= 0.0, p_term / open_v, 2.0 * p_term / (open_v + ca.sqrt(disc)))
        limited = ca.logic_or(ca.logic_and(r0 > 0.0, disc < 0.0), ca.fabs(i) > k["current_max"])
        limited_any = limited_any + limited
        bat_loss = r0 * i * i + u1 * i
        soc_new = soc - i * h / k["q_ws_per_soc"]
        depleted_any = depleted_any + ca.logic_and(soc_new <= k["soc_min"], k["soc_min"] < soc)
        e_traction = e_traction + p_mech * h
        e_motor = e_motor + (p_motor - p_mech) * h
        e_inverter = e_inverter + p_inv * h
        e_battery = e_battery + bat_loss * h
        chem_sum = chem_sum + ocv * i * h
        regen_wheel = if_else(p_mech < 0.0, regen_wheel - p_mech * h, regen_wheel)
        regen_battery = if_else(i < 0.0, regen_battery - ocv * i * h, regen_battery)
        u1 = u1 * k["decay"] + k["r1"] * i * (1.0 - k["decay"])
        u_term = ocv - u1 - r0 * i
        torque_sum = torque_sum + applied
        inv_sum = inv_sum + p_inv * h
        bat_sum = bat_sum + bat_loss * h
        t, d, v, soc = k["time0"] + done * h, d + dd, v_new, soc_new
    out = [ca.vertcat(t, d, v, soc, u1, u_term),
           ca.vertcat(e_traction, e_motor, e_inverter, e_battery, regen_wheel, regen_battery),
           ca.vertcat(torque_sum, inv_sum, bat_sum, chem_sum), ca.vertcat(limited_any, depleted_any)]
    return ca.Function("ecb_plant", [x, carried, cmd, c, lines, ocv_x, ocv_y], out)


def _cache_dir() -> Path:
    from ecobench.cache import cache_root

    return cache_root() / "plant"


def wanted() -> bool:
    """Compile unless ``ECOBENCH_NMPC_COMPILE=0`` (the switch of the controller's compiled step too)
    or there is no C compiler."""
    return c_compiler() is not None


def library(n_sub: int, n_knots: int, n_lines: int):
    """The compiled :func:`substeps` (``ctypes`` library, built once per shape and cached on disk),
    or None when it cannot be had."""
    key = (n_sub, n_knots, n_lines)
    if key in _LIBRARIES:
        return _LIBRARIES[key]
    lib = None
    cc = shutil.which(os.environ.get("CC", "gcc"))
    if cc is not None:
        gen = ca.CodeGenerator("ecb_plant.c", {"with_header": False})
        gen.add(substeps(*key))
        source = gen.dump()

        def build(tmp: Path) -> Path:
            src, out = tmp / "plant.c", tmp / "plant.so"
            src.write_text(source)
            subprocess.run([cc, *GENERATED_FLAGS, str(src), "-o", str(out), "-lm"], check=True,
                           capture_output=True, timeout=300)
            return out

        try:
            path = built_once(_cache_dir(), "plant", "\n".join([source, cc, *GENERATED_FLAGS, ca.__version__]), build)
            lib = ctypes.CDLL(str(path))
        except (OSError, subprocess.SubprocessError):
            lib = None
    _LIBRARIES[key] = lib
    return lib


class CompiledSubsteps:
    """The compiled loop bound to one plant's buffers: :meth:`run` fills ``out`` from ``inputs``.

    ``inputs`` holds ``[state (6), carried (6), cmd, constants, lines, ocv_x, ocv_y]`` back to back,
    ``out`` ``[state (6), carried (6), step sums (4), flags (2)]``.
    """

    def __init__(self, lib, n_sub: int, n_knots: int, n_lines: int) -> None:
        sizes = [len(STATE), len(CARRIED), 1, len(CONSTANTS), 2 * max(n_lines, 1), n_knots, n_knots]
        self.cuts = np.cumsum([0, *sizes])
        self.inputs = np.zeros(int(self.cuts[-1]))
        self.out = np.zeros(len(STATE) + len(CARRIED) + len(STEP_SUMS) + len(FLAGS))
        out_cuts = np.cumsum([0, len(STATE), len(CARRIED), len(STEP_SUMS), len(FLAGS)])
        ptr = ctypes.POINTER(ctypes.c_double)
        self._arg = (ptr * len(sizes))(*(self.inputs[a:].ctypes.data_as(ptr) for a in self.cuts[:-1]))
        self._res = (ptr * 4)(*(self.out[a:].ctypes.data_as(ptr) for a in out_cuts[:-1]))
        n_iw, n_w = (ctypes.c_longlong() for _ in range(2))
        dummy = ctypes.c_longlong()
        lib.ecb_plant_work(ctypes.byref(dummy), ctypes.byref(dummy), ctypes.byref(n_iw), ctypes.byref(n_w))
        self._iw = np.zeros(max(int(n_iw.value), 1), dtype=np.int64)
        self._w = np.zeros(max(int(n_w.value), 1))
        fn = lib.ecb_plant
        fn.restype = ctypes.c_int
        self._call = fn
        self._call_args = (self._arg, self._res, self._iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
                           self._w.ctypes.data_as(ptr), ctypes.c_int(0))
        self.constants = self.inputs[self.cuts[3]:self.cuts[4]]
        self.lines = self.inputs[self.cuts[4]:self.cuts[5]]
        self.ocv_x = self.inputs[self.cuts[5]:self.cuts[6]]
        self.ocv_y = self.inputs[self.cuts[6]:self.cuts[7]]
        self.index = {name: i for i, name in enumerate(CONSTANTS)}

    def run(self) -> None:
        self._call(*self._call_args)
