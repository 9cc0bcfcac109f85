/* Compiled interior-point method for banded convex QPs (module solver.lp._banded).
 *
 *   min 1/2 x^T P x + c^T x   s.t.  A x = b,  G x <= h,  lb <= x <= ub
 *
 * The least-squares phase of a repair window has this form with a narrow band: its variables
 * are ordered point by point, P = 2 R^T R couples the axes of one point, and every row of G
 * and A (direction rules and holds) couples one axis of two neighbouring points. So the
 * quasi-definite KKT matrix [P + C^T W C + delta I, A^T; A, -eps I] (C = [G; I; -I]: the rules
 * and the finite bounds, W = Z S^-1) is banded when each equality's multiplier is placed right
 * after its last variable, and its LDL^T factorization without pivoting costs N bw^2 flops
 * instead of a general sparse one.
 *
 * Mehrotra's predictor-corrector method from an infeasible start; each solve is refined
 * against the unregularized matrix. Converged when the primal and dual residuals and the
 * complementarity gap are within tol (relative, as Clarabel's tolerances); status 0 then.
 * Anything else (iteration limit, a factorization that loses its sign pattern, a band wider
 * than max_band) is status > 0 and the caller hands the problem to Clarabel, which also decides
 * infeasibility: this solver never declares it.
 *
 * solve(P, c, A, b, G, h, lb, ub, x, tol, max_iter, max_band) -> (status, iterations, band)
 *   P, A, G: (indptr, indices, data) CSR triples (int64, int64, float64); P symmetric, both
 *   triangles stored. x (n,) float64 receives the solution. The GIL is released throughout.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const int64_t *ptr, *idx;
    const double *val;
    int64_t rows;
} csr_t;

typedef struct {
    int64_t n, me, mg, nu, nl, m; /* vars, equalities, rule rows, upper / lower bounds, m = mg+nu+nl */
    int64_t N, bw;                 /* KKT dimension and bandwidth */
    csr_t P, A, G;
    const double *c, *b, *h, *lb, *ub;
    int64_t *up, *lo;              /* variables with a finite upper / lower bound */
    int64_t *pos_var, *pos_eq;     /* positions in the KKT ordering */
    double *M0, *L;                /* band storage (N x (bw + 1)): unregularized, factor */
    double *D;                     /* LDL^T pivots (N) */
    double *work, *work2, *work3;  /* N each */
} qp_t;

#define BAND(S, q, i, j) ((S)[(j) * ((q)->bw + 1) + ((i) - (j))]) /* i >= j, i - j <= bw */

static double norm_inf(const double *v, int64_t n)
{
    double m = 0.0;
    for (int64_t i = 0; i < n; i++) {
        double a = fabs(v[i]);
        if (a > m || a != a) m = a;
    }
    return m;
}

/* C x: rule rows, then upper bounds (x_j), then lower bounds (-x_j) */
static void c_mult(const qp_t *q, const double *x, double *out)
{
    for (int64_t r = 0; r < q->mg; r++) {
        double s = 0.0;
        for (int64_t k = q->G.ptr[r]; k < q->G.ptr[r + 1]; k++) s += q->G.val[k] * x[q->G.idx[k]];
        out[r] = s;
    }
    for (int64_t k = 0; k < q->nu; k++) out[q->mg + k] = x[q->up[k]];
    for (int64_t k = 0; k < q->nl; k++) out[q->mg + q->nu + k] = -x[q->lo[k]];
}

/* out += C^T v */
static void ct_mult_add(const qp_t *q, const double *v, double *out)
{
    for (int64_t r = 0; r < q->mg; r++)
        for (int64_t k = q->G.ptr[r]; k < q->G.ptr[r + 1]; k++) out[q->G.idx[k]] += q->G.val[k] * v[r];
    for (int64_t k = 0; k < q->nu; k++) out[q->up[k]] += v[q->mg + k];
    for (int64_t k = 0; k < q->nl; k++) out[q->lo[k]] -= v[q->mg + q->nu + k];
}

static void csr_mult(const csr_t *M, const double *x, double *out)
{
    for (int64_t r = 0; r < M->rows; r++) {
        double s = 0.0;
        for (int64_t k = M->ptr[r]; k < M->ptr[r + 1]; k++) s += M->val[k] * x[M->idx[k]];
        out[r] = s;
    }
}

