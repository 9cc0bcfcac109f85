/* Compiled per-point least-1-norm basic solutions of the fast path (module solver.lp._basic).
 *
 * best_basic(M, c, cols, signs, y, cols_out, signs_out, det_ratio): for every point g, the
 * basic solution of M_g y = c_g (M_g r x n of full row rank, r <= n) of least 1-norm, as
 * solver.lp.fastpath.best_basic_from computes it in numpy (the tests' reference):
 *   1. the point's previous optimal basis cols[g] (all >= 0) with the signs signs[g] (all
 *      nonzero) is tried first: solved and refined once, it is kept when its solution has the
 *      same signs (the dual certificate of an optimal basis depends on M and the signs only);
 *   2. otherwise all C(n, r) bases in lexicographic order: those with |det| > det_ratio times
 *      the largest |det| of the point and a finite solution compete, the least 1-norm wins
 *      (the first on ties), and is refined once; none -> y = 0, cols -1, signs 0.
 * Every basis is solved by the same arithmetic whichever path asks (closed forms for r <= 4:
 * Cramer's rule, and for r = 4 the Laplace expansion over 2 x 2 minors; Gaussian elimination
 * with partial pivoting above), so a reused basis gives the enumeration's values bit for bit.
 * The loop runs with the GIL released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define R_MAX 8
#define N_MAX 8
#define MAX_BASES 70 /* C(8, 4): the most bases of a point with n <= N_MAX */

/* B: r x r, row-major (B[i * r + j]); returns det, x (inf where det == 0) */
static double solve_small(int r, const double *B, const double *rhs, double *x)
{
    double det;
    if (r == 1) {
        det = B[0];
        x[0] = rhs[0] / det;
    } else if (r == 2) {
        double a = B[0], b = B[1], c = B[2], d = B[3];
        det = a * d - b * c;
        x[0] = (d * rhs[0] - b * rhs[1]) / det;
        x[1] = (a * rhs[1] - c * rhs[0]) / det;
    } else if (r == 3) {
        /* columns c0, c1, c2; x12 = c1 x c2, x20 = c2 x c0, x01 = c0 x c1 */
        double c0[3] = {B[0], B[3], B[6]}, c1[3] = {B[1], B[4], B[7]}, c2[3] = {B[2], B[5], B[8]};
        double x12[3] = {c1[1] * c2[2] - c1[2] * c2[1], c1[2] * c2[0] - c1[0] * c2[2],
                         c1[0] * c2[1] - c1[1] * c2[0]};
        double x20[3] = {c2[1] * c0[2] - c2[2] * c0[1], c2[2] * c0[0] - c2[0] * c0[2],
                         c2[0] * c0[1] - c2[1] * c0[0]};
        double x01[3] = {c0[1] * c1[2] - c0[2] * c1[1], c0[2] * c1[0] - c0[0] * c1[2],
                         c0[0] * c1[1] - c0[1] * c1[0]};
        det = c0[0] * x12[0] + c0[1] * x12[1] + c0[2] * x12[2];
        x[0] = (rhs[0] * x12[0] + rhs[1] * x12[1] + rhs[2] * x12[2]) / det;
        x[1] = (rhs[0] * x20[0] + rhs[1] * x20[1] + rhs[2] * x20[2]) / det;
        x[2] = (rhs[0] * x01[0] + rhs[1] * x01[1] + rhs[2] * x01[2]) / det;
    } else if (r == 4) {
        /* every 4 x 4 minor of [B | rhs] by the Laplace expansion over rows (0, 1) | (2, 3) */
        double aug[4][5];
        for (int i = 0; i < 4; i++) {
            for (int j = 0; j < 4; j++) aug[i][j] = B[i * 4 + j];
            aug[i][4] = rhs[i];
        }
        double top[5][5], bot[5][5];
        for (int a = 0; a < 5; a++)
            for (int b = a + 1; b < 5; b++) {
                top[a][b] = aug[0][a] * aug[1][b] - aug[0][b] * aug[1][a];
                bot[a][b] = aug[2][a] * aug[3][b] - aug[2][b] * aug[3][a];
            }
#define PAIR(m, a, b) ((a) < (b) ? (m)[a][b] : -(m)[b][a])
        double minors[5];
        for (int k = -1; k < 4; k++) {
            int cl[4] = {0, 1, 2, 3};
            if (k >= 0) cl[k] = 4;
            int c1 = cl[0], c2 = cl[1], c3 = cl[2], c4 = cl[3];
            double m = 0.0;
            m += PAIR(top, c1, c2) * PAIR(bot, c3, c4);
            m -= PAIR(top, c1, c3) * PAIR(bot, c2, c4);
            m += PAIR(top, c1, c4) * PAIR(bot, c2, c3);
            m += PAIR(top, c2, c3) * PAIR(bot, c1, c4);
            m -= PAIR(top, c2, c4) * PAIR(bot, c1, c3);
            m += PAIR(top, c3, c4) * PAIR(bot, c1, c2);
            minors[k + 1] = m;
        }
#undef PAIR
        det = minors[0];
        for (int k = 0; k < 4; k++) x[k] = minors[k + 1] / det;
    } else {
        double A[R_MAX][R_MAX + 1];
        for (int i = 0; i < r; i++) {
            for (int j = 0; j < r; j++) A[i][j] = B[i * r + j];
            A[i][r] = rhs[i];
        }
        det = 1.0;
        for (int k = 0; k < r; k++) {
            int p = k;
            for (int i = k + 1; i < r; i++)
                if (fabs(A[i][k]) > fabs(A[p][k])) p = i;
            if (A[p][k] == 0.0) {
                det = 0.0;
                break;
            }
            if (p != k) {
                for (int j = k; j <= r; j++) {
                    double t = A[k][j];
                    A[k][j] = A[p][j];
                    A[p][j] = t;
                }
                det = -det;
            }
            det *= A[k][k];
            for (int i = k + 1; i < r; i++) {
                double f = A[i][k] / A[k][k];
                for (int j = k; j <= r; j++) A[i][j] -= f * A[k][j];
            }
        }
        if (det != 0.0)
            for (int i = r - 1; i >= 0; i--) {
                double s = A[i][r];
                for (int j = i + 1; j < r; j++) s -= A[i][j] * x[j];
                x[i] = s / A[i][i];
            }
    }
    if (det == 0.0)
        for (int i = 0; i < r; i++) x[i] = INFINITY;
    return det;
}

