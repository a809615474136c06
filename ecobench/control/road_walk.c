/* The road forecast's walk with the SoC and the temperatures followed, as C.
 *
 * ecobench/control/road_forecast.py, RoadForecast._walk (the "hot" walk: SoC tables with
 * temperature corners, the pack's charge and its thermal networks) walks every beta2 of the grid
 * at once in numpy. This file walks one beta2 at a time with the same operations in the same
 * order, element by element: np.interp's own loop for the pack's charge, the forecast's
 * interpolation over SoC and its mixing of the temperature corners, the Foster networks' step with
 * libm's exp (the one Python's math.exp calls). It is compiled without floating-point
 * contraction, so every number is the numpy walk's to the bit (tests/unit/test_road_walk.py).
 *
 * Return codes: 0 done; 1 the inverter temperature left its R_ds_on table's range (the caller
 * runs the numpy walk, which raises the lookup's own error); 2 the walk did not end.
 */
#include <math.h>
#include <stddef.h>

typedef struct {
    int n_beta2;
    /* the chunks of one period of the road: key index and duration (s) */
    int n_chunks;
    const int *chunk_key;
    const double *chunk_dur;
    /* per key: SoC knots (count, offset into soc), temperature corners, offset of its table
     * (rows x corners x beta2 x SoC, C order) into table, and its road's factor */
    const int *key_nsoc;
    const int *key_soc_off;
    const double *soc;
    const int *key_corners;
    const long long *key_table_off;
    const double *table;
    const double *key_factor;
    /* the pack's charge: np.interp tables SoC grid <-> cumulative energy (Ws) */
    int n_grid;
    const double *grid;
    const double *cum_ws;
    /* the thermal networks */
    int n_bs;
    const double *b_r;
    const double *b_tau;
    int n_is;
    const double *i_r;
    const double *i_tau;
    double amb_b, amb_i, tb0, ti0;
    int n_knots;
    const double *knots;
    /* the inverter weight: 0 when none, else (R_ds_on(t) - f0) / (f1 - f0) on its table */
    int wi_kind;
    int n_rds;
    const double *rds_x;
    const double *rds_y;
    double rds_low, rds_high, f0, f1;
} Walk;

#define MAX_STAGES 16
#define POWER 0
#define SPEED 1
#define BATTERY_LOSS 2
#define INVERTER_LOSS 3

/* np.interp at one point (numpy's arr_interp: the knot's value on a knot, slope * (x - x_j) + y_j
 * between knots, the ends held) */
static double np_interp(double x, const double *xp, const double *fp, int n)
{
    if (isnan(x))
        return x;
    if (n == 1)
        return fp[0];
    if (x < xp[0])
        return fp[0];
    if (x > xp[n - 1])
        return fp[n - 1];
    int lo = 0, hi = n; /* first index with xp > x */
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (xp[mid] <= x)
            lo = mid + 1;
        else
            hi = mid;
    }
    int j = lo - 1;
    if (j == n - 1 || xp[j] == x)
        return fp[j];
    double slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
    double out = slope * (x - xp[j]) + fp[j];
    if (isnan(out)) {
        out = slope * (x - xp[j + 1]) + fp[j + 1];
        if (isnan(out) && fp[j] == fp[j + 1])
            out = fp[j];
    }
    return out;
}

/* PackCharge.soc_after */
static double soc_after(const Walk *w, double s, double energy_ws)
{
    double c = np_interp(s, w->grid, w->cum_ws, w->n_grid);
    return np_interp(c - energy_ws, w->cum_ws, w->grid, w->n_grid);
}

/* Where road_forecast._interp_rows reads a SoC x on knots xs[0..m): the end held (edge -1 / +1),
 * else between knots k - 1 and k at weight wt. Found once per SoC, used for every row and corner. */
typedef struct {
    int edge, k;
    double wt;
} SocAt;

static SocAt soc_at(double x, const double *xs, int m)
{
    SocAt a = {0, 1, 0.0};
    if (m == 1 || x <= xs[0]) {
        a.edge = -1;
        return a;
    }
    if (x >= xs[m - 1]) {
        a.edge = 1;
        return a;
    }
    for (int i = 1; i < m - 1; i++)
        if (xs[i] <= x)
            a.k++;
    a.wt = (x - xs[a.k - 1]) / (xs[a.k] - xs[a.k - 1]);
    return a;
}

static double interp_row(SocAt a, const double *row, int m)
{
    if (a.edge)
        return a.edge < 0 ? row[0] : row[m - 1];
    double lo = row[a.k - 1];
    return lo + a.wt * (row[a.k] - lo);
}

/* road_forecast._mix_rows for one row of one key at one beta2, the SoC placed by soc_at */
static double mix(const Walk *w, int key, int row, int b, SocAt a, int j, double share, double wi)
{
    int m = w->key_nsoc[key], corners = w->key_corners[key], nb = w->n_beta2;
    const double *t = w->table + w->key_table_off[key];
#define AT(c) interp_row(a, t + ((size_t)(row * corners + (c)) * nb + b) * m, m)
    if (corners == 1)
        return AT(0);
    double lo = AT(j);
    int up = j + 1 < corners - 1 ? j + 1 : corners - 1;
    double value = share == 0.0 ? lo : lo + share * (AT(up) - lo);
    return wi != 0.0 ? value + wi * (AT(corners - 1) - AT(0)) : value;
#undef AT
}

