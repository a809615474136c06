"""The NMPC's solver: SQP with the QP condensed onto the torques, in C and in numpy.

The horizon problem of :mod:`ecobench.control.nmpc` is a multiple-shooting NLP in
``w = [T_0..T_{N-1} / T_max, v_1..v_N]`` whose first ``N`` constraint rows are the dynamics
defects ``v_{k+1} - F(v_k, T_k)``. Each SQP iteration:

1. evaluates the cost, constraints, their Jacobian ``J`` and the exact Hessian ``H`` of the
   Lagrangian (one CasADi-generated function, sparse outputs);
2. condenses the QP onto the torques: the linearised defects give the speeds as
   ``dv = S dT + s0`` (``S`` lower triangular: one state, defect rows bidiagonal), so the QP has
   the ``N`` torque steps as variables, the reduced Hessian ``Z' H Z`` (``Z = [I; S]``), the
   torque bounds as simple bounds and the speed bounds and the other rows (energy, torque limit,
   held torques) as general rows; a row that no step within the torque bounds can make bind is
   left out (the same QP solution, fewer rows);
3. keeps the exact Hessian while the reduced Hessian is positive definite (Cholesky test); when
   it is not, reflects the eigenvalues (``|lambda|``, at least ``margin``) of the Lagrangian
   Hessian's diagonal blocks (T_k with v_k: CasADi ``sqpmethod``'s eigen-reflect) and condenses
   again (``convexify="blocks-when-needed"``; ``"blocks"`` does so at every iteration, like
   ``sqpmethod``; ``"reduced"`` reflects the reduced Hessian's eigenvalues instead), then solves
   the QP with DAQP;
4. recovers the defects' multipliers from the speeds' stationarity (a triangular solve);
5. takes an l1-merit Armijo line search (backtracking by ``ls_beta`` up to ``max_ls`` trials, the
   last one taken if none decreases enough); the full-step candidate is evaluated with its
   derivatives, which then serve the next iteration when it is accepted (most steps).

It stops when the primal infeasibility is below ``tol_pr`` and the Lagrangian's gradient below
``tol_du`` (``Solve_Succeeded``); when a step of the exact QP (reduced Hessian positive definite,
not changed) is below ``newton_tol`` and is taken in full onto a feasible point: near the solution
the error left after a Newton step is of the order of its square, so the derivatives at that point
are not evaluated (``Search_Direction_Becomes_Too_Small``, also on a step below ``min_step``); or
at ``max_iter``.

Measured with the reduced Hessian reflected (``"reduced"``) on 3,248 recorded steps of a tight
20 km trip (beta2 1-2.2), each solved from its recorded warm start, against CasADi ``sqpmethod`` on
the same NLP: 3.7 iterations on average instead of 7.1, 15 at the 99th percentile instead of 47, no
step at the iteration limit instead of 13; the first move within 0.012 Nm of the fully converged
solution's (tolerances 1e-9) at the 99th percentile. That mode's closed loops land in other local
optima often enough to move the tracking error by 0.6-0.7 % against ``sqpmethod``'s; the shipped
``"blocks-when-needed"`` keeps them within 0.5 % at 4.2-4.5 iterations (``benchmarks/RESULTS.md``,
"NMPC solve time").

:func:`step_python` and the C ``ecb_step`` (``nmpc_sqp.c``) are the same controller step (bounds,
warm start, one retry from the feed-forward plan, choice between the attempts, fallback,
prediction) on the same :class:`CStep` record; the numpy one runs without a C compiler and is the
oracle of the C one in the tests.
"""

from __future__ import annotations

import ctypes
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

C_SOURCE = Path(__file__).with_name("nmpc_sqp.c")
#: SQP statuses by code (the C enum); the first two count as converged
STATUS = ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small", "Maximum_Iterations_Exceeded",
          "Invalid_Number_Detected", "QP_Failed", "solver error: injected failure")
SOLVED, SMALL_STEP, MAX_ITER, EVAL_ERROR, QP_FAILED, INJECTED = range(6)
CONVERGED, SUBOPTIMAL, FALLBACK = range(3)
#: Hessian modifications (the C ``convexify`` codes in this order): the reduced Hessian's
#: eigenvalues reflected when it is not positive definite; the full Hessian's diagonal blocks
#: reflected at every iteration (CasADi ``sqpmethod``'s eigen-reflect); the blocks reflected when
#: the reduced Hessian is not positive definite
CONVEXIFY = ("reduced", "blocks", "blocks-when-needed")
#: the QP solver's infinity (DAQP_INF)
QP_INF = 1e30
#: p = [v0, e0, T_prev, beta2, budget, v_ref[N], grade[N]]
N_FIXED = 5


