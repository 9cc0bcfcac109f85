/* Compiled kinematic-chain kernel of vecomp (module solver._chain).
 *
 * One function, run(ops, consts, sources, out, n_regs): for every point k it runs a short
 * program of pose operations on registers holding rigid poses (R 3x3, t 3, mm) and writes the
 * point's row of `out`. The programs are built by solver.chain_program from the machine's
 * kinematic model; each operation is the per-point form of one method of solver.poses.Poses,
 * with the same floating-point operations in the same order (no fused multiply-add: built with
 * -ffp-contract=off), so the numpy implementation stays the reference of the tests.
 *
 * Why compiled: the numpy chain makes ~40 passes over length-N arrays per pose, each with a
 * temporary; here a point's registers stay in the CPU's registers and cache. The loop runs
 * with the GIL released, so the thread pool's batches run on all cores.
 *
 * ops:     int32 (n_ops, 5)  [opcode, reg, a, b, c]
 * consts:  float64 (n_ops, 16) constant operands of each operation
 * sources: tuple of float64 C-contiguous 2-D arrays, each (N, cols): per-point operands
 * out:     float64 C-contiguous 2-D array (N, width): each point's outputs
 */
#define _GNU_SOURCE /* sincos */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

enum {
    OP_IDENTITY = 0,       /* reg = I */
    OP_CONST = 1,          /* reg = (R = consts[0:9] row-major, t = consts[9:12]) */
    OP_TRANSLATE = 2,      /* reg @ Trans(consts[0:3]) */
    OP_TRANSLATE_ALONG = 3,/* reg @ Trans(consts[0] * x e_a), x = sources[b][k, c] */
    OP_ROTATE = 4,         /* reg @ Rot(e_a, consts[0] * x) */
    OP_APPLY_CONST = 5,    /* reg @ T, T = consts[0:16] row-major 4x4 */
    OP_PRE_TRANSLATE = 6,  /* Trans(consts[0:3]) @ reg */
    OP_PRE_TRANSLATE_ALONG = 7, /* Trans(consts[0] * x e_a) @ reg */
    OP_PRE_ROTATE = 8,     /* Rot(e_a, consts[0] * x) @ reg */
    OP_RELATIVE = 9,       /* reg = regs[a]^-1 @ regs[b] */
    OP_JACOBIAN_COLUMN = 10, /* out[r * b + a] = consts[6] * [R^T (v - t x w); R^T w][r] */
    OP_TWIST = 11,         /* out[a:a+6] = [t, rotation vector of R] */
    OP_COUNT = 12
};

#define MAX_REGS 8
#define MAX_SOURCES 32

typedef struct {
    double R[9]; /* row-major */
    double t[3];
} pose_t;

static const int PLANE_I[3] = {1, 2, 0};
static const int PLANE_J[3] = {2, 0, 1};

static void rotation_vector(const double *R, double *out)
{
    double w0 = 0.5 * (R[7] - R[5]);
    double w1 = 0.5 * (R[2] - R[6]);
    double w2 = 0.5 * (R[3] - R[1]);
    double s = sqrt(w0 * w0 + w1 * w1 + w2 * w2);
    double c = 0.5 * (R[0] + R[4] + R[8] - 1.0);
    double factor;
    if (s < 1e-3 && c > 0) {
        /* small angles, the error twists: theta / sin(theta) by its series (exact to double
           precision below 1e-3 rad with three terms), as poses.rotation_vector_soa */
        double s2 = s * s;
        factor = 1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0;
    } else {
        double theta = atan2(s, c);
        if (c < -0.99) {
            /* near pi: from the symmetric part (R + R^T)/2 = c I + (1 - c) k k^T */
            double B[9];
            double ct = cos(theta);
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    B[i * 3 + j] = 0.5 * (R[i * 3 + j] + R[j * 3 + i]) - (i == j ? ct : 0.0);
            int col = 0;
            for (int i = 1; i < 3; i++)
                if (B[i * 3 + i] > B[col * 3 + col]) col = i;
            double d = B[col * 3 + col] > 1e-300 ? B[col * 3 + col] : 1e-300;
            double r = sqrt(d);
            double k0 = B[0 * 3 + col] / r, k1 = B[1 * 3 + col] / r, k2 = B[2 * 3 + col] / r;
            double nk = sqrt(k0 * k0 + k1 * k1 + k2 * k2);
            k0 /= nk; k1 /= nk; k2 /= nk;
            if (k0 * w0 + k1 * w1 + k2 * w2 < 0) { k0 = -k0; k1 = -k1; k2 = -k2; }
            out[0] = k0 * theta; out[1] = k1 * theta; out[2] = k2 * theta;
            return;
        }
        if (s < 1e-300)
            factor = 1.0;
        else
            factor = theta / s;
        if (s < 1e-8) factor = 1.0 + theta * theta / 6.0;
    }
    out[0] = w0 * factor;
    out[1] = w1 * factor;
    out[2] = w2 * factor;
}

