"""The road forecast's walk with the SoC and the temperatures followed, compiled (``road_walk.c``).

:meth:`ecobench.control.road_forecast.RoadForecast._walk` walks the road ahead for every beta2 of
the grid at once in numpy; with the temperatures followed (the trip's case) a walk takes one numpy
pass per 60 s chunk of the road ahead, a few milliseconds, and the energy loop walks the rest of
the trip at each of its updates. The C walk takes one beta2 at a time through the same operations
in the same order (numpy's interpolation loop, the forecast's mixing of the temperature corners,
the networks' step with libm's ``exp``), compiled without floating-point contraction, so its
numbers are the numpy walk's to the bit (``tests/unit/test_road_walk.py``). It is built once per
source and compiler into the cache (like the NMPC's step), and used when a C compiler is there and
``ECOBENCH_NMPC_COMPILE`` is not ``0``; otherwise, and for any walk it does not cover (an inverter
temperature outside its R_ds_on table, networks of more than 16 stages), the numpy walk runs.
"""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np

from ecobench.cache import built_once, c_compiler, cache_root

C_SOURCE = Path(__file__).with_name("road_walk.c")
#: no contraction into fused multiply-adds: the numpy walk rounds every product and sum
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
#: the networks' stages the C walk holds (``MAX_STAGES`` in the source)
MAX_STAGES = 16

_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)
_lp = ctypes.POINTER(ctypes.c_longlong)


class _Walk(ctypes.Structure):
    _fields_ = [
        ("n_beta2", ctypes.c_int),
        ("n_chunks", ctypes.c_int), ("chunk_key", _ip), ("chunk_dur", _dp),
        ("key_nsoc", _ip), ("key_soc_off", _ip), ("soc", _dp), ("key_corners", _ip), ("key_table_off", _lp),
        ("table", _dp), ("key_factor", _dp),
        ("n_grid", ctypes.c_int), ("grid", _dp), ("cum_ws", _dp),
        ("n_bs", ctypes.c_int), ("b_r", _dp), ("b_tau", _dp),
        ("n_is", ctypes.c_int), ("i_r", _dp), ("i_tau", _dp),
        ("amb_b", ctypes.c_double), ("amb_i", ctypes.c_double), ("tb0", ctypes.c_double), ("ti0", ctypes.c_double),
        ("n_knots", ctypes.c_int), ("knots", _dp),
        ("wi_kind", ctypes.c_int), ("n_rds", ctypes.c_int), ("rds_x", _dp), ("rds_y", _dp),
        ("rds_low", ctypes.c_double), ("rds_high", ctypes.c_double), ("f0", ctypes.c_double), ("f1", ctypes.c_double),
    ]


_LIBRARY: list = []   # [library or None] once looked for


def library():
    """The compiled walk (``ctypes``), or None without a compiler or when the build fails."""
    if not _LIBRARY:
        lib = None
        cc = c_compiler()
        if cc is not None and C_SOURCE.is_file():
            source = C_SOURCE.read_text()

            def build(tmp: Path) -> Path:
                src, out = tmp / "road_walk.c", tmp / "road_walk.so"
                src.write_text(source)
                subprocess.run([cc, *FLAGS, str(src), "-o", str(out), "-lm"], check=True, capture_output=True,
                               timeout=300)
                return out

            try:
                lib = ctypes.CDLL(str(built_once(cache_root() / "road_walk", "road_walk",
                                                 "\n".join([source, cc, *FLAGS]), build)))
                lib.ecb_road_walk.restype = ctypes.c_int
                lib.ecb_road_walk.argtypes = [ctypes.POINTER(_Walk), ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                              _dp, _dp, ctypes.c_double, ctypes.c_double, _dp, _dp]
            except (OSError, subprocess.SubprocessError):
                lib = None
        _LIBRARY.append(lib)
    return _LIBRARY[0]


def _ptr(a: np.ndarray, kind=_dp):
    return a.ctypes.data_as(kind)


