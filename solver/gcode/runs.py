"""Vectorized reading and writing of runs of simple straight-move lines (the bulk of CAM output).

Which lines are simple is decided for the whole text at once (solver.gcode.scan): an optional N
word, an optional G0/G1, axis words and an optional F, with numbers without inner blanks:
`X12.5 Y-3 Z.25 B10 C-90.5 F800`. Consecutive simple lines in G0/G1 mode are interpreted with
numpy (forward-filled absolute words or cumulated G91 steps) and, when their numbers have at most
the resolution's decimals, written with numpy too: the new numbers are formatted from their
integer count of resolution units and spliced into the original bytes, which are otherwise
copied. The result is identical to the line-by-line path (which handles everything else and is
the fallback whenever a run has anything unusual); tests compare both. Runs of canned-cycle
hole lines (`X.. Y..` in a G81..G89 cycle under way) are read with the same `parse_run` /
`run_positions` (`Interpreter._hole_lines`) and written by the compiled `_text.holes`
(`Writer._hole_run_compiled`), whose axis words `_axis_words` finds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

# _text: the compiled scan, number reader and formatter (solver/gcode/_text.c), None where the
# extension was not built (numpy's code then); imported once, by the scan
from solver.gcode.scan import AXIS_ORDER, C_AXIS, C_F, C_G, C_LF, NUMBERS_ONLY, TextScan, _text
from solver.threads import thread_map

# numpy >= 2.4 types some index arrays (sums with a bool array, a dtype chosen at run time)
# as generic, which it does not take as an index: named here for mypy
_Ints = np.ndarray[tuple[int, ...], np.dtype[np.int64]]

if TYPE_CHECKING:
    from solver.gcode.blocks import Block
    from solver.gcode.writer import Writer

MIN_RUN = 16  #: shorter runs go line by line (the numpy set-up would cost more)
#: `_axis_words` in C where `_text` is built (tests compare it with the numpy code)
COMPILED_WORDS = True
#: `parse_run` and `run_positions` in C where `_text` is built (tests compare them with the
#: numpy code)
COMPILED_RUNS = True
#: a written chunk's edits found and spliced in one compiled pass (`_text.chunk_text`; the numpy
#: code, whose numbers `_text.splice` writes, is the tests' reference)
COMPILED_CHUNKS = True
MAX_ABS_VALUE = 1e9  #: a run with a larger word value goes line by line
_CHUNK_LINES = 8192  #: lines per numpy pass of the writer (cache-sized arrays)
_MAX_UNITS = 10**15  #: corrected numbers of more resolution units go line by line

_BLANK_BYTE = np.zeros(256, dtype=bool)
_BLANK_BYTE[[ord(" "), ord("\t")]] = True
_DIGIT_BYTE = np.zeros(256, dtype=bool)
_DIGIT_BYTE[ord("0"):ord("9") + 1] = True
_NONNUM_END = np.zeros(256, dtype=bool)  #: bytes between a number and the next word or line end
_NONNUM_END[[ord(" "), ord("\t"), ord("\r")]] = True
#: "0000".."9999" as rows of 4 ASCII digits
_DIGITS4 = np.frombuffer("".join(f"{i:04d}" for i in range(10000)).encode("ascii"),
                         dtype=np.uint8).reshape(10000, 4)
#: bytes per formatted number: blank and letter of an inserted word, sign, digits, point
_W = 20


@dataclass(slots=True)
class RunInfo:
    """Words of a run of k simple lines over n machine axes: `present` (k, n) bool, `values`
    (k, n) word values in program units (0 where absent), or None once they equal the run's
    positions where present (G90, mm, no offset: the interpreter drops the copy); the run's
    letters and line feeds are tokens t0..t1 of the program's TextScan."""

    present: np.ndarray
    values: np.ndarray | None
    t0: int
    t1: int


def axis_columns(axes: tuple[str, ...]) -> np.ndarray:
    """(16,) int64: the machine column of each token class that is an axis letter of `axes`,
    -1 for the other classes."""
    col_of = np.full(16, -1, dtype=np.int64)
    for c, a in enumerate(axes):
        col_of[C_AXIS + AXIS_ORDER.index(a)] = c
    return col_of