static void gather(int r, int n, const double *M, const int64_t *cols, double *B)
{
    for (int i = 0; i < r; i++)
        for (int j = 0; j < r; j++) B[i * r + j] = M[i * n + cols[j]];
}

/* xb after one step of iterative refinement on basis B (Cramer is not backward stable) */
static void refine(int r, const double *B, const double *c, double *xb)
{
    double corr[R_MAX], dx[R_MAX];
    for (int i = 0; i < r; i++) {
        double s = 0.0;
        for (int j = 0; j < r; j++) s += B[i * r + j] * xb[j];
        corr[i] = c[i] - s;
    }
    solve_small(r, B, corr, dx);
    for (int i = 0; i < r; i++) xb[i] += isfinite(dx[i]) ? dx[i] : 0.0;
}

static int8_t sign_of(double v) { return (int8_t)((v > 0) - (v < 0)); }

static void point(int r, int n, const double *M, const double *c, const int64_t *cols_in,
                  const int8_t *signs_in, double *y, int64_t *cols_out, int8_t *signs_out,
                  double det_ratio, const int64_t *combos, int nb, double *dets, double *xs)
{
    double B[R_MAX * R_MAX], xb[R_MAX];
    for (int j = 0; j < n; j++) y[j] = 0.0;
    int warm = 1;
    for (int i = 0; i < r; i++) warm &= cols_in[i] >= 0 && cols_in[i] < n && signs_in[i] != 0;
    if (warm) {
        gather(r, n, M, cols_in, B);
        solve_small(r, B, c, xb);
        int ok = 1;
        for (int i = 0; i < r; i++) {
            if (!isfinite(xb[i])) xb[i] = 0.0;
        }
        refine(r, B, c, xb);
        for (int i = 0; i < r; i++) ok &= isfinite(xb[i]) && sign_of(xb[i]) == signs_in[i];
        if (ok) {
            for (int i = 0; i < r; i++) {
                y[cols_in[i]] = xb[i];
                cols_out[i] = cols_in[i];
                signs_out[i] = signs_in[i];
            }
            return;
        }
    }
    double top = 0.0;
    for (int q = 0; q < nb; q++) {
        gather(r, n, M, combos + q * r, B);
        dets[q] = fabs(solve_small(r, B, c, xs + q * r));
        if (dets[q] > top) top = dets[q];
    }
    int best = -1;
    double best_obj = INFINITY;
    for (int q = 0; q < nb; q++) {
        if (!(dets[q] > det_ratio * top)) continue;
        double obj = 0.0;
        for (int i = 0; i < r; i++) obj += fabs(xs[q * r + i]);
        if (isfinite(obj) && obj < best_obj) {
            best_obj = obj;
            best = q;
        }
    }
    if (best < 0) {
        for (int i = 0; i < r; i++) {
            cols_out[i] = -1;
            signs_out[i] = 0;
        }
        return;
    }
    const int64_t *bc = combos + best * r;
    gather(r, n, M, bc, B);
    memcpy(xb, xs + best * r, (size_t)r * sizeof(double));
    refine(r, B, c, xb);
    for (int i = 0; i < r; i++) {
        y[bc[i]] = xb[i];
        cols_out[i] = bc[i];
        signs_out[i] = sign_of(xb[i]);
    }
}