class PackedWalk:
    """One forecast's tables, chunks, charge and networks laid out for the C walk (built once per
    forecast; the arrays stay referenced here while the structure points at them)."""

    def __init__(self, fc, keys: list[str]) -> None:
        heat, charge = fc.heat, fc.charge
        index = {k: i for i, k in enumerate(keys)}
        self.keys = keys
        self.chunk_key = np.array([index[k] for k, _ in fc._chunks], dtype=np.intc)
        self.chunk_dur = np.array([d for _, d in fc._chunks], dtype=float)
        rows = [fc._rows[k] for k in keys]
        self.key_nsoc = np.array([r[0].size for r in rows], dtype=np.intc)
        self.key_soc_off = np.concatenate([[0], np.cumsum(self.key_nsoc)[:-1]]).astype(np.intc)
        self.soc = np.ascontiguousarray(np.concatenate([r[0] for r in rows]), dtype=float)
        self.key_corners = np.array([r[2].shape[1] for r in rows], dtype=np.intc)
        sizes = [r[2].size for r in rows]
        self.key_table_off = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.table = np.ascontiguousarray(np.concatenate([r[2].ravel() for r in rows]), dtype=float)
        self.key_factor = np.ones(len(keys))
        self.grid = np.ascontiguousarray(charge._grid, dtype=float)
        self.cum_ws = np.ascontiguousarray(charge._cum_ws, dtype=float)
        self.b_r, self.b_tau = (np.array(x, dtype=float) for x in (heat.battery_r_k_per_w, heat.battery_tau_s))
        self.i_r, self.i_tau = (np.array(x, dtype=float) for x in (heat.inverter_r_k_per_w, heat.inverter_tau_s))
        self.knots = np.array(heat.battery_corners_c, dtype=float)
        weight = heat.weight_inverter
        table = weight.table
        self.rds_x = np.array(table.xs if table is not None else [0.0], dtype=float)
        self.rds_y = np.array(table.ys if table is not None else [0.0], dtype=float)
        self.walk = _Walk(
            n_beta2=fc.beta2.size, n_chunks=len(self.chunk_key), chunk_key=_ptr(self.chunk_key, _ip),
            chunk_dur=_ptr(self.chunk_dur), key_nsoc=_ptr(self.key_nsoc, _ip), key_soc_off=_ptr(self.key_soc_off, _ip),
            soc=_ptr(self.soc), key_corners=_ptr(self.key_corners, _ip), key_table_off=_ptr(self.key_table_off, _lp),
            table=_ptr(self.table), key_factor=_ptr(self.key_factor), n_grid=self.grid.size, grid=_ptr(self.grid),
            cum_ws=_ptr(self.cum_ws), n_bs=self.b_r.size, b_r=_ptr(self.b_r), b_tau=_ptr(self.b_tau),
            n_is=self.i_r.size, i_r=_ptr(self.i_r), i_tau=_ptr(self.i_tau), amb_b=float(heat.ambient_c[0]),
            amb_i=float(heat.ambient_c[1]), n_knots=self.knots.size, knots=_ptr(self.knots),
            wi_kind=0 if table is None else 1, n_rds=self.rds_x.size, rds_x=_ptr(self.rds_x), rds_y=_ptr(self.rds_y),
            rds_low=float(table.low) if table is not None else 0.0, rds_high=float(table.high) if table is not None else 0.0,
            f0=float(weight.f0), f1=float(weight.f1))
        self.road_keys = [fc._road_key[k] for k in keys]
        self.out_m, self.out_ws = np.zeros(fc.beta2.size), np.zeros(fc.beta2.size)


def walk(packed: PackedWalk, start_chunk: int, into_s: float, soc: float, stages, temps_c, factor,
         distance_m: float, energy_ws: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(distance, energy) over beta2 of the hot walk (see :meth:`RoadForecast._walk`), or None when
    the C walk cannot answer it (the caller then walks in numpy)."""
    lib = library()
    if lib is None:
        return None
    f = packed.key_factor
    for i, road in enumerate(packed.road_keys):
        f[i] = factor.get(road, 1.0)
    sb, si = (np.array(x, dtype=float) for x in stages)
    w = packed.walk
    w.tb0, w.ti0 = float(temps_c[0]), float(temps_c[1])
    code = lib.ecb_road_walk(ctypes.byref(w), int(start_chunk), float(into_s), float(soc), _ptr(sb), _ptr(si),
                             float(distance_m), float(energy_ws), _ptr(packed.out_m), _ptr(packed.out_ws))
    if code:
        return None
    return packed.out_m.copy(), packed.out_ws.copy()