def parse_run(scan: TextScan, i0: int, i1: int, axes: tuple[str, ...], start_motion: int,
              start_feed: float
              ) -> tuple[RunInfo, np.ndarray, np.ndarray, np.ndarray] | np.ndarray:
    """Words of the simple lines i0..i1 (0-based, end excluded), motion code (0 / 10) and feed
    of each line; or the (sorted, absolute) lines that must go line by line instead (a value
    beyond MAX_ABS_VALUE, as the line path reports; or a number with two points)."""
    k, n = i1 - i0, len(axes)
    col_of = axis_columns(axes)
    if _text is not None and COMPILED_RUNS:
        done = _parse_run_compiled(scan, i0, i1, k, n, col_of, start_motion, start_feed)
        if done is not None:
            return done
    present = np.zeros(k * n, dtype=bool)
    vals = np.zeros(k * n)
    motion = np.full(k, -1, dtype=np.int64)
    feed = np.full(k, np.nan)
    raw = scan.raw
    bounds = scan.starts[i0:i1 + 1:_CHUNK_LINES].tolist()
    if bounds[-1] != int(scan.starts[i1]):
        bounds.append(int(scan.starts[i1]))
    tb = scan.token_index(bounds)
    r0 = 0
    for c in range(len(bounds) - 1):
        s, e = bounds[c], bounds[c + 1]
        codes = scan.tok_code[tb[c]:tb[c + 1]]
        is_lf = codes == C_LF
        row = np.cumsum(is_lf) - is_lf + r0
        letter = ~is_lf
        lcode = codes[letter]
        lrow = row[letter]
        values = _numbers(raw, s, e, len(lcode))
        if values is None:
            bad = scan.multi_dot_lines(i0, i1)
            return bad if bad.size else np.arange(i0, i1)
        huge = ~(np.abs(values) < MAX_ABS_VALUE)
        if huge.any():
            return np.unique(lrow[huge]) + i0
        is_axis = lcode >= C_AXIS
        flat = lrow[is_axis] * n + col_of[lcode[is_axis]]
        present[flat] = True
        vals[flat] = values[is_axis]
        mg = lcode == C_G
        motion[lrow[mg]] = np.where(values[mg] == 0, 0, 10)
        mf = lcode == C_F
        feed[lrow[mf]] = values[mf]
        r0 += int(np.count_nonzero(is_lf))
    has_feed = ~np.isnan(feed)
    motion = _forward_fill(motion, motion >= 0, start_motion)
    feed = _forward_fill(feed, has_feed, start_feed)
    tr = scan.token_index([bounds[0], bounds[-1]])
    info = RunInfo(present.reshape(k, n), vals.reshape(k, n), int(tr[0]), int(tr[1]))
    return info, motion, feed, has_feed


def _parse_run_compiled(scan: TextScan, i0: int, i1: int, k: int, n: int, col_of: np.ndarray,
                        start_motion: int, start_feed: float
                        ) -> tuple[RunInfo, np.ndarray, np.ndarray, np.ndarray] | None:
    """`parse_run`'s words in one compiled pass (`_text.run_words`); None when anything is not
    regular (a value too large, a number that is not plain, ...): the numpy path then decides
    and reports it, as before."""
    assert _text is not None
    s0 = int(scan.starts[i0])
    t0, t1 = scan.token_index([s0, int(scan.starts[i1])])
    present = np.empty((k, n), dtype=bool)
    vals = np.empty((k, n))
    motion = np.empty(k, dtype=np.int64)
    feed = np.empty(k)
    has_feed = np.empty(k, dtype=bool)
    codes = np.array([C_LF, C_AXIS, C_G, C_F], dtype=np.int64)
    params = np.array([MAX_ABS_VALUE, float(start_motion), float(start_feed)])
    status = _text.run_words(scan.buf, scan.tok_pos, scan.tok_code, s0, int(t0), int(t1),
                             np.ascontiguousarray(col_of, dtype=np.int64), codes, params,
                             present.view(np.uint8), vals, motion, feed, has_feed.view(np.uint8))
    if status != 0:
        return None
    return RunInfo(present, vals, int(t0), int(t1)), motion, feed, has_feed