static void csr_t_mult_add(const csr_t *M, const double *v, double *out)
{
    for (int64_t r = 0; r < M->rows; r++)
        for (int64_t k = M->ptr[r]; k < M->ptr[r + 1]; k++) out[M->idx[k]] += M->val[k] * v[r];
}

/* M0 = [P + C^T W C, A^T; A, 0] in the KKT ordering (lower band) */
static void assemble(qp_t *q, const double *w)
{
    memset(q->M0, 0, (size_t)(q->N * (q->bw + 1)) * sizeof(double));
    for (int64_t i = 0; i < q->n; i++)
        for (int64_t k = q->P.ptr[i]; k < q->P.ptr[i + 1]; k++) {
            int64_t a = q->pos_var[i], b = q->pos_var[q->P.idx[k]];
            if (a >= b) BAND(q->M0, q, a, b) += q->P.val[k];
        }
    for (int64_t r = 0; r < q->mg; r++)
        for (int64_t k = q->G.ptr[r]; k < q->G.ptr[r + 1]; k++)
            for (int64_t l = q->G.ptr[r]; l < q->G.ptr[r + 1]; l++) {
                int64_t a = q->pos_var[q->G.idx[k]], b = q->pos_var[q->G.idx[l]];
                if (a >= b) BAND(q->M0, q, a, b) += w[r] * q->G.val[k] * q->G.val[l];
            }
    for (int64_t k = 0; k < q->nu; k++) {
        int64_t a = q->pos_var[q->up[k]];
        BAND(q->M0, q, a, a) += w[q->mg + k];
    }
    for (int64_t k = 0; k < q->nl; k++) {
        int64_t a = q->pos_var[q->lo[k]];
        BAND(q->M0, q, a, a) += w[q->mg + q->nu + k];
    }
    for (int64_t j = 0; j < q->me; j++)
        for (int64_t k = q->A.ptr[j]; k < q->A.ptr[j + 1]; k++)
            BAND(q->M0, q, q->pos_eq[j], q->pos_var[q->A.idx[k]]) += q->A.val[k];
}

/* LDL^T of M0 + reg (delta on the primal diagonal, -eps on the multipliers'); pivots of the
   wrong sign or too small are replaced (dynamic regularization). 0, or -1 on NaN. */
static int factor(qp_t *q, double delta, double eps)
{
    int64_t N = q->N, bw = q->bw;
    memcpy(q->L, q->M0, (size_t)(N * (bw + 1)) * sizeof(double));
    char *is_eq = (char *)q->work3; /* N bytes fit in N doubles */
    memset(is_eq, 0, (size_t)N);
    for (int64_t j = 0; j < q->me; j++) is_eq[q->pos_eq[j]] = 1;
    for (int64_t j = 0; j < N; j++) BAND(q->L, q, j, j) += is_eq[j] ? -eps : delta;
    double *v = q->work;
    for (int64_t j = 0; j < N; j++) {
        int64_t k0 = j - bw > 0 ? j - bw : 0;
        double d = BAND(q->L, q, j, j);
        for (int64_t k = k0; k < j; k++) {
            v[k] = BAND(q->L, q, j, k) * q->D[k];
            d -= BAND(q->L, q, j, k) * v[k];
        }
        if (d != d) return -1;
        if (is_eq[j]) {
            if (d > -eps) d = -eps;
        } else if (d < delta) {
            d = delta;
        }
        q->D[j] = d;
        int64_t i1 = j + bw < N - 1 ? j + bw : N - 1;
        for (int64_t i = j + 1; i <= i1; i++) {
            int64_t kk = i - bw > k0 ? i - bw : k0;
            double s = BAND(q->L, q, i, j);
            for (int64_t k = kk; k < j; k++) s -= BAND(q->L, q, i, k) * v[k];
            BAND(q->L, q, i, j) = s / d;
        }
    }
    return 0;
}

