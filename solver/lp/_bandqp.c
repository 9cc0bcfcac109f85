/* A primal-dual interior-point method for convex QPs whose normal-equation matrix is banded
 * but for a few "hub" variables (module solver.lp._bandqp; solver.lp.bandqp prepares the data).
 *
 *     min 1/2 y^T P y + c^T y (+ fconst)   s.t.   C y <= d   (each row of C: one or two entries)
 *
 * Variables 0 .. nb-1 form the band (every entry of P and of C^T C between two of them lies
 * within bw of the diagonal); nb .. n-1 are the hubs. Each iteration forms
 * M = P + C^T W C (W = z / s; P's part assembled once) as a lower band B, its hub columns E
 * (nb x nh) and the hub block F (nh x nh), factors B = L D L^T (a pivot below eps times its
 * diagonal becomes delta times it: dynamic regularization), Y = L^-1 E and the Schur
 * complement F - Y^T D^-1 Y densely, and solves by these.
 * Mehrotra's predictor-corrector with one step length (0.99 of the way to the boundary) for
 * primal and dual, and a centering step where the corrector's step is short.
 * Converged: primal and dual residuals within tol of the largest term each sums, and the gap
 * within gtol (absolute) or tol times the objective with its constant fconst; from there up
 * to three more iterations for a smaller gap (or gtol / 100 at once).
 *
 * solve(pr, pc, pv, ci, cv, d, c, nb, bw, tol, gtol, fconst, maxit, y, eps, delta)
 *     -> (status, iterations, gap, pres, dres)
 *   pr, pc (p,) int64, pv (p,) float64: entries of P's lower triangle (pr >= pc; repeated
 *   entries add); ci (m, 2) int64 (second column -1 where a row has one entry), cv (m, 2)
 *   float64, d (m,); c (n,); y (n,) float64, written. status 0 = converged, 1 = iteration limit, 2 = a
 *   factorization failed, 3 = the step length collapsed; the caller keeps y only for 0.
 * normal_entries(...) and join(...): the data's preparation (their docstrings below).
 * Every index is checked before use; the loops run with the GIL released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__SSE2__)
#include <xmmintrin.h>
#endif

typedef struct {
    int64_t n, nb, nh, bw, m, p;
    const int64_t *pr, *pc, *ci;
    const double *pv, *cv, *d, *c;
    double *band;  /* nb * (bw + 1): band[j * (bw + 1) + k] = M[j + k, j] */
    double *band0; /* band, E, X, F of P alone (assemble_p) */
    double *E;     /* nb * nh, row-major: E[i * nh + h] = M[i, nb + h] */
    double *F;     /* nh * nh, row-major */
    double *X;     /* nb * nh: B^-1 E */
    double *W;     /* m */
    double *tmp;   /* n */
    double *dinv;  /* nb: 1 / L[j, j] */
    int64_t *pos;  /* m x 4: offsets from band of each row's entries (ii, jj, ij, ji; -1: none) */
    double delta;  /* added to a pivot that is not positive enough (dynamic regularization) */
    double eps;    /* pivots below eps times their diagonal get delta */
    double gtol;   /* the gap's tolerance (absolute, in the objective's units as given) */
    double fconst; /* the objective's constant term */
} Sys;

/* the offset from S->band of M[i, j]'s place in band, E or F (band, E, X, F are one block);
   for an entry of F off its diagonal, *twin gets its mirror's (else -1) */
static int64_t entry_offset(const Sys *S, int64_t i, int64_t j, int64_t *twin)
{
    if (i < j) {
        int64_t t = i;
        i = j;
        j = t;
    }
    *twin = -1;
    if (i < S->nb) return j * (S->bw + 1) + (i - j);
    if (j < S->nb) return (S->E - S->band) + j * S->nh + (i - S->nb);
    if (i != j) *twin = (S->F - S->band) + (j - S->nb) * S->nh + (i - S->nb);
    return (S->F - S->band) + (i - S->nb) * S->nh + (j - S->nb);
}

static void add_entry(Sys *S, int64_t i, int64_t j, double v)
{
    if (i < j) {
        int64_t t = i;
        i = j;
        j = t;
    }
    if (i < S->nb) {
        S->band[j * (S->bw + 1) + (i - j)] += v;
    } else if (j < S->nb) {
        S->E[j * S->nh + (i - S->nb)] += v;
    } else {
        S->F[(i - S->nb) * S->nh + (j - S->nb)] += v;
        if (i != j) S->F[(j - S->nb) * S->nh + (i - S->nb)] += v;
    }
}

/* P alone into band, E and F, then copied to band0 (the rest of the block): done once, since
   only the rules' weights change from one iteration to the next */
static void assemble_p(Sys *S)
{
    int64_t nb = S->nb, nh = S->nh, bw = S->bw;
    size_t len = (size_t)(nb * (bw + 1) + 2 * nb * nh + nh * nh);
    memset(S->band, 0, len * sizeof(double));
    for (int64_t k = 0; k < S->p; k++) add_entry(S, S->pr[k], S->pc[k], S->pv[k]);
    memcpy(S->band0, S->band, len * sizeof(double));
    /* the places each rule's weight goes to, found once: the assembly of every iteration
       then adds at them (the same sums in the same order as add_entry) */
    for (int64_t r = 0; r < S->m; r++) {
        int64_t i = S->ci[2 * r], j = S->ci[2 * r + 1], *q = S->pos + 4 * r, twin;
        q[0] = entry_offset(S, i, i, &twin);
        q[1] = q[2] = q[3] = -1;
        if (j >= 0) {
            q[1] = entry_offset(S, j, j, &twin);
            q[2] = entry_offset(S, i, j, &q[3]);
        }
    }
}

