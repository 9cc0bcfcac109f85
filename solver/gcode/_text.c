/* Compiled number text of the G-code reader and writer (module solver.gcode._text).
 *
 * parse_numbers(region, out) -> count: the numbers of `region` (runs of 0-9 . + -, anything
 * else separates them), as np.fromstring(region.translate(NUMBERS_ONLY), sep=" ") reads them,
 * into out (float64): -1 when a run is not one plain number ([+-]digits[.digits], a digit at
 * least), -2 when one has more digits than the exact path holds (the caller then uses numpy),
 * -3 when out is full before the end of region.
 * A number of at most 2^53 - 1 in its digits and at most 22 decimals is digits / 10^decimals,
 * one division of two exact doubles: correctly rounded, the value strtod gives.
 *
 * splice(region, p, q, units, res, flags, letters) -> bytes: `region` with bytes p[j]..q[j]
 * (sorted, relative to the region, p[j] >= q[j-1]) replaced by the number units[j] * 10**-res[j]
 * written with res[j] decimals, in the style solver.gcode.numbers.format_number keeps:
 *   flags bit 0: an explicit '+' (when not negative); bit 1: no '0' before the point when the
 *   integer part is 0 ('.5'); bit 2: a blank before an inserted word;
 *   letters[j] != 0: an inserted word, its letter written before the number.
 * Never "-0": units 0 has no sign. The numpy implementation (runs._format, runs._splice) is the
 * tests' reference; this one runs with the GIL released and makes no temporaries.
 *
 * records(nums, lines, frags, tails, tail_id, first, head) -> bytes: K JSON records put
 * together (solver.points): record r is (first if r == 0 else head) + lines[r] + frags[0] +
 * nums[r M] + frags[1] + nums[r M + 1] + ... + frags[M-1] + nums[r M + M-1] + tails[tail_id[r]],
 * where `nums` holds K M and `lines` K comma-separated JSON numbers (JSON numbers hold no comma)
 * and M = len(frags). The Python implementation (points._records_py) is the tests' reference. *
 * scan(raw, cls, pair, order, codes, starts, simple, tok_pos, tok_code) -> tokens: the line scan
 * of solver.gcode.scan.TextScan in one pass over the bytes (its numpy `_chunk` is the tests'
 * reference): simple[i] = 1 for the simple lines, and the offset and class of every letter of
 * the classes N, G, F, axes and of every line feed (a last line without one gets one at
 * len(raw)) into tok_pos (int32 or int64) / tok_code; returns how many. cls, pair and order are
 * the module's tables (256 bytes each), codes its class and pair codes (C_BLANK, C_LF, C_DIGIT,
 * C_DOT, C_N, C_G, C_AXIS, P_DOT_END, P_BLANK_NUM, P_BAD, O_BAD, O_CHECK): one source of truth.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_DECIMALS 12
#define MAX_TEXT 48 /* blank, letter, sign, 19 integer digits, point, 12 decimals */

static Py_ssize_t format_one(char *dst, int64_t u, int64_t rv, uint8_t flags, uint8_t letter)
{
    char tmp[MAX_TEXT];
    int pos = MAX_TEXT;
    int neg = u < 0;
    uint64_t a = neg ? (uint64_t)(-(u + 1)) + 1u : (uint64_t)u;
    uint64_t scale = 1;
    for (int i = 0; i < rv; i++) scale *= 10u;
    uint64_t ip = a / scale, fp = a % scale;
    for (int i = 0; i < rv; i++) {
        tmp[--pos] = (char)('0' + fp % 10u);
        fp /= 10u;
    }
    tmp[--pos] = '.';
    if (!(ip == 0 && (flags & 2))) {
        do {
            tmp[--pos] = (char)('0' + ip % 10u);
            ip /= 10u;
        } while (ip);
    }
    if (neg)
        tmp[--pos] = '-';
    else if (flags & 1)
        tmp[--pos] = '+';
    if (letter) {
        tmp[--pos] = (char)letter;
        if (flags & 4) tmp[--pos] = ' ';
    }
    Py_ssize_t len = MAX_TEXT - pos;
    memcpy(dst, tmp + pos, (size_t)len);
    return len;
}

typedef struct {
    Py_buffer view;
    int held;
} buf_t;

static int get_vector(PyObject *obj, buf_t *b, const char *name, const char *fmt, Py_ssize_t size,
                      Py_ssize_t n)
{
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    b->held = 1;
    const char *f = b->view.format ? b->view.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    int ok = b->view.ndim == 1 && b->view.itemsize == size &&
             (strcmp(f, fmt) == 0 || (size == 8 && (strcmp(f, "l") == 0 || strcmp(f, "q") == 0)));
    if (ok && n >= 0) ok = b->view.shape[0] == n;
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous 1-D array of %s%s", name,
                     size == 8 ? "int64" : "uint8", n >= 0 ? " of the length of p" : "");
        return -1;
    }
    return 0;
}

/* region (length bytes) with bytes p[j]..q[j] replaced by the number units[j] * 10**-res[j] in
 * the style flags[j] (after letters[j], an inserted word's letter, where nonzero), for the e
 * edits; `name` names the caller in its errors. A new bytes object, or NULL with an exception:
 * the edits must be sorted (p[j] >= q[j-1], p[j] <= q[j] <= length), the numbers in range. */
static PyObject *emit_edits(const char *name, const uint8_t *region, Py_ssize_t length,
                            const int64_t *p, const int64_t *q, const int64_t *units,
                            const int64_t *res, const uint8_t *flags, const uint8_t *letters,
                            Py_ssize_t e)
{
    Py_ssize_t prev = 0;
    for (Py_ssize_t j = 0; j < e; j++) {
        if (p[j] < prev || q[j] < p[j] || q[j] > length) {
            PyErr_Format(PyExc_ValueError, "%s %zd: bytes %lld..%lld are not sorted in 0..%zd",
                         name, j, (long long)p[j], (long long)q[j], length);
            return NULL;
        }
        if (res[j] < 1 || res[j] > MAX_DECIMALS || units[j] <= -1000000000000000000LL ||
            units[j] >= 1000000000000000000LL) {
            PyErr_Format(PyExc_ValueError, "%s %zd: number out of range", name, j);
            return NULL;
        }
        prev = q[j];
    }
    PyObject *out = PyBytes_FromStringAndSize(NULL, length + e * MAX_TEXT);
    if (!out) return NULL;
    char *dst = PyBytes_AS_STRING(out);
    Py_ssize_t at = 0;
    Py_BEGIN_ALLOW_THREADS
    prev = 0;
    for (Py_ssize_t j = 0; j < e; j++) {
        memcpy(dst + at, region + prev, (size_t)(p[j] - prev));
        at += p[j] - prev;
        at += format_one(dst + at, units[j], res[j], flags[j], letters[j]);
        prev = q[j];
    }
    memcpy(dst + at, region + prev, (size_t)(length - prev));
    at += length - prev;
    Py_END_ALLOW_THREADS
    if (_PyBytes_Resize(&out, at) < 0) return NULL;
    return out;
}