@dataclass(frozen=True)
class SqpOptions:
    """Solver settings (see the module docstring); ``feas_tol`` decides whether a plan is usable."""

    max_iter: int = 60
    max_ls: int = 10
    tol_pr: float = 1e-6
    tol_du: float = 1e-2
    min_step: float = 1e-10
    margin: float = 1e-7
    ls_beta: float = 0.8
    ls_c1: float = 1e-4
    feas_tol: float = 1e-5
    newton_tol: float = 1e-3
    convexify: str = "blocks-when-needed"

    def __post_init__(self) -> None:
        if self.convexify not in CONVEXIFY:
            raise ValueError(f"convexify '{self.convexify}': expected one of {', '.join(CONVEXIFY)}")


_P = ctypes.POINTER(ctypes.c_double)
_PI = ctypes.POINTER(ctypes.c_int)


class CStep(ctypes.Structure):
    """The controller's step record, shared by the C and numpy steps (field order = ``ecb_step_t``)."""

    _fields_ = [
        ("n", ctypes.c_int), ("ng", ctypes.c_int), ("np", ctypes.c_int), ("n_e", ctypes.c_int),
        ("n_hold", ctypes.c_int),
        ("max_iter", ctypes.c_int), ("max_ls", ctypes.c_int),
        ("tol_pr", ctypes.c_double), ("tol_du", ctypes.c_double), ("min_step", ctypes.c_double),
        ("margin", ctypes.c_double), ("ls_beta", ctypes.c_double), ("ls_c1", ctypes.c_double),
        ("feas_tol", ctypes.c_double), ("newton_tol", ctypes.c_double),
        ("convexify", ctypes.c_int), ("n_blocks", ctypes.c_int), ("block_ptr", _PI), ("block_pos", _PI),
        ("scale", _P), ("lbx0", _P), ("ubx0", _P), ("lbg0", _P), ("ubg0", _P),
        ("shift_w", _PI), ("shift_g", _PI),
        ("j_nnz", ctypes.c_int), ("h_nnz", ctypes.c_int),
        ("j_col", _PI), ("j_row", _PI), ("h_col", _PI), ("h_row", _PI),
        ("p", _P), ("speed_meas", ctypes.c_double), ("energy_meas", ctypes.c_double), ("beta2", ctypes.c_double),
        ("speed_min", ctypes.c_double), ("speed_max", ctypes.c_double), ("energy_budget", ctypes.c_double),
        ("energy_scale", ctypes.c_double), ("limit_max", ctypes.c_double), ("n_lines", ctypes.c_int),
        ("lines", _P), ("last_torque", ctypes.c_double),
        ("plan", _P), ("lam_x", _P), ("lam_g", _P), ("has_plan", ctypes.c_int),
        ("torque", _P), ("speeds", _P), ("energies", _P), ("x_out", _P),
        ("outcome", ctypes.c_int), ("status", ctypes.c_int), ("iterations", ctypes.c_int),
        ("attempts", ctypes.c_int), ("predicted", ctypes.c_int), ("f", ctypes.c_double),
        ("inject", ctypes.c_int),
        ("dwork", _P), ("iwork", _PI),
    ]