def _numbers(raw: bytes, s: int, e: int, expected: int) -> np.ndarray | None:
    """The `expected` numbers of raw[s:e] (runs of number characters), None when they are not
    that many plain numbers."""
    if _text is not None:
        out = np.empty(expected)
        count = _text.parse_numbers(memoryview(raw)[s:e], out)
        if count != -2:  # -1: not plain numbers, -3: more than expected
            return out if count == expected else None
        # -2: more digits than the exact path holds: numpy reads them
    # np.fromstring stops (with a DeprecationWarning, an error under -W error) at a number
    # it cannot read to its end (`1.2.3`): then the sentinel 0 is not read.
    try:
        values = np.fromstring(raw[s:e].translate(NUMBERS_ONLY) + b" 0", sep=" ")
    except ValueError:
        return None
    if len(values) != expected + 1:
        return None
    return values[:-1]


def _forward_fill(values: np.ndarray, mask: np.ndarray, initial: float) -> np.ndarray:
    idx = np.where(mask, np.arange(len(values)), -1)
    idx = np.maximum.accumulate(idx)
    return np.where(idx >= 0, values[np.maximum(idx, 0)], initial)


def run_positions(words: RunInfo, start: np.ndarray, scale: np.ndarray, offset: np.ndarray,
                  incremental: bool) -> np.ndarray:
    """(k, n) machine positions of a run from `start` (n,), per-axis `scale` (mm per unit)."""
    assert words.values is not None
    k, n = words.values.shape
    out = np.empty((k, n))
    if _text is not None and COMPILED_RUNS:
        _text.run_positions(np.ascontiguousarray(words.present).view(np.uint8),
                            np.ascontiguousarray(words.values, dtype=np.float64),
                            *(np.ascontiguousarray(a, dtype=np.float64).reshape(n)
                              for a in (start, scale, offset)),
                            incremental, out)  # fmt: skip
        return out
    return _run_positions_numpy(words, start, scale, offset, incremental)


def _run_positions_numpy(words: RunInfo, start: np.ndarray, scale: np.ndarray,
                         offset: np.ndarray, incremental: bool) -> np.ndarray:
    """`run_positions` in numpy (the reference of the compiled pass)."""
    assert words.values is not None
    k, n = words.values.shape
    out = np.empty((k, n))
    last = np.asarray(start, dtype=np.float64)
    cols = np.arange(n)[None, :]
    for r0 in range(0, k, _CHUNK_LINES):
        r1 = min(r0 + _CHUNK_LINES, k)
        x = words.values[r0:r1] * scale[None, :]
        present = words.present[r0:r1]
        if incremental:
            # Summed from the start one step after the other, as the line path adds each step
            # to the position (start + cumsum(steps) can differ from it in the last bit).
            steps = np.concatenate([last[None, :], np.where(present, x, 0.0)])
            out[r0:r1] = np.cumsum(steps, axis=0)[1:]
        else:
            idx = np.where(present, np.arange(r1 - r0)[:, None], -1)
            idx = np.maximum.accumulate(idx, axis=0)
            filled = (x + offset[None, :])[np.maximum(idx, 0), cols]
            out[r0:r1] = np.where(idx >= 0, filled, last[None, :])
        last = out[r1 - 1]
    return out


@dataclass(slots=True)
class _Words:
    """The axis words of some lines of a run in text order: letter offset, number start and
    end offsets, row (line of the run) and machine column; and per row (from the first row)
    whether any word letter of the line (N, G, F or an axis) is lower case, which words
    inserted on it follow (as the line writer's `_style`)."""

    lp: np.ndarray
    ns: np.ndarray
    ne: np.ndarray
    row: np.ndarray
    col: np.ndarray
    lower: np.ndarray