static void ldl_solve(const qp_t *q, double *x)
{
    int64_t N = q->N, bw = q->bw;
    for (int64_t j = 0; j < N; j++) {
        double xj = x[j];
        int64_t i1 = j + bw < N - 1 ? j + bw : N - 1;
        for (int64_t i = j + 1; i <= i1; i++) x[i] -= BAND(q->L, q, i, j) * xj;
    }
    for (int64_t j = 0; j < N; j++) x[j] /= q->D[j];
    for (int64_t j = N - 1; j >= 0; j--) {
        double s = x[j];
        int64_t i1 = j + bw < N - 1 ? j + bw : N - 1;
        for (int64_t i = j + 1; i <= i1; i++) s -= BAND(q->L, q, i, j) * x[i];
        x[j] = s;
    }
}

/* out = M0 x (symmetric band) */
static void band_mult(const qp_t *q, const double *x, double *out)
{
    int64_t N = q->N, bw = q->bw;
    memset(out, 0, (size_t)N * sizeof(double));
    for (int64_t j = 0; j < N; j++) {
        out[j] += BAND(q->M0, q, j, j) * x[j];
        int64_t i1 = j + bw < N - 1 ? j + bw : N - 1;
        for (int64_t i = j + 1; i <= i1; i++) {
            double a = BAND(q->M0, q, i, j);
            out[i] += a * x[j];
            out[j] += a * x[i];
        }
    }
}

/* Solves M0 u = rhs (KKT ordering) by the factorization and iterative refinement. */
static void kkt_solve(qp_t *q, const double *rhs, double *u)
{
    int64_t N = q->N;
    double *r = q->work, *du = q->work2;
    memcpy(u, rhs, (size_t)N * sizeof(double));
    ldl_solve(q, u);
    double scale = norm_inf(rhs, N);
    for (int it = 0; it < 4; it++) {
        band_mult(q, u, r);
        for (int64_t i = 0; i < N; i++) r[i] = rhs[i] - r[i];
        if (norm_inf(r, N) <= 1e-15 * (1.0 + scale)) break;
        memcpy(du, r, (size_t)N * sizeof(double));
        ldl_solve(q, du);
        for (int64_t i = 0; i < N; i++) u[i] += du[i];
    }
}

/* Newton direction: (P + C^T W C) dx + A^T dy = r1, A dx = r2 */
static void newton(qp_t *q, const double *r1, const double *r2, double *dx, double *dy,
                   double *rhs, double *u)
{
    for (int64_t i = 0; i < q->n; i++) rhs[q->pos_var[i]] = r1[i];
    for (int64_t j = 0; j < q->me; j++) rhs[q->pos_eq[j]] = r2[j];
    kkt_solve(q, rhs, u);
    for (int64_t i = 0; i < q->n; i++) dx[i] = u[q->pos_var[i]];
    for (int64_t j = 0; j < q->me; j++) dy[j] = u[q->pos_eq[j]];
}

/* the largest a with v + a dv >= 0 (unbounded: 1e300) */
static double max_step(const double *v, const double *dv, int64_t m)
{
    double a = 1e300;
    for (int64_t i = 0; i < m; i++)
        if (dv[i] < 0.0) {
            double t = -v[i] / dv[i];
            if (t < a) a = t;
        }
    return a;
}