class StepBuffers:
    """The numpy arrays behind a :class:`CStep` (kept alive here) and the record itself.

    Parameters
    ----------
    n, ng, n_p
        Horizon steps, constraint rows (defects first), parameters.
    n_e, n_hold
        Energy rows (right after the defects) and held-torque rows (last).
    scale, lbx0, ubx0, lbg0, ubg0
        The solver's scaling of ``w`` and the constant bounds (physical units).
    shift_w, shift_g
        Index arrays of the warm start's shift.
    options
        :class:`SqpOptions`.
    """

    ARRAYS = ("scale", "lbx0", "ubx0", "lbg0", "ubg0", "p", "plan", "lam_x", "lam_g", "torque", "speeds",
              "energies", "x_out", "lines")

    def __init__(self, n: int, ng: int, n_p: int, n_e: int, n_hold: int, scale, lbx0, ubx0, lbg0, ubg0,
                 shift_w, shift_g, options: SqpOptions, jac_sparsity: ca.Sparsity, hess_sparsity: ca.Sparsity,
                 speed_range: tuple[float, float], energy_scale: float, limit_lines, limit_max: float) -> None:
        nw = 2 * n
        self.lines = np.ascontiguousarray(np.asarray(limit_lines or [], dtype=float).reshape(-1))
        if not self.lines.size:
            self.lines = np.zeros(1)
        self.scale = np.ascontiguousarray(scale, dtype=float)
        self.lbx0 = np.ascontiguousarray(lbx0, dtype=float)
        self.ubx0 = np.ascontiguousarray(ubx0, dtype=float)
        self.lbg0 = np.ascontiguousarray(lbg0, dtype=float)
        self.ubg0 = np.ascontiguousarray(ubg0, dtype=float)
        self.shift_w = np.ascontiguousarray(shift_w, dtype=np.intc)
        self.shift_g = np.ascontiguousarray(shift_g, dtype=np.intc)
        self.j_col, self.j_row = (np.ascontiguousarray(x, dtype=np.intc) for x in (jac_sparsity.colind(), jac_sparsity.row()))
        self.h_col, self.h_row = (np.ascontiguousarray(x, dtype=np.intc) for x in (hess_sparsity.colind(), hess_sparsity.row()))
        self.blocks = hessian_blocks(hess_sparsity)
        self.block_ptr = np.ascontiguousarray(np.cumsum([0] + [len(b) ** 2 for b in self.blocks]), dtype=np.intc)
        self.block_pos = np.ascontiguousarray(_block_positions(hess_sparsity, self.blocks), dtype=np.intc)
        self.plan = np.zeros(nw)
        self.lam_x = np.zeros(nw)
        self.lam_g = np.zeros(ng)
        # the step's outputs and parameters in one array (one copy hands them out): plan torques,
        # predicted speeds and energies drawn (N + 1 each, from the measured state; filled for a
        # fallback, else predicted when asked for), the parameter vector p
        self.out = np.zeros(3 * n + 2 + n_p)
        self.torque = self.out[:n]
        self.speeds = self.out[n:2 * n + 1]
        self.energies = self.out[2 * n + 1:3 * n + 2]
        self.p = self.out[3 * n + 2:]
        self.x_out = np.zeros(nw)
        self.dwork = np.zeros(1)
        self.iwork = np.zeros(1, dtype=np.intc)
        rec = CStep()
        rec.n, rec.ng, rec.np, rec.n_e, rec.n_hold = n, ng, n_p, n_e, n_hold
        rec.j_nnz, rec.h_nnz = jac_sparsity.nnz(), hess_sparsity.nnz()
        rec.speed_min, rec.speed_max = (float(x) for x in speed_range)
        rec.energy_scale, rec.limit_max = float(energy_scale), float(limit_max)
        rec.n_lines = len(limit_lines or [])
        rec.max_iter, rec.max_ls = options.max_iter, options.max_ls
        rec.convexify, rec.n_blocks = CONVEXIFY.index(options.convexify), len(self.blocks)
        for name in ("tol_pr", "tol_du", "min_step", "margin", "ls_beta", "ls_c1", "feas_tol", "newton_tol"):
            setattr(rec, name, float(getattr(options, name)))
        self.rec = rec
        self.options = options
        self._bind()

    def size_work(self, library) -> None:
        """Allocate the work arrays the C step needs (``ecb_work_sizes`` of the library)."""
        nd, ni = ctypes.c_long(), ctypes.c_long()
        library.ecb_work_sizes(self.rec.n, self.rec.ng, self.rec.j_nnz, self.rec.h_nnz, ctypes.byref(nd), ctypes.byref(ni))
        self.dwork = np.zeros(int(nd.value))
        self.iwork = np.zeros(int(ni.value), dtype=np.intc)
        self._bind()

    def _bind(self) -> None:
        rec = self.rec
        for name in self.ARRAYS + ("dwork",):
            setattr(rec, name, getattr(self, name).ctypes.data_as(_P))
        for name in ("shift_w", "shift_g", "j_col", "j_row", "h_col", "h_row", "iwork", "block_ptr", "block_pos"):
            setattr(rec, name, getattr(self, name).ctypes.data_as(_PI))