/* all r-subsets of 0..n-1 in lexicographic order (itertools.combinations), into combos
   (nb x r); their number nb (at most C(8, 4) = 70 = MAX_BASES for n <= 8) */
static int make_combos(int r, int n, int64_t *combos)
{
    int nb = 0, idx[R_MAX];
    for (int i = 0; i < r; i++) idx[i] = i;
    for (;;) {
        for (int i = 0; i < r; i++) combos[nb * r + i] = idx[i];
        nb++;
        int i = r - 1;
        while (i >= 0 && idx[i] == n - r + i) i--;
        if (i < 0) return nb;
        idx[i]++;
        for (int j = i + 1; j < r; j++) idx[j] = idx[j - 1] + 1;
    }
}

static int check(PyObject *obj, Py_buffer *v, const char *name, char kind, int size, int ndim,
                 int writable)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, v, flags) < 0) return -1;
    const char *f = v->format ? v->format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    int ok = v->ndim == ndim && v->itemsize == size;
    if (ok && kind == 'f') ok = strcmp(f, "d") == 0;
    if (ok && kind == 'i') ok = strcmp(f, "l") == 0 || strcmp(f, "q") == 0;
    if (ok && kind == 'b') ok = strcmp(f, "b") == 0;
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous %d-D %s array", name, ndim,
                     kind == 'f' ? "float64" : (kind == 'i' ? "int64" : "int8"));
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