static PyObject *splice(PyObject *self, PyObject *args)
{
    PyObject *objs[7];
    buf_t b[7];
    const char *names[7] = {"region", "p", "q", "units", "res", "flags", "letters"};
    const int sizes[7] = {1, 8, 8, 8, 8, 1, 1};
    PyObject *out = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4],
                          &objs[5], &objs[6]))
        return NULL;
    memset(b, 0, sizeof(b));
    Py_ssize_t e = -1;
    for (int i = 0; i < 7; i++) {
        if (get_vector(objs[i], &b[i], names[i], sizes[i] == 8 ? "q" : "B", sizes[i],
                       i >= 2 ? e : -1) < 0)
            goto done;
        if (i == 1) e = b[1].view.shape[0];
    }
    const uint8_t *region = b[0].view.buf;
    Py_ssize_t length = b[0].view.shape[0];
    const int64_t *p = b[1].view.buf, *q = b[2].view.buf, *units = b[3].view.buf,
                  *res = b[4].view.buf;
    const uint8_t *flags = b[5].view.buf, *letters = b[6].view.buf;
    out = emit_edits("splice", region, length, p, q, units, res, flags, letters, e);
done:
    for (int i = 0; i < 7; i++)
        if (b[i].held) PyBuffer_Release(&b[i].view);
    return out;
}

static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                 1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

static int is_num_char(uint8_t ch) { return (ch >= '0' && ch <= '9') || ch == '.' || ch == '+' || ch == '-'; }

/* count (>= 0), -1 not plain numbers, -2 beyond the exact path, -3 out too small */
static Py_ssize_t parse_region(const uint8_t *s, Py_ssize_t len, double *out, Py_ssize_t cap)
{
    Py_ssize_t i = 0, k = 0;
    while (i < len) {
        while (i < len && !is_num_char(s[i])) i++;
        if (i >= len) break;
        Py_ssize_t end = i;
        while (end < len && is_num_char(s[end])) end++;
        int neg = 0;
        if (s[i] == '+' || s[i] == '-') {
            neg = s[i] == '-';
            i++;
        }
        uint64_t m = 0;
        int digits = 0, decimals = 0, big = 0;
        while (i < end && s[i] >= '0' && s[i] <= '9') {
            if (m >= 900719925474099ULL) big = 1; /* 2^53 / 10: one more digit may not fit */
            m = m * 10u + (uint64_t)(s[i] - '0');
            digits++;
            i++;
        }
        if (i < end && s[i] == '.') {
            i++;
            while (i < end && s[i] >= '0' && s[i] <= '9') {
                if (m >= 900719925474099ULL) big = 1;
                m = m * 10u + (uint64_t)(s[i] - '0');
                digits++;
                decimals++;
                i++;
            }
        }
        if (i != end || digits == 0) return -1;
        if (big || decimals > 22) return -2;
        if (k >= cap) return -3;
        double v = (double)m / POW10[decimals];
        out[k++] = neg ? -v : v;
    }
    return k;
}

static PyObject *parse_numbers(PyObject *self, PyObject *args)
{
    PyObject *region_o, *out_o;
    Py_buffer region, out;
    (void)self;
    if (!PyArg_ParseTuple(args, "OO", &region_o, &out_o)) return NULL;
    if (PyObject_GetBuffer(region_o, &region, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    if (PyObject_GetBuffer(out_o, &out, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&region);
        return NULL;
    }
    const char *f = out.format ? out.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    if (out.ndim != 1 || out.itemsize != 8 || strcmp(f, "d") != 0) {
        PyBuffer_Release(&region);
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_TypeError, "out: expected a contiguous 1-D float64 array");
        return NULL;
    }
    Py_ssize_t k;
    Py_BEGIN_ALLOW_THREADS
    k = parse_region((const uint8_t *)region.buf, region.len, (double *)out.buf, out.shape[0]);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&region);
    PyBuffer_Release(&out);
    return PyLong_FromSsize_t(k);
}


/* The start of each of the `count` comma-separated items of text[0..len) into at[0..count]
   (at[count] = len + 1, as if a comma followed the last); 0 when the items are not `count`. */
static int split_items(const char *text, Py_ssize_t len, Py_ssize_t count, Py_ssize_t *at)
{
    Py_ssize_t k = 0;
    if (count == 0) return len == 0;
    at[k++] = 0;
    for (Py_ssize_t i = 0; i < len; i++)
        if (text[i] == ',') {
            if (k == count) return 0;
            at[k++] = i + 1;
        }
    if (k != count) return 0;
    at[count] = len + 1;
    return 1;
}