def _axis_words(scan: TextScan, t0: int, t1: int, r0: int, col_of: np.ndarray) -> _Words:
    """Axis words of the tokens t0..t1 of the scan, which start row `r0` of a run (compiled
    where `_text` is built: the same arrays as `_axis_words_numpy`, in one pass)."""
    if _text is None or not COMPILED_WORDS:
        return _axis_words_numpy(scan, t0, t1, r0, col_of)
    span = t1 - t0
    out = np.empty((5, span), dtype=np.int64)
    lower = np.empty(span, dtype=np.uint8)
    words, lines = _text.axis_words(scan.buf, scan.tok_pos, scan.tok_code, t0, t1, r0,
                                    np.ascontiguousarray(col_of, dtype=np.int64), C_LF, C_AXIS,
                                    out[0], out[1], out[2], out[3], out[4], lower)  # fmt: skip
    return _Words(out[0, :words], out[1, :words], out[2, :words], out[3, :words],
                  out[4, :words], lower[:lines].astype(bool))


def _axis_words_numpy(scan: TextScan, t0: int, t1: int, r0: int, col_of: np.ndarray) -> _Words:
    """`_axis_words` in numpy (the reference of the compiled one)."""
    codes = scan.tok_code[t0:t1]
    is_lf = codes == C_LF
    row = np.cumsum(is_lf) - is_lf + r0
    sel = np.flatnonzero(codes >= C_AXIS)
    lp = scan.tok_pos[t0 + sel]
    nxt = scan.tok_pos[t0 + sel + 1]  # the next letter or line feed (or the sentinel)
    buf = scan.buf
    ns = lp + 1
    blank = _BLANK_BYTE[buf[cast(_Ints, ns)]]
    while blank.any():  # `X 12.5`: blanks between letter and number
        ns = ns + blank
        blank = _BLANK_BYTE[buf[cast(_Ints, ns)]] & blank
    ne = nxt
    back = _NONNUM_END[buf[cast(_Ints, ne - 1)]]
    while back.any():  # blanks (and a CR) between the number and what follows
        ne = ne - back
        back = _NONNUM_END[buf[ne - 1]] & back
    letter = ~is_lf
    lower = np.bincount(row[letter] - r0, weights=buf[scan.tok_pos[t0:t1][letter]] >= ord("a"),
                        minlength=int(is_lf.sum()))  # fmt: skip
    return _Words(lp, ns, ne, row[sel], col_of[codes[sel]], lower > 0)


def _too_many_decimals(buf: np.ndarray, wd: _Words, res: np.ndarray) -> bool:
    """Whether a word has more decimals than its axis' resolution `res` (n,)."""
    r = res[wd.col]
    q = wd.ne - r - 1  # where the point of a number with r decimals is
    cand = np.flatnonzero((q >= wd.ns) & _DIGIT_BYTE[buf[np.maximum(q, 0)]])
    if not cand.size:
        return False
    # The last r + 1 bytes must all be digits, with a point before them.
    ok = np.ones(cand.size, dtype=bool)
    for j in range(1, int(r.max()) + 1):
        at = wd.ne[cand] - j
        ok &= (j > r[cand]) | _DIGIT_BYTE[buf[at]]
    pos = q[cand] - 1
    active = ok & (pos >= wd.ns[cand])
    while active.any():
        if (buf[pos[active]] == ord(".")).any():
            return True
        pos = pos - 1
        active &= pos >= wd.ns[cand]
    return False


