/* The NMPC's solver and step in C: SQP with the QP condensed onto the torques.
 *
 * Compiled by ecobench/control/nmpc.py into one shared library per controller configuration,
 * linked with the CasADi-generated C of four functions of that configuration:
 *
 *   ecb_fg(w, p) -> (f, g)                               cost and constraints (line search)
 *   ecb_derivs(w, p, lam_g) -> (f, grad f, g, J, H)      J and H dense, column-major; H is the
 *                                                        Hessian of f + lam_g' g
 *   ecb_traj(T, p) -> (v[N+1], e[N+1])                   prediction of a torque plan (here for a
 *                                                        fallback's plan; else when asked for)
 *   ecb_ff(p) -> w                                       tracking feed-forward plan
 *
 * w = [T_0..T_{N-1} (scaled by T_max), v_1..v_N]; the first N rows of g are the dynamics
 * defects v_{k+1} - F(v_k, T_k). The algorithm, its numpy twin (the same steps, used without a
 * C compiler and as the test oracle) and the measurements behind its choices are described in
 * ecobench/control/nmpc_sqp.py; the step logic (warm start, retry, fallback) mirrors
 * nmpc_sqp.step_python.
 */

#include <math.h>
#include <string.h>
#include <daqp/api.h>

/* the generated code's types (CasADi's defaults) */
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif

#define ECB_N_SLOTS 2
#define ECB_N_FIXED 5   /* p = [v0, e0, T_prev, beta2, budget, v_ref[N], grade[N]] */

/* What a controller keeps between steps and exchanges with Python (field order and types mirror
 * nmpc_sqp.CStep). The arrays are owned by numpy; the library keeps no state of its own, so
 * controllers in different threads never share memory. */
typedef struct {
  /* sizes */
  int n, ng, np, n_e, n_hold;
  /* options */
  int max_iter, max_ls;
  double tol_pr, tol_du, min_step, margin, ls_beta, ls_c1, feas_tol, newton_tol;
  /* Hessian modification: 0 the reduced Hessian's eigenvalues reflected when it is not positive
   * definite; 1 the full Hessian's diagonal blocks reflected at every iteration (CasADi
   * sqpmethod's eigen-reflect); 2 the blocks reflected when the reduced Hessian is not positive
   * definite. Blocks: n_blocks dense diagonal blocks of H, block b's b_s^2 entries (column-major)
   * at positions block_pos[block_ptr[b]..block_ptr[b+1]) of H's nonzeros. */
  int convexify, n_blocks;
  const int *block_ptr, *block_pos;
  /* constant data (physical units) */
  const double *scale, *lbx0, *ubx0, *lbg0, *ubg0;
  const int *shift_w, *shift_g;
  /* CCS patterns of the derivatives' J (ng x nw) and H (nw x nw): column starts, row indices */
  int j_nnz, h_nnz;
  const int *j_col, *j_row, *h_col, *h_row;
  /* per-step inputs: the measured speed and energy drawn, beta2 and the previews (written into
   * p[N_FIXED:] by Python); the step fills p[0..4] = (v0, e0, T_prev, beta2, budget) */
  double *p;
  double speed_meas, energy_meas, beta2;
  /* the vehicle's speed range, the energy budget and its scale, the torque-limit envelope's lines
   * (slope, intercept pairs; n_lines 0 without one) and its ceiling */
  double speed_min, speed_max, energy_budget, energy_scale, limit_max;
  int n_lines;
  const double* lines;
  double last_torque;
  /* state between steps: plan and multipliers (physical units) */
  double *plan, *lam_x, *lam_g;
  int has_plan;
  /* outputs */
  double *torque, *speeds, *energies, *x_out;   /* energies: drawn over the plan (from e0) */
  int outcome, status, iterations, attempts;
  int predicted;   /* speeds and energies filled (a fallback's plan needs them; else the caller
                    * predicts the plan when it is asked for) */
  double f;
  /* tests: attempt number k (1-based) reports a solver error when bit k-1 is set */
  int inject;
  /* work */
  double *dwork;
  int *iwork;
} ecb_step_t;

/* ---------------------------------------------------------------------------------------------
 * CasADi-generated functions (same library) */
