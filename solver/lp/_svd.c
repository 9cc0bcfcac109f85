/* Compiled batched SVD of small matrices (module solver.lp._svd).
 *
 * svd(M, U, s): for every M_g (m x n, m, n <= 8), the thin SVD M_g = U_g diag(s_g) V_g^T with
 * k = min(m, n) singular values s_g in descending order and U_g (m x k), as
 * numpy.linalg.svd(M, full_matrices=False) gives them (up to the signs of singular vectors,
 * and U's columns for zero singular values, which are left zero). With U = None only s.
 *
 * gram_det(M, out): det(M_g M_g^T) for every M_g (m x n, m <= n <= 8), by Gaussian
 * elimination with partial pivoting of the Gram matrix, as numpy.linalg.det(M M^T) computes it
 * (to rounding).
 *
 * One-sided Jacobi (Hestenes): rotations orthogonalize the columns of M^T (m <= n) or of M
 * (m > n); a pair is rotated while |x_i . x_j| > 1e-15 sqrt(|x_i|^2 |x_j|^2). It computes
 * small singular values to high relative accuracy, and for these sizes it is several times
 * faster than LAPACK called once per matrix. The loop runs with the GIL released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define DIM 8
#define SWEEPS 60

/* columns X[:, c] of a (len x cols) column-major work array, orthogonalized in place; the
   rotations are applied to V (cols x cols, column-major) too when V is given. */
static void jacobi(double *X, int len, int cols, double *V)
{
    for (int sweep = 0; sweep < SWEEPS; sweep++) {
        int rotated = 0;
        for (int i = 0; i < cols - 1; i++)
            for (int j = i + 1; j < cols; j++) {
                double *xi = X + i * len, *xj = X + j * len;
                double a = 0.0, b = 0.0, g = 0.0;
                for (int t = 0; t < len; t++) {
                    a += xi[t] * xi[t];
                    b += xj[t] * xj[t];
                    g += xi[t] * xj[t];
                }
                if (g == 0.0 || fabs(g) <= 1e-15 * sqrt(a * b)) continue;
                rotated = 1;
                double zeta = (b - a) / (2.0 * g);
                double tt = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + tt * tt), sn = c * tt;
                for (int t = 0; t < len; t++) {
                    double u = xi[t], v = xj[t];
                    xi[t] = c * u - sn * v;
                    xj[t] = sn * u + c * v;
                }
                if (V) {
                    double *vi = V + i * cols, *vj = V + j * cols;
                    for (int t = 0; t < cols; t++) {
                        double u = vi[t], v = vj[t];
                        vi[t] = c * u - sn * v;
                        vj[t] = sn * u + c * v;
                    }
                }
            }
        if (!rotated) break;
    }
}

static void one(const double *M, int m, int n, double *U, double *s)
{
    double X[DIM * DIM], V[DIM * DIM], norm[DIM];
    int order[DIM];
    int k = m < n ? m : n;
    if (m <= n) {
        /* X = M^T: column i is row i of M (length n); M = V diag(|y|) (Y / |y|)^T */
        for (int i = 0; i < m; i++)
            for (int t = 0; t < n; t++) X[i * n + t] = M[i * n + t];
        memset(V, 0, sizeof(V));
        for (int i = 0; i < m; i++) V[i * m + i] = 1.0;
        jacobi(X, n, m, U ? V : NULL);
        for (int i = 0; i < m; i++) {
            double a = 0.0;
            for (int t = 0; t < n; t++) a += X[i * n + t] * X[i * n + t];
            norm[i] = sqrt(a);
        }
    } else {
        /* X = M: column j is column j of M (length m); U_j = y_j / |y_j| */
        for (int j = 0; j < n; j++)
            for (int t = 0; t < m; t++) X[j * m + t] = M[t * n + j];
        jacobi(X, m, n, NULL);
        for (int j = 0; j < n; j++) {
            double a = 0.0;
            for (int t = 0; t < m; t++) a += X[j * m + t] * X[j * m + t];
            norm[j] = sqrt(a);
        }
    }
    for (int i = 0; i < k; i++) order[i] = i;
    for (int i = 1; i < k; i++) { /* descending, stable */
        int o = order[i], j = i;
        while (j > 0 && norm[order[j - 1]] < norm[o]) {
            order[j] = order[j - 1];
            j--;
        }
        order[j] = o;
    }
    for (int c = 0; c < k; c++) {
        int o = order[c];
        s[c] = norm[o];
        if (!U) continue;
        for (int t = 0; t < m; t++) {
            double v;
            if (m <= n)
                v = V[o * m + t];
            else
                v = norm[o] > 0 ? X[o * m + t] / norm[o] : 0.0;
            U[t * k + c] = v;
        }
    }
}