static PyObject *records(PyObject *self, PyObject *args)
{
    PyObject *nums_o, *lines_o, *frags_o, *tails_o, *ids_o, *first_o, *head_o;
    (void)self;
    if (!PyArg_ParseTuple(args, "SSO!O!OSS", &nums_o, &lines_o, &PyTuple_Type, &frags_o,
                          &PyTuple_Type, &tails_o, &ids_o, &first_o, &head_o))
        return NULL;
    Py_ssize_t M = PyTuple_GET_SIZE(frags_o), T = PyTuple_GET_SIZE(tails_o);
    for (Py_ssize_t j = 0; j < M; j++)
        if (!PyBytes_Check(PyTuple_GET_ITEM(frags_o, j))) {
            PyErr_SetString(PyExc_TypeError, "frags: expected a tuple of bytes");
            return NULL;
        }
    for (Py_ssize_t j = 0; j < T; j++)
        if (!PyBytes_Check(PyTuple_GET_ITEM(tails_o, j))) {
            PyErr_SetString(PyExc_TypeError, "tails: expected a tuple of bytes");
            return NULL;
        }
    Py_buffer ids;
    if (PyObject_GetBuffer(ids_o, &ids, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    const char *f = ids.format ? ids.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    if (ids.ndim != 1 || ids.itemsize != 8 || (strcmp(f, "q") != 0 && strcmp(f, "l") != 0)) {
        PyBuffer_Release(&ids);
        PyErr_SetString(PyExc_TypeError, "tail_id: expected a contiguous 1-D int64 array");
        return NULL;
    }
    Py_ssize_t K = ids.shape[0];
    const int64_t *tid = (const int64_t *)ids.buf;
    const char *nums = PyBytes_AS_STRING(nums_o), *lines = PyBytes_AS_STRING(lines_o);
    Py_ssize_t nlen = PyBytes_GET_SIZE(nums_o), llen = PyBytes_GET_SIZE(lines_o);
    Py_ssize_t *nat = PyMem_Malloc(sizeof(Py_ssize_t) * (size_t)(K * M + 1));
    Py_ssize_t *lat = PyMem_Malloc(sizeof(Py_ssize_t) * (size_t)(K + 1));
    PyObject *out = NULL;
    if (!nat || !lat) {
        PyErr_NoMemory();
        goto done;
    }
    if (!split_items(nums, nlen, K * M, nat) || !split_items(lines, llen, K, lat)) {
        PyErr_SetString(PyExc_ValueError, "nums / lines: not K * len(frags) / K items");
        goto done;
    }
    Py_ssize_t flen = 0, size = 0;
    for (Py_ssize_t j = 0; j < M; j++) flen += PyBytes_GET_SIZE(PyTuple_GET_ITEM(frags_o, j));
    for (Py_ssize_t r = 0; r < K; r++) {
        if (tid[r] < 0 || tid[r] >= T) {
            PyErr_SetString(PyExc_ValueError, "tail_id out of range");
            goto done;
        }
        size += PyBytes_GET_SIZE(PyTuple_GET_ITEM(tails_o, tid[r]));
    }
    if (K) {
        /* the items without their commas, the fragments, the heads */
        size += (nlen - (K * M - 1)) + (llen - (K - 1)) + K * flen;
        size += PyBytes_GET_SIZE(first_o) + (K - 1) * PyBytes_GET_SIZE(head_o);
    }
    out = PyBytes_FromStringAndSize(NULL, size);
    if (!out) goto done;
    char *dst = PyBytes_AS_STRING(out);
    for (Py_ssize_t r = 0; r < K; r++) {
        PyObject *h = r ? head_o : first_o;
        memcpy(dst, PyBytes_AS_STRING(h), (size_t)PyBytes_GET_SIZE(h));
        dst += PyBytes_GET_SIZE(h);
        memcpy(dst, lines + lat[r], (size_t)(lat[r + 1] - 1 - lat[r]));
        dst += lat[r + 1] - 1 - lat[r];
        for (Py_ssize_t j = 0; j < M; j++) {
            PyObject *fr = PyTuple_GET_ITEM(frags_o, j);
            memcpy(dst, PyBytes_AS_STRING(fr), (size_t)PyBytes_GET_SIZE(fr));
            dst += PyBytes_GET_SIZE(fr);
            Py_ssize_t a = nat[r * M + j], z = nat[r * M + j + 1] - 1;
            memcpy(dst, nums + a, (size_t)(z - a));
            dst += z - a;
        }
        PyObject *t = PyTuple_GET_ITEM(tails_o, tid[r]);
        memcpy(dst, PyBytes_AS_STRING(t), (size_t)PyBytes_GET_SIZE(t));
        dst += PyBytes_GET_SIZE(t);
    }
done:
    PyMem_Free(nat);
    PyMem_Free(lat);
    PyBuffer_Release(&ids);
    return out;
}


typedef struct {
    int blank, lf, digit, dot, n, g, axis, p_dot_end, p_blank_num, p_bad, o_bad, o_check;
} scan_codes;

/* Whether the letter N or G at raw[b] is followed by digits only (no point after them); with
   g01, digits reading 0*[01]. Past the end of the text counts as a line feed. */
static int digits_only(const uint8_t *raw, Py_ssize_t n, const uint8_t *cls, Py_ssize_t b,
                       int g01, const scan_codes *k)
{
    for (Py_ssize_t pos = b + 1;; pos++) {
        int d = pos < n ? raw[pos] : '\n';
        int after = pos + 1 < n ? cls[raw[pos + 1]] : k->lf;
        int more = after == k->digit;
        int done = !more && after != k->dot;
        if (g01) {
            done = done && (d == '0' || d == '1');
            more = more && d == '0';
        }
        if (done) return 1;
        if (!more) return 0;
    }
}

/* Whether raw[s..e) (one line) holds an axis letter twice. */
static int repeats_axis(const uint8_t *raw, Py_ssize_t s, Py_ssize_t e, const uint8_t *cls,
                        const scan_codes *k)
{
    int seen = 0;
    for (Py_ssize_t b = s; b < e; b++) {
        int c = cls[raw[b]];
        if (c >= k->axis) {
            int bit = 1 << (c - k->axis);
            if (seen & bit) return 1;
            seen |= bit;
        }
    }
    return 0;
}

static Py_ssize_t scan_text(const uint8_t *restrict raw, Py_ssize_t n,
                            const uint8_t *restrict cls, const uint8_t *restrict pair,
                            const uint8_t *restrict order, const scan_codes *k,
                            const int64_t *restrict starts, Py_ssize_t lines,
                            uint8_t *restrict simple, void *restrict tok_pos, int pos_size,
                            uint8_t *restrict tok_code, Py_ssize_t cap)
{
    const int lf = k->lf, c_n = k->n, c_g = k->g, digit = k->digit, blank = k->blank;
    const int p_bad = k->p_bad, p_dot_end = k->p_dot_end, p_blank_num = k->p_blank_num;
    const int o_bad = k->o_bad, o_check = k->o_check;
    Py_ssize_t at = 0;
    int prev = lf, prev2 = lf;  /* classes of the last two bytes (a line feed before all) */
    int tok = lf;               /* class of the last token */
    int spaced = 0, numbers = 0;  /* the last token: a letter followed by a blank; numbers
                                     after blanks since it */
    for (Py_ssize_t i = 0; i < lines; i++) {
        Py_ssize_t s = (Py_ssize_t)starts[i], e = (Py_ssize_t)starts[i + 1];
        int virtual_lf = (i == lines - 1) && (e == s || raw[e - 1] != '\n');
        int bad = 0, check = 0;
        for (Py_ssize_t b = s; b < e + virtual_lf; b++) {
            int c = b < e ? cls[raw[b]] : lf;
            int p = pair[(prev << 4) | c];
            if (p != 0) {  /* P_OK is 0: the common case goes straight on */
                if (p == p_bad) bad = 1;
                else if (p == p_dot_end) {
                    if (prev2 != digit) bad = 1;
                } else if (p == p_blank_num) numbers++;
            }
            if (c >= c_n || c == lf) {
                if (numbers != spaced) bad = 1;
                int o = order[(tok << 4) | c];
                if (o == o_bad) bad = 1;
                else if (o == o_check) check = 1;
                if ((c == c_n || c == c_g) && !digits_only(raw, n, cls, b, c == c_g, k))
                    bad = 1;
                if (at >= cap) return -1;
                if (pos_size == 4) ((int32_t *)tok_pos)[at] = (int32_t)b;
                else ((int64_t *)tok_pos)[at] = (int64_t)b;
                tok_code[at++] = (uint8_t)c;
                tok = c;
                numbers = 0;
                spaced = c != lf && b + 1 < n && cls[raw[b + 1]] == blank;
            }
            prev2 = prev;
            prev = c;
        }
        if (check && !bad) bad = repeats_axis(raw, s, e, cls, k);
        simple[i] = (uint8_t)!bad;
    }
    return at;
}

static PyObject *scan(PyObject *self, PyObject *args)
{
    PyObject *raw_o, *cls_o, *pair_o, *order_o, *codes_o, *starts_o, *simple_o, *pos_o, *code_o;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &raw_o, &cls_o, &pair_o, &order_o, &codes_o,
                          &starts_o, &simple_o, &pos_o, &code_o))
        return NULL;
    scan_codes k;
    if (!PyArg_ParseTuple(codes_o, "iiiiiiiiiiii", &k.blank, &k.lf, &k.digit, &k.dot, &k.n, &k.g,
                          &k.axis, &k.p_dot_end, &k.p_blank_num, &k.p_bad, &k.o_bad, &k.o_check))
        return NULL;
    Py_buffer raw, cls, pair, order, starts, simple, pos, code;
    Py_buffer *held[8] = {&raw, &cls, &pair, &order, &starts, &simple, &pos, &code};
    PyObject *objs[8] = {raw_o, cls_o, pair_o, order_o, starts_o, simple_o, pos_o, code_o};
    int got = 0;
    PyObject *result = NULL;
    for (; got < 8; got++) {
        int flags = PyBUF_C_CONTIGUOUS | (got >= 5 ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(objs[got], held[got], flags) < 0) goto done;
    }
    Py_ssize_t lines = simple.len;
    if (cls.len != 256 || pair.len != 256 || order.len != 256 || starts.len != 8 * (lines + 1)
        || (pos.itemsize != 4 && pos.itemsize != 8) || pos.len / pos.itemsize != code.len) {
        PyErr_SetString(PyExc_ValueError, "scan: tables of 256 bytes, starts (lines + 1,) int64, "
                        "tok_pos int32 or int64 of tok_code's length");
        goto done;
    }
    Py_ssize_t count;
    Py_BEGIN_ALLOW_THREADS
    count = scan_text((const uint8_t *)raw.buf, raw.len, (const uint8_t *)cls.buf,
                      (const uint8_t *)pair.buf, (const uint8_t *)order.buf, &k,
                      (const int64_t *)starts.buf, lines, (uint8_t *)simple.buf, pos.buf,
                      (int)pos.itemsize, (uint8_t *)code.buf, code.len);
    Py_END_ALLOW_THREADS
    if (count < 0) {
        PyErr_SetString(PyExc_ValueError, "scan: more tokens than tok_code holds");
        goto done;
    }
    result = PyLong_FromSsize_t(count);
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(held[i]);
    return result;
}