/* PackHeat.weight_inverter: 0 on success, 1 outside the table's range */
static int inverter_weight(const Walk *w, double ti, double *out)
{
    if (w->wi_kind == 0) {
        *out = 0.0;
        return 0;
    }
    if (ti != ti || ti < w->rds_low || ti > w->rds_high)
        return 1;
    /* lookup.interp_like_numpy: np.interp's operations */
    double v = np_interp(ti, w->rds_x, w->rds_y, w->n_rds);
    *out = (v - w->f0) / (w->f1 - w->f0);
    return 0;
}

/* np.minimum: a NaN on either side wins */
static double np_minimum(double a, double b)
{
    if (isnan(a) || isnan(b))
        return isnan(a) ? a : b;
    return a < b ? a : b;
}

static double stage_sum(const double *x, int n)
{
    /* Python's sum(): 0 + x0 + x1 + ... */
    double s = 0.0;
    for (int i = 0; i < n; i++)
        s = s + x[i];
    return s;
}

/* One beta2 walked from chunk i0, into0 s into it. sb0, si0: the networks' stages at the start. */
static int walk_one(const Walk *w, int b, int i0, double into0, double soc0, const double *sb0, const double *si0,
                    double distance_m, double energy_ws, double *out_m, double *out_ws)
{
    double sb[MAX_STAGES], si[MAX_STAGES];
    for (int k = 0; k < w->n_bs; k++)
        sb[k] = sb0[k];
    for (int k = 0; k < w->n_is; k++)
        si[k] = si0[k];
    double covered = 0.0, spent = 0.0, s = soc0;
    double d_end = distance_m * (1 - 1e-12), e_end = energy_ws * (1 - 1e-12);
    int i = i0;
    double into = into0;
    for (long it = 0; it < 100000000L; it++) {
        int key = w->chunk_key[i];
        double dur = w->chunk_dur[i];
        /* PackHeat.weights_many */
        double tb = w->n_bs ? w->amb_b + stage_sum(sb, w->n_bs) : w->tb0;
        double ti = w->n_is ? w->amb_i + stage_sum(si, w->n_is) : w->ti0;
        double wi;
        if (inverter_weight(w, ti, &wi))
            return 1;
        int j = 0;
        double share = 0.0;
        int nk = w->n_knots;
        if (nk > 1) {
            if (tb <= w->knots[0]) {
                j = 0;
                share = 0.0;
            } else if (tb >= w->knots[nk - 1]) {
                j = nk - 2;
                share = 1.0;
            } else {
                for (int q = 1; q < nk - 1; q++)
                    if (w->knots[q] <= tb)
                        j++;
                share = (tb - w->knots[j]) / (w->knots[j + 1] - w->knots[j]);
            }
        }
        double left = dur - into;
        double f = w->key_factor[key];
        const double *xs = w->soc + w->key_soc_off[key];
        int m = w->key_nsoc[key];
        double p = mix(w, key, POWER, b, soc_at(s, xs, m), j, share, wi) * f;
        double s_mid = soc_after(w, s, 0.5 * left * p);
        SocAt mid = soc_at(s_mid, xs, m);
        p = mix(w, key, POWER, b, mid, j, share, wi) * f;
        double v = mix(w, key, SPEED, b, mid, j, share, wi);
        double lb = mix(w, key, BATTERY_LOSS, b, mid, j, share, wi) * f;
        double li = mix(w, key, INVERTER_LOSS, b, mid, j, share, wi) * f;
        double dm = left * v, de = left * p;
        double fd = dm > 0 ? (distance_m - covered) / dm : INFINITY;
        double fe = de > 0 ? (energy_ws - spent) / de : INFINITY;
        double frac = np_minimum(np_minimum(1.0, fd), fe);
        covered = covered + frac * dm;
        spent = spent + frac * de;
        if (frac < 1.0 || covered >= d_end || spent >= e_end) {
            *out_m = covered;
            *out_ws = spent;
            return 0;
        }
        for (int k = 0; k < w->n_bs; k++) {
            double a = exp(-left / w->b_tau[k]);
            sb[k] = a * sb[k] + w->b_r[k] * (1.0 - a) * lb;
        }
        for (int k = 0; k < w->n_is; k++) {
            double a = exp(-left / w->i_tau[k]);
            si[k] = a * si[k] + w->i_r[k] * (1.0 - a) * li;
        }
        s = soc_after(w, s, frac * de);
        i = (i + 1) % w->n_chunks;
        into = 0.0;
    }
    return 2;
}

int ecb_road_walk(const Walk *w, int i0, double into0, double soc0, const double *sb0, const double *si0,
                  double distance_m, double energy_ws, double *out_m, double *out_ws)
{
    if (w->n_bs > MAX_STAGES || w->n_is > MAX_STAGES)
        return 3;
    for (int b = 0; b < w->n_beta2; b++) {
        int code = walk_one(w, b, i0, into0, soc0, sb0, si0, distance_m, energy_ws, out_m + b, out_ws + b);
        if (code)
            return code;
    }
    return 0;
}