static int view(PyObject *o, Py_buffer *v, int ndim, int writable, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(o, v, flags) < 0) return -1;
    const char *f = v->format ? v->format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    if (v->ndim != ndim || v->itemsize != 8 || strcmp(f, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous %d-D float64 array", name, ndim);
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

static PyObject *svd(PyObject *self, PyObject *args)
{
    PyObject *Mo, *Uo, *so;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOO", &Mo, &Uo, &so)) return NULL;
    Py_buffer Mv, Uv, sv;
    int hasU = Uo != Py_None;
    if (view(Mo, &Mv, 3, 0, "M") < 0) return NULL;
    if (view(so, &sv, 2, 1, "s") < 0) {
        PyBuffer_Release(&Mv);
        return NULL;
    }
    if (hasU && view(Uo, &Uv, 3, 1, "U") < 0) {
        PyBuffer_Release(&Mv);
        PyBuffer_Release(&sv);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t G = Mv.shape[0], m = Mv.shape[1], n = Mv.shape[2], k = m < n ? m : n;
    if (m < 1 || n < 1 || m > DIM || n > DIM) {
        PyErr_Format(PyExc_ValueError, "M: matrices up to %d x %d", DIM, DIM);
        goto done;
    }
    if (sv.shape[0] != G || sv.shape[1] != k ||
        (hasU && (Uv.shape[0] != G || Uv.shape[1] != m || Uv.shape[2] != k))) {
        PyErr_SetString(PyExc_ValueError, "U (G, m, k) and s (G, k) with k = min(m, n)");
        goto done;
    }
    {
        const double *M = Mv.buf;
        double *U = hasU ? Uv.buf : NULL, *s = sv.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t g = 0; g < G; g++)
            one(M + g * m * n, (int)m, (int)n, U ? U + g * m * k : NULL, s + g * k);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&Mv);
    PyBuffer_Release(&sv);
    if (hasU) PyBuffer_Release(&Uv);
    return result;
}

/* det(M_g M_g^T) of one m x n matrix (m <= n): its Gram matrix, then Gaussian elimination
   with partial pivoting (the product of the pivots, signed by the row exchanges) */
static double gram_det_one(const double *M, int m, int n)
{
    double A[DIM * DIM];
    for (int i = 0; i < m; i++)
        for (int j = 0; j <= i; j++) {
            double t = 0.0;
            for (int c = 0; c < n; c++) t += M[i * n + c] * M[j * n + c];
            A[i * m + j] = t;
            A[j * m + i] = t;
        }
    double det = 1.0;
    for (int c = 0; c < m; c++) {
        int p = c;
        for (int r = c + 1; r < m; r++)
            if (fabs(A[r * m + c]) > fabs(A[p * m + c])) p = r;
        if (A[p * m + c] == 0.0) return 0.0;
        if (p != c) {
            for (int t = 0; t < m; t++) {
                double x = A[c * m + t];
                A[c * m + t] = A[p * m + t];
                A[p * m + t] = x;
            }
            det = -det;
        }
        double piv = A[c * m + c];
        det *= piv;
        for (int r = c + 1; r < m; r++) {
            double f = A[r * m + c] / piv;
            for (int t = c + 1; t < m; t++) A[r * m + t] -= f * A[c * m + t];
        }
    }
    return det;
}

static PyObject *gram_det(PyObject *self, PyObject *args)
{
    PyObject *Mo, *oo;
    (void)self;
    if (!PyArg_ParseTuple(args, "OO", &Mo, &oo)) return NULL;
    Py_buffer Mv, ov;
    if (view(Mo, &Mv, 3, 0, "M") < 0) return NULL;
    if (view(oo, &ov, 1, 1, "out") < 0) {
        PyBuffer_Release(&Mv);
        return NULL;
    }
    PyObject *result = NULL;
    Py_ssize_t G = Mv.shape[0], m = Mv.shape[1], n = Mv.shape[2];
    if (m < 1 || m > n || m > DIM || n > DIM) {
        PyErr_Format(PyExc_ValueError, "M: m x n matrices, 1 <= m <= n <= %d", DIM);
        goto done;
    }
    if (ov.shape[0] != G) {
        PyErr_SetString(PyExc_ValueError, "out: (G,) for M (G, m, n)");
        goto done;
    }
    {
        const double *M = Mv.buf;
        double *out = ov.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t g = 0; g < G; g++) out[g] = gram_det_one(M + g * m * n, (int)m, (int)n);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&Mv);
    PyBuffer_Release(&ov);
    return result;
}

static PyMethodDef svd_methods[] = {
    {"svd", svd, METH_VARARGS, "svd(M, U or None, s): batched thin SVD (GIL released)."},
    {"gram_det", gram_det, METH_VARARGS,
     "gram_det(M, out): det(M_g M_g^T) of each m x n M_g, m <= n <= 8 (GIL released)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef svd_module = {
    PyModuleDef_HEAD_INIT, "_svd", "Batched SVD of small matrices.", -1, svd_methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__svd(void) { return PyModule_Create(&svd_module); }