/* ---------------------------------------------------------------- canned-cycle hole runs */

/* Python's format_number(value, dec, like) (solver.gcode.numbers) into dst (NUL-terminated):
 * "%.*f" (glibc's printf rounds the exact binary value half to even, as Python's float
 * formatting does), never "-0", and the style of `like` (an explicit '+', no '0' before the
 * point) when like_len > 0. Returns the length, -1 when the text would not fit. */
static int fmt_number(char *dst, int cap, double value, int dec, const char *like,
                      Py_ssize_t like_len)
{
    char text[400];
    int len = snprintf(text + 1, sizeof text - 1, "%.*f", dec, value);
    if (len < 0 || len >= (int)sizeof text - 2) return -1;
    char *t = text + 1;
    if (t[0] == '-' && strtod(t, NULL) == 0.0) {
        t++;
        len--;
    }
    if (like_len > 0) {
        Py_ssize_t k = 0;
        while (k < like_len && (like[k] == ' ' || like[k] == '\t')) k++;
        if (k < like_len && like[k] == '+' && t[0] != '-') {
            *--t = '+';
            len++;
        }
        while (k < like_len && (like[k] == '+' || like[k] == '-' || like[k] == ' ' ||
                                like[k] == '\t'))
            k++;
        if (k < like_len && like[k] == '.' && dec > 0) {
            if (t[0] == '0' && t[1] == '.') {
                t++;
                len--;
            } else if ((t[0] == '-' || t[0] == '+') && t[1] == '0' && t[2] == '.') {
                t[1] = t[0];
                t++;
                len--;
            }
        }
    }
    if (len >= cap) return -1;
    memcpy(dst, t, (size_t)len + 1);
    return len;
}

/* Python's round_to(value, dec): the value format_number prints, read back. */
static double round_dec(double value, int dec)
{
    char text[400];
    snprintf(text, sizeof text, "%.*f", dec, value);
    return strtod(text, NULL);
}

typedef struct {
    char *data;
    Py_ssize_t len, cap;
} out_t;

static int out_put(out_t *o, const char *src, Py_ssize_t n)
{
    if (o->len + n > o->cap) {
        Py_ssize_t cap = o->cap ? o->cap : 4096;
        while (cap < o->len + n) cap *= 2;
        char *grown = (char *)realloc(o->data, (size_t)cap);
        if (!grown) return -1;
        o->data = grown;
        o->cap = cap;
    }
    memcpy(o->data + o->len, src, (size_t)n);
    o->len += n;
    return 0;
}

typedef struct {
    Py_ssize_t p, q; /* span replaced (p == q: an insert) */
    char text[420];
    int len;
} edit_t;

/* An inserted word at `anchor`: the separator, the letter (lower case where the line's
 * letters are), the number with `res` decimals. -1 when it would not fit. */
static int insert_word(edit_t *e, Py_ssize_t anchor, const char *sep, uint8_t letter, int low,
                       double value, int res)
{
    e->p = e->q = anchor;
    int head = (int)strlen(sep);
    memcpy(e->text, sep, (size_t)head);
    e->text[head++] = (char)(low ? letter | 0x20 : letter);
    int len = fmt_number(e->text + head, (int)sizeof e->text - head, value, res, NULL, 0);
    if (len < 0) return -1;
    e->len = head + len;
    return 0;
}

/* holes(region, starts, ns, ne, lp, row, col, lower, corr, pos, hole, letters, drift, offset,
 *       applied, params) -> (bytes | None, changed_lines, inserted_words, r_delta, z_delta)
 * The lines of a run of simple G90 canned-cycle hole lines written as Writer._cycle_simple
 * writes each (solver.gcode.writer; the Python loop is the tests' reference), hole by hole:
 * the words of the hole axes corrected or inserted, R and the bottom word inserted where the
 * sticky values no longer hold, `applied` (n, float64, updated in place) carried from hole to
 * hole. region: the run's bytes with endings; starts (k + 1, int64) its line offsets; the axis
 * words in text order: number start / end and letter offsets, row and machine column (int64);
 * lower (k, uint8) a line with a lower-case letter; corr, pos (k n, float64) the corrections
 * and nominal positions; hole, letters (n, uint8) the hole axes and the axis letters; drift,
 * offset (n, float64). params: (n, d, res, scale, r_word, z_word, retract_to_r, initial,
 * r_level, il_applied, r_delta, z_delta). None (instead of bytes) when no line changed; the
 * exception ValueError when a number is too long for this path (the caller then loops). */