/* ordering and bandwidth; -1 on allocation failure */
static int order(qp_t *q)
{
    int64_t n = q->n, me = q->me;
    int64_t *key = malloc((size_t)(me + 1) * sizeof(int64_t));
    int64_t *count = calloc((size_t)(n + 2), sizeof(int64_t));
    if (!key || !count) {
        free(key);
        free(count);
        return -1;
    }
    for (int64_t j = 0; j < me; j++) {
        int64_t k = -1;
        for (int64_t t = q->A.ptr[j]; t < q->A.ptr[j + 1]; t++)
            if (q->A.idx[t] > k) k = q->A.idx[t];
        key[j] = k;
        count[k + 1]++;
    }
    /* equalities without a variable first, then each after its last variable */
    int64_t cur = 0;
    int64_t *start = calloc((size_t)(n + 2), sizeof(int64_t));
    if (!start) {
        free(key);
        free(count);
        return -1;
    }
    for (int64_t k = 1; k <= n + 1; k++) start[k] = start[k - 1] + count[k - 1];
    int64_t *byk = malloc((size_t)(me + 1) * sizeof(int64_t));
    if (!byk) {
        free(key);
        free(count);
        free(start);
        return -1;
    }
    int64_t *fill = count; /* reuse as cursor */
    memset(fill, 0, (size_t)(n + 2) * sizeof(int64_t));
    for (int64_t j = 0; j < me; j++) byk[start[key[j] + 1] + fill[key[j] + 1]++] = j;
    for (int64_t t = start[0]; t < start[1]; t++) q->pos_eq[byk[t]] = cur++;
    for (int64_t i = 0; i < n; i++) {
        q->pos_var[i] = cur++;
        for (int64_t t = start[i + 1]; t < start[i + 2]; t++) q->pos_eq[byk[t]] = cur++;
    }
    free(key);
    free(count);
    free(start);
    free(byk);
    int64_t bw = 0;
    for (int64_t i = 0; i < n; i++)
        for (int64_t k = q->P.ptr[i]; k < q->P.ptr[i + 1]; k++) {
            int64_t d = q->pos_var[i] - q->pos_var[q->P.idx[k]];
            if (d < 0) d = -d;
            if (d > bw) bw = d;
        }
    for (int64_t r = 0; r < q->mg; r++) {
        int64_t lo = INT64_MAX, hi = -1;
        for (int64_t k = q->G.ptr[r]; k < q->G.ptr[r + 1]; k++) {
            int64_t p = q->pos_var[q->G.idx[k]];
            if (p < lo) lo = p;
            if (p > hi) hi = p;
        }
        if (hi >= 0 && hi - lo > bw) bw = hi - lo;
    }
    for (int64_t j = 0; j < me; j++)
        for (int64_t k = q->A.ptr[j]; k < q->A.ptr[j + 1]; k++) {
            int64_t d = q->pos_eq[j] - q->pos_var[q->A.idx[k]];
            if (d > bw) bw = d;
        }
    q->bw = bw;
    return 0;
}