def hessian_blocks(sparsity: ca.Sparsity) -> list[list[int]]:
    """The diagonal blocks of a symmetric sparsity (connected components of its pattern), each
    made dense (a modified block may fill the entries the pattern leaves out).

    >>> hessian_blocks(ca.Sparsity.triplet(3, 3, [0, 1, 0, 2], [0, 0, 1, 2]))
    [[0, 1], [2]]
    """
    n = sparsity.size1()
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for r, c in zip(sparsity.row(), sparsity.get_col()):
        parent[root(r)] = root(c)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values())


def dense_blocks(sparsity: ca.Sparsity) -> ca.Sparsity:
    """The sparsity with each of its :func:`hessian_blocks` dense."""
    rows, cols = [], []
    for block in hessian_blocks(sparsity):
        for c in block:
            rows += block
            cols += [c] * len(block)
    return ca.Sparsity.triplet(sparsity.size1(), sparsity.size2(), rows, cols)


def _block_positions(sparsity: ca.Sparsity, blocks) -> list[int]:
    """Positions in the nonzeros of each block's entries, column-major; the pattern must hold
    every entry of its blocks (:func:`dense_blocks`)."""
    colind, row = sparsity.colind(), sparsity.row()
    where = {(row[i], c): i for c in range(sparsity.size2()) for i in range(colind[c], colind[c + 1])}
    try:
        return [where[(r, c)] for block in blocks for c in block for r in block]
    except KeyError:
        raise ValueError("the Hessian's pattern does not hold its diagonal blocks densely") from None


def reflect_blocks(hess: np.ndarray, blocks, margin: float) -> bool:
    """The diagonal blocks of the dense ``hess`` with their eigenvalues reflected (``|lambda|``,
    at least ``margin``), in place; whether one was changed."""
    changed = False
    for block in blocks:
        ix = np.ix_(block, block)
        ev, vec = np.linalg.eigh(hess[ix])
        changed = changed or bool(np.any(ev < margin))
        hess[ix] = (vec * np.maximum(np.abs(ev), margin)) @ vec.T
    return changed


def load_library(path: str | Path):
    """The compiled step: ``ctypes`` library with ``ecb_step`` and ``ecb_work_sizes`` typed."""
    lib = ctypes.CDLL(str(path))
    lib.ecb_step.argtypes = [ctypes.POINTER(CStep)]
    lib.ecb_step.restype = ctypes.c_int
    lib.ecb_work_sizes.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_long, ctypes.c_long,
                                   ctypes.POINTER(ctypes.c_long), ctypes.POINTER(ctypes.c_long)]
    lib.ecb_work_sizes.restype = ctypes.c_int
    return lib


# ------------------------------------------------------------------------------------------------
# numpy twin of nmpc_sqp.c
# ------------------------------------------------------------------------------------------------

@dataclass
class PythonFunctions:
    """The four CasADi functions of a configuration (virtual machine) and a QP solver cache."""

    fg: ca.Function
    derivs: ca.Function
    traj: ca.Function
    ff: ca.Function

    def __post_init__(self) -> None:
        self._qp: dict = {}
        self.keep_all_rows = False   # tests: pass every row to the QP
        self.rows_left_out = 0       # rows left out of the QPs so far (they cannot bind)

    def qp(self, n: int, m_rows: int) -> ca.Function:
        key = (n, m_rows)
        if key not in self._qp:
            self._qp[key] = ca.conic("ecb_qp", "daqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m_rows, n)},
                                     {"error_on_fail": False})
        return self._qp[key]


def _derivs(fns: PythonFunctions, z, p, lam_g):
    out = fns.derivs(z, p, lam_g)
    f, gf, g, jac, hess = (np.asarray(x, dtype=float) for x in out)
    vals = (f.item(), gf.reshape(-1), g.reshape(-1), jac.reshape(g.size, -1), hess)
    ok = np.isfinite(vals[0]) and all(np.all(np.isfinite(v)) for v in vals[1:])
    return vals, bool(ok)


def _fg(fns: PythonFunctions, z, p):
    f, g = fns.fg(z, p)
    f, g = np.asarray(f, dtype=float).item(), np.asarray(g, dtype=float).reshape(-1)
    return f, g, bool(np.isfinite(f) and np.all(np.isfinite(g)))


def _max_viol(x, lb, ub) -> float:
    return float(max(np.max(lb - x, initial=0.0), np.max(x - ub, initial=0.0)))