static void assemble(Sys *S)
{
    int64_t nb = S->nb, nh = S->nh, ld = S->bw + 1;
    /* band and E, then F, from band0 (X, between E and F, is rewritten by the factor) */
    memcpy(S->band, S->band0, (size_t)(nb * ld + nb * nh) * sizeof(double));
    memcpy(S->F, S->band0 + (S->F - S->band), (size_t)(nh * nh) * sizeof(double));
    double *restrict M = S->band;
    const int64_t *restrict pos = S->pos;
    const double *restrict cv = S->cv, *restrict W = S->W;
    for (int64_t r = 0; r < S->m; r++) {
        const int64_t *q = pos + 4 * r;
        double a = cv[2 * r], b = cv[2 * r + 1], w = W[r];
        M[q[0]] += w * a * a;
        if (q[1] >= 0) {
            M[q[1]] += w * b * b;
            double ab = w * a * b;
            M[q[2]] += ab;
            if (q[3] >= 0) M[q[3]] += ab;
        }
    }
}

/* in place: band -> L D L^T, L unit lower (its strict part in the band's places), the
   reciprocal pivots in dinv. A pivot that elimination has left below eps times the matrix's
   own diagonal (a direction only rounding keeps positive) becomes delta times that diagonal:
   dynamic regularization. 0 on success. */
static int band_ldl(double *A, double *dinv, int64_t nb, int64_t bw, double eps, double delta)
{
    int64_t ld = bw + 1;
    for (int64_t j = 0; j < nb; j++) {
        if (!isfinite(A[j * ld])) return -1;
        dinv[j] = A[j * ld]; /* the diagonal before elimination, for the pivot test */
    }
    for (int64_t j = 0; j < nb; j++) {
        double *col = A + j * ld;
        double diag = dinv[j];
        double piv = col[0];
        if (!(piv > eps * diag)) {
            if (!(diag > 0.0)) return -1;
            piv = delta * diag;
        }
        double pinv = 1.0 / piv;
        col[0] = piv;
        dinv[j] = pinv;
        int64_t last = (j + bw < nb - 1) ? j + bw : nb - 1;
        /* col holds A[i, j]; the update uses A[i, j] A[k, j] / piv, then col becomes L */
        for (int64_t k = j + 1; k <= last; k++) {
            double akj = col[k - j] * pinv;
            double *ck = A + k * ld;
            for (int64_t i = k; i <= last; i++) ck[i - k] -= col[i - j] * akj;
        }
        for (int64_t i = j + 1; i <= last; i++) col[i - j] *= pinv;
    }
    return 0;
}

/* x <- L^-1 x (unit L), row by row: each row's terms are independent but for the last */
static void band_forward(const double *L, int64_t nb, int64_t bw, double *x)
{
    int64_t ld = bw + 1;
    for (int64_t i = 1; i < nb; i++) {
        int64_t first = i - bw > 0 ? i - bw : 0;
        double s = 0.0;
        for (int64_t k = first; k < i; k++) s += L[k * ld + (i - k)] * x[k];
        x[i] -= s;
    }
}

/* x <- L^-T x (unit L) */
static void band_backward(const double *L, int64_t nb, int64_t bw, double *x)
{
    int64_t ld = bw + 1;
    for (int64_t j = nb - 2; j >= 0; j--) {
        const double *col = L + j * ld;
        int64_t last = (j + bw < nb - 1) ? j + bw : nb - 1;
        double s = 0.0;
        /* the newest x (x[j + 1]) last: the other terms do not wait for it */
        for (int64_t i = last; i > j; i--) s += col[i - j] * x[i];
        x[j] -= s;
    }
}

/* Y <- L^-1 Y for nh columns at once (row-major nb x nh): independent chains side by side */
static void band_forward_many(const double *L, int64_t nb, int64_t bw, double *Y, int64_t nh)
{
    int64_t ld = bw + 1;
    for (int64_t i = 1; i < nb; i++) {
        int64_t first = i - bw > 0 ? i - bw : 0;
        double *yi = Y + i * nh;
        for (int64_t k = first; k < i; k++) {
            double l = L[k * ld + (i - k)];
            if (l == 0.0) continue;
            const double *yk = Y + k * nh;
            for (int64_t h = 0; h < nh; h++) yi[h] -= l * yk[h];
        }
    }
}

/* dense Cholesky of F (nh x nh, row-major, lower triangle used) in place; 0 on success */
static int dense_cholesky(double *F, int64_t nh, double eps, double delta)
{
    for (int64_t j = 0; j < nh; j++) {
        double diag = F[j * nh + j];
        double s = diag;
        for (int64_t k = 0; k < j; k++) s -= F[j * nh + k] * F[j * nh + k];
        if (!isfinite(s) || !(diag > 0.0)) return -1;
        if (!(s > eps * diag)) s = delta * diag;
        double l = sqrt(s);
        F[j * nh + j] = l;
        for (int64_t i = j + 1; i < nh; i++) {
            double t = F[i * nh + j];
            for (int64_t k = 0; k < j; k++) t -= F[i * nh + k] * F[j * nh + k];
            F[i * nh + j] = t / l;
        }
    }
    return 0;
}