/* the interior-point iterations; returns the status */
static int ipm(qp_t *q, double *x, double tol, int max_iter, int *iters)
{
    int64_t n = q->n, me = q->me, m = q->m, N = q->N;
    size_t szn = (size_t)(n > 0 ? n : 1) * sizeof(double);
    size_t sze = (size_t)(me > 0 ? me : 1) * sizeof(double);
    size_t szm = (size_t)(m > 0 ? m : 1) * sizeof(double);
    double *y = calloc(1, sze), *s = malloc(szm), *z = malloc(szm), *w = malloc(szm);
    double *rd = malloc(szn), *re = malloc(sze), *ri = malloc(szm), *Cx = malloc(szm);
    double *dx = malloc(szn), *dy = malloc(sze), *ds = malloc(szm), *dz = malloc(szm);
    double *r1 = malloc(szn), *r2 = malloc(sze), *rsz = malloc(szm), *tmp = malloc(szm);
    double *dsa = malloc(szm), *dza = malloc(szm), *Px = malloc(szn), *Ax = malloc(sze);
    double *rhs = malloc((size_t)N * sizeof(double)), *u = malloc((size_t)N * sizeof(double));
    double *d = malloc(szm);
    int status = 1;
    *iters = 0;
    if (!y || !s || !z || !w || !rd || !re || !ri || !Cx || !dx || !dy || !ds || !dz || !r1 ||
        !r2 || !rsz || !tmp || !dsa || !dza || !Px || !Ax || !rhs || !u || !d) {
        status = 4;
        goto out;
    }
    for (int64_t r = 0; r < q->mg; r++) d[r] = q->h[r];
    for (int64_t k = 0; k < q->nu; k++) d[q->mg + k] = q->ub[q->up[k]];
    for (int64_t k = 0; k < q->nl; k++) d[q->mg + q->nu + k] = -q->lb[q->lo[k]];
    double nc = norm_inf(q->c, n), nb = norm_inf(q->b, me), nd = norm_inf(d, m);
    const double delta = 1e-10, eps = 1e-10;
    /* start: min 1/2 x'Px + c'x + 1/2 |C x - d|^2 s.t. A x = b (W = 1) */
    for (int64_t i = 0; i < m; i++) w[i] = 1.0;
    assemble(q, w);
    if (factor(q, delta, eps) < 0) {
        status = 2;
        goto out;
    }
    for (int64_t i = 0; i < n; i++) r1[i] = -q->c[i];
    ct_mult_add(q, d, r1);
    for (int64_t j = 0; j < me; j++) r2[j] = q->b[j];
    newton(q, r1, r2, x, y, rhs, u);
    c_mult(q, x, Cx);
    double smin = INFINITY;
    for (int64_t i = 0; i < m; i++) {
        s[i] = d[i] - Cx[i];
        z[i] = 1.0;
        if (s[i] < smin) smin = s[i];
    }
    if (m) {
        double shift = smin < 0 ? -1.5 * smin : 0.0, sz = 0.0, ss = 0.0, zs = 0.0;
        for (int64_t i = 0; i < m; i++) {
            s[i] += shift;
            if (s[i] < 1e-8 * (1.0 + nd)) s[i] = 1e-8 * (1.0 + nd);
            sz += s[i] * z[i];
            ss += s[i];
            zs += z[i];
        }
        double ds2 = 0.5 * sz / zs, dz2 = 0.5 * sz / ss;
        for (int64_t i = 0; i < m; i++) {
            s[i] += ds2;
            z[i] += dz2;
        }
    }
    for (int it = 0; it <= max_iter; it++) {
        *iters = it;
        /* residuals */
        csr_mult(&q->P, x, Px);
        for (int64_t i = 0; i < n; i++) rd[i] = Px[i] + q->c[i];
        csr_t_mult_add(&q->A, y, rd);
        ct_mult_add(q, z, rd);
        csr_mult(&q->A, x, Ax);
        for (int64_t j = 0; j < me; j++) re[j] = Ax[j] - q->b[j];
        c_mult(q, x, Cx);
        for (int64_t i = 0; i < m; i++) ri[i] = Cx[i] + s[i] - d[i];
        double gap = 0.0;
        for (int64_t i = 0; i < m; i++) gap += s[i] * z[i];
        double xPx = 0.0, cx = 0.0;
        for (int64_t i = 0; i < n; i++) {
            xPx += x[i] * Px[i];
            cx += q->c[i] * x[i];
        }
        double pobj = 0.5 * xPx + cx;
        double pres = fmax(norm_inf(re, me), norm_inf(ri, m));
        double pscale = 1.0 + fmax(fmax(nb, nd), fmax(norm_inf(Ax, me), norm_inf(Cx, m)));
        double dres = norm_inf(rd, n);
        double dscale = 1.0 + fmax(nc, norm_inf(Px, n));
        if (!(pres == pres) || !(dres == dres) || !(gap == gap)) {
            status = 2;
            goto out;
        }
        if (pres <= tol * pscale && dres <= tol * dscale && gap <= tol * (1.0 + fabs(pobj))) {
            status = 0;
            goto out;
        }
        if (it == max_iter) break;
        double mu = m ? gap / (double)m : 0.0;
        for (int64_t i = 0; i < m; i++) w[i] = z[i] / s[i];
        assemble(q, w);
        if (factor(q, delta, eps) < 0) {
            status = 2;
            goto out;
        }
        /* predictor (affine) and corrector share the factorization */
        for (int pass = 0; pass < 2; pass++) {
            if (pass == 0) {
                for (int64_t i = 0; i < m; i++) rsz[i] = -s[i] * z[i];
            } else {
                double ap = max_step(s, dsa, m), ad = max_step(z, dza, m);
                double a = fmin(1.0, fmin(ap, ad)), mua = 0.0;
                for (int64_t i = 0; i < m; i++) mua += (s[i] + a * dsa[i]) * (z[i] + a * dza[i]);
                mua = m ? mua / (double)m : 0.0;
                double sigma = mu > 0 ? pow(mua / mu, 3.0) : 0.0;
                if (sigma > 1.0) sigma = 1.0;
                for (int64_t i = 0; i < m; i++) rsz[i] = -s[i] * z[i] - dsa[i] * dza[i] + sigma * mu;
            }
            /* r1 = -rd - C^T (S^-1 rsz + W ri), r2 = -re */
            for (int64_t i = 0; i < m; i++) tmp[i] = rsz[i] / s[i] + w[i] * ri[i];
            for (int64_t i = 0; i < n; i++) r1[i] = -rd[i];
            for (int64_t i = 0; i < m; i++) tmp[i] = -tmp[i];
            ct_mult_add(q, tmp, r1);
            for (int64_t j = 0; j < me; j++) r2[j] = -re[j];
            newton(q, r1, r2, dx, dy, rhs, u);
            c_mult(q, dx, Cx);
            double *dS = pass == 0 ? dsa : ds, *dZ = pass == 0 ? dza : dz;
            for (int64_t i = 0; i < m; i++) {
                dS[i] = -ri[i] - Cx[i];
                dZ[i] = rsz[i] / s[i] + w[i] * ri[i] + w[i] * Cx[i];
            }
        }
        double ap = max_step(s, ds, m), ad = max_step(z, dz, m);
        double a = fmin(1.0, 0.99 * fmin(ap, ad));
        for (int64_t i = 0; i < n; i++) x[i] += a * dx[i];
        for (int64_t j = 0; j < me; j++) y[j] += a * dy[j];
        for (int64_t i = 0; i < m; i++) {
            s[i] += a * ds[i];
            z[i] += a * dz[i];
            if (s[i] <= 0.0) s[i] = 1e-300;
            if (z[i] <= 0.0) z[i] = 1e-300;
        }
    }
    status = 1;
out:
    free(y); free(s); free(z); free(w); free(rd); free(re); free(ri); free(Cx); free(dx);
    free(dy); free(ds); free(dz); free(r1); free(r2); free(rsz); free(tmp); free(dsa);
    free(dza); free(Px); free(Ax); free(rhs); free(u); free(d);
    return status;
}