def _sum_viol(x, lb, ub) -> float:
    return float(np.sum(np.maximum(lb - x, 0.0)) + np.sum(np.maximum(x - ub, 0.0)))


def _positive_definite(hr, margin: float) -> bool:
    try:
        lower = np.linalg.cholesky(hr)
    except np.linalg.LinAlgError:
        return False
    return bool(np.all(np.diag(lower) ** 2 > margin))


def _condensed_qp(fns, n, z, lbx, ubx, lbg, ubg, vals, margin, convexify="reduced", blocks=()):
    """Step ``d``, QP multipliers ``(lam_x, lam_g)`` and whether the Hessian was modified, or
    None (QP failed). ``convexify`` as :data:`CONVEXIFY` (the blocks are changed in ``vals``)."""
    f, gf, g, jac, hess = vals
    jcv, jct = jac[:n, n:], jac[:n, :n]
    s_mat = np.linalg.solve(jcv, -jct)       # lower triangular in exact arithmetic
    s0 = np.linalg.solve(jcv, -g[:n])
    z_mat = np.vstack([np.eye(n), s_mat])
    blocks_changed = reflect_blocks(hess, blocks, margin) if convexify == "blocks" else False
    while True:
        hr = z_mat.T @ hess @ z_mat
        hr = 0.5 * (hr + hr.T)
        gr = z_mat.T @ (gf + hess[:, n:] @ s0)
        pd = _positive_definite(hr, margin)
        if pd or convexify != "blocks-when-needed" or blocks_changed:
            break
        blocks_changed = reflect_blocks(hess, blocks, margin) or True
    if not pd:
        ev, vec = np.linalg.eigh(hr)
        hr = (vec * np.maximum(np.abs(ev), margin)) @ vec.T
    jo = jac[n:]
    rows = np.vstack([s_mat, jo[:, :n] + jo[:, n:] @ s_mat])
    off = jo[:, n:] @ s0
    lba = np.concatenate([lbx[n:] - z[n:] - s0, lbg[n:] - g[n:] - off])
    uba = np.concatenate([ubx[n:] - z[n:] - s0, ubg[n:] - g[n:] - off])
    lo_t, hi_t = lbx[:n] - z[:n], ubx[:n] - z[:n]
    # a row that cannot bind for any step within the torque bounds is left out of the QP
    pos = rows > 0
    lo_sum = np.sum(np.where(pos, rows * lo_t, rows * hi_t), axis=1)
    hi_sum = np.sum(np.where(pos, rows * hi_t, rows * lo_t), axis=1)
    keep = ~((lba < uba) & (lo_sum >= lba) & (hi_sum <= uba)) | fns.keep_all_rows
    fns.rows_left_out += int(np.sum(~keep))
    solver = fns.qp(n, int(keep.sum()))
    res = solver(h=hr, g=gr, a=rows[keep], lba=np.maximum(lba[keep], -QP_INF), uba=np.minimum(uba[keep], QP_INF),
                 lbx=np.maximum(lo_t, -QP_INF), ubx=np.minimum(hi_t, QP_INF))
    dt = np.asarray(res["x"], dtype=float).reshape(-1)
    mu_t = np.asarray(res["lam_x"], dtype=float).reshape(-1)
    mu_a = np.zeros(rows.shape[0])
    mu_a[keep] = np.asarray(res["lam_a"], dtype=float).reshape(-1)
    if not (np.all(np.isfinite(dt)) and np.all(np.isfinite(mu_t)) and np.all(np.isfinite(mu_a))):
        return None
    if not solver.stats().get("success", False):
        return None
    d = np.concatenate([dt, s_mat @ dt + s0])
    mu_v, mu_o = mu_a[:n], mu_a[n:]
    r_v = (hess @ d + gf)[n:] + jo[:, n:].T @ mu_o + mu_v
    lam_c = np.linalg.solve(jcv.T, -r_v)
    return d, np.concatenate([mu_t, mu_v]), np.concatenate([lam_c, mu_o]), not pd or blocks_changed