static void dense_solve(const double *F, int64_t nh, double *x)
{
    for (int64_t i = 0; i < nh; i++) {
        double s = x[i];
        for (int64_t k = 0; k < i; k++) s -= F[i * nh + k] * x[k];
        x[i] = s / F[i * nh + i];
    }
    for (int64_t i = nh - 1; i >= 0; i--) {
        double s = x[i];
        for (int64_t k = i + 1; k < nh; k++) s -= F[k * nh + i] * x[k];
        x[i] = s / F[i * nh + i];
    }
}

/* factor M (assembled): B = L D L^T, Y = L^-1 E, and the Schur complement
   F - Y^T D^-1 Y by its Cholesky factor; 0 on success */
static int factor(Sys *S)
{
    int64_t nb = S->nb, nh = S->nh;
    if (band_ldl(S->band, S->dinv, nb, S->bw, S->eps, S->delta) < 0) return -1;
    if (nh == 0) return 0;
    memcpy(S->X, S->E, (size_t)(nb * nh) * sizeof(double));
    band_forward_many(S->band, nb, S->bw, S->X, nh);
    for (int64_t a = 0; a < nh; a++)
        for (int64_t b = 0; b <= a; b++) {
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
            const double *X = S->X, *dv = S->dinv;
            int64_t i = 0;
            for (; i + 3 < nb; i += 4) {
                s0 += X[i * nh + a] * dv[i] * X[i * nh + b];
                s1 += X[(i + 1) * nh + a] * dv[i + 1] * X[(i + 1) * nh + b];
                s2 += X[(i + 2) * nh + a] * dv[i + 2] * X[(i + 2) * nh + b];
                s3 += X[(i + 3) * nh + a] * dv[i + 3] * X[(i + 3) * nh + b];
            }
            for (; i < nb; i++) s0 += X[i * nh + a] * dv[i] * X[i * nh + b];
            double s = (s0 + s1) + (s2 + s3);
            S->F[a * nh + b] -= s;
            if (a != b) S->F[b * nh + a] -= s;
        }
    return dense_cholesky(S->F, nh, S->eps, S->delta);
}

/* x <- M^-1 x by the factors of `factor` */
static void solve_factored(Sys *S, double *x)
{
    int64_t nb = S->nb, nh = S->nh;
    const double *Y = S->X, *dinv = S->dinv;
    band_forward(S->band, nb, S->bw, x);
    double *xh = x + nb;
    if (nh > 0) {
        /* per hub a sum over the band in a register (an inner loop over the hubs would carry
           each hub's running sum through memory from one band variable to the next) */
        for (int64_t i = 0; i < nb; i++) S->tmp[i] = x[i] * dinv[i];
        for (int64_t h = 0; h < nh; h++) {
            /* four partial sums: a single running sum waits on each addition in turn */
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
            int64_t i = 0;
            for (; i + 3 < nb; i += 4) {
                s0 += Y[i * nh + h] * S->tmp[i];
                s1 += Y[(i + 1) * nh + h] * S->tmp[i + 1];
                s2 += Y[(i + 2) * nh + h] * S->tmp[i + 2];
                s3 += Y[(i + 3) * nh + h] * S->tmp[i + 3];
            }
            for (; i < nb; i++) s0 += Y[i * nh + h] * S->tmp[i];
            xh[h] -= (s0 + s1) + (s2 + s3);
        }
        dense_solve(S->F, nh, xh);
        for (int64_t i = 0; i < nb; i++) {
            double s = 0.0;
            for (int64_t h = 0; h < nh; h++) s += Y[i * nh + h] * xh[h];
            x[i] = (x[i] - s) * dinv[i];
        }
    } else {
        for (int64_t i = 0; i < nb; i++) x[i] *= dinv[i];
    }
    band_backward(S->band, nb, S->bw, x);
}

/* out = P y from P's assembled block (band0: its lower band, E, F), row by row: the band's
   row i holds P[i, i-k] (stored in column i-k) and P[i+k, i] (stored in column i) */
static void p_times(const Sys *S, const double *restrict y, double *restrict out)
{
    int64_t nb = S->nb, nh = S->nh, bw = S->bw, ld = bw + 1;
    const double *restrict B = S->band0;
    const double *restrict E = S->band0 + (S->E - S->band);
    const double *restrict F = S->band0 + (S->F - S->band);
    const double *yh = y + nb;
    for (int64_t i = 0; i < nb; i++) {
        double s = B[i * ld] * y[i];
        int64_t lo = i - bw > 0 ? bw : i, hi = i + bw < nb ? bw : nb - 1 - i;
        for (int64_t k = 1; k <= lo; k++) s += B[(i - k) * ld + k] * y[i - k];
        for (int64_t k = 1; k <= hi; k++) s += B[i * ld + k] * y[i + k];
        for (int64_t h = 0; h < nh; h++) s += E[i * nh + h] * yh[h];
        out[i] = s;
    }
    for (int64_t h = 0; h < nh; h++) {
        double s0 = 0.0, s1 = 0.0;
        int64_t i = 0;
        for (; i + 1 < nb; i += 2) {
            s0 += E[i * nh + h] * y[i];
            s1 += E[(i + 1) * nh + h] * y[i + 1];
        }
        for (; i < nb; i++) s0 += E[i * nh + h] * y[i];
        double s = s0 + s1;
        for (int64_t g = 0; g < nh; g++) s += F[h * nh + g] * yh[g];
        out[nb + h] = s;
    }
}