typedef struct {
    Py_buffer v;
    int held;
} view_t;

static int get(PyObject *o, view_t *b, char kind, Py_ssize_t len, int writable, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(o, &b->v, flags) < 0) return -1;
    b->held = 1;
    const char *f = b->v.format ? b->v.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    int ok = b->v.ndim == 1 && b->v.itemsize == 8 &&
             (kind == 'f' ? strcmp(f, "d") == 0 : (strcmp(f, "l") == 0 || strcmp(f, "q") == 0));
    if (ok && len >= 0) ok = b->v.shape[0] == len;
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous 1-D %s array%s", name,
                     kind == 'f' ? "float64" : "int64", len >= 0 ? " of the right length" : "");
        return -1;
    }
    return 0;
}

static int get_csr(PyObject *t, view_t *b, csr_t *M, int64_t cols, const char *name)
{
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 3) {
        PyErr_Format(PyExc_TypeError, "%s: expected (indptr, indices, data)", name);
        return -1;
    }
    if (get(PyTuple_GET_ITEM(t, 0), &b[0], 'i', -1, 0, name) < 0) return -1;
    M->rows = b[0].v.shape[0] - 1;
    M->ptr = b[0].v.buf;
    if (M->rows < 0) {
        PyErr_Format(PyExc_ValueError, "%s: empty indptr", name);
        return -1;
    }
    int64_t nnz = M->ptr[M->rows];
    if (get(PyTuple_GET_ITEM(t, 1), &b[1], 'i', nnz, 0, name) < 0) return -1;
    if (get(PyTuple_GET_ITEM(t, 2), &b[2], 'f', nnz, 0, name) < 0) return -1;
    M->idx = b[1].v.buf;
    M->val = b[2].v.buf;
    for (int64_t r = 0; r < M->rows; r++)
        if (M->ptr[r + 1] < M->ptr[r] || M->ptr[r] < 0) {
            PyErr_Format(PyExc_ValueError, "%s: indptr not sorted", name);
            return -1;
        }
    for (int64_t k = 0; k < nnz; k++)
        if (M->idx[k] < 0 || M->idx[k] >= cols) {
            PyErr_Format(PyExc_ValueError, "%s: column index out of range", name);
            return -1;
        }
    return 0;
}