def sqp_python(fns: PythonFunctions, n: int, p, z, lam_x, lam_g, lbx, ubx, lbg, ubg, opt: SqpOptions, blocks=()):
    """One SQP solve in the scaled variables: ``(z, lam_x, lam_g, status, iterations)``."""
    z, lam_x, lam_g = z.copy(), lam_x.copy(), lam_g.copy()
    sigma, dx_inf, it = 0.0, 0.0, 0
    vals, ok = _derivs(fns, z, p, lam_g)
    if not ok:
        return z, lam_x, lam_g, EVAL_ERROR, 0
    while True:
        f, gf, g, jac, _ = vals
        pr = max(_max_viol(z, lbx, ubx), _max_viol(g, lbg, ubg))
        du = float(np.max(np.abs(gf + jac.T @ lam_g + lam_x)))
        if pr < opt.tol_pr and du < opt.tol_du:
            return z, lam_x, lam_g, SOLVED, it
        if it >= opt.max_iter:
            return z, lam_x, lam_g, MAX_ITER, it
        if it >= 1 and dx_inf <= opt.min_step:
            return z, lam_x, lam_g, SMALL_STEP, it
        qp = _condensed_qp(fns, n, z, lbx, ubx, lbg, ubg, vals, opt.margin, opt.convexify, blocks)
        if qp is None:
            return z, lam_x, lam_g, QP_FAILED, it
        it += 1
        d, q_x, q_g, convexified = qp
        sigma = max(sigma, 1.01 * max(float(np.max(np.abs(q_x))), float(np.max(np.abs(q_g)))))
        l1_inf = _sum_viol(z, lbx, ubx) + _sum_viol(g, lbg, ubg)
        l1 = f + sigma * l1_inf
        tl1 = float(gf @ d) - sigma * l1_inf
        # a small full step of the exact Newton QP on a feasible point ends the solve (nmpc_sqp.c)
        newton = not convexified and float(np.max(np.abs(d))) <= opt.newton_tol
        t, cand = 1.0, None
        for ls in range(1, opt.max_ls + 1):
            zc = z + t * d
            if ls == 1 and not newton:
                cand, ok = _derivs(fns, zc, p, q_g)
                fc, gc = (cand[0], cand[2]) if ok else (np.nan, None)
            else:
                fc, gc, ok = _fg(fns, zc, p)
            if ok and fc + sigma * (_sum_viol(zc, lbx, ubx) + _sum_viol(gc, lbg, ubg)) <= l1 + t * opt.ls_c1 * tl1:
                if newton and ls == 1 and max(_max_viol(zc, lbx, ubx), _max_viol(gc, lbg, ubg)) < opt.tol_pr:
                    return zc, q_x, q_g, SMALL_STEP, it
                break
            if ls == opt.max_ls:
                break
            t *= opt.ls_beta
        if not ok:
            return z, lam_x, lam_g, EVAL_ERROR, it
        lam_x = (1.0 - t) * lam_x + t * q_x
        lam_g = (1.0 - t) * lam_g + t * q_g
        step = t * d
        z = z + step
        dx_inf = float(np.max(np.abs(step)))
        if t == 1.0 and not newton:
            vals = cand
        else:
            vals, ok = _derivs(fns, z, p, lam_g)
            if not ok:
                return z, lam_x, lam_g, EVAL_ERROR, it