static void c_times(const Sys *S, const double *y, double *out)
{
    for (int64_t r = 0; r < S->m; r++) {
        int64_t i = S->ci[2 * r], j = S->ci[2 * r + 1];
        double s = S->cv[2 * r] * y[i];
        if (j >= 0) s += S->cv[2 * r + 1] * y[j];
        out[r] = s;
    }
}

/* out += C^T u */
static void ct_times_add(const Sys *S, const double *u, double *out)
{
    for (int64_t r = 0; r < S->m; r++) {
        int64_t i = S->ci[2 * r], j = S->ci[2 * r + 1];
        out[i] += S->cv[2 * r] * u[r];
        if (j >= 0) out[j] += S->cv[2 * r + 1] * u[r];
    }
}

static double max_step(const double *v, const double *dv, int64_t m)
{
    /* v + a dv >= 0 for every i; a division only where the step shrinks */
    double a = 1.0;
    for (int64_t i = 0; i < m; i++)
        if (dv[i] < 0.0 && v[i] + a * dv[i] < 0.0) a = -v[i] / dv[i];
    return a;
}

static double norm_inf(const double *v, int64_t n)
{
    double b = 0.0;
    for (int64_t i = 0; i < n; i++)
        if (fabs(v[i]) > b) b = fabs(v[i]);
    return b;
}

typedef struct {
    int status, iterations;
    double gap, pres, dres;
} Outcome;

static Outcome run(Sys *S, double tol, int maxit, double *y)
{
    Outcome out = {2, 0, 0.0, 0.0, 0.0};
    int64_t n = S->n, m = S->m;
    double *buf = calloc((size_t)(8 * m + 6 * n), sizeof(double));
    if (!buf) return out;
    double *s = buf, *z = s + m, *rp = z + m, *ds = rp + m, *dz = ds + m, *rc = dz + m,
           *wm2 = rc + m, *sinv = wm2 + m;
    double *rd = sinv + m, *dy = rd + n, *r1 = dy + n, *wn2 = r1 + n, *py = wn2 + n,
           *ysave = py + n;
    double nd = 1.0 + norm_inf(S->d, m), nc = 1.0 + norm_inf(S->c, n);

    assemble_p(S);
    /* start: (P + C^T C) y = -c + C^T d, then slacks shifted positive, duals 1 */
    for (int64_t r = 0; r < m; r++) S->W[r] = 1.0;
    assemble(S);
    if (factor(S) < 0) goto done;
    for (int64_t i = 0; i < n; i++) r1[i] = -S->c[i];
    ct_times_add(S, S->d, r1);
    memcpy(y, r1, (size_t)n * sizeof(double));
    solve_factored(S, y);
    c_times(S, y, s);
    double smin = INFINITY;
    for (int64_t r = 0; r < m; r++) {
        s[r] = S->d[r] - s[r];
        if (s[r] < smin) smin = s[r];
    }
    double shift = smin <= 0.0 ? 1.0 - smin : 0.0;
    for (int64_t r = 0; r < m; r++) {
        s[r] += shift;
        if (s[r] < 1.0) s[r] = 1.0;
        z[r] = 1.0;
    }
    Outcome kept = out;
    int accepted = 0, extra = 0;
    for (int it = 0; it <= maxit; it++) {
        out.iterations = it;
        /* rd = P y + c + C^T z;  rp = C y + s - d */
        p_times(S, y, py);
        /* residuals relative to the largest term they sum (as Clarabel scales them) */
        memset(wn2, 0, (size_t)n * sizeof(double));
        ct_times_add(S, z, wn2);
        double sc = norm_inf(py, n), sz = norm_inf(wn2, n);
        for (int64_t i = 0; i < n; i++) rd[i] = py[i] + S->c[i] + wn2[i];
        c_times(S, y, rp);
        double scy = norm_inf(rp, m);
        nc = 1.0 + (sc > sz ? sc : sz) + norm_inf(S->c, n);
        nd = 1.0 + scy + norm_inf(S->d, m);
        double gap = 0.0;
        for (int64_t r = 0; r < m; r++) {
            rp[r] += s[r] - S->d[r];
            gap += s[r] * z[r];
        }
        double pres = norm_inf(rp, m), dres = norm_inf(rd, n);
        out.gap = gap;
        out.pres = pres;
        out.dres = dres;
        /* the gap absolute, or relative to the objective with its constant (r^T r for a
           least-squares stage): Clarabel's two tests */
        double fobj = S->fconst;
        for (int64_t i = 0; i < n; i++) fobj += (0.5 * py[i] + S->c[i]) * y[i];
        double gap_tol = tol * fobj > S->gtol ? tol * fobj : S->gtol;
        if (pres <= tol * nd && dres <= tol * nc) {
            if (gap <= gap_tol * 1e-2) {
                out.status = 0;
                break;
            }
            /* within the tolerances: kept, and a few more iterations tried for a smaller gap;
               whatever ends them (a collapsed step, a failed factorization) returns this one */
            if (gap <= gap_tol) {
                if (!accepted || gap < kept.gap) {
                    memcpy(ysave, y, (size_t)n * sizeof(double));
                    kept = out;
                    kept.status = 0;
                    accepted = 1;
                }
                if (++extra > 3) break;
            }
        }
        if (it == maxit) {
            out.status = 1;
            break;
        }
        double mu = gap / (double)m;
        for (int64_t r = 0; r < m; r++) {
            sinv[r] = 1.0 / s[r]; /* the iteration's one division per row */
            S->W[r] = z[r] * sinv[r];
        }
        assemble(S);
        if (factor(S) < 0) {
            out.status = 2;
            break;
        }
        double alpha = 1.0, sigma = 0.0;
        for (int pass = 0; pass < 3; pass++) {
            /* rc = s z (predictor), s z + ds dz - sigma mu (corrector), or, where the
               corrector's step is short, s z - sigma mu with at least half centering */
            if (pass == 2) {
                if (alpha >= 0.1) break;
                if (sigma < 0.5) sigma = 0.5;
            }
            for (int64_t r = 0; r < m; r++)
                rc[r] = pass == 0   ? s[r] * z[r]
                        : pass == 1 ? s[r] * z[r] + ds[r] * dz[r] - sigma * mu
                                    : s[r] * z[r] - sigma * mu;
            /* r1 = -rd - C^T ((z rp - rc) / s) */
            for (int64_t r = 0; r < m; r++) wm2[r] = -(z[r] * rp[r] - rc[r]) * sinv[r];
            for (int64_t i = 0; i < n; i++) r1[i] = -rd[i];
            ct_times_add(S, wm2, r1);
            memcpy(dy, r1, (size_t)n * sizeof(double));
            solve_factored(S, dy);
            c_times(S, dy, ds);
            for (int64_t r = 0; r < m; r++) {
                ds[r] = -rp[r] - ds[r];
                dz[r] = (-rc[r] - z[r] * ds[r]) * sinv[r];
            }
            double as = max_step(s, ds, m), az = max_step(z, dz, m);
            alpha = as < az ? as : az;
            if (pass == 0) {
                double mu_aff = 0.0;
                for (int64_t r = 0; r < m; r++)
                    mu_aff += (s[r] + alpha * ds[r]) * (z[r] + alpha * dz[r]);
                mu_aff /= (double)m;
                double ratio = mu_aff / mu;
                sigma = ratio * ratio * ratio;
            }
        }
        alpha = 0.99 * alpha;
        if (alpha > 1.0) alpha = 1.0;
        if (alpha < 1e-10) {
            out.status = 3;
            break;
        }
        for (int64_t i = 0; i < n; i++) y[i] += alpha * dy[i];
        for (int64_t r = 0; r < m; r++) {
            s[r] += alpha * ds[r];
            z[r] += alpha * dz[r];
        }
    }
    if (accepted && (out.status != 0 || kept.gap < out.gap)) {
        memcpy(y, ysave, (size_t)n * sizeof(double));
        out = kept;
    }
done:
    free(buf);
    return out;
}