static PyObject *holes(PyObject *self, PyObject *args)
{
    PyObject *objs[15];
    Py_buffer v[15];
    int got = 0;
    PyObject *params, *result = NULL;
    out_t out = {NULL, 0, 0};
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOO", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &objs[6], &objs[7], &objs[8], &objs[9],
                          &objs[10], &objs[11], &objs[12], &objs[13], &objs[14], &params))
        return NULL;
    for (; got < 15; got++) {
        int flags = PyBUF_C_CONTIGUOUS | (got == 14 ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(objs[got], &v[got], flags) < 0) goto done;
    }
    long n, d, res, retract_to_r;
    double s, r_word, z_word, initial, r_level, il_applied, r_delta, z_delta;
    if (!PyArg_ParseTuple(params, "llldddlddddd", &n, &d, &res, &s, &r_word, &z_word,
                          &retract_to_r, &initial, &r_level, &il_applied, &r_delta, &z_delta))
        goto done;
    const char *region = (const char *)v[0].buf;
    const int64_t *starts = (const int64_t *)v[1].buf;
    const int64_t *ns = (const int64_t *)v[2].buf, *ne = (const int64_t *)v[3].buf;
    const int64_t *lp = (const int64_t *)v[4].buf, *row = (const int64_t *)v[5].buf;
    const int64_t *col = (const int64_t *)v[6].buf;
    const uint8_t *lower = (const uint8_t *)v[7].buf;
    const double *corr = (const double *)v[8].buf, *pos = (const double *)v[9].buf;
    const uint8_t *hole = (const uint8_t *)v[10].buf, *letters = (const uint8_t *)v[11].buf;
    const double *drift = (const double *)v[12].buf, *offset = (const double *)v[13].buf;
    double *applied = (double *)v[14].buf;
    Py_ssize_t k = v[1].len / 8 - 1, nw = v[2].len / 8;
    if (n < 1 || n > 6 || d < 0 || d >= n || k < 0 || v[8].len != k * n * 8 ||
        v[9].len != k * n * 8 || v[14].len != n * 8 || v[7].len != k) {
        PyErr_SetString(PyExc_ValueError, "holes: inconsistent sizes");
        goto done;
    }
    double half = 0.5 * pow(10.0, (double)-res);
    long changed = 0, inserted = 0;
    int too_long = 0;
    Py_ssize_t w = 0, copied = 0;
    for (Py_ssize_t r = 0; r < k && !too_long; r++) {
        Py_ssize_t w0 = w;
        while (w < nw && row[w] == r) w++;
        if (w == w0) { /* every simple line has an axis word */
            PyErr_SetString(PyExc_ValueError, "holes: a line without axis words");
            goto done;
        }
        Py_ssize_t at[6] = {-1, -1, -1, -1, -1, -1};
        for (Py_ssize_t j = w0; j < w; j++) {
            if (col[j] < 0 || col[j] >= n) {
                PyErr_SetString(PyExc_ValueError, "holes: a word of no machine axis");
                goto done;
            }
            at[col[j]] = j;
        }
        Py_ssize_t last = w - 1;
        Py_ssize_t anchor = ne[last];
        Py_ssize_t start = lp[last];
        int blank = start == starts[r] || region[start - 1] == ' ' || region[start - 1] == '\t';
        const char *sep = blank ? " " : "";
        int low = lower[r] != 0;
        const double *c = corr + r * n;
        double new_applied[6];
        for (long i = 0; i < n; i++) new_applied[i] = applied[i];
        edit_t edits[8];
        int ne_ = 0;
        for (long i = 0; i < n; i++) {
            if (i == d || !hole[i]) continue;
            double ci = c[i];
            Py_ssize_t j = at[i];
            if (j >= 0) {
                char num[400];
                Py_ssize_t len = ne[j] - ns[j];
                if (len >= (Py_ssize_t)sizeof num) { too_long = 1; break; }
                memcpy(num, region + ns[j], (size_t)len);
                num[len] = 0;
                double val = strtod(num, NULL);
                int dec = 0;
                const char *dot = strchr(num, '.');
                if (dot)
                    for (const char *q = dot + 1; *q; q++) dec += *q >= '0' && *q <= '9';
                if (dec < res) dec = (int)res;
                double nv = round_dec(val + (ci - drift[i]) / s, dec);
                if (fabs(nv - val) < 0.5 * pow(10.0, (double)-dec)) {
                    nv = val;
                } else {
                    edit_t *e = &edits[ne_++];
                    e->p = ns[j];
                    e->q = ne[j];
                    e->len = fmt_number(e->text, sizeof e->text, nv, dec, num, len);
                    if (e->len < 0) { too_long = 1; break; }
                }
                new_applied[i] = (nv - val) * s + drift[i];
            } else {
                if (ci == applied[i]) continue;
                double val = (pos[r * n + i] - offset[i]) / s;
                double actual = val + (applied[i] - drift[i]) / s;
                double nv = round_dec(val + (ci - drift[i]) / s, (int)res);
                if (fabs(nv - actual) < half) continue;
                if (insert_word(&edits[ne_++], anchor, sep, letters[i], low, nv, (int)res) < 0) {
                    too_long = 1;
                    break;
                }
                inserted++;
                new_applied[i] = (nv - val) * s + drift[i];
            }
        }
        if (too_long) break;
        double cd = c[d];
        double want[2] = {r_word + (cd - drift[d]) / s, z_word + (cd - drift[d]) / s};
        double nominal[2] = {r_word, z_word};
        double *delta[2] = {&r_delta, &z_delta};
        char letter[2] = {'R', (char)letters[d]};
        for (int t = 0; t < 2; t++) {
            double nv = round_dec(want[t], (int)res);
            double current = nominal[t] + *delta[t];
            if (fabs(want[t] - current) < half || fabs(nv - current) < half) {
                nv = current;
            } else {
                if (insert_word(&edits[ne_++], anchor, sep, (uint8_t)letter[t], low, nv,
                                (int)res) < 0) {
                    too_long = 1;
                    break;
                }
                inserted++;
            }
            *delta[t] = nv - nominal[t];
        }
        if (too_long) break;
        double r_applied = r_delta * s + drift[d];
        if (retract_to_r) {
            new_applied[d] = r_applied;
        } else {
            double a = initial + il_applied, b = r_level + r_applied;
            double top = b > a ? b : a;
            double nom = r_level > initial ? r_level : initial;
            new_applied[d] = top - nom;
        }
        for (long i = 0; i < n; i++) applied[i] = new_applied[i];
        if (!ne_) continue;
        changed++;
        /* the replacements in text order (all end by the anchor), then the inserts in the
         * order they were made, all at the anchor */
        int order[8], no = 0;
        for (int a = 0; a < ne_; a++)
            if (edits[a].p != edits[a].q) {
                int b = no++;
                while (b > 0 && edits[order[b - 1]].p > edits[a].p) {
                    order[b] = order[b - 1];
                    b--;
                }
                order[b] = a;
            }
        for (int a = 0; a < ne_; a++)
            if (edits[a].p == edits[a].q) order[no++] = a;
        for (int a = 0; a < no; a++) {
            const edit_t *e = &edits[order[a]];
            if (out_put(&out, region + copied, e->p - copied) < 0 ||
                out_put(&out, e->text, e->len) < 0) {
                PyErr_NoMemory();
                goto done;
            }
            copied = e->q;
        }
    }
    if (too_long) {
        PyErr_SetString(PyExc_ValueError, "holes: a number too long for the compiled path");
        goto done;
    }
    PyObject *text;
    if (changed) {
        Py_ssize_t total = starts[k];
        if (out_put(&out, region + copied, total - copied) < 0) {
            PyErr_NoMemory();
            goto done;
        }
        text = PyBytes_FromStringAndSize(out.data, out.len);
        if (!text) goto done;
    } else {
        text = Py_None;
        Py_INCREF(text);
    }
    result = Py_BuildValue("Nlldd", text, changed, inserted, r_delta, z_delta);
done:
    free(out.data);
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}