int ecb_fg(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int ecb_derivs(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int ecb_traj(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int ecb_ff(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int ecb_fg_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
int ecb_derivs_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
int ecb_traj_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
int ecb_ff_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

/* SQP statuses (nmpc_sqp.STATUS names them) */
enum { ECB_SOLVED = 0, ECB_SMALL_STEP = 1, ECB_MAX_ITER = 2, ECB_EVAL_ERROR = 3, ECB_QP_FAILED = 4,
       ECB_INJECTED = 5 };
/* step outcomes */
enum { ECB_CONVERGED = 0, ECB_SUBOPTIMAL = 1, ECB_FALLBACK = 2 };

/* ---------------------------------------------------------------------------------------------
 * Work: one pass counts (base NULL), the next hands out slices of the numpy buffers */
typedef struct { double* base; long used; } dpool_t;
typedef struct { int* base; long used; } ipool_t;

static double* dtake(dpool_t* p, long count) {
  double* out = p->base ? p->base + p->used : 0;
  p->used += count;
  return out;
}

typedef struct {
  casadi_int* gen_iw;
  double* gen_w;
  /* derivatives at the current point [0] and at the full-step candidate [1] */
  double *fk[2], *gf[2], *g[2], *J[2], *H[2];
  double *z, *zc, *gc, *d, *lam_x, *lam_g, *qlam_x, *qlam_g, *lbx, *ubx, *lbg, *ubg;
  double *S, *s0, *HZ, *Hr, *gr, *V, *ev, *tmp, *A, *bl, *bu, *qx, *qlam, *Jd, *rowbuf;
  double *bA, *bV, *bev, *be;   /* a Hessian block and its eigen-decomposition (convexify 1, 2) */
  int *sense, *keep;
  /* CCS patterns of J and H (derivs outputs 3 and 4): column starts and row indices */
  const int *j_col, *j_row, *h_col, *h_row;
  /* the attempts of one step */
  double *ax[ECB_N_SLOTS], *ag[ECB_N_SLOTS], *alx[ECB_N_SLOTS], *alg[ECB_N_SLOTS];
  double af[ECB_N_SLOTS];
  int astatus[ECB_N_SLOTS], aiter[ECB_N_SLOTS], afeas[ECB_N_SLOTS];
  int at_z;         /* the derivatives in slot 0 are those at z (after sqp) */
  int convexified;  /* the last QP's reduced Hessian was not positive definite */
  double *x0, *lx0, *lg0, *bx_lo, *bx_hi, *bg_lo, *bg_hi, *tq, *ws, *wf;
} work_t;

static void gen_sizes(casadi_int* n_iw, casadi_int* n_w) {
  casadi_int a, r, iw, w;
  *n_iw = 0;
  *n_w = 0;
#define ECB_MAX_WORK(fn) fn(&a, &r, &iw, &w); if (iw > *n_iw) *n_iw = iw; if (w > *n_w) *n_w = w;
  ECB_MAX_WORK(ecb_fg_work)
  ECB_MAX_WORK(ecb_derivs_work)
  ECB_MAX_WORK(ecb_traj_work)
  ECB_MAX_WORK(ecb_ff_work)
#undef ECB_MAX_WORK
}

/* returns (doubles, ints) used; with NULL buffers only counts */
static void layout(int n, int ng, long j_nnz, long h_nnz, double* dbase, int* ibase, work_t* k, long* nd, long* ni) {
  dpool_t dp = {dbase, 0};
  int nw = 2 * n, m = n + ng, i;
  casadi_int gen_iw, gen_w;
  long n_int;
  gen_sizes(&gen_iw, &gen_w);
  for (i = 0; i < 2; ++i) {
    k->fk[i] = dtake(&dp, 1);
    k->gf[i] = dtake(&dp, nw);
    k->g[i] = dtake(&dp, ng);
    k->J[i] = dtake(&dp, j_nnz);
    k->H[i] = dtake(&dp, h_nnz);
  }
  k->z = dtake(&dp, nw); k->zc = dtake(&dp, nw); k->d = dtake(&dp, nw);
  k->lam_x = dtake(&dp, nw); k->qlam_x = dtake(&dp, nw); k->lbx = dtake(&dp, nw); k->ubx = dtake(&dp, nw);
  k->gc = dtake(&dp, ng); k->lam_g = dtake(&dp, ng); k->qlam_g = dtake(&dp, ng);
  k->lbg = dtake(&dp, ng); k->ubg = dtake(&dp, ng);
  k->S = dtake(&dp, (long) n * n); k->s0 = dtake(&dp, n); k->HZ = dtake(&dp, (long) nw * n);
  k->Hr = dtake(&dp, (long) n * n); k->gr = dtake(&dp, n); k->V = dtake(&dp, (long) n * n);
  k->ev = dtake(&dp, n); k->tmp = dtake(&dp, nw); k->A = dtake(&dp, (long) (m - n) * n);
  k->bl = dtake(&dp, m); k->bu = dtake(&dp, m); k->qx = dtake(&dp, n); k->qlam = dtake(&dp, m);
  k->Jd = dtake(&dp, (long) ng * nw); k->rowbuf = dtake(&dp, n);
  k->bA = dtake(&dp, (long) nw * nw); k->bV = dtake(&dp, (long) nw * nw); k->bev = dtake(&dp, nw);
  k->be = dtake(&dp, nw);
  for (i = 0; i < ECB_N_SLOTS; ++i) {
    k->ax[i] = dtake(&dp, nw); k->alx[i] = dtake(&dp, nw);
    k->ag[i] = dtake(&dp, ng); k->alg[i] = dtake(&dp, ng);
  }
  k->x0 = dtake(&dp, nw); k->lx0 = dtake(&dp, nw); k->bx_lo = dtake(&dp, nw); k->bx_hi = dtake(&dp, nw);
  k->lg0 = dtake(&dp, ng); k->bg_lo = dtake(&dp, ng); k->bg_hi = dtake(&dp, ng);
  k->tq = dtake(&dp, n); k->ws = dtake(&dp, 2 * (n + 1)); k->wf = dtake(&dp, nw);
  k->gen_w = dtake(&dp, (long) gen_w + 1);
  *nd = dp.used;
  /* ints: the QP's constraint senses and kept rows, then the generated functions' casadi_int
   * work, aligned */
  n_int = 2 * m;
  k->sense = ibase;
  k->keep = ibase ? ibase + m : 0;
  {
    long per = (long) ((sizeof(casadi_int) + sizeof(int) - 1) / sizeof(int));
    long start = n_int + per;  /* room to align */
    if (ibase) {
      size_t addr = (size_t) (ibase + n_int);
      size_t al = sizeof(casadi_int);
      addr = (addr + al - 1) / al * al;
      k->gen_iw = (casadi_int*) addr;
    } else {
      k->gen_iw = 0;
    }
    n_int = start + per * ((long) gen_iw + 1);
  }
  *ni = n_int;
}

int ecb_work_sizes(int n, int ng, long j_nnz, long h_nnz, long* n_double, long* n_int) {
  work_t k;
  layout(n, ng, j_nnz, h_nnz, 0, 0, &k, n_double, n_int);
  return 0;
}

/* ---------------------------------------------------------------------------------------------
 * Small dense helpers (column-major: M[i + j * rows]) */
static double norm_inf(int n, const double* x) {
  double r = 0.0;
  int i;
  for (i = 0; i < n; ++i) {
    double a = fabs(x[i]);
    if (a > r || a != a) r = a;  /* NaN propagates */
  }
  return r;
}

static double max_viol(int n, const double* x, const double* lb, const double* ub) {
  double r = 0.0;
  int i;
  for (i = 0; i < n; ++i) {
    double v = lb[i] - x[i];
    if (x[i] - ub[i] > v) v = x[i] - ub[i];
    if (v > r || v != v) r = v;
  }
  return r;
}

static double sum_viol(int n, const double* x, const double* lb, const double* ub) {
  double r = 0.0;
  int i;
  for (i = 0; i < n; ++i) {
    if (x[i] < lb[i]) r += lb[i] - x[i];
    if (x[i] > ub[i]) r += x[i] - ub[i];
    if (x[i] != x[i]) r += x[i];
  }
  return r;
}

static int all_finite(int n, const double* x) {
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(x[i])) return 0;
  }
  return 1;
}

static double clip(double x, double lo, double hi) {
  return x < lo ? lo : (x > hi ? hi : x);
}

/* Cholesky of the symmetric n x n matrix A (only read); 1 when every pivot exceeds margin */
static int positive_definite(int n, const double* A, double* L, double margin) {
  int i, j, l;
  for (j = 0; j < n; ++j) {
    double dsum = A[j + j * n];
    for (l = 0; l < j; ++l) dsum -= L[j + l * n] * L[j + l * n];
    if (!(dsum > margin)) return 0;
    L[j + j * n] = sqrt(dsum);
    for (i = j + 1; i < n; ++i) {
      double s = A[i + j * n];
      for (l = 0; l < j; ++l) s -= L[i + l * n] * L[j + l * n];
      L[i + j * n] = s / L[j + j * n];
    }
  }
  return 1;
}

/* Eigen-decomposition of the symmetric n x n A (column-major, only read): eigenvalues in ev,
 * eigenvectors in the columns of V; e is n scratch. Householder reduction to tridiagonal form
 * and the implicit QL iteration (EISPACK tred2/tql2, as in JAMA). */
static void symmetric_eigen(int n, const double* A, double* V, double* d, double* e) {
  int i, j, k, l, m, iter;
  double f, g, h, hh, scale, tst1, eps = 2.220446049250313e-16;
#define VV(r, c) V[(r) + (c) * n]
  memcpy(V, A, sizeof(double) * n * n);
  for (j = 0; j < n; ++j) d[j] = VV(n - 1, j);
  for (i = n - 1; i > 0; --i) {
    scale = 0.0;
    h = 0.0;
    for (k = 0; k < i; ++k) scale += fabs(d[k]);
    if (scale == 0.0) {
      e[i] = d[i - 1];
      for (j = 0; j < i; ++j) {
        d[j] = VV(i - 1, j);
        VV(i, j) = 0.0;
        VV(j, i) = 0.0;
      }
    } else {
      for (k = 0; k < i; ++k) {
        d[k] /= scale;
        h += d[k] * d[k];
      }
      f = d[i - 1];
      g = sqrt(h);
      if (f > 0) g = -g;
      e[i] = scale * g;
      h = h - f * g;
      d[i - 1] = f - g;
      for (j = 0; j < i; ++j) e[j] = 0.0;
      for (j = 0; j < i; ++j) {
        f = d[j];
        VV(j, i) = f;
        g = e[j] + VV(j, j) * f;
        for (k = j + 1; k <= i - 1; ++k) {
          g += VV(k, j) * d[k];
          e[k] += VV(k, j) * f;
        }
        e[j] = g;
      }
      f = 0.0;
      for (j = 0; j < i; ++j) {
        e[j] /= h;
        f += e[j] * d[j];
      }
      hh = f / (h + h);
      for (j = 0; j < i; ++j) e[j] -= hh * d[j];
      for (j = 0; j < i; ++j) {
        f = d[j];
        g = e[j];
        for (k = j; k <= i - 1; ++k) VV(k, j) -= (f * e[k] + g * d[k]);
        d[j] = VV(i - 1, j);
        VV(i, j) = 0.0;
      }
    }
    d[i] = h;
  }
  for (i = 0; i < n - 1; ++i) {   /* accumulate the transformations */
    VV(n - 1, i) = VV(i, i);
    VV(i, i) = 1.0;
    h = d[i + 1];
    if (h != 0.0) {
      for (k = 0; k <= i; ++k) d[k] = VV(k, i + 1) / h;
      for (j = 0; j <= i; ++j) {
        g = 0.0;
        for (k = 0; k <= i; ++k) g += VV(k, i + 1) * VV(k, j);
        for (k = 0; k <= i; ++k) VV(k, j) -= g * d[k];
      }
    }
    for (k = 0; k <= i; ++k) VV(k, i + 1) = 0.0;
  }
  for (j = 0; j < n; ++j) {
    d[j] = VV(n - 1, j);
    VV(n - 1, j) = 0.0;
  }
  VV(n - 1, n - 1) = 1.0;
  e[0] = 0.0;
  /* implicit QL */
  for (i = 1; i < n; ++i) e[i - 1] = e[i];
  e[n - 1] = 0.0;
  f = 0.0;
  tst1 = 0.0;
  for (l = 0; l < n; ++l) {
    double t = fabs(d[l]) + fabs(e[l]);
    if (t > tst1) tst1 = t;
    m = l;
    while (m < n - 1 && fabs(e[m]) > eps * tst1) ++m;
    if (m > l) {
      iter = 0;
      do {
        double p, r, dl1, c, c2, c3, el1, s, s2;
        ++iter;
        g = d[l];
        p = (d[l + 1] - g) / (2.0 * e[l]);
        r = sqrt(p * p + 1.0);
        if (p < 0) r = -r;
        d[l] = e[l] / (p + r);
        d[l + 1] = e[l] * (p + r);
        dl1 = d[l + 1];
        h = g - d[l];
        for (i = l + 2; i < n; ++i) d[i] -= h;
        f += h;
        p = d[m];
        c = 1.0;
        c2 = c;
        c3 = c;
        el1 = e[l + 1];
        s = 0.0;
        s2 = 0.0;
        for (i = m - 1; i >= l; --i) {
          c3 = c2;
          c2 = c;
          s2 = s;
          g = c * e[i];
          h = c * p;
          r = sqrt(p * p + e[i] * e[i]);
          e[i + 1] = s * r;
          s = e[i] / r;
          c = p / r;
          p = c * d[i] - s * g;
          d[i + 1] = h + s * (c * g + s * d[i]);
          for (k = 0; k < n; ++k) {
            h = VV(k, i + 1);
            VV(k, i + 1) = s * VV(k, i) + c * h;
            VV(k, i) = c * VV(k, i) - s * h;
          }
        }
        p = -s * s2 * c3 * el1 * e[l] / dl1;
        e[l] = s * p;
        d[l] = c * p;
      } while (fabs(e[l]) > eps * tst1 && iter < 60);
    }
    d[l] = d[l] + f;
    e[l] = 0.0;
  }
#undef VV
}

/* for the tests: the eigen-decomposition above on an n x n column-major matrix */
int ecb_symmetric_eigen(int n, const double* A, double* V, double* ev, double* scratch) {
  symmetric_eigen(n, A, V, ev, scratch);
  return 0;
}

/* ---------------------------------------------------------------------------------------------
 * Generated-function calls */
static int eval_derivs(const ecb_step_t* s, work_t* k, const double* z, const double* lam_g, int slot) {
  const double* arg[3];
  double* res[5];
  arg[0] = z; arg[1] = s->p; arg[2] = lam_g;
  res[0] = k->fk[slot]; res[1] = k->gf[slot]; res[2] = k->g[slot]; res[3] = k->J[slot]; res[4] = k->H[slot];
  if (ecb_derivs(arg, res, k->gen_iw, k->gen_w, 0)) return 0;
  return isfinite(k->fk[slot][0]) && all_finite(2 * s->n, k->gf[slot]) && all_finite(s->ng, k->g[slot])
         && all_finite(s->j_nnz, k->J[slot]) && all_finite(s->h_nnz, k->H[slot]);
}

static int eval_fg(const ecb_step_t* s, work_t* k, const double* z, double* f, double* g) {
  const double* arg[2];
  double* res[2];
  arg[0] = z; arg[1] = s->p;
  res[0] = f; res[1] = g;
  if (ecb_fg(arg, res, k->gen_iw, k->gen_w, 0)) return 0;
  return isfinite(*f) && all_finite(s->ng, g);
}

static void eval_traj(const ecb_step_t* s, work_t* k, const double* torque, double* v, double* e) {
  const double* arg[2];
  double* res[2];
  arg[0] = torque; arg[1] = s->p;
  res[0] = v; res[1] = e;
  ecb_traj(arg, res, k->gen_iw, k->gen_w, 0);
}

static void eval_ff(const ecb_step_t* s, work_t* k, double* w) {
  const double* arg[1];
  double* res[1];
  arg[0] = s->p;
  res[0] = w;
  ecb_ff(arg, res, k->gen_iw, k->gen_w, 0);
}

/* The diagonal blocks of the Hessian in slot 0 with their eigenvalues reflected (|lambda|, at
 * least margin), in place: CasADi sqpmethod's eigen-reflect. Returns whether one was changed. */
static int reflect_blocks(const ecb_step_t* s, work_t* k) {
  double* Hz = k->H[0];
  int b, i, j, l, changed = 0;
  for (b = 0; b < s->n_blocks; ++b) {
    const int* pos = s->block_pos + s->block_ptr[b];
    int count = s->block_ptr[b + 1] - s->block_ptr[b], bs = 1;
    while (bs * bs < count) ++bs;
    for (i = 0; i < count; ++i) k->bA[i] = Hz[pos[i]];
    symmetric_eigen(bs, k->bA, k->bV, k->bev, k->be);
    for (i = 0; i < bs; ++i) {
      double e = fabs(k->bev[i]);
      if (k->bev[i] < s->margin) changed = 1;
      k->bev[i] = e > s->margin ? e : s->margin;
    }
    for (j = 0; j < bs; ++j) {
      for (i = 0; i < bs; ++i) {
        double acc = 0.0;
        for (l = 0; l < bs; ++l) acc += k->bV[i + l * bs] * k->bev[l] * k->bV[j + l * bs];
        Hz[pos[i + j * bs]] = acc;
      }
    }
  }
  return changed;
}

/* ---------------------------------------------------------------------------------------------
 * The condensed QP of one SQP iteration at the derivatives in slot 0: step d (nw) and the QP
 * multipliers (qlam_x, qlam_g). Returns 0 when the QP could not be solved.
 *
 * Structure used (checked by nmpc.py when it builds the functions): defect row k depends on T_k
 * and v_{k+1} (and v_k for k > 0) only, so J_cT is diagonal and J_cv lower bidiagonal. */
static int condensed_qp(const ecb_step_t* s, work_t* k) {
  const int n = s->n, ng = s->ng, nw = 2 * n, no = ng - n;
  const double *Jz = k->J[0], *Hz = k->H[0], *gf = k->gf[0], *g = k->g[0];
  const int *jc = k->j_col, *jr = k->j_row, *hc = k->h_col, *hr = k->h_row;
  double *S = k->S, *s0 = k->s0, *HZ = k->HZ, *Hr = k->Hr, *gr = k->gr, *A = k->A, *Jd = k->Jd;
  int i, j, l, r, m_kept, idx, pass, not_pd, blocks_changed = 0;
#define JD(row, col) Jd[(row) + (long) (col) * ng]
  if (s->convexify == 1) blocks_changed = reflect_blocks(s, k);
  /* J dense (zeros where the pattern has none) */
  memset(Jd, 0, sizeof(double) * ng * nw);
  for (j = 0; j < nw; ++j) {
    for (idx = jc[j]; idx < jc[j + 1]; ++idx) JD(jr[idx], j) = Jz[idx];
  }
  /* linearised defects J_cv dv + J_cT dT + c = 0: dv = S dT + s0, S lower triangular; dv_r =
   * (-J(r, T_r) dT_r - J(r, v_{r-1}) dv_{r-1} - c_r) / J(r, v_r) */
  for (r = 0; r < n; ++r) {
    k->rowbuf[r] = 1.0 / JD(r, n + r);
    k->ev[r] = r > 0 ? -JD(r, n + r - 1) * k->rowbuf[r] : 0.0;
  }
  for (i = 0; i < n; ++i) {
    for (r = 0; r < i; ++r) S[r + i * n] = 0.0;
    S[i + i * n] = -JD(i, i) * k->rowbuf[i];
    for (r = i + 1; r < n; ++r) S[r + i * n] = k->ev[r] * S[r - 1 + i * n];
  }
  s0[0] = -g[0] * k->rowbuf[0];
  for (r = 1; r < n; ++r) s0[r] = -g[r] * k->rowbuf[r] + k->ev[r] * s0[r - 1];
  pass = 0;
condense:
  /* H Z with Z = [I; S] (nw x n), from the sparse H */
  memset(HZ, 0, sizeof(double) * nw * n);
  for (j = 0; j < n; ++j) {
    for (idx = hc[j]; idx < hc[j + 1]; ++idx) HZ[hr[idx] + (long) j * nw] = Hz[idx];
  }
  for (l = 0; l < n; ++l) {
    for (idx = hc[n + l]; idx < hc[n + l + 1]; ++idx) {
      double h = Hz[idx];
      int row = (int) hr[idx];
      for (j = 0; j <= l; ++j) HZ[row + (long) j * nw] += h * S[l + j * n];
    }
  }
  /* reduced Hessian Z' H Z (symmetrised) and gradient Z' (gf + H z0), z0 = [0; s0] */
  for (j = 0; j < n; ++j) {
    for (i = 0; i < n; ++i) {
      double acc = HZ[i + (long) j * nw];
      for (l = i; l < n; ++l) acc += S[l + i * n] * HZ[n + l + (long) j * nw];
      Hr[i + j * n] = acc;
    }
  }
  for (j = 0; j < n; ++j) {
    for (i = j + 1; i < n; ++i) {
      double a = 0.5 * (Hr[i + j * n] + Hr[j + i * n]);
      Hr[i + j * n] = a;
      Hr[j + i * n] = a;
    }
  }
  memcpy(k->tmp, gf, sizeof(double) * nw);
  for (l = 0; l < n; ++l) {
    for (idx = hc[n + l]; idx < hc[n + l + 1]; ++idx) k->tmp[hr[idx]] += Hz[idx] * s0[l];
  }
  for (i = 0; i < n; ++i) {
    double acc = k->tmp[i];
    for (l = i; l < n; ++l) acc += S[l + i * n] * k->tmp[n + l];
    gr[i] = acc;
  }
  /* convexify: a reduced Hessian that is not positive definite gets its eigenvalues reflected
   * (|lambda|, at least margin) */
  not_pd = !positive_definite(n, Hr, k->V, s->margin);
  if (not_pd && s->convexify == 2 && pass == 0) {   /* the blocks reflected, condensed again */
    blocks_changed = reflect_blocks(s, k);
    pass = 1;
    goto condense;
  }
  k->convexified = not_pd || blocks_changed;   /* not the exact Newton QP */
  if (not_pd) {
    symmetric_eigen(n, Hr, k->V, k->ev, k->HZ);   /* HZ is no longer needed: scratch */
    for (i = 0; i < n; ++i) {
      double e = fabs(k->ev[i]);
      k->ev[i] = e > s->margin ? e : s->margin;
    }
    for (j = 0; j < n; ++j) {
      for (i = 0; i < n; ++i) {
        double acc = 0.0;
        for (l = 0; l < n; ++l) acc += k->V[i + l * n] * k->ev[l] * k->V[j + l * n];
        Hr[i + j * n] = acc;
      }
    }
  }
  /* bounds on the torque step, then the general rows: speeds (S dT), the other constraints
   * (J_o Z dT). A row that cannot bind for any step within the torque bounds is left out of the
   * QP (its multiplier is zero): the same solution, a smaller QP. */
  for (i = 0; i < n; ++i) {
    k->bl[i] = k->lbx[i] - k->z[i];
    k->bu[i] = k->ubx[i] - k->z[i];
  }
  m_kept = n;
  for (r = 0; r < n + no; ++r) {
    double lo, hi, lo_sum = 0.0, hi_sum = 0.0;
    double* a = k->rowbuf;
    if (r < n) {
      for (j = 0; j < n; ++j) a[j] = S[r + j * n];
      lo = k->lbx[n + r] - k->z[n + r] - s0[r];
      hi = k->ubx[n + r] - k->z[n + r] - s0[r];
    } else {
      int row = r;   /* g row n + (r - n) = r */
      double off = 0.0;
      for (l = 0; l < n; ++l) off += JD(row, n + l) * s0[l];
      for (j = 0; j < n; ++j) {
        double acc = JD(row, j);
        for (l = j; l < n; ++l) acc += JD(row, n + l) * S[l + j * n];
        a[j] = acc;
      }
      lo = k->lbg[row] - g[row] - off;
      hi = k->ubg[row] - g[row] - off;
    }
    for (j = 0; j < n; ++j) {
      if (a[j] > 0) {
        lo_sum += a[j] * k->bl[j];
        hi_sum += a[j] * k->bu[j];
      } else {
        lo_sum += a[j] * k->bu[j];
        hi_sum += a[j] * k->bl[j];
      }
    }
    k->keep[r] = !(lo < hi && lo_sum >= lo && hi_sum <= hi);
    if (!k->keep[r]) continue;
    memcpy(A + (long) (m_kept - n) * n, a, sizeof(double) * n);   /* daqp: A row-major */
    k->bl[m_kept] = lo;
    k->bu[m_kept] = hi;
    ++m_kept;
  }
  for (i = 0; i < m_kept; ++i) {
    if (k->bl[i] < -DAQP_INF) k->bl[i] = -DAQP_INF;
    if (k->bu[i] > DAQP_INF) k->bu[i] = DAQP_INF;
    k->sense[i] = k->bl[i] == k->bu[i] ? (ACTIVE | IMMUTABLE) : 0;
  }
  {
    DAQPProblem qp;
    DAQPWorkspace work;
    DAQPSettings settings;
    DAQPResult res;
    int flag;
    memset(&work, 0, sizeof(work));
    daqp_default_settings(&settings);
    qp.n = n;
    qp.m = m_kept;
    qp.ms = n;
    qp.H = Hr;
    qp.f = gr;
    qp.A = A;
    qp.bupper = k->bu;
    qp.blower = k->bl;
    qp.sense = k->sense;
    res.x = k->qx;
    res.lam = k->qlam;
    work.settings = &settings;
    flag = setup_daqp(&qp, &work, &res.setup_time);
    if (flag < 0) {
      work.settings = 0;
      free_daqp_workspace(&work);
      free_daqp_ldp(&work);
      return 0;
    }
    daqp_solve(&res, &work);
    work.settings = 0;
    free_daqp_workspace(&work);
    free_daqp_ldp(&work);
    if (res.exitflag != EXIT_OPTIMAL || !all_finite(n, k->qx) || !all_finite(m_kept, k->qlam)) return 0;
  }
  /* the multipliers of all rows (zero for the rows left out), in qlam_x = [mu_T; mu_v] and the
   * tail of qlam_g = [lam_c; mu_o] */
  for (i = 0; i < n; ++i) k->qlam_x[i] = k->qlam[i];
  {
    int kept = n;
    for (r = 0; r < n + no; ++r) {
      double mu = k->keep[r] ? k->qlam[kept++] : 0.0;
      if (r < n) k->qlam_x[n + r] = mu; else k->qlam_g[r] = mu;
    }
  }
  /* full step, and the defects' multipliers from the stationarity of the speeds:
   * (H d + gf)_v + J_cv' lam_c + J_ov' mu_o + mu_v = 0, J_cv' upper bidiagonal */
  for (i = 0; i < n; ++i) k->d[i] = k->qx[i];
  for (r = 0; r < n; ++r) {
    double acc = s0[r];
    for (j = 0; j <= r; ++j) acc += S[r + j * n] * k->qx[j];
    k->d[n + r] = acc;
  }
  for (j = 0; j < n; ++j) {
    double acc = gf[n + j] + k->qlam_x[n + j];
    for (idx = hc[n + j]; idx < hc[n + j + 1]; ++idx) acc += Hz[idx] * k->d[hr[idx]];   /* H symmetric */
    for (r = n; r < ng; ++r) acc += JD(r, n + j) * k->qlam_g[r];
    k->tmp[j] = acc;
  }
  k->qlam_g[n - 1] = -k->tmp[n - 1] / JD(n - 1, 2 * n - 1);
  for (j = n - 2; j >= 0; --j) k->qlam_g[j] = (-k->tmp[j] - JD(j + 1, n + j) * k->qlam_g[j + 1]) / JD(j, n + j);
#undef JD
  return 1;
}

/* swap derivative slots 0 and 1 */
static void swap_slots(work_t* k) {
  double* t;
#define ECB_SWAP(a) t = a[0]; a[0] = a[1]; a[1] = t;
  ECB_SWAP(k->fk) ECB_SWAP(k->gf) ECB_SWAP(k->g) ECB_SWAP(k->J) ECB_SWAP(k->H)
#undef ECB_SWAP
}

/* One SQP solve in the scaled variables from k->z, k->lam_x, k->lam_g within the bounds
 * k->lbx..k->ubg. Leaves the iterate there and returns the status; *iters counts QPs. */
static int sqp(const ecb_step_t* s, work_t* k, int* iters) {
  const int n = s->n, ng = s->ng, nw = 2 * n;
  double sigma = 0.0, dx_inf = 0.0;
  int it = 0, i;
  *iters = 0;
  k->at_z = 1;
  if (!eval_derivs(s, k, k->z, k->lam_g, 0)) {
    k->at_z = 0;
    return ECB_EVAL_ERROR;
  }
  while (1) {
    double pr, du, l1_inf, l1, tl1, t, fc = 0.0;
    int ls, ok = 0, newton;
    const double *gf = k->gf[0], *g = k->g[0], *J = k->J[0];
    /* convergence: primal feasibility and stationarity of the Lagrangian */
    for (i = 0; i < nw; ++i) {
      double acc = gf[i] + k->lam_x[i];
      int idx;
      for (idx = k->j_col[i]; idx < k->j_col[i + 1]; ++idx) acc += J[idx] * k->lam_g[k->j_row[idx]];
      k->tmp[i] = acc;
    }
    pr = max_viol(nw, k->z, k->lbx, k->ubx);
    {
      double prg = max_viol(ng, g, k->lbg, k->ubg);
      if (prg > pr || prg != prg) pr = prg;
    }
    du = norm_inf(nw, k->tmp);
    if (pr < s->tol_pr && du < s->tol_du) { *iters = it; return ECB_SOLVED; }
    if (it >= s->max_iter) { *iters = it; return ECB_MAX_ITER; }
    if (it >= 1 && dx_inf <= s->min_step) { *iters = it; return ECB_SMALL_STEP; }
    if (!condensed_qp(s, k)) { *iters = it; return ECB_QP_FAILED; }
    ++it;
    /* l1 merit line search (Armijo, backtracking) */
    {
      double qmax = norm_inf(nw, k->qlam_x), qg = norm_inf(ng, k->qlam_g);
      if (qg > qmax) qmax = qg;
      if (1.01 * qmax > sigma) sigma = 1.01 * qmax;
    }
    l1_inf = sum_viol(nw, k->z, k->lbx, k->ubx) + sum_viol(ng, g, k->lbg, k->ubg);
    l1 = k->fk[0][0] + sigma * l1_inf;
    tl1 = -sigma * l1_inf;
    for (i = 0; i < nw; ++i) tl1 += gf[i] * k->d[i];
    /* a small step of the exact Newton QP (reduced Hessian positive definite, not changed) ends
     * the solve when it is taken in full on a feasible point: near the solution the error after
     * such a step is of the order of the step squared */
    newton = !k->convexified && norm_inf(nw, k->d) <= s->newton_tol;
    t = 1.0;
    for (ls = 1; ls <= s->max_ls; ++ls) {
      for (i = 0; i < nw; ++i) k->zc[i] = k->z[i] + t * k->d[i];
      if (ls == 1 && !newton) {  /* the full step is usually taken: its derivatives serve the next iteration */
        ok = eval_derivs(s, k, k->zc, k->qlam_g, 1);
        if (ok) { fc = k->fk[1][0]; memcpy(k->gc, k->g[1], sizeof(double) * ng); }
      } else {
        ok = eval_fg(s, k, k->zc, &fc, k->gc);
      }
      if (ok && fc + sigma * (sum_viol(nw, k->zc, k->lbx, k->ubx) + sum_viol(ng, k->gc, k->lbg, k->ubg))
                    <= l1 + t * s->ls_c1 * tl1) {
        if (newton && ls == 1 && max_viol(nw, k->zc, k->lbx, k->ubx) < s->tol_pr
            && max_viol(ng, k->gc, k->lbg, k->ubg) < s->tol_pr) {
          memcpy(k->z, k->zc, sizeof(double) * nw);
          memcpy(k->lam_x, k->qlam_x, sizeof(double) * nw);
          memcpy(k->lam_g, k->qlam_g, sizeof(double) * ng);
          k->fk[0][0] = fc;                      /* the final cost and constraints (attempt reads them) */
          memcpy(k->g[0], k->gc, sizeof(double) * ng);
          *iters = it;
          return ECB_SMALL_STEP;
        }
        break;
      }
      if (ls == s->max_ls) break;   /* not sufficient decrease: the last candidate is taken */
      t *= s->ls_beta;
    }
    if (!ok) { *iters = it; return ECB_EVAL_ERROR; }  /* the iterate stays at the last good point */
    for (i = 0; i < nw; ++i) k->lam_x[i] = (1.0 - t) * k->lam_x[i] + t * k->qlam_x[i];
    for (i = 0; i < ng; ++i) k->lam_g[i] = (1.0 - t) * k->lam_g[i] + t * k->qlam_g[i];
    dx_inf = 0.0;
    for (i = 0; i < nw; ++i) {
      double step = t * k->d[i];
      k->z[i] += step;
      if (fabs(step) > dx_inf) dx_inf = fabs(step);
    }
    if (t == 1.0 && !newton) {   /* the candidate's derivatives, at lam_g = qlam_g */
      swap_slots(k);
    } else if (!eval_derivs(s, k, k->z, k->lam_g, 0)) {
      *iters = it;
      k->at_z = 0;
      return ECB_EVAL_ERROR;
    }
  }
}

/* ---------------------------------------------------------------------------------------------
 * The controller step (nmpc_sqp.step_python is the same logic in numpy) */
static void attempt(const ecb_step_t* s, work_t* k, int slot, const double* x0, const double* lx0,
                    const double* lg0) {
  const int n = s->n, ng = s->ng, nw = 2 * n;
  int i, status, iters;
  double worst;
  for (i = 0; i < nw; ++i) {
    k->lbx[i] = k->bx_lo[i] / s->scale[i];
    k->ubx[i] = k->bx_hi[i] / s->scale[i];
    k->z[i] = x0[i] / s->scale[i];
    k->lam_x[i] = lx0[i] * s->scale[i];
  }
  for (i = 0; i < ng; ++i) {
    k->lbg[i] = k->bg_lo[i];
    k->ubg[i] = k->bg_hi[i];
    k->lam_g[i] = lg0[i];
  }
  if (s->inject & (1 << slot)) {
    status = ECB_INJECTED;
    iters = 0;
    k->at_z = 0;
    for (i = 0; i < nw; ++i) k->z[i] = NAN;
  } else {
    status = sqp(s, k, &iters);
  }
  /* the iterate in physical units, its cost and constraints */
  for (i = 0; i < nw; ++i) {
    k->ax[slot][i] = k->z[i] * s->scale[i];
    k->alx[slot][i] = k->lam_x[i] / s->scale[i];
  }
  for (i = 0; i < ng; ++i) k->alg[slot][i] = k->lam_g[i];
  if (k->at_z) {   /* the cost and constraints at the iterate are known */
    k->af[slot] = k->fk[0][0];
    memcpy(k->ag[slot], k->g[0], sizeof(double) * ng);
  } else if (!eval_fg(s, k, k->z, &k->af[slot], k->ag[slot])) {
    k->af[slot] = NAN;
  }
  worst = max_viol(nw, k->ax[slot], k->bx_lo, k->bx_hi);
  {
    double wg = max_viol(ng, k->ag[slot], k->bg_lo, k->bg_hi);
    if (wg > worst || wg != wg) worst = wg;
  }
  k->afeas[slot] = all_finite(nw, k->ax[slot]) && isfinite(k->af[slot]) && worst <= s->feas_tol;
  k->astatus[slot] = status;
  k->aiter[slot] = iters;
}

static int converged(const work_t* k, int slot) {
  return (k->astatus[slot] == ECB_SOLVED || k->astatus[slot] == ECB_SMALL_STEP) && k->afeas[slot];
}

int ecb_step(ecb_step_t* s) {
  const int n = s->n, ng = s->ng, nw = 2 * n;
  work_t k;
  long nd, ni;
  int i, pick = -1, n_att, usable;
  double v0, budget, ub_t0, ub_e;
  /* the previews must be finite (the caller raises) */
  if (!all_finite(s->np - ECB_N_FIXED, s->p + ECB_N_FIXED)) return -1;
  layout(n, ng, s->j_nnz, s->h_nnz, s->dwork, s->iwork, &k, &nd, &ni);
  k.j_col = s->j_col; k.j_row = s->j_row; k.h_col = s->h_col; k.h_row = s->h_row;
  /* a noisy sensor may read below 0 or above v_max; the bike itself cannot be there */
  v0 = s->speed_meas < s->speed_min ? s->speed_min : s->speed_meas;
  v0 = v0 > s->speed_max ? s->speed_max : v0;
  budget = s->energy_budget - s->energy_meas;
  budget = budget > 0.0 ? budget : 0.0;
  s->p[0] = v0;
  s->p[1] = s->energy_meas;
  s->p[2] = s->last_torque;
  s->p[3] = s->beta2;
  s->p[4] = budget;
  /* this step's bounds: the constant ones, the first torque's limit at the measured speed (the
   * exact envelope of [torque_limit], the later ones its smooth version inside the problem) and
   * the energy rows' bound */
  ub_t0 = s->ubx0[0];
  if (s->n_lines > 0) {
    double vv = v0 > 0.0 ? v0 : 0.0, upper = -INFINITY;
    for (i = 0; i < s->n_lines; ++i) {
      double lim = s->lines[2 * i] * vv + s->lines[2 * i + 1];
      if (lim > upper) upper = lim;
    }
    upper = upper > 0.0 ? upper : 0.0;
    upper = upper < s->limit_max ? upper : s->limit_max;
    ub_t0 = upper > 0.0 ? upper : 0.0;
  }
  ub_e = budget / s->energy_scale;
  memcpy(k.bx_lo, s->lbx0, sizeof(double) * nw);
  memcpy(k.bx_hi, s->ubx0, sizeof(double) * nw);
  k.bx_hi[0] = ub_t0;
  memcpy(k.bg_lo, s->lbg0, sizeof(double) * ng);
  memcpy(k.bg_hi, s->ubg0, sizeof(double) * ng);
  for (i = 0; i < s->n_e; ++i) k.bg_hi[n + i] = ub_e;
  /* warm start: the shifted previous solution and multipliers, else a coasting plan */
  if (s->has_plan) {
    for (i = 0; i < nw; ++i) {
      k.x0[i] = clip(s->plan[s->shift_w[i]], k.bx_lo[i], k.bx_hi[i]);
      k.lx0[i] = s->lam_x[s->shift_w[i]];
    }
    for (i = 0; i < ng; ++i) k.lg0[i] = s->lam_g[s->shift_g[i]];
    for (i = ng - s->n_hold; i < ng; ++i) k.lg0[i] = 0.0;
  } else {
    for (i = 0; i < n; ++i) k.tq[i] = clip(0.0, k.bx_lo[i], k.bx_hi[i]);
    eval_traj(s, &k, k.tq, k.ws, k.ws + n + 1);
    for (i = 0; i < n; ++i) {
      k.x0[i] = k.tq[i];
      k.x0[n + i] = clip(k.ws[1 + i], k.bx_lo[n + i], k.bx_hi[n + i]);
    }
    memset(k.lx0, 0, sizeof(double) * nw);
    memset(k.lg0, 0, sizeof(double) * ng);
  }
  attempt(s, &k, 0, k.x0, k.lx0, k.lg0);
  n_att = 1;
  if (!converged(&k, 0)) {
    /* the warm start can sit on a plateau (braking at rest does nothing): once more from the
     * tracking feed-forward plan */
    eval_ff(s, &k, k.wf);
    for (i = 0; i < nw; ++i) k.x0[i] = clip(k.wf[i], k.bx_lo[i], k.bx_hi[i]);
    memset(k.lx0, 0, sizeof(double) * nw);
    memset(k.lg0, 0, sizeof(double) * ng);
    attempt(s, &k, 1, k.x0, k.lx0, k.lg0);
    n_att = 2;
  }
  /* the first converged attempt, else the feasible one with the lowest cost, else the last */
  for (i = 0; i < n_att && pick < 0; ++i) {
    if (converged(&k, i)) { pick = i; s->outcome = ECB_CONVERGED; }
  }
  if (pick < 0) {
    for (i = 0; i < n_att; ++i) {
      if (k.afeas[i] && (pick < 0 || k.af[i] < k.af[pick])) pick = i;
    }
    if (pick >= 0) s->outcome = ECB_SUBOPTIMAL;
  }
  if (pick < 0) { pick = n_att - 1; s->outcome = ECB_FALLBACK; }
  s->status = k.astatus[pick];
  s->iterations = k.aiter[pick];
  s->attempts = n_att;
  s->f = k.af[pick];
  usable = s->outcome != ECB_FALLBACK;
  if (usable) {
    for (i = 0; i < n; ++i) s->torque[i] = k.ax[pick][i];
    memcpy(s->lam_x, k.alx[pick], sizeof(double) * nw);
    memcpy(s->lam_g, k.alg[pick], sizeof(double) * ng);
  } else {
    /* no feasible plan: the shifted previous plan clipped to this step's bounds */
    for (i = 0; i < n; ++i) {
      double prev = s->has_plan ? s->plan[i + 1 < n ? i + 1 : n - 1] : 0.0;
      s->torque[i] = clip(prev, k.bx_lo[i], k.bx_hi[i]);
    }
    memset(s->lam_x, 0, sizeof(double) * nw);
    memset(s->lam_g, 0, sizeof(double) * ng);
  }
  memcpy(s->x_out, k.ax[pick], sizeof(double) * nw);
  s->predicted = !usable;
  if (usable) {
    memcpy(s->plan, k.ax[pick], sizeof(double) * nw);
  } else {
    eval_traj(s, &k, s->torque, s->speeds, s->energies);
    for (i = 0; i <= n; ++i) s->energies[i] -= s->p[1];   /* drawn from the measured state on */
    for (i = 0; i < n; ++i) {
      s->plan[i] = s->torque[i];
      s->plan[n + i] = s->speeds[1 + i];
    }
  }
  s->has_plan = 1;
  s->last_torque = s->torque[0];
  return 0;
}