static int get(PyObject *o, Py_buffer *v, const char *name, char kind, int ndim, int writable)
{
    if (PyObject_GetBuffer(o, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    const char *f = v->format ? v->format : "B";
    int ok = v->ndim == ndim && v->itemsize == 8;
    if (ok && kind == 'f') ok = strcmp(f, "d") == 0;
    if (ok && kind == 'i') ok = strcmp(f, "l") == 0 || strcmp(f, "q") == 0;
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous %d-D %s array", name, ndim,
                     kind == 'f' ? "float64" : "int64");
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

static PyObject *solve(PyObject *self, PyObject *args)
{
    PyObject *o[8];
    long long nb, bw;
    double tol, gtol, fconst, eps, dyn;
    int maxit;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOLLdddiOdd", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &nb, &bw, &tol, &gtol, &fconst, &maxit, &o[7], &eps, &dyn))
        return NULL;
    static const char *names[8] = {"pr", "pc", "pv", "ci", "cv", "d", "c", "y"};
    static const char kinds[8] = {'i', 'i', 'f', 'i', 'f', 'f', 'f', 'f'};
    static const int ndims[8] = {1, 1, 1, 2, 2, 1, 1, 1};
    Py_buffer v[8];
    int got = 0;
    PyObject *result = NULL;
    for (; got < 8; got++)
        if (get(o[got], &v[got], names[got], kinds[got], ndims[got], got == 7) < 0) goto done;
    Sys S;
    memset(&S, 0, sizeof S);
    S.n = v[6].shape[0];
    S.m = v[5].shape[0];
    S.p = v[0].shape[0];
    S.nb = nb;
    S.bw = bw;
    S.nh = S.n - nb;
    if (nb < 0 || nb > S.n || bw < 0 || v[1].shape[0] != S.p || v[2].shape[0] != S.p ||
        v[3].shape[0] != S.m || v[3].shape[1] != 2 || v[4].shape[0] != S.m ||
        v[4].shape[1] != 2 || v[7].shape[0] != S.n || S.m == 0) {
        PyErr_SetString(PyExc_ValueError, "inconsistent shapes");
        goto done;
    }
    S.pr = v[0].buf;
    S.pc = v[1].buf;
    S.pv = v[2].buf;
    S.ci = v[3].buf;
    S.cv = v[4].buf;
    S.d = v[5].buf;
    S.c = v[6].buf;
    /* every index in range, and every band entry within bw: else the assembly would write
       outside its arrays */
    for (int64_t k = 0; k < S.p; k++) {
        int64_t i = S.pr[k], j = S.pc[k];
        if (i < 0 || j < 0 || i >= S.n || j >= S.n || i < j || (i < nb && i - j > bw)) {
            PyErr_SetString(PyExc_ValueError, "P entry outside the lower band or range");
            goto done;
        }
    }
    for (int64_t r = 0; r < S.m; r++) {
        int64_t i = S.ci[2 * r], j = S.ci[2 * r + 1];
        int64_t lo = i < j ? i : j, hi = i < j ? j : i;
        if (i < 0 || i >= S.n || j < -1 || j >= S.n || j == i ||
            (j >= 0 && hi < nb && hi - lo > bw)) {
            PyErr_SetString(PyExc_ValueError, "C row outside the band or range");
            goto done;
        }
    }
    size_t block = (size_t)(nb * (bw + 1) + 2 * nb * S.nh + S.nh * S.nh);
    size_t need = 2 * block + (size_t)(S.m + S.n + nb);
    double *mem = calloc(need, sizeof(double));
    S.pos = malloc((size_t)(4 * S.m) * sizeof(int64_t));
    if (!mem || !S.pos) {
        free(mem);
        free(S.pos);
        PyErr_NoMemory();
        goto done;
    }
    S.band = mem;
    S.E = S.band + nb * (bw + 1);
    S.X = S.E + nb * S.nh;
    S.F = S.X + nb * S.nh;
    S.W = S.F + S.nh * S.nh;
    S.tmp = S.W + S.m;
    S.dinv = S.tmp + S.n;
    S.band0 = S.dinv + nb;
    S.eps = eps;
    S.delta = dyn;
    S.gtol = gtol;
    S.fconst = fconst;
    Outcome res;
    double *y = v[7].buf;
    Py_BEGIN_ALLOW_THREADS
#if defined(__SSE2__)
    /* values that decay along the band (B^-1 E, the solves) reach the subnormal range, where
       every operation costs ~100 cycles: flushed to zero here, restored after */
    unsigned int csr = _mm_getcsr();
    _mm_setcsr(csr | 0x8040);
#endif
    res = run(&S, tol, maxit, y);
#if defined(__SSE2__)
    _mm_setcsr(csr);
#endif
    Py_END_ALLOW_THREADS
    free(mem);
    free(S.pos);
    result = Py_BuildValue("iiddd", res.status, res.iterations, res.gap, res.pres, res.dres);
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}


/* normal_entries(indptr, indices, data, r, group, rows, cols, vals, c): the entries of
 * 2 R^T R over the groups (row >= col; one per pair a <= b of a row's entries, 2 v_a v_b, twice
 * that where the pair falls into one group) into rows, cols, vals (sized by the caller: the
 * sum of k (k + 1) / 2 over the rows' counts k), and c = -2 R^T r over the groups. */
static PyObject *normal_entries(PyObject *self, PyObject *args)
{
    PyObject *o[9];
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8]))
        return NULL;
    static const char *names[9] = {"indptr", "indices", "data", "r", "group",
                                   "rows", "cols", "vals", "c"};
    static const char kinds[9] = {'i', 'i', 'f', 'f', 'i', 'i', 'i', 'f', 'f'};
    Py_buffer v[9];
    int got = 0;
    PyObject *result = NULL;
    for (; got < 9; got++)
        if (get(o[got], &v[got], names[got], kinds[got], 1, got >= 5) < 0) goto done;
    {
        const int64_t *indptr = v[0].buf, *indices = v[1].buf, *group = v[4].buf;
        const double *data = v[2].buf, *r = v[3].buf;
        int64_t *rows = v[5].buf, *cols = v[6].buf;
        double *vals = v[7].buf, *c = v[8].buf;
        Py_ssize_t nrow = v[0].shape[0] - 1, nnz = v[1].shape[0], ng = v[8].shape[0];
        Py_ssize_t nv = v[4].shape[0], cap = v[5].shape[0];
        if (nrow < 0 || v[2].shape[0] != nnz || v[3].shape[0] != nrow || v[6].shape[0] != cap ||
            v[7].shape[0] != cap || indptr[0] != 0 || indptr[nrow] != nnz) {
            PyErr_SetString(PyExc_ValueError, "inconsistent shapes");
            goto done;
        }
        Py_ssize_t need = 0;
        for (Py_ssize_t q = 0; q < nrow; q++) {
            int64_t k = indptr[q + 1] - indptr[q];
            if (k < 0) {
                PyErr_SetString(PyExc_ValueError, "indptr: not increasing");
                goto done;
            }
            need += k * (k + 1) / 2;
        }
        for (Py_ssize_t t = 0; t < nnz; t++)
            if (indices[t] < 0 || indices[t] >= nv || group[indices[t]] < 0 ||
                group[indices[t]] >= ng) {
                PyErr_SetString(PyExc_ValueError, "indices or group out of range");
                goto done;
            }
        if (need != cap) {
            PyErr_SetString(PyExc_ValueError, "rows, cols, vals: not the number of pairs");
            goto done;
        }
        Py_BEGIN_ALLOW_THREADS
        memset(c, 0, (size_t)ng * sizeof(double));
        Py_ssize_t at = 0;
        for (Py_ssize_t q = 0; q < nrow; q++) {
            for (int64_t a = indptr[q]; a < indptr[q + 1]; a++) {
                int64_t ga = group[indices[a]];
                c[ga] += -2.0 * (data[a] * r[q]);
                for (int64_t b = a; b < indptr[q + 1]; b++) {
                    int64_t gb = group[indices[b]];
                    double val = 2.0 * data[a] * data[b];
                    if (b != a && ga == gb) val = 2.0 * val;
                    rows[at] = ga > gb ? ga : gb;
                    cols[at] = ga > gb ? gb : ga;
                    vals[at] = val;
                    at++;
                }
            }
        }
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

static int64_t find_root(int64_t *parent, int64_t a)
{
    while (parent[a] != a) {
        parent[a] = parent[parent[a]];
        a = parent[a];
    }
    return a;
}

/* join(pairs, label): label (v,) int64 becomes the smallest member of each set of variables
 * that the pairs (q, 2) join (union-find; label holds 0 .. v-1 on entry) */
static PyObject *join(PyObject *self, PyObject *args)
{
    PyObject *o[2];
    (void)self;
    if (!PyArg_ParseTuple(args, "OO", &o[0], &o[1])) return NULL;
    Py_buffer v[2];
    int got = 0;
    PyObject *result = NULL;
    if (get(o[0], &v[0], "pairs", 'i', 2, 0) < 0) goto done;
    got = 1;
    if (get(o[1], &v[1], "label", 'i', 1, 1) < 0) goto done;
    got = 2;
    {
        const int64_t *pairs = v[0].buf;
        int64_t *label = v[1].buf;
        Py_ssize_t q = v[0].shape[0], nv = v[1].shape[0];
        if (v[0].shape[1] != 2) {
            PyErr_SetString(PyExc_ValueError, "pairs: expected shape (q, 2)");
            goto done;
        }
        for (Py_ssize_t t = 0; t < nv; t++)
            if (label[t] != t) {
                PyErr_SetString(PyExc_ValueError, "label: expected 0 .. v-1");
                goto done;
            }
        for (Py_ssize_t t = 0; t < 2 * q; t++)
            if (pairs[t] < 0 || pairs[t] >= nv) {
                PyErr_SetString(PyExc_ValueError, "pairs: index out of range");
                goto done;
            }
        for (Py_ssize_t t = 0; t < q; t++) {
            int64_t a = find_root(label, pairs[2 * t]), b = find_root(label, pairs[2 * t + 1]);
            if (a < b) label[b] = a;
            else if (b < a) label[a] = b;
        }
        for (Py_ssize_t t = 0; t < nv; t++) label[t] = find_root(label, t);
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

/* layout(P_row, P_col, P_val, ci, ny, band, max_hubs, pr, pc, ci_out, perm)
 *     -> (status, nb, bw, scale)
 * The hubs, band and numbering of `bandqp.prepare`: couplings are P's entries (P_row >= P_col)
 * and the rows of ci (m, 2) with two variables. While a coupling wider than `band` has
 * neither end a hub, the variable with the most such couplings (the first of equals) becomes
 * one (status 1 if that would make more than max_hubs). perm (ny,): band variables first in
 * their order, then the hubs in theirs; bw: the widest coupling between band variables; pr,
 * pc (p,): P's entries renumbered (pr >= pc), ci_out (m, 2) the rows' (-1 stays); scale: the
 * largest sum of P's diagonal entries of one variable, in their order (as numpy's bincount
 * sums them). */
static PyObject *layout(PyObject *self, PyObject *args)
{
    PyObject *o[8];
    long long ny_, band_, max_hubs_;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOLLLOOOO", &o[0], &o[1], &o[2], &o[3], &ny_, &band_,
                          &max_hubs_, &o[4], &o[5], &o[6], &o[7]))
        return NULL;
    static const char *names[8] = {"P_row", "P_col", "P_val", "ci", "pr", "pc", "ci_out", "perm"};
    static const char kinds[8] = {'i', 'i', 'f', 'i', 'i', 'i', 'i', 'i'};
    static const int ndims[8] = {1, 1, 1, 2, 1, 1, 2, 1};
    Py_buffer v[8];
    int got = 0;
    PyObject *result = NULL;
    int64_t *count = NULL, *far_i = NULL, *far_j = NULL;
    uint8_t *hub = NULL;
    double *diag = NULL;
    for (; got < 8; got++)
        if (get(o[got], &v[got], names[got], kinds[got], ndims[got], got >= 4) < 0) goto done;
    {
        int64_t ny = ny_, band = band_, max_hubs = max_hubs_;
        int64_t p = v[0].shape[0], m = v[3].shape[0];
        const int64_t *Pr = v[0].buf, *Pc = v[1].buf, *ci = v[3].buf;
        const double *Pv = v[2].buf;
        int64_t *pr = v[4].buf, *pc = v[5].buf, *co = v[6].buf, *perm = v[7].buf;
        if (ny < 1 || v[1].shape[0] != p || v[2].shape[0] != p || v[3].shape[1] != 2 ||
            v[4].shape[0] != p || v[5].shape[0] != p || v[6].shape[0] != m ||
            v[6].shape[1] != 2 || v[7].shape[0] != ny) {
            PyErr_SetString(PyExc_ValueError, "layout: inconsistent shapes");
            goto done;
        }
        for (int64_t k = 0; k < p; k++)
            if (Pr[k] < 0 || Pr[k] >= ny || Pc[k] < 0 || Pc[k] > Pr[k]) {
                PyErr_SetString(PyExc_ValueError, "layout: P entry outside 0 <= col <= row < ny");
                goto done;
            }
        for (int64_t r = 0; r < m; r++)
            if (ci[2 * r] < 0 || ci[2 * r] >= ny || ci[2 * r + 1] < -1 || ci[2 * r + 1] >= ny) {
                PyErr_SetString(PyExc_ValueError, "layout: C row index outside 0 .. ny-1");
                goto done;
            }
        count = calloc((size_t)ny, sizeof(int64_t));
        hub = calloc((size_t)ny, 1);
        diag = calloc((size_t)ny, sizeof(double));
        far_i = malloc((size_t)(p + m + 1) * sizeof(int64_t));
        far_j = malloc((size_t)(p + m + 1) * sizeof(int64_t));
        if (!count || !hub || !diag || !far_i || !far_j) {
            PyErr_NoMemory();
            goto done;
        }
        int status = 0;
        int64_t nfar = 0, nhub = 0, nb = 0, bw = 0;
        double scale = 0.0;
        Py_BEGIN_ALLOW_THREADS
        for (int64_t k = 0; k < p; k++)
            if (Pr[k] - Pc[k] > band) {
                far_i[nfar] = Pr[k];
                far_j[nfar++] = Pc[k];
            }
        for (int64_t r = 0; r < m; r++) {
            int64_t i = ci[2 * r], j = ci[2 * r + 1];
            if (j >= 0 && (i > j ? i - j : j - i) > band) {
                far_i[nfar] = i;
                far_j[nfar++] = j;
            }
        }
        for (;;) {
            memset(count, 0, (size_t)ny * sizeof(int64_t));
            int any = 0;
            for (int64_t k = 0; k < nfar; k++)
                if (!hub[far_i[k]] && !hub[far_j[k]]) {
                    count[far_i[k]]++;
                    count[far_j[k]]++;
                    any = 1;
                }
            if (!any) break;
            if (nhub >= max_hubs) {
                status = 1;
                break;
            }
            int64_t best = 0;
            for (int64_t i = 1; i < ny; i++)
                if (count[i] > count[best]) best = i;
            hub[best] = 1;
            nhub++;
        }
        if (status == 0) {
            nb = ny - nhub;
            int64_t next_band = 0, next_hub = nb;
            for (int64_t i = 0; i < ny; i++) perm[i] = hub[i] ? next_hub++ : next_band++;
            for (int64_t k = 0; k < p; k++) {
                int64_t i = Pr[k], j = Pc[k];
                if (!hub[i] && !hub[j] && i - j > bw) bw = i - j;
                int64_t a = perm[i], b = perm[j];
                pr[k] = a >= b ? a : b;
                pc[k] = a >= b ? b : a;
                if (i == j) diag[i] += Pv[k];
            }
            for (int64_t r = 0; r < m; r++) {
                int64_t i = ci[2 * r], j = ci[2 * r + 1];
                if (j >= 0 && !hub[i] && !hub[j] && (i > j ? i - j : j - i) > bw)
                    bw = i > j ? i - j : j - i;
                co[2 * r] = perm[i];
                co[2 * r + 1] = j >= 0 ? perm[j] : -1;
            }
            for (int64_t i = 0; i < ny; i++)
                if (i == 0 || diag[i] > scale || isnan(diag[i])) scale = diag[i];
        }
        Py_END_ALLOW_THREADS
        result = Py_BuildValue("(iLLd)", status, (long long)nb, (long long)bw, scale);
    }
done:
    free(count);
    free(hub);
    free(diag);
    free(far_i);
    free(far_j);
    for (int k = 0; k < got; k++) PyBuffer_Release(&v[k]);
    return result;
}

static PyMethodDef bandqp_methods[] = {
    {"solve", solve, METH_VARARGS,
     "solve(pr, pc, pv, ci, cv, d, c, nb, bw, tol, gtol, fconst, maxit, y, eps, delta) -> "
     "(status, iterations, gap, pres, dres): interior-point QP with a banded normal matrix "
     "(GIL released)."},
    {"normal_entries", normal_entries, METH_VARARGS,
     "normal_entries(indptr, indices, data, r, group, rows, cols, vals, c): 2 R^T R and "
     "-2 R^T r over the groups."},
    {"layout", layout, METH_VARARGS,
     "layout(P_row, P_col, P_val, ci, ny, band, max_hubs, pr, pc, ci_out, perm) -> "
     "(status, nb, bw, scale): the hubs, band and numbering of prepare."},
    {"join", join, METH_VARARGS,
     "join(pairs, label): each variable's label becomes the smallest member of its set."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef bandqp_module = {
    PyModuleDef_HEAD_INIT, "_bandqp", "Interior-point QP on banded normal equations.", -1,
    bandqp_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__bandqp(void) { return PyModule_Create(&bandqp_module); }