typedef struct {
    const double *data;
    Py_ssize_t cols;
} source_t;

/* Runs the program on points [0, n). Returns -1 (and the op index in *bad) on a bad op. */
static int run_points(const int *ops, const double *consts, Py_ssize_t n_ops,
                      const source_t *src, double *out, Py_ssize_t width, Py_ssize_t n,
                      Py_ssize_t *bad)
{
    pose_t regs[MAX_REGS];
    for (Py_ssize_t k = 0; k < n; k++) {
        double *row = out + k * width;
        for (Py_ssize_t o = 0; o < n_ops; o++) {
            const int *op = ops + 5 * o;
            const double *cst = consts + 16 * o;
            pose_t *P = &regs[op[1]];
            double *R = P->R, *t = P->t;
            int code = op[0], a = op[2];
            double x = 0.0;
            if (code == OP_TRANSLATE_ALONG || code == OP_ROTATE || code == OP_PRE_TRANSLATE_ALONG ||
                code == OP_PRE_ROTATE)
                x = cst[0] * src[op[3]].data[k * src[op[3]].cols + op[4]];
            switch (code) {
            case OP_IDENTITY:
                memset(P, 0, sizeof(*P));
                R[0] = R[4] = R[8] = 1.0;
                break;
            case OP_CONST:
                memcpy(R, cst, 9 * sizeof(double));
                memcpy(t, cst + 9, 3 * sizeof(double));
                break;
            case OP_TRANSLATE:
                for (int j = 0; j < 3; j++)
                    if (cst[j] != 0.0)
                        for (int i = 0; i < 3; i++) t[i] += R[i * 3 + j] * cst[j];
                break;
            case OP_TRANSLATE_ALONG:
                for (int i = 0; i < 3; i++) t[i] += R[i * 3 + a] * x;
                break;
            case OP_ROTATE: {
                int pi = PLANE_I[a], pj = PLANE_J[a];
                double c, s;
                sincos(x, &s, &c);
                for (int r = 0; r < 3; r++) {
                    double ci = R[r * 3 + pi], cj = R[r * 3 + pj];
                    R[r * 3 + pi] = c * ci + s * cj;
                    R[r * 3 + pj] = c * cj - s * ci;
                }
                break;
            }
            case OP_APPLY_CONST: {
                double Rn[9];
                for (int j = 0; j < 3; j++)
                    if (cst[j * 4 + 3] != 0.0)
                        for (int i = 0; i < 3; i++) t[i] += R[i * 3 + j] * cst[j * 4 + 3];
                for (int b = 0; b < 3; b++)
                    for (int i = 0; i < 3; i++) {
                        double v = R[i * 3 + 0] * cst[0 * 4 + b];
                        if (cst[1 * 4 + b] != 0.0) v += R[i * 3 + 1] * cst[1 * 4 + b];
                        if (cst[2 * 4 + b] != 0.0) v += R[i * 3 + 2] * cst[2 * 4 + b];
                        Rn[i * 3 + b] = v;
                    }
                memcpy(R, Rn, sizeof(Rn));
                break;
            }
            case OP_PRE_TRANSLATE:
                for (int i = 0; i < 3; i++) t[i] += cst[i];
                break;
            case OP_PRE_TRANSLATE_ALONG:
                t[a] += x;
                break;
            case OP_PRE_ROTATE: {
                int pi = PLANE_I[a], pj = PLANE_J[a];
                double c, s;
                sincos(x, &s, &c);
                for (int col = 0; col < 3; col++) {
                    double ri = R[pi * 3 + col], rj = R[pj * 3 + col];
                    R[pi * 3 + col] = c * ri - s * rj;
                    R[pj * 3 + col] = s * ri + c * rj;
                }
                double ti = t[pi], tj = t[pj];
                t[pi] = c * ti - s * tj;
                t[pj] = s * ti + c * tj;
                break;
            }
            case OP_RELATIVE: {
                const pose_t *A = &regs[op[2]], *B = &regs[op[3]];
                pose_t D;
                for (int i = 0; i < 3; i++)
                    for (int j = 0; j < 3; j++)
                        D.R[i * 3 + j] = A->R[0 * 3 + i] * B->R[0 * 3 + j] +
                                         A->R[1 * 3 + i] * B->R[1 * 3 + j] +
                                         A->R[2 * 3 + i] * B->R[2 * 3 + j];
                double d0 = B->t[0] - A->t[0], d1 = B->t[1] - A->t[1], d2 = B->t[2] - A->t[2];
                for (int i = 0; i < 3; i++)
                    D.t[i] = A->R[0 * 3 + i] * d0 + A->R[1 * 3 + i] * d1 + A->R[2 * 3 + i] * d2;
                *P = D;
                break;
            }
            case OP_JACOBIAN_COLUMN: {
                const double *v = cst, *w = cst + 3;
                double c = cst[6];
                Py_ssize_t col = op[2], stride = op[3];
                /* v - t x w, with numpy.cross's component formulas */
                double m0 = v[0] - (t[1] * w[2] - t[2] * w[1]);
                double m1 = v[1] - (t[2] * w[0] - t[0] * w[2]);
                double m2 = v[2] - (t[0] * w[1] - t[1] * w[0]);
                for (int i = 0; i < 3; i++) {
                    row[i * stride + col] =
                        c * (R[0 * 3 + i] * m0 + R[1 * 3 + i] * m1 + R[2 * 3 + i] * m2);
                    row[(3 + i) * stride + col] =
                        c * (R[0 * 3 + i] * w[0] + R[1 * 3 + i] * w[1] + R[2 * 3 + i] * w[2]);
                }
                break;
            }
            case OP_TWIST:
                row[a + 0] = t[0];
                row[a + 1] = t[1];
                row[a + 2] = t[2];
                rotation_vector(R, row + a + 3);
                break;
            default:
                *bad = o;
                return -1;
            }
        }
    }
    return 0;
}