def step_python(buf: StepBuffers, fns: PythonFunctions) -> int:
    """The controller step of ``nmpc_sqp.c`` (``ecb_step``) in numpy, on the same record: 0, or -1
    (nothing done) when the previews are not finite."""
    rec = buf.rec
    n, ng = rec.n, rec.ng
    p = buf.p
    if not np.all(np.isfinite(p[N_FIXED:])):
        return -1
    v0 = min(max(rec.speed_meas, rec.speed_min), rec.speed_max)
    budget = max(rec.energy_budget - rec.energy_meas, 0.0)
    p[:N_FIXED] = (v0, rec.energy_meas, rec.last_torque, rec.beta2, budget)
    lbx, ubx = buf.lbx0.copy(), buf.ubx0.copy()
    if rec.n_lines:
        lines = buf.lines.reshape(-1, 2)
        upper = float(np.max(lines[:, 0] * max(v0, 0.0) + lines[:, 1]))
        ubx[0] = max(min(max(upper, 0.0), rec.limit_max), 0.0)
    lbg, ubg = buf.lbg0.copy(), buf.ubg0.copy()
    ubg[n:n + rec.n_e] = budget / rec.energy_scale
    if rec.has_plan:
        x0 = np.clip(buf.plan[buf.shift_w], lbx, ubx)
        lx0 = buf.lam_x[buf.shift_w]
        lg0 = buf.lam_g[buf.shift_g]
        if rec.n_hold:
            lg0[ng - rec.n_hold:] = 0.0
    else:
        torque = np.clip(np.zeros(n), lbx[:n], ubx[:n])
        speeds = np.asarray(fns.traj(torque, p)[0], dtype=float).reshape(-1)[1:]
        x0 = np.clip(np.concatenate([torque, speeds]), lbx, ubx)
        lx0, lg0 = np.zeros(2 * n), np.zeros(ng)
    attempts = [_attempt(buf, fns, 0, x0, lx0, lg0, lbx, ubx, lbg, ubg)]
    if not _converged(attempts[0]):
        wf = np.asarray(fns.ff(p), dtype=float).reshape(-1)
        attempts.append(_attempt(buf, fns, 1, np.clip(wf, lbx, ubx), np.zeros(2 * n), np.zeros(ng), lbx, ubx, lbg, ubg))
    pick = next((i for i, a in enumerate(attempts) if _converged(a)), None)
    if pick is not None:
        rec.outcome = CONVERGED
    else:
        feasible = [i for i, a in enumerate(attempts) if a["feasible"]]
        if feasible:
            pick = min(feasible, key=lambda i: attempts[i]["f"])   # the first of equal costs, as in C
            rec.outcome = SUBOPTIMAL
        else:
            pick = len(attempts) - 1
            rec.outcome = FALLBACK
    a = attempts[pick]
    rec.status, rec.iterations, rec.attempts, rec.f = a["status"], a["iterations"], len(attempts), a["f"]
    usable = rec.outcome != FALLBACK
    if usable:
        buf.torque[:] = a["x"][:n]
        buf.lam_x[:] = a["lam_x"]
        buf.lam_g[:] = a["lam_g"]
    else:
        prev = np.concatenate([buf.plan[1:n], buf.plan[n - 1:n]]) if rec.has_plan else np.zeros(n)
        buf.torque[:] = np.clip(prev, lbx[:n], ubx[:n])
        buf.lam_x[:] = 0.0
        buf.lam_g[:] = 0.0
    buf.x_out[:] = a["x"]
    rec.predicted = int(not usable)
    if usable:
        buf.plan[:] = a["x"]
    else:
        predict(fns.traj, buf.out, n)
        buf.plan[:n] = buf.torque
        buf.plan[n:] = buf.speeds[1:]
    rec.has_plan = 1
    rec.last_torque = float(buf.torque[0])
    return 0


def predict(traj: ca.Function, out: np.ndarray, n: int) -> None:
    """Fill the speeds and energies of a step's output array (``StepBuffers.out`` layout) with the
    prediction of its torque plan from its parameters."""
    p = out[3 * n + 2:]
    v, e = traj(out[:n], p)
    out[n:2 * n + 1] = np.asarray(v, dtype=float).reshape(-1)
    out[2 * n + 1:3 * n + 2] = np.asarray(e, dtype=float).reshape(-1) - p[1]


def _attempt(buf: StepBuffers, fns, slot, x0, lx0, lg0, lbx, ubx, lbg, ubg) -> dict:
    rec, scale = buf.rec, buf.scale
    if rec.inject & (1 << slot):
        z, lam_x, lam_g, status, iters = np.full(2 * rec.n, np.nan), lx0 * scale, lg0.copy(), INJECTED, 0
    else:
        # the options as the record holds them (what the C step reads)
        values = {f.name: getattr(rec, f.name) for f in dataclasses.fields(SqpOptions)}
        values["convexify"] = CONVEXIFY[rec.convexify]
        z, lam_x, lam_g, status, iters = sqp_python(fns, rec.n, buf.p, x0 / scale, lx0 * scale, lg0.copy(),
                                                    lbx / scale, ubx / scale, lbg, ubg, SqpOptions(**values),
                                                    buf.blocks)
    x = z * scale
    f, g, ok = _fg(fns, z, buf.p)
    worst = max(_max_viol(x, lbx, ubx), _max_viol(g, lbg, ubg))
    feasible = bool(np.all(np.isfinite(x)) and ok and worst <= rec.feas_tol)
    return {"x": x, "f": f if ok else np.nan, "lam_x": lam_x / scale, "lam_g": lam_g, "status": status,
            "iterations": iters, "feasible": feasible}


def _converged(a: dict) -> bool:
    return a["status"] in (SOLVED, SMALL_STEP) and a["feasible"]