static PyObject *best_basic(PyObject *self, PyObject *args)
{
    PyObject *o[7];
    double det_ratio;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOd", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &det_ratio))
        return NULL;
    static const char *names[7] = {"M", "c", "cols", "signs", "y", "cols_out", "signs_out"};
    static const char kinds[7] = {'f', 'f', 'i', 'b', 'f', 'i', 'b'};
    static const int sizes[7] = {8, 8, 8, 1, 8, 8, 1};
    static const int ndims[7] = {3, 2, 2, 2, 2, 2, 2};
    Py_buffer v[7];
    int got = 0;
    PyObject *result = NULL;
    for (; got < 7; got++)
        if (check(o[got], &v[got], names[got], kinds[got], sizes[got], ndims[got], got >= 4) < 0)
            goto done;
    Py_ssize_t G = v[0].shape[0], r = v[0].shape[1], n = v[0].shape[2];
    if (r > n || n > N_MAX || r > R_MAX) {
        PyErr_Format(PyExc_ValueError, "M: need r <= n <= %d, got r = %zd, n = %zd", N_MAX, r, n);
        goto done;
    }
    for (int i = 1; i < 7; i++) {
        Py_ssize_t want = (i == 4) ? n : r;
        if (v[i].shape[0] != G || v[i].shape[1] != want) {
            PyErr_Format(PyExc_ValueError, "%s: expected shape (%zd, %zd)", names[i], G, want);
            goto done;
        }
    }
    if (r == 0) {
        memset(v[4].buf, 0, (size_t)(G * n) * sizeof(double));
        Py_INCREF(Py_None);
        result = Py_None;
        goto done;
    }
    int64_t combos[MAX_BASES * R_MAX];
    int nb = make_combos((int)r, (int)n, combos);
    {
        const double *M = v[0].buf, *c = v[1].buf;
        const int64_t *cols = v[2].buf;
        const int8_t *signs = v[3].buf;
        double *y = v[4].buf;
        int64_t *cols_out = v[5].buf;
        int8_t *signs_out = v[6].buf;
        double dets[MAX_BASES], xs[MAX_BASES * R_MAX];
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t g = 0; g < G; g++)
            point((int)r, (int)n, M + g * r * n, c + g * r, cols + g * r, signs + g * r,
                  y + g * n, cols_out + g * r, signs_out + g * r, det_ratio, combos, nb, dets, xs);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

/* best_basic_rows(A, b, sel, rows, S, w, basis, signs, y, det_ratio): the same for the points
   sel of a path, each point's system gathered here: M = (S A_p / w)[rows], c = (S b_p)[rows]
   (the operations and order of numpy's (S[rows] * A[sel][:, rows]) / w), its previous basis
   and signs read from and written back to basis[p, :r], signs[p, :r], and its y to y[p]. */
static PyObject *best_basic_rows(PyObject *self, PyObject *args)
{
    PyObject *o[9];
    double det_ratio;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOd", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8], &det_ratio))
        return NULL;
    static const char *names[9] = {"A", "b", "sel", "rows", "S", "w", "basis", "signs", "y"};
    static const char kinds[9] = {'f', 'f', 'i', 'i', 'f', 'f', 'b', 'b', 'f'};
    static const int sizes[9] = {8, 8, 8, 8, 8, 8, 1, 1, 8};
    static const int ndims[9] = {3, 2, 1, 1, 1, 1, 2, 2, 2};
    Py_buffer v[9];
    int got = 0;
    PyObject *result = NULL;
    for (; got < 9; got++)
        if (check(o[got], &v[got], names[got], kinds[got], sizes[got], ndims[got], got >= 6) < 0)
            goto done;
    Py_ssize_t N = v[0].shape[0], m = v[0].shape[1], n = v[0].shape[2];
    Py_ssize_t G = v[2].shape[0], r = v[3].shape[0];
    if (r > n || n > N_MAX || r > R_MAX || r < 1 || v[1].shape[0] != N || v[1].shape[1] != m ||
        v[4].shape[0] != m || v[5].shape[0] != n) {
        PyErr_SetString(PyExc_ValueError, "A (N, m, n), b (N, m), S (m,), w (n,), 1 <= r <= n <= 8");
        goto done;
    }
    for (int i = 6; i < 9; i++)
        if (v[i].shape[0] != N || v[i].shape[1] != n) {
            PyErr_Format(PyExc_ValueError, "%s: expected shape (N, n)", names[i]);
            goto done;
        }
    {
        const int64_t *sel = v[2].buf, *rows = v[3].buf;
        for (Py_ssize_t g = 0; g < G; g++)
            if (sel[g] < 0 || sel[g] >= N) {
                PyErr_SetString(PyExc_ValueError, "sel: point index out of range");
                goto done;
            }
        for (Py_ssize_t i = 0; i < r; i++)
            if (rows[i] < 0 || rows[i] >= m) {
                PyErr_SetString(PyExc_ValueError, "rows: row index out of range");
                goto done;
            }
        int64_t combos[MAX_BASES * R_MAX];
        int nb = make_combos((int)r, (int)n, combos);
        const double *A = v[0].buf, *b = v[1].buf, *S = v[4].buf, *w = v[5].buf;
        int8_t *basis = v[6].buf, *signs = v[7].buf;
        double *y = v[8].buf;
        double dets[MAX_BASES], xs[MAX_BASES * R_MAX];
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t g = 0; g < G; g++) {
            int64_t p = sel[g];
            double M[R_MAX * N_MAX], c[R_MAX];
            int64_t cols_in[R_MAX], cols_out[R_MAX];
            int8_t signs_in[R_MAX], signs_out[R_MAX];
            for (Py_ssize_t i = 0; i < r; i++) {
                double Si = S[rows[i]];
                const double *Ai = A + (p * m + rows[i]) * n;
                for (Py_ssize_t j = 0; j < n; j++) M[i * n + j] = (Si * Ai[j]) / w[j];
                c[i] = Si * b[p * m + rows[i]];
                cols_in[i] = basis[p * n + i];
                signs_in[i] = signs[p * n + i];
            }
            point((int)r, (int)n, M, c, cols_in, signs_in, y + p * n, cols_out, signs_out,
                  det_ratio, combos, nb, dets, xs);
            for (Py_ssize_t i = 0; i < r; i++) {
                basis[p * n + i] = (int8_t)cols_out[i];
                signs[p * n + i] = signs_out[i];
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

static PyMethodDef basic_methods[] = {
    {"best_basic_rows", best_basic_rows, METH_VARARGS,
     "best_basic_rows(A, b, sel, rows, S, w, basis, signs, y, det_ratio): best_basic for the "
     "points sel, their systems gathered from A, b (GIL released)."},
    {"best_basic", best_basic, METH_VARARGS,
     "best_basic(M, c, cols, signs, y, cols_out, signs_out, det_ratio): per-point least-1-norm "
     "basic solutions (GIL released)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef basic_module = {
    PyModuleDef_HEAD_INIT, "_basic", "Compiled per-point basic solutions of the fast path.", -1,
    basic_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__basic(void) { return PyModule_Create(&basic_module); }
