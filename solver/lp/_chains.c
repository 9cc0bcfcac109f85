/* Compiled elimination of a window's zero-cost chain variables (module solver.lp._chains; the
 * method and its exactness: solver/lp/chains.py, whose numpy form the tests compare this with).
 *
 * reduce(step_lo, step_hi, lb, ub, kept, number, new_lb, new_ub,
 *        e_minus, e_plus, e_rhs, g_minus, g_plus, g_rhs) -> (ne, ng)
 *   step_lo, step_hi (K-1, n) float64: bounds of x[k+1, i] - x[k, i] (-inf / +inf: none);
 *   lb, ub (K, n) float64; kept (K, n) uint8 (its first and last row all 1); number (K, n)
 *   int64: the reduced variable of each kept (k, i); new_lb, new_ub (v,) float64: the kept
 *   variables' bounds, tightened in place. Per axis, over each run between consecutive kept
 *   points p < q, it writes the equality x_q - x_p = L (when L == U, finite) into e_*, else
 *   x_q - x_p <= U and x_p - x_q <= -L (where finite) into g_* (the axis's <= U rows, then its
 *   >= L rows); minus / plus are the variables' numbers. The arrays take n (K - 1) rows (e_*)
 *   and 2 n (K - 1) (g_*); returns how many were written.
 *
 * Each number is formed as chains.reduce_chains forms it: sums of the finite steps as prefix
 * sums in long double (numpy's longdouble), their differences rounded to double, then the
 * double operations; max / min propagate NaN as numpy's maximum / minimum. So the result is
 * the numpy implementation's bit for bit. The loops run with the GIL released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static double max_nan(double a, double b)
{
    if (isnan(a) || isnan(b)) return NAN;
    return b > a ? b : a;
}

static double min_nan(double a, double b)
{
    if (isnan(a) || isnan(b)) return NAN;
    return b < a ? b : a;
}

typedef struct {
    int64_t K, n, cap;
    const double *lo, *hi, *lb, *ub;
    const uint8_t *kept;
    const int64_t *number;
    double *new_lb, *new_ub;
    int64_t *em, *ep, *gm, *gp;
    double *er, *gr;
} Chains;

/* 0 on success, -1 out of memory, -2 a number outside new_lb */
static int reduce_all(Chains *C, int64_t v, int64_t *ne_out, int64_t *ng_out)
{
    int64_t K = C->K, n = C->n, ne = 0, ng = 0;
    long double *PL = malloc((size_t)K * sizeof(long double));
    long double *PU = malloc((size_t)K * sizeof(long double));
    int64_t *CL = malloc((size_t)K * sizeof(int64_t));
    int64_t *CU = malloc((size_t)K * sizeof(int64_t));
    int64_t *dn_m = malloc((size_t)K * sizeof(int64_t));
    int64_t *dn_p = malloc((size_t)K * sizeof(int64_t));
    double *dn_r = malloc((size_t)K * sizeof(double));
    int status = 0;
    if (!PL || !PU || !CL || !CU || !dn_m || !dn_p || !dn_r) {
        status = -1;
        goto done;
    }
    for (int64_t i = 0; i < n; i++) {
        PL[0] = PU[0] = 0.0L;
        CL[0] = CU[0] = 0;
        for (int64_t k = 0; k + 1 < K; k++) {
            double l = C->lo[k * n + i], h = C->hi[k * n + i];
            int l_inf = isinf(l) && l < 0, h_inf = isinf(h) && h > 0;
            PL[k + 1] = PL[k] + (long double)(l_inf ? 0.0 : l);
            PU[k + 1] = PU[k] + (long double)(h_inf ? 0.0 : h);
            CL[k + 1] = CL[k] + l_inf;
            CU[k + 1] = CU[k] + h_inf;
        }
        int64_t ndn = 0, p = 0;
        for (int64_t q = 1; q < K; q++) {
            if (!C->kept[q * n + i]) continue;
            double L = CL[q] == CL[p] ? (double)(PL[q] - PL[p]) : -INFINITY;
            double U = CU[q] == CU[p] ? (double)(PU[q] - PU[p]) : INFINITY;
            double lb_q = -INFINITY, ub_q = INFINITY, lb_p = -INFINITY, ub_p = INFINITY;
            for (int64_t j = p + 1; j < q; j++) {
                double lbj = C->lb[j * n + i], ubj = C->ub[j * n + i];
                double t_a = CL[q] == CL[j] ? lbj + (double)(PL[q] - PL[j]) : -INFINITY;
                double t_b = CU[q] == CU[j] ? ubj + (double)(PU[q] - PU[j]) : INFINITY;
                double t_c = CU[j] == CU[p] ? lbj - (double)(PU[j] - PU[p]) : -INFINITY;
                double t_d = CL[j] == CL[p] ? ubj - (double)(PL[j] - PL[p]) : INFINITY;
                lb_q = max_nan(lb_q, t_a);
                ub_q = min_nan(ub_q, t_b);
                lb_p = max_nan(lb_p, t_c);
                ub_p = min_nan(ub_p, t_d);
            }
            int64_t iq = C->number[q * n + i], ip = C->number[p * n + i];
            if (iq < 0 || iq >= v || ip < 0 || ip >= v) {
                status = -2;
                goto done;
            }
            C->new_lb[iq] = max_nan(C->new_lb[iq], lb_q);
            C->new_ub[iq] = min_nan(C->new_ub[iq], ub_q);
            C->new_lb[ip] = max_nan(C->new_lb[ip], lb_p);
            C->new_ub[ip] = min_nan(C->new_ub[ip], ub_p);
            int eq = isfinite(L) && L == U;
            if (eq) {
                C->em[ne] = ip;
                C->ep[ne] = iq;
                C->er[ne] = L;
                ne++;
            } else {
                if (isfinite(U)) {
                    C->gm[ng] = ip;
                    C->gp[ng] = iq;
                    C->gr[ng] = U;
                    ng++;
                }
                if (isfinite(L)) {
                    dn_m[ndn] = iq;
                    dn_p[ndn] = ip;
                    dn_r[ndn] = -L;
                    ndn++;
                }
            }
            p = q;
        }
        /* the axis's >= L rows after its <= U rows, as the numpy form appends them */
        memcpy(C->gm + ng, dn_m, (size_t)ndn * sizeof(int64_t));
        memcpy(C->gp + ng, dn_p, (size_t)ndn * sizeof(int64_t));
        memcpy(C->gr + ng, dn_r, (size_t)ndn * sizeof(double));
        ng += ndn;
    }
done:
    free(PL);
    free(PU);
    free(CL);
    free(CU);
    free(dn_m);
    free(dn_p);
    free(dn_r);
    *ne_out = ne;
    *ng_out = ng;
    return status;
}