static int get_matrix(PyObject *obj, Py_buffer *view, const char *name, int writable,
                      Py_ssize_t cols)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    const char *fmt = view->format ? view->format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@') fmt++;
    int want_double = strcmp(name, "ops") != 0;
    int ok = view->ndim == 2 && (want_double ? (strcmp(fmt, "d") == 0 && view->itemsize == 8)
                                             : (strcmp(fmt, "i") == 0 && view->itemsize == 4));
    if (ok && cols > 0) ok = view->shape[1] == cols;
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous 2-D %s array%s", name,
                     want_double ? "float64" : "int32",
                     cols == 5 ? " (n_ops, 5)" : (cols == 16 ? " (n_ops, 16)" : ""));
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *chain_run(PyObject *self, PyObject *args)
{
    PyObject *ops_o, *consts_o, *sources_o, *out_o;
    int n_regs;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOO!Oi", &ops_o, &consts_o, &PyTuple_Type, &sources_o, &out_o,
                          &n_regs))
        return NULL;
    Py_buffer ops, consts, out;
    Py_buffer srcv[MAX_SOURCES];
    source_t src[MAX_SOURCES];
    Py_ssize_t n_src = PyTuple_GET_SIZE(sources_o), got = 0;
    PyObject *result = NULL;
    if (n_src > MAX_SOURCES) return PyErr_Format(PyExc_ValueError, "at most %d sources", MAX_SOURCES);
    if (n_regs < 1 || n_regs > MAX_REGS)
        return PyErr_Format(PyExc_ValueError, "n_regs must be 1..%d", MAX_REGS);
    if (get_matrix(ops_o, &ops, "ops", 0, 5) < 0) return NULL;
    if (get_matrix(consts_o, &consts, "consts", 0, 16) < 0) goto release_ops;
    if (get_matrix(out_o, &out, "out", 1, 0) < 0) goto release_consts;
    Py_ssize_t n_ops = ops.shape[0], n = out.shape[0], width = out.shape[1];
    if (consts.shape[0] != n_ops) {
        PyErr_SetString(PyExc_ValueError, "consts must have one row per op");
        goto release_out;
    }
    for (; got < n_src; got++) {
        if (get_matrix(PyTuple_GET_ITEM(sources_o, got), &srcv[got], "sources", 0, 0) < 0)
            goto release_sources;
        if (srcv[got].shape[0] != n) {
            PyErr_Format(PyExc_ValueError, "source %zd has %zd rows, out has %zd", got,
                         srcv[got].shape[0], n);
            PyBuffer_Release(&srcv[got]);
            goto release_sources;
        }
        src[got].data = (const double *)srcv[got].buf;
        src[got].cols = srcv[got].shape[1];
    }
    /* every operand index is checked once here, not per point */
    const int *op = (const int *)ops.buf;
    for (Py_ssize_t o = 0; o < n_ops; o++, op += 5) {
        int code = op[0], bad = code < 0 || code >= OP_COUNT || op[1] < 0 || op[1] >= n_regs;
        if (!bad && (code == OP_TRANSLATE_ALONG || code == OP_ROTATE ||
                     code == OP_PRE_TRANSLATE_ALONG || code == OP_PRE_ROTATE))
            bad = op[2] < 0 || op[2] > 2 || op[3] < 0 || op[3] >= n_src || op[4] < 0 ||
                  op[4] >= src[op[3]].cols;
        if (!bad && code == OP_RELATIVE)
            bad = op[2] < 0 || op[2] >= n_regs || op[3] < 0 || op[3] >= n_regs;
        if (!bad && code == OP_JACOBIAN_COLUMN)
            bad = op[2] < 0 || op[3] < 1 || op[2] >= op[3] || 6 * (Py_ssize_t)op[3] > width;
        if (!bad && code == OP_TWIST) bad = op[2] < 0 || op[2] + 6 > width;
        if (bad) {
            PyErr_Format(PyExc_ValueError, "op %zd is invalid", o);
            goto release_sources;
        }
    }
    Py_ssize_t bad_op = -1;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = run_points((const int *)ops.buf, (const double *)consts.buf, n_ops, src,
                    (double *)out.buf, width, n, &bad_op);
    Py_END_ALLOW_THREADS
    if (rc < 0) {
        PyErr_Format(PyExc_ValueError, "op %zd is invalid", bad_op);
        goto release_sources;
    }
    Py_INCREF(Py_None);
    result = Py_None;
release_sources:
    for (Py_ssize_t i = 0; i < got; i++) PyBuffer_Release(&srcv[i]);
release_out:
    PyBuffer_Release(&out);
release_consts:
    PyBuffer_Release(&consts);
release_ops:
    PyBuffer_Release(&ops);
    return result;
}

static PyMethodDef chain_methods[] = {
    {"run", chain_run, METH_VARARGS,
     "run(ops, consts, sources, out, n_regs): run a pose program on every point (GIL released)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef chain_module = {
    PyModuleDef_HEAD_INIT, "_chain", "Compiled kinematic-chain kernel (see solver.chain_program).",
    -1, chain_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__chain(void) { return PyModule_Create(&chain_module); }