/* axis_words(buf, tok_pos, tok_code, t0, t1, r0, col_of, c_lf, c_axis, lp, ns, ne, row, col,
 *            lower) -> (words, lines)
 * The axis words of the scan's tokens t0..t1 (runs._axis_words, whose numpy code is the tests'
 * reference): for each token of class >= c_axis, its letter offset lp, its number's start ns
 * (after blanks) and end ne (before the blanks and CR ahead of the next token), its row
 * (r0 + line feeds before it) and column col_of[class]; lower[line] = 1 where a letter of that
 * line (any class but c_lf) is lower case. tok_pos int32 or int64; the outputs int64 (lower
 * uint8), of at least t1 - t0 entries each. Returns the number of words and of lines. */
static PyObject *axis_words(PyObject *self, PyObject *args)
{
    PyObject *o[12];
    Py_buffer v[12];
    Py_ssize_t t0, t1, r0;
    long c_lf, c_axis;
    int got = 0;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "OOOnnnOllOOOOOO", &o[0], &o[1], &o[2], &t0, &t1, &r0, &o[3],
                          &c_lf, &c_axis, &o[4], &o[5], &o[6], &o[7], &o[8], &o[9]))
        return NULL;
    for (; got < 10; got++) {
        int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (got >= 4 ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(o[got], &v[got], flags) < 0) goto done;
    }
    const uint8_t *buf = (const uint8_t *)v[0].buf;
    Py_ssize_t nbuf = v[0].len;
    Py_ssize_t ipos = v[1].itemsize, ntok = v[1].len / (ipos ? ipos : 1);
    const uint8_t *code = (const uint8_t *)v[2].buf;
    const int64_t *col_of = (const int64_t *)v[3].buf;
    int64_t *lp = (int64_t *)v[4].buf, *ns = (int64_t *)v[5].buf, *ne = (int64_t *)v[6].buf;
    int64_t *row = (int64_t *)v[7].buf, *col = (int64_t *)v[8].buf;
    uint8_t *lower = (uint8_t *)v[9].buf;
    Py_ssize_t span = t1 - t0;
    if ((ipos != 4 && ipos != 8) || v[2].itemsize != 1 || v[3].len != 16 * 8 || t0 < 0 ||
        t1 < t0 || t1 >= ntok || v[2].len != ntok || v[4].len < span * 8 || v[5].len < span * 8 ||
        v[6].len < span * 8 || v[7].len < span * 8 || v[8].len < span * 8 || v[9].len < span) {
        PyErr_SetString(PyExc_ValueError, "axis_words: inconsistent arrays");
        goto done;
    }
#define POS(k) (ipos == 4 ? (Py_ssize_t)((const int32_t *)v[1].buf)[k] \
                          : (Py_ssize_t)((const int64_t *)v[1].buf)[k])
    Py_ssize_t words = 0, line = 0, lines = 0;
    memset(lower, 0, (size_t)span);
    for (Py_ssize_t t = t0; t < t1; t++) {
        uint8_t c = code[t];
        if (c == c_lf) {
            line++;
            continue;
        }
        Py_ssize_t at = POS(t);
        if (at < 0 || at >= nbuf) {
            PyErr_SetString(PyExc_ValueError, "axis_words: a token outside the text");
            goto done;
        }
        if (buf[at] >= 'a') lower[line] = 1;
        if (line + 1 > lines) lines = line + 1; /* a letter after the last line feed */
        if (c < c_axis) continue;
        Py_ssize_t s = at + 1, e = POS(t + 1);
        while (s < nbuf && (buf[s] == ' ' || buf[s] == '\t')) s++;
        while (e > 0 && (buf[e - 1] == ' ' || buf[e - 1] == '\t' || buf[e - 1] == '\r')) e--;
        lp[words] = at;
        ns[words] = s;
        ne[words] = e;
        row[words] = r0 + line;
        col[words] = col_of[c & 15];
        words++;
    }
#undef POS
    result = Py_BuildValue("nn", words, line > lines ? line : lines);
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

/* run_words(raw, tok_pos, tok_code, s0, t0, t1, col_of, codes, params, present, vals, motion,
 *           feed, has_feed) -> status
 * The words of a run of k simple lines (runs.parse_run, whose numpy code is the tests'
 * reference): tokens t0..t1 of the scan, which start at byte s0 of raw and hold the run's k
 * line feeds; codes = (c_lf, c_axis, c_g, c_f); params = (max_abs, start_motion, start_feed).
 * Each letter's number is the one plain number between it and the next token (parse_region);
 * an axis word sets present / vals (k * n, n = the machine's axes), a G word the line's motion
 * (0 for G0, 10 otherwise), an F word its feed; motion and feed are then forward-filled from
 * the start values, has_feed[line] = 1 where the line has an F. Returns 0, or -1 whenever
 * anything is not regular (a region with no number, two or one that is not plain, a value of
 * at least max_abs, a number char before the first letter or after a line feed, another count
 * of lines): the numpy path then decides, and reports, exactly as before. */
static PyObject *run_words(PyObject *self, PyObject *args)
{
    PyObject *o[12];
    Py_buffer v[12];
    Py_ssize_t s0, t0, t1;
    int got = 0;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOnnnOOOOOOOO", &o[0], &o[1], &o[2], &s0, &t0, &t1, &o[3],
                          &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10]))
        return NULL;
    for (; got < 11; got++) {
        int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (got >= 6 ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(o[got], &v[got], flags) < 0) goto done;
    }
    const uint8_t *buf = (const uint8_t *)v[0].buf;
    Py_ssize_t nbuf = v[0].len;
    Py_ssize_t ipos = v[1].itemsize, ntok = v[1].len / (ipos ? ipos : 1);
    const uint8_t *code = (const uint8_t *)v[2].buf;
    const int64_t *col_of = (const int64_t *)v[3].buf;
    const int64_t *codes = (const int64_t *)v[4].buf;
    const double *params = (const double *)v[5].buf;
    uint8_t *present = (uint8_t *)v[6].buf;
    double *vals = (double *)v[7].buf;
    int64_t *motion = (int64_t *)v[8].buf;
    double *feed = (double *)v[9].buf;
    uint8_t *has_feed = (uint8_t *)v[10].buf;
    Py_ssize_t k = v[8].len / 8, n = k ? v[6].len / k : 0;
    if ((ipos != 4 && ipos != 8) || v[2].itemsize != 1 || v[2].len != ntok || v[3].len != 16 * 8 ||
        v[4].len != 4 * 8 || v[5].len != 3 * 8 || v[6].itemsize != 1 || v[7].len != k * n * 8 ||
        v[6].len != k * n || v[9].len != k * 8 || v[10].len != k || t0 < 0 || t1 < t0 ||
        t1 >= ntok || s0 < 0 || s0 > nbuf) {
        PyErr_SetString(PyExc_ValueError, "run_words: inconsistent arrays");
        goto done;
    }
    const long c_lf = (long)codes[0], c_axis = (long)codes[1], c_g = (long)codes[2],
               c_f = (long)codes[3];
    const double max_abs = params[0];
    int status = 0;