static PyObject *solve(PyObject *self, PyObject *args)
{
    PyObject *Po, *co, *Ao, *bo, *Go, *ho, *lbo, *ubo, *xo;
    double tol;
    int max_iter;
    Py_ssize_t max_band;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOdin", &Po, &co, &Ao, &bo, &Go, &ho, &lbo, &ubo, &xo,
                          &tol, &max_iter, &max_band))
        return NULL;
    view_t v[15];
    memset(v, 0, sizeof(v));
    qp_t q;
    memset(&q, 0, sizeof(q));
    PyObject *result = NULL;
    int status = 3, iters = 0;
    if (get(co, &v[0], 'f', -1, 0, "c") < 0) goto done;
    q.n = v[0].v.shape[0];
    q.c = v[0].v.buf;
    if (get_csr(Po, &v[1], &q.P, q.n, "P") < 0 || get_csr(Ao, &v[4], &q.A, q.n, "A") < 0 ||
        get_csr(Go, &v[7], &q.G, q.n, "G") < 0)
        goto done;
    if (q.P.rows != q.n) {
        PyErr_SetString(PyExc_ValueError, "P: expected n rows");
        goto done;
    }
    q.me = q.A.rows;
    q.mg = q.G.rows;
    if (get(bo, &v[10], 'f', q.me, 0, "b") < 0 || get(ho, &v[11], 'f', q.mg, 0, "h") < 0 ||
        get(lbo, &v[12], 'f', q.n, 0, "lb") < 0 || get(ubo, &v[13], 'f', q.n, 0, "ub") < 0 ||
        get(xo, &v[14], 'f', q.n, 1, "x") < 0)
        goto done;
    q.b = v[10].v.buf;
    q.h = v[11].v.buf;
    q.lb = v[12].v.buf;
    q.ub = v[13].v.buf;
    double *x = v[14].v.buf;
    q.up = malloc((size_t)(q.n + 1) * sizeof(int64_t));
    q.lo = malloc((size_t)(q.n + 1) * sizeof(int64_t));
    q.pos_var = malloc((size_t)(q.n + 1) * sizeof(int64_t));
    q.pos_eq = malloc((size_t)(q.me + 1) * sizeof(int64_t));
    if (!q.up || !q.lo || !q.pos_var || !q.pos_eq) {
        PyErr_NoMemory();
        goto done;
    }
    for (int64_t i = 0; i < q.n; i++) {
        if (isfinite(q.ub[i])) q.up[q.nu++] = i;
        if (isfinite(q.lb[i])) q.lo[q.nl++] = i;
    }
    q.m = q.mg + q.nu + q.nl;
    q.N = q.n + q.me;
    Py_BEGIN_ALLOW_THREADS
    if (order(&q) < 0) {
        status = 4;
    } else if (q.bw > max_band) {
        status = 3;
    } else {
        size_t band = (size_t)(q.N * (q.bw + 1)) * sizeof(double);
        size_t vec = (size_t)(q.N + 1) * sizeof(double);
        q.M0 = malloc(band);
        q.L = malloc(band);
        q.D = malloc(vec);
        q.work = malloc(vec);
        q.work2 = malloc(vec);
        q.work3 = malloc(vec);
        if (!q.M0 || !q.L || !q.D || !q.work || !q.work2 || !q.work3)
            status = 4;
        else
            status = ipm(&q, x, tol, max_iter, &iters);
    }
    Py_END_ALLOW_THREADS
    result = Py_BuildValue("iin", status, iters, (Py_ssize_t)q.bw);
done:
    free(q.up); free(q.lo); free(q.pos_var); free(q.pos_eq);
    free(q.M0); free(q.L); free(q.D); free(q.work); free(q.work2); free(q.work3);
    for (int i = 0; i < 15; i++)
        if (v[i].held) PyBuffer_Release(&v[i].v);
    return result;
}

static PyMethodDef banded_methods[] = {
    {"solve", solve, METH_VARARGS,
     "solve(P, c, A, b, G, h, lb, ub, x, tol, max_iter, max_band) -> (status, iterations, band)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef banded_module = {
    PyModuleDef_HEAD_INIT, "_banded", "Interior-point method for banded convex QPs.", -1,
    banded_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__banded(void) { return PyModule_Create(&banded_module); }