static int get(PyObject *o, Py_buffer *v, const char *name, char kind, int ndim, int writable)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(o, v, flags) < 0) return -1;
    const char *f = v->format ? v->format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    int ok = v->ndim == ndim &&
             ((kind == 'd' && v->itemsize == 8 && strcmp(f, "d") == 0) ||
              (kind == 'q' && v->itemsize == 8 && (strcmp(f, "q") == 0 || strcmp(f, "l") == 0)) ||
              (kind == 'B' && v->itemsize == 1 && (strcmp(f, "B") == 0 || strcmp(f, "?") == 0)));
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous %d-D %s array", name, ndim,
                     kind == 'd' ? "float64" : kind == 'q' ? "int64" : "uint8 / bool");
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

#define NARGS 14

static PyObject *reduce(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[NARGS];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13]))
        return NULL;
    static const char *names[NARGS] = {"step_lo", "step_hi", "lb",      "ub",    "kept",
                                       "number",  "new_lb",  "new_ub",  "e_minus", "e_plus",
                                       "e_rhs",   "g_minus", "g_plus",  "g_rhs"};
    static const char kinds[NARGS] = {'d', 'd', 'd', 'd', 'B', 'q', 'd',
                                      'd', 'q', 'q', 'd', 'q', 'q', 'd'};
    static const int ndims[NARGS] = {2, 2, 2, 2, 2, 2, 1, 1, 1, 1, 1, 1, 1, 1};
    Py_buffer b[NARGS];
    int got = 0;
    PyObject *result = NULL;
    for (; got < NARGS; got++)
        if (get(o[got], &b[got], names[got], kinds[got], ndims[got], got >= 6) < 0) goto done;
    {
        Py_ssize_t K = b[2].shape[0], n = b[2].shape[1];
        Py_ssize_t steps = K > 0 ? K - 1 : 0, cap = n * steps, v = b[6].shape[0];
        int shapes_ok = b[3].shape[0] == K && b[3].shape[1] == n && b[4].shape[0] == K &&
                        b[4].shape[1] == n && b[5].shape[0] == K && b[5].shape[1] == n &&
                        b[0].shape[0] == steps && b[0].shape[1] == n &&
                        b[1].shape[0] == steps && b[1].shape[1] == n && b[7].shape[0] == v &&
                        b[8].shape[0] >= cap && b[9].shape[0] >= cap && b[10].shape[0] >= cap &&
                        b[11].shape[0] >= 2 * cap && b[12].shape[0] >= 2 * cap &&
                        b[13].shape[0] >= 2 * cap;
        if (!shapes_ok) {
            PyErr_SetString(PyExc_ValueError,
                            "reduce: shapes (K-1, n), (K, n), (v,) and outputs of n (K-1) "
                            "and 2 n (K-1) rows expected");
            goto done;
        }
        Chains C = {K, n, cap, b[0].buf, b[1].buf, b[2].buf, b[3].buf, b[4].buf, b[5].buf,
                    b[6].buf, b[7].buf, b[8].buf, b[9].buf, b[11].buf, b[12].buf, b[10].buf,
                    b[13].buf};
        int64_t ne = 0, ng = 0;
        int status = 0;
        if (K >= 2) {
            Py_BEGIN_ALLOW_THREADS
            status = reduce_all(&C, v, &ne, &ng);
            Py_END_ALLOW_THREADS
        }
        if (status == -1) {
            PyErr_NoMemory();
            goto done;
        }
        if (status == -2) {
            PyErr_SetString(PyExc_ValueError, "reduce: a kept point's number is outside new_lb");
            goto done;
        }
        result = Py_BuildValue("(LL)", (long long)ne, (long long)ng);
    }
done:
    for (int k = 0; k < got; k++) PyBuffer_Release(&b[k]);
    return result;
}

static PyMethodDef chains_methods[] = {
    {"reduce", reduce, METH_VARARGS,
     "reduce(step_lo, step_hi, lb, ub, kept, number, new_lb, new_ub, e_minus, e_plus, e_rhs, "
     "g_minus, g_plus, g_rhs) -> (ne, ng): the chains' elimination (GIL released)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef chains_module = {
    PyModuleDef_HEAD_INIT, "_chains", "Elimination of zero-cost chain variables.", -1,
    chains_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__chains(void) { return PyModule_Create(&chains_module); }