#define POS(q) (ipos == 4 ? (Py_ssize_t)((const int32_t *)v[1].buf)[q] \
                          : (Py_ssize_t)((const int64_t *)v[1].buf)[q])
    for (Py_ssize_t t = t0; t <= t1; t++) {
        Py_ssize_t at = POS(t);
        if (at < s0 || at > nbuf || (t > t0 && at < POS(t - 1))) {
            PyErr_SetString(PyExc_ValueError, "run_words: a token outside the text");
            goto done;
        }
    }
    Py_BEGIN_ALLOW_THREADS
    memset(present, 0, (size_t)(k * n));
    memset(vals, 0, (size_t)(k * n) * sizeof(double));
    memset(has_feed, 0, (size_t)k);
    for (Py_ssize_t i = 0; i < k; i++) {
        motion[i] = -1;
        feed[i] = 0.0;
    }
    /* before the first letter: no number */
    for (Py_ssize_t b = s0; b < POS(t0) && !status; b++)
        if (is_num_char(buf[b])) status = -1;
    Py_ssize_t row = 0;
    for (Py_ssize_t t = t0; t < t1 && !status; t++) {
        long c = code[t];
        Py_ssize_t s = POS(t) + 1, e = POS(t + 1);
        if (s > e) s = e;
        if (c == c_lf) {
            row++;
            /* the last line feed's region is the next line's, which is not the run's */
            for (Py_ssize_t b = s; t + 1 < t1 && b < e; b++)
                if (is_num_char(buf[b])) {
                    status = -1;
                    break;
                }
            continue;
        }
        double x;
        if (row >= k || parse_region(buf + s, e - s, &x, 1) != 1 || !(fabs(x) < max_abs)) {
            status = -1;
            break;
        }
        if (c >= c_axis) {
            int64_t col = col_of[c & 15];
            if (col < 0 || col >= n) {
                status = -1;
                break;
            }
            present[row * n + col] = 1;
            vals[row * n + col] = x;
        } else if (c == c_g) {
            motion[row] = x == 0.0 ? 0 : 10;
        } else if (c == c_f) {
            feed[row] = x;
            has_feed[row] = 1;
        }
    }
    /* the last line of a text without a final line feed: its feed is token t1, at nbuf */
    if (!status && row != k && !(row == k - 1 && POS(t1) == nbuf)) status = -1;
    if (!status) {
        int64_t m = (int64_t)params[1];
        double f = params[2];
        for (Py_ssize_t i = 0; i < k; i++) {
            if (motion[i] >= 0) m = motion[i];
            motion[i] = m;
            if (has_feed[i]) f = feed[i];
            feed[i] = f;
        }
    }
    Py_END_ALLOW_THREADS
#undef POS
    result = PyLong_FromLong(status);
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

/* run_positions(present, values, start, scale, offset, incremental, out): the machine positions
 * (k, n) of a run (runs.run_positions, whose numpy code is the tests' reference): from start
 * (n), each present word sets its axis to values * scale + offset (G90), or adds values * scale
 * to it (G91; an absent word adds 0.0, as the numpy cumulative sum does), row after row. */
static PyObject *run_positions(PyObject *self, PyObject *args)
{
    PyObject *o[7];
    Py_buffer v[7];
    int incremental, got = 0;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOpO", &o[0], &o[1], &o[2], &o[3], &o[4], &incremental,
                          &o[5]))
        return NULL;
    for (; got < 6; got++) {
        int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (got == 5 ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(o[got], &v[got], flags) < 0) goto done;
    }
    Py_ssize_t n = v[2].len / 8, k = n ? v[1].len / 8 / n : 0;
    if (v[0].itemsize != 1 || v[0].len != k * n || v[1].len != k * n * 8 || v[2].len != n * 8 ||
        v[3].len != n * 8 || v[4].len != n * 8 || v[5].len != k * n * 8 || n > 16) {
        PyErr_SetString(PyExc_ValueError, "run_positions: inconsistent arrays");
        goto done;
    }
    const uint8_t *present = (const uint8_t *)v[0].buf;
    const double *values = (const double *)v[1].buf, *start = (const double *)v[2].buf;
    const double *scale = (const double *)v[3].buf, *offset = (const double *)v[4].buf;
    double *out = (double *)v[5].buf;
    Py_BEGIN_ALLOW_THREADS
    double cur[16];
    for (Py_ssize_t c = 0; c < n; c++) cur[c] = start[c];
    for (Py_ssize_t r = 0; r < k; r++) {
        for (Py_ssize_t c = 0; c < n; c++) {
            Py_ssize_t j = r * n + c;
            if (incremental)
                cur[c] = cur[c] + (present[j] ? values[j] * scale[c] : 0.0);
            else if (present[j])
                cur[c] = values[j] * scale[c] + offset[c];
            out[j] = cur[c];
        }
    }
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

/* chunk_text(buf, a, z, r0, lp, ns, ne, row, col, lower, changed, inserted, units, res,
 *            letters, line_start) -> bytes
 * Bytes a..z of the text, rows r0.. of a run with its changed words renumbered and its words
 * inserted (runs._chunk_text, whose numpy code is the tests' reference): the axis words are
 * those of axis_words (lp, ns, ne, row, col in text order; lower per row from r0); changed,
 * inserted (rows x n, uint8), units (rows x n, int64) the rows' edits; res, letters (n) per
 * axis; line_start (rows) each row's first byte. A row's replaced numbers come in text order,
 * then its inserted words in axis order after its last axis word (a blank before the letter
 * when that word's letter starts the line or follows a blank or tab; the letter lower case
 * when any word letter of the line is). A replaced number keeps an explicit '+' and a missing
 * '0' before the point ('.5', '-.5'). The numbers are written as splice writes them. */