def write_run(w: Writer, b: Block, corr: np.ndarray) -> bool:
    """Write a run's corrections with numpy; False when the line path must do it (numbers with
    more decimals than the resolution, or a start that is off the resolution grid). Done in
    chunks of lines, each starting from the previous line's written values."""
    info = b.run
    assert info is not None
    d = w.d
    scan = d.scan
    assert scan is not None
    k = b.count
    n = w.n
    res = np.array([w._res(i, b) for i in range(n)])
    scale = np.array([w._s(i, b) for i in range(n)])
    unit = 10.0 ** -res
    prev = np.asarray(w._prev(b), dtype=np.float64)
    applied0 = np.asarray(w.applied)
    col_of = axis_columns(d.axes)
    if b.incremental:
        t0 = (prev + applied0) / scale
        before = np.zeros(n)  # the previous line's total (G91: steps from t0)
    else:
        off = np.asarray(b.offset) + np.asarray(w.drift)
        w0 = (prev + applied0 - off) / scale
        w0r = np.round(w0 / unit) * unit
        if np.abs(w0 - w0r).max() > 1e-9:
            return False
        before = w0r
    i0 = b.index
    bounds = [*range(0, k, _CHUNK_LINES), k]
    tb = scan.token_index(scan.starts[[i0 + r for r in bounds]].tolist())
    letters = np.array([ord(a) for a in d.axes], dtype=np.uint8)

    def written(r0: int, r1: int) -> np.ndarray:
        """The values rows r0..r1 of the run get written (G91: the totals from t0), (r, n)."""
        x = d.positions[b.first + r0:b.first + r1]
        cc = corr[r0:r1]
        if b.incremental:
            out: np.ndarray = np.round(((x + cc) / scale - t0) / unit) * unit
        else:
            out = np.round(((x + cc - off) / scale) / unit) * unit
        return out

    # Each chunk's previous row, from the same element-wise formula as inside the chunk: the
    # chunks are then independent and go to the thread pool (the formatter releases the GIL);
    # the same chunks whatever the thread count, put together in order.
    firsts = [before] + [written(r - 1, r)[0] for r in bounds[1:-1]]

    def one(c: int) -> tuple[bytes, int, int] | None:
        r0, r1 = bounds[c], bounds[c + 1]
        wd = _axis_words(scan, tb[c], tb[c + 1], r0, col_of)
        if _too_many_decimals(scan.buf, wd, res):
            return None
        present = info.present[r0:r1]
        v = d.positions[b.first + r0:b.first + r1] if info.values is None else info.values[r0:r1]
        rows = written(r0, r1)
        prev_rows = np.vstack([firsts[c][None, :], rows[:-1]])
        if b.incremental:
            units = np.round((rows - prev_rows) / unit)
            new = units * unit
            changed = present & (np.abs(new - v) >= 0.5 * unit)
            inserted = ~present & (np.abs(new) >= 0.5 * unit)
        else:
            units = np.round(rows / unit)
            new = rows
            changed = present & (np.abs(new - v) >= 0.5 * unit)
            inserted = ~present & (np.abs(new - prev_rows) >= 0.5 * unit)
        touched = changed | inserted
        a = int(scan.starts[i0 + r0])
        z = int(scan.starts[i0 + r1])
        if not touched.any():
            return scan.raw[a:z], 0, 0
        if not (np.abs(units[touched]) < _MAX_UNITS).all():
            return None
        text = _chunk_text(scan, i0, r0, a, z, wd, changed, inserted, units.astype(np.int64),
                           res, letters)  # fmt: skip
        return text, int(np.count_nonzero(touched.any(axis=1))), int(np.count_nonzero(inserted))

    done = thread_map(one, range(len(bounds) - 1))
    if any(r is None for r in done):
        return False
    parts = [r[0] for r in done if r is not None]
    lines = sum(r[1] for r in done if r is not None)
    words = sum(r[2] for r in done if r is not None)
    last_row = written(k - 1, k)[0]
    if b.incremental:
        final_applied = (t0 + last_row) * scale - d.positions[b.first + k - 1]
    else:
        final_applied = last_row * scale + off - d.positions[b.first + k - 1]
    if lines:
        w.regions.append((i0, i0 + k, b"".join(parts).decode("ascii")))
        w.result.changed_lines += lines
        w.result.inserted_words += words
    w.applied = final_applied.tolist()
    return True