static PyObject *chunk_text(PyObject *self, PyObject *args)
{
    PyObject *o[14];
    Py_buffer v[14];
    Py_ssize_t a, z, r0;
    int got = 0;
    PyObject *result = NULL;
    int64_t *p = NULL, *q = NULL, *u = NULL, *rr = NULL;
    uint8_t *fl = NULL, *le = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "OnnnOOOOOOOOOOOO", &o[0], &a, &z, &r0, &o[1], &o[2], &o[3],
                          &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12]))
        return NULL;
    for (; got < 13; got++)
        if (PyObject_GetBuffer(o[got], &v[got], PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) goto done;
    const uint8_t *buf = (const uint8_t *)v[0].buf;
    Py_ssize_t nbuf = v[0].len;
    Py_ssize_t nw = v[1].len / 8, n = v[10].len / 8, rows = v[12].len / 8;
    const int64_t *lp = v[1].buf, *ns = v[2].buf, *ne = v[3].buf, *row = v[4].buf,
                  *col = v[5].buf, *units = v[9].buf, *res = v[10].buf, *start = v[12].buf;
    const uint8_t *lower = v[6].buf, *changed = v[7].buf, *inserted = v[8].buf,
                  *letters = v[11].buf;
    if (v[0].itemsize != 1 || v[1].len != nw * 8 || v[2].len != nw * 8 || v[3].len != nw * 8 ||
        v[4].len != nw * 8 || v[5].len != nw * 8 || v[6].itemsize != 1 || v[6].len < rows ||
        v[7].len != rows * n || v[8].len != rows * n || v[9].len != rows * n * 8 ||
        v[11].len != n || v[12].len != rows * 8 || a < 0 || z < a || z > nbuf || r0 < 0) {
        PyErr_SetString(PyExc_ValueError, "chunk_text: inconsistent arrays");
        goto done;
    }
    /* edits: at most one per word and one per (row, axis) */
    Py_ssize_t cap = nw + rows * n, e = 0;
    p = PyMem_Malloc((size_t)(cap ? cap : 1) * 8);
    q = PyMem_Malloc((size_t)(cap ? cap : 1) * 8);
    u = PyMem_Malloc((size_t)(cap ? cap : 1) * 8);
    rr = PyMem_Malloc((size_t)(cap ? cap : 1) * 8);
    fl = PyMem_Malloc((size_t)(cap ? cap : 1));
    le = PyMem_Malloc((size_t)(cap ? cap : 1));
    if (!p || !q || !u || !rr || !fl || !le) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t j = 0; j < nw;) {
        Py_ssize_t rl = row[j] - r0, j1 = j;
        if (rl < 0 || rl >= rows) {
            PyErr_SetString(PyExc_ValueError, "chunk_text: a word outside the rows");
            goto done;
        }
        while (j1 < nw && row[j1] == row[j]) j1++; /* words j..j1 of this row */
        for (Py_ssize_t t = j; t < j1; t++) {
            int64_t c = col[t];
            if (c < 0 || c >= n || ns[t] < a || ne[t] > z || ns[t] >= nbuf || ns[t] > ne[t]) {
                PyErr_SetString(PyExc_ValueError, "chunk_text: a word outside the text");
                goto done;
            }
            if (!changed[rl * n + c]) continue;
            uint8_t first = buf[ns[t]];
            int sign = first == '+' || first == '-';
            int lead = first == '.' || (sign && ns[t] + 1 < nbuf && buf[ns[t] + 1] == '.');
            p[e] = ns[t] - a;
            q[e] = ne[t] - a;
            u[e] = units[rl * n + c];
            rr[e] = res[c];
            fl[e] = (uint8_t)((first == '+') | (lead << 1));
            le[e] = 0;
            e++;
        }
        Py_ssize_t last = j1 - 1, at = ne[last] - a, l = lp[last];
        int blank = l == start[rl] || (l > 0 && (buf[l - 1] == ' ' || buf[l - 1] == '\t')) ||
                    (l == 0 && (buf[0] == ' ' || buf[0] == '\t'));
        for (Py_ssize_t c = 0; c < n; c++) {
            if (!inserted[rl * n + c]) continue;
            p[e] = at;
            q[e] = at;
            u[e] = units[rl * n + c];
            rr[e] = res[c];
            fl[e] = (uint8_t)(blank << 2);
            le[e] = (uint8_t)(letters[c] | (lower[rl] ? 32 : 0));
            e++;
        }
        j = j1;
    }
    /* every simple line has an axis word, after which its insertions go: a row without one
       (never passed) would lose them, so the numpy path is left to decide then */
    Py_ssize_t wanted = 0, done_ins = 0;
    for (Py_ssize_t k = 0; k < rows * n; k++) wanted += inserted[k] != 0;
    for (Py_ssize_t j = 0; j < e; j++) done_ins += le[j] != 0;
    if (wanted != done_ins) {
        result = Py_None;
        Py_INCREF(result);
        goto done;
    }
    result = emit_edits("chunk_text", buf + a, z - a, p, q, u, rr, fl, le, e);
done:
    PyMem_Free(p);
    PyMem_Free(q);
    PyMem_Free(u);
    PyMem_Free(rr);
    PyMem_Free(fl);
    PyMem_Free(le);
    for (int i = 0; i < got; i++) PyBuffer_Release(&v[i]);
    return result;
}

/* contains_ci(raw, pattern) -> bool: whether raw holds pattern (lower-case ASCII letters and
 * other bytes) in any mix of ASCII letter cases, as `pattern in raw.lower()` says, without the
 * lowered copy of raw: memchr finds each candidate first byte (both of its cases). */
static PyObject *contains_ci(PyObject *self, PyObject *args)
{
    Py_buffer raw, pat;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*", &raw, &pat)) return NULL;
    const uint8_t *s = (const uint8_t *)raw.buf, *t = (const uint8_t *)pat.buf;
    Py_ssize_t n = raw.len, m = pat.len;
    int found = m == 0;
    Py_BEGIN_ALLOW_THREADS
    for (int pass = 0; pass < 2 && !found && m <= n; pass++) {
        int first = t[0];
        if (pass == 1) {
            if (first < 'a' || first > 'z') break; /* one case only */
            first -= 32;
        }
        const uint8_t *p = s, *end = s + n;
        while (!found && (p = memchr(p, first, (size_t)(end - p))) != NULL) {
            if (end - p >= m) {
                Py_ssize_t j = 1;
                while (j < m) {
                    int c = p[j];
                    if (c >= 'A' && c <= 'Z') c += 32;
                    if (c != t[j]) break;
                    j++;
                }
                if (j == m) found = 1;
            } else {
                break;
            }
            p++;
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&raw);
    PyBuffer_Release(&pat);
    return PyBool_FromLong(found);
}

static PyMethodDef splice_methods[] = {
    {"parse_numbers", parse_numbers, METH_VARARGS,
     "parse_numbers(region, out) -> count (-1 not plain numbers, -2 beyond the exact path, "
     "-3 out full)."},
    {"splice", splice, METH_VARARGS,
     "splice(region, p, q, units, res, flags, letters) -> bytes (GIL released)."},
    {"records", records, METH_VARARGS,
     "records(nums, lines, frags, tails, tail_id, first, head) -> bytes: JSON point records."},
    {"axis_words", axis_words, METH_VARARGS,
     "axis_words(buf, tok_pos, tok_code, t0, t1, r0, col_of, c_lf, c_axis, lp, ns, ne, row, "
     "col, lower) -> (words, lines)."},
    {"holes", holes, METH_VARARGS,
     "holes(region, starts, ns, ne, lp, row, col, lower, corr, pos, hole, letters, drift, "
     "offset, applied, params) -> (bytes | None, changed, inserted, r_delta, z_delta)."},
    {"run_words", run_words, METH_VARARGS,
     "run_words(raw, tok_pos, tok_code, s0, t0, t1, col_of, codes, params, present, vals, "
     "motion, feed, has_feed) -> 0, or -1 for the numpy path (GIL released)."},
    {"run_positions", run_positions, METH_VARARGS,
     "run_positions(present, values, start, scale, offset, incremental, out) (GIL released)."},
    {"chunk_text", chunk_text, METH_VARARGS,
     "chunk_text(buf, a, z, r0, lp, ns, ne, row, col, lower, changed, inserted, units, res, "
     "letters, line_start) -> bytes (GIL released for the copy)."},
    {"contains_ci", contains_ci, METH_VARARGS,
     "contains_ci(raw, pattern) -> bool: pattern (lower case) in raw.lower() (GIL released)."},
    {"scan", scan, METH_VARARGS,
     "scan(raw, cls, pair, order, codes, starts, simple, tok_pos, tok_code) -> tokens (GIL "
     "released)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef splice_module = {
    PyModuleDef_HEAD_INIT, "_text", "Compiled number text of the G-code reader and writer, and of the JSON point records.", -1,
    splice_methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__text(void) { return PyModule_Create(&splice_module); }