def _chunk_text(scan: TextScan, i0: int, r0: int, a: int, z: int, wd: _Words,
                changed: np.ndarray, inserted: np.ndarray, units: np.ndarray, res: np.ndarray,
                letters: np.ndarray) -> bytes:
    """Bytes a..z of the text (rows r0.. of the run from line i0, endings included; `changed`,
    `inserted`, `units` are those rows') with changed words renumbered and words inserted."""
    n = changed.shape[1]
    buf = scan.buf
    if _text is not None and COMPILED_CHUNKS:
        rows = len(changed)
        text = _text.chunk_text(
            buf, a, z, r0, wd.lp, wd.ns, wd.ne, wd.row, wd.col,
            np.ascontiguousarray(wd.lower).view(np.uint8),
            np.ascontiguousarray(changed).view(np.uint8),
            np.ascontiguousarray(inserted).view(np.uint8),
            np.ascontiguousarray(units, dtype=np.int64),
            np.ascontiguousarray(res, dtype=np.int64), np.ascontiguousarray(letters),
            np.ascontiguousarray(scan.starts[i0 + r0:i0 + r0 + rows], dtype=np.int64),
        )  # fmt: skip
        if text is not None:
            out: bytes = text
            return out
    nw = len(wd.row)
    # Last axis word of each row (every simple line has one): inserted words go after it.
    last = np.append(np.flatnonzero(wd.row[1:] != wd.row[:-1]), nw - 1)
    rl = wd.row - r0
    rep = np.flatnonzero(changed[rl, wd.col])  # replaced numbers, in text order
    rep_row = rl[rep]
    rep_col = wd.col[rep]
    ins = np.flatnonzero(inserted.ravel())  # inserted words, by row and then column
    ins_row = ins // n
    ins_col = ins % n
    ne_ = len(rep) + len(ins)
    # Merge: a row's replacements come before its insertions (after its last axis word).
    rows = len(changed)
    n_rep = np.bincount(rep_row, minlength=rows)
    n_ins = np.bincount(ins_row, minlength=rows)
    slot_rep = np.arange(len(rep)) + (np.cumsum(n_ins) - n_ins)[rep_row]
    slot_ins = np.arange(len(ins)) + np.cumsum(n_rep)[ins_row]
    p = np.empty(ne_, dtype=np.int64)
    q = np.empty(ne_, dtype=np.int64)
    u = np.empty(ne_, dtype=np.int64)
    r = np.empty(ne_, dtype=np.int64)
    plus = np.zeros(ne_, dtype=bool)
    lead = np.zeros(ne_, dtype=bool)
    pre_letter = np.zeros(ne_, dtype=np.uint8)  # 0: a replacement, no prefix
    pre_blank = np.zeros(ne_, dtype=bool)
    ns = wd.ns[rep]
    first = buf[ns]
    p[slot_rep] = ns
    q[slot_rep] = wd.ne[rep]
    u[slot_rep] = units[rep_row, rep_col]
    r[slot_rep] = res[rep_col]
    plus[slot_rep] = first == ord("+")
    sign = (first == ord("+")) | (first == ord("-"))
    lead[slot_rep] = (first == ord(".")) | (sign & (buf[ns + 1] == ord(".")))
    if len(ins):
        anchor_w = last[ins_row]
        at = wd.ne[anchor_w]
        p[slot_ins] = at
        q[slot_ins] = at
        u[slot_ins] = units[ins_row, ins_col]
        r[slot_ins] = res[ins_col]
        lp = wd.lp[anchor_w]
        lower = wd.lower[ins_row].astype(np.uint8) << 5
        pre_letter[slot_ins] = letters[ins_col] | lower
        line_start = scan.starts[i0 + r0 + ins_row]
        pre_blank[slot_ins] = (lp == line_start) | _BLANK_BYTE[buf[np.maximum(lp - 1, 0)]]
    if _text is not None:
        flags = (plus | (lead << 1) | (pre_blank << 2)).astype(np.uint8)
        spliced: bytes = _text.splice(buf[a:z], p - a, q - a, u, r, flags, pre_letter)
        return spliced
    mat, start = _format(u, r, np.unique(res).tolist(), plus, lead, pre_letter, pre_blank)
    return _splice_numpy(buf[a:z], p - a, q - a, mat, start)


def _format(units: np.ndarray, res: np.ndarray, res_values: list[int], plus: np.ndarray,
            lead: np.ndarray, pre_letter: np.ndarray,
            pre_blank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(E, _W) uint8 rows holding, right-aligned from column `start`, each number `units` *
    10**-res with `res` decimals (an explicit `+` where `plus`, no `0` before the point where
    `lead`, as format_number keeps the style), after the blank and letter of an inserted word
    (`pre_letter` nonzero; the blank where `pre_blank`). `res_values`: the values in `res`."""
    e = len(units)
    mat = np.empty((e, _W), dtype=np.uint8)
    neg = units < 0
    a = np.abs(units)
    start = np.empty(e, dtype=np.int64)
    for rv in res_values:
        sel = None if len(res_values) == 1 else np.flatnonzero(res == rv)
        asel = a if sel is None else a[sel]
        block = mat if sel is None else np.empty((len(sel), _W), dtype=np.uint8)
        ip, fp = np.divmod(asel, 10 ** rv)
        # Fraction: rv digits at the end; point before it; integer digits before the point.
        dot = _W - rv - 1
        block[:, _W - 4:] = _DIGITS4[fp % 10000]
        if rv > 4:
            block[:, dot + 1:_W - 4] = _DIGITS4[fp // 10000 % 10000][:, 8 - rv:]
        block[:, dot] = ord(".")
        block[:, dot - 4:dot] = _DIGITS4[ip % 10000]
        top = int(ip.max()) if len(ip) else 0
        if top >= 10**4:
            block[:, dot - 8:dot - 4] = _DIGITS4[ip // 10000 % 10000]
        if top >= 10**8:
            block[:, dot - 12:dot - 8] = _DIGITS4[ip // 100000000 % 10000]
        nd = np.ones(len(ip), dtype=np.int64)
        for t in range(1, 12):
            if top < 10**t:
                break
            nd += ip >= 10**t
        nd[(ip == 0) & (lead if sel is None else lead[sel])] = 0
        if sel is None:
            start[:] = dot - nd
        else:
            mat[sel] = block
            start[sel] = dot - nd
    signed = neg | plus
    start -= signed
    rows = np.flatnonzero(signed)
    mat[rows, start[rows]] = np.where(neg[rows], ord("-"), ord("+"))
    rows = np.flatnonzero(pre_letter)
    start[rows] -= 1
    mat[rows, start[rows]] = pre_letter[rows]
    rows = rows[pre_blank[rows]]
    start[rows] -= 1
    mat[rows, start[rows]] = ord(" ")
    return mat, start


def _splice_numpy(region: np.ndarray, p: np.ndarray, q: np.ndarray, mat: np.ndarray,
            start: np.ndarray) -> bytes:
    """`region` with bytes p[j]..q[j] (sorted, relative) replaced by row j of `mat` from
    column `start[j]`."""
    e = len(p)
    length = len(region)
    src = np.concatenate([region, mat.ravel()])
    seg_src = np.empty(2 * e + 1, dtype=np.int64)
    seg_len = np.empty(2 * e + 1, dtype=np.int64)
    q_prev = np.concatenate([[0], q])
    seg_src[0::2] = q_prev
    seg_len[0::2] = np.append(p, length) - q_prev
    seg_src[1::2] = length + np.arange(e) * _W + start
    seg_len[1::2] = _W - start
    keep = seg_len > 0
    seg_src = seg_src[keep]
    seg_len = seg_len[keep]
    total = int(seg_len.sum())
    idx = np.ones(total, dtype=np.int32 if len(src) < 2**31 else np.int64)
    out_at = np.cumsum(seg_len) - seg_len
    idx[0] = seg_src[0]
    idx[out_at[1:]] = seg_src[1:] - (seg_src[:-1] + seg_len[:-1]) + 1
    np.cumsum(idx, out=idx)
    return src[cast(_Ints, idx)].tobytes()
