r"""One pass over the whole program text: which lines are *simple*, and where their words are.

A simple line (the bulk of CAM output) holds, in this order, an optional N word, an optional
G0 / G1, one or more words of the machine's axes and an optional F, any case, with numbers
without inner blanks, e.g. `N10 G1 X12.5 Y-3 Z.25 B10 C-90.5 F800`; as a regex:

    [ \t]*(N\d+[ \t]*)?(G0*[01][ \t]*)?(A[ \t]*NUM[ \t]*)+(F[ \t]*NUM[ \t]*)?\r?

with A an axis letter of the machine, NUM `[+-]?(\d+\.?\d*|\.\d+)`, no axis twice on a line.
(The vectorized run path formerly matched this regex line by line, with any axis letter; lines
with an axis the machine lacks or a repeated axis were then left to the line path, which
reports them.) The check runs on the bytes of all lines at once: a class per byte, allowed
pairs of neighbouring classes, allowed sequences of letters per line, and per word one number
(one run of number characters with a digit, no two points in a row and a sign only in front;
N and G numbers digits only, G valued 0 or 1). A number with two points (`X1.2.3`) passes the
scan; reading the run finds it (np.fromstring stops there) and sends its line to the line path
(`multi_dot_lines`). Lines that fail go through the line-by-line interpreter.

The scan also keeps, for the run paths of the interpreter and the writer, the offset and class
of every letter of those classes and of every line feed.

The pass is `_text.scan` (C, one loop over the bytes with these tables, the GIL released) where
the extension was built, else numpy passes over chunks of lines (`TextScan._chunk`), which are
the tests' reference: 0.16-0.20 s against 0.29-0.37 s for a 10^6-line text.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import overload

import numpy as np

from solver.threads import default_threads, thread_map

# Byte classes.
C_BAD = 0
C_BLANK = 1
C_CR = 2
C_LF = 3
C_DIGIT = 4
C_DOT = 5
C_SIGN = 6
C_N = 7
C_G = 8
C_F = 9
C_AXIS = 10  #: X, Y, Z, A, B, C are 10..15 (canonical order), when the machine has the axis
AXIS_ORDER = "XYZABC"

# Pair codes (PAIR[prev << 4 | cur]).
P_OK = 0
P_DOT_END = 1  #: a point followed by a non-digit: the byte before the point must be a digit
P_BLANK_NUM = 2  #: blanks, then a number: allowed only between a letter and its number
P_BAD = 3

# Letter sequence codes (ORDER[prev << 4 | cur] over letters and line ends).
O_OK = 0
O_BAD = 1
O_CHECK = 2  #: an axis after an axis not before it in canonical order: look for repeats

_CHUNK = 1 << 18  #: bytes per numpy pass (cache-sized arrays)
SPLIT_LINES = 100_000  #: texts of this many lines are scanned in two halves side by side

#: bytes.translate table keeping number characters and blanking everything else (np.fromstring)
NUMBERS_ONLY = bytes(b if chr(b) in "0123456789.+-" else 32 for b in range(256))


def _class_table(axes: tuple[str, ...]) -> np.ndarray:
    t = np.zeros(256, dtype=np.uint8)
    t[ord(" ")] = t[ord("\t")] = C_BLANK
    t[ord("\r")] = C_CR
    t[ord("\n")] = C_LF
    t[ord("0"):ord("9") + 1] = C_DIGIT
    t[ord(".")] = C_DOT
    t[ord("+")] = t[ord("-")] = C_SIGN
    for ch, c in (("N", C_N), ("G", C_G), ("F", C_F)):
        t[ord(ch)] = t[ord(ch.lower())] = c
    for k, a in enumerate(AXIS_ORDER):
        if a in axes:
            t[ord(a)] = t[ord(a.lower())] = C_AXIS + k
    return t


def _pair_table() -> np.ndarray:
    t = np.full(256, P_BAD, dtype=np.uint8)
    axes = range(C_AXIS, C_AXIS + 6)
    letters = [C_N, C_G, C_F, *axes]
    number = (C_DIGIT, C_DOT, C_SIGN)

    def ok(prev: int, cur: int, code: int = P_OK) -> None:
        t[prev << 4 | cur] = code

    for cur in (C_BLANK, C_CR, C_LF, *letters):
        ok(C_BLANK, cur)
    for cur in number:
        ok(C_BLANK, cur, P_BLANK_NUM)
    ok(C_CR, C_LF)
    for cur in (C_BLANK, C_N, C_G, *axes):
        ok(C_LF, cur)
    for cur in (C_BLANK, C_CR, C_LF, C_DIGIT, C_DOT, *letters):
        ok(C_DIGIT, cur)
    ok(C_DOT, C_DIGIT)
    for cur in (C_BLANK, C_CR, C_LF, *letters):
        ok(C_DOT, cur, P_DOT_END)
    ok(C_SIGN, C_DIGIT)
    ok(C_SIGN, C_DOT)
    ok(C_N, C_DIGIT)
    ok(C_G, C_DIGIT)
    for prev in (C_F, *axes):
        for cur in (C_BLANK, *number):
            ok(prev, cur)
    return t


def _order_table() -> np.ndarray:
    t = np.full(256, O_BAD, dtype=np.uint8)
    axes = range(C_AXIS, C_AXIS + 6)
    for cur in (C_N, C_G, *axes):
        t[C_LF << 4 | cur] = O_OK
    for cur in (C_G, *axes):
        t[C_N << 4 | cur] = O_OK
    for cur in axes:
        t[C_G << 4 | cur] = O_OK
    for prev in axes:
        for cur in axes:
            t[prev << 4 | cur] = O_OK if cur > prev else O_CHECK
        t[prev << 4 | C_F] = O_OK
        t[prev << 4 | C_LF] = O_OK
    t[C_F << 4 | C_LF] = O_OK
    return t


_PAIR = _pair_table()
_PAIR_BYTES = _PAIR.tobytes()
_ORDER = _order_table()
_ORDER_BYTES = _ORDER.tobytes()
#: the codes the C scan works with, in the order it takes them
_CODES = (C_BLANK, C_LF, C_DIGIT, C_DOT, C_N, C_G, C_AXIS, P_DOT_END, P_BLANK_NUM, P_BAD, O_BAD,
          O_CHECK)  # fmt: skip

try:  # the compiled scan, number reader and formatter (solver/gcode/_text.c); numpy's else
    from solver.gcode import _text  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only in an unbuilt source tree
    _text = None


def text_bytes(text: str) -> bytes:
    """One byte per character of `text`: the character for ASCII, 255 (no class) otherwise."""
    if text.isascii():
        return text.encode("ascii")
    cp = np.frombuffer(text.encode("utf-32-le", "surrogatepass"), dtype=np.uint32)
    return np.minimum(cp, 255).astype(np.uint8).tobytes()


class TextScan:
    """The scan of one program text for the machine's `axes` (see the module docstring).

    `starts` (lines + 1,) holds the character offset of each line (its ending included in the
    line) and the text length; `simple` (lines,) the simple lines; `tok_pos` / `tok_code` the
    offsets (int32 for a text under 2 GB, else int64) and classes of the letters (N, G, F,
    machine axes) and line feeds of the text in order, ending with a line feed at offset
    len(text) (a sentinel)."""

    def __init__(self, text: str, axes: tuple[str, ...], compiled: bool = True) -> None:
        """`compiled`: the C scan where it was built (`_text.scan`), else the numpy passes."""
        self.text = text
        self.raw = text_bytes(text)
        buf = np.frombuffer(self.raw, dtype=np.uint8)
        self.buf = buf
        n = len(buf)
        block = 1 << 22  # (no text-sized temporary)
        # The arrays kept are filled in place, counted first: parts collected and concatenated
        # would leave their total (tens of MB at 10^6 lines) as freed but unreturned heap.
        n_nl = sum(int(np.count_nonzero(buf[i:i + block] == 10)) for i in range(0, n, block))
        ends_nl = n > 0 and self.raw[-1] == 10
        lines = n_nl + (0 if n == 0 or ends_nl else 1)
        starts = np.empty(lines + 1, dtype=np.int64)
        starts[0] = 0
        at = 1
        for i in range(0, n, block):
            nl = np.flatnonzero(buf[i:i + block] == 10)
            starts[at:at + len(nl)] = nl + (i + 1)
            at += len(nl)
        starts[-1] = n
        self.starts = starts
        self.lines = lines
        self._cls = _class_table(axes)
        self._cls_bytes = self._cls.tobytes()  # (bytes.translate: faster than np.take)
        is_tok = (self._cls >= C_N) | (self._cls == C_LF)
        # tokens: letters and line feeds, a line feed after a last line without one, the sentinel
        # (counted as what is left when every other byte is deleted)
        others = bytes(np.flatnonzero(~is_tok).astype(np.uint8))
        raw = self.raw
        # two halves from a line start (the compiled scan's state is the same at every line
        # start), scanned side by side below
        half = lines // 2 if lines >= SPLIT_LINES and default_threads() >= 2 else 0
        cut = int(starts[half])

        def tokens(a: int, z: int) -> int:
            return sum(len(raw[i:min(i + block, z)].translate(None, others))
                       for i in range(a, z, block))

        first_tok = tokens(0, cut)
        n_tok = first_tok + tokens(cut, n)
        n_tok += (1 if lines and not ends_nl else 0) + 1
        self.tok_pos = np.empty(n_tok, dtype=np.int32 if n < 2**31 - 1 else np.int64)
        self.tok_code = np.empty(n_tok, dtype=np.uint8)
        simple = np.zeros(lines, dtype=bool)
        at = 0
        la = 0
        if _text is not None and compiled:
            # one pass over the bytes with the GIL released; the numpy passes below are its
            # reference (tests/solver/gcode/test_scan_kernel.py)
            parts = ([(0, half, 0, first_tok), (half, lines, first_tok, n_tok - 1)] if half
                     else [(0, lines, 0, n_tok - 1)])

            def one(part: tuple[int, int, int, int]) -> int:
                l0, l1, t0, t1 = part
                assert _text is not None
                return int(_text.scan(raw, self._cls_bytes, _PAIR_BYTES, _ORDER_BYTES, _CODES,
                                      starts[l0:l1 + 1], simple[l0:l1].view(np.uint8),
                                      self.tok_pos[t0:t1], self.tok_code[t0:t1]))

            counts = thread_map(one, parts)
            if counts != [t1 - t0 for _, _, t0, t1 in parts]:
                raise AssertionError(f"token counts {counts}")  # pragma: no cover
            at = n_tok - 1
            la = lines
        while la < lines:
            a = int(starts[la])
            lz = int(np.searchsorted(starts, a + _CHUNK))
            lz = min(max(lz, la + 1), lines)
            z = int(starts[lz])
            ok, tp, seq = self._chunk(a, z, starts[la:lz] - a, final=z == n and not ends_nl)
            simple[la:lz] = ok
            self.tok_pos[at:at + len(tp)] = tp
            self.tok_code[at:at + len(seq)] = seq
            at += len(tp)
            la = lz
        if at != n_tok - 1:
            raise AssertionError(f"token count {at} != {n_tok - 1}")  # pragma: no cover
        self.tok_pos[-1] = n
        self.tok_code[-1] = C_LF
        self.simple = simple

    @property
    def start_offsets(self) -> memoryview:
        """`starts` as a sequence of Python ints (a view: no list of a million ints)."""
        return self.starts.data

    def contents(self) -> Lines:
        """The line contents (without endings), as split_lines gives them."""
        return Lines(self.text, self.start_offsets)

    def endings(self) -> Lines:
        """The line endings ("\\r\\n", "\\n" or "" for a last line without one)."""
        return Lines(self.text, self.start_offsets, endings=True)

    def token_index(self, offsets: list[int]) -> list[int]:
        """Index of the first token at or after each (sorted) text offset."""
        # (in the tokens' dtype: searchsorted would convert all tokens to the offsets' one)
        return np.searchsorted(self.tok_pos, np.asarray(offsets, dtype=self.tok_pos.dtype)
                               ).tolist()

    def multi_dot_lines(self, i0: int, i1: int) -> np.ndarray:
        """Lines of i0..i1 with a word whose number has two points (`X1.2.3`), absolute."""
        s, e = int(self.starts[i0]), int(self.starts[i1])
        t0, t1 = self.token_index([s, e])
        tp = self.tok_pos[t0:t1] - s
        codes = self.tok_code[t0:t1]
        if not len(tp):
            return np.zeros(0, dtype=np.int64)
        is_lf = codes == C_LF
        row = np.cumsum(is_lf) - is_lf
        dots = np.add.reduceat((self.buf[s:e] == ord(".")).astype(np.int64), tp.astype(np.int64))
        return np.unique(row[~is_lf & (dots > 1)]) + i0

    def _chunk(self, a: int, z: int, ls: np.ndarray,
               final: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Simple-line flags of the lines starting at `ls` (offsets from `a`) in bytes a..z,
        and the chunk's tokens (absolute offsets, classes)."""
        cb = self.buf[a:z]
        m = len(cb)
        # cx: the classes with a line feed before (the previous line's end) and, at the end of a
        # text without a final newline, after; byte j of the chunk is cx[j + 1].
        padded = np.empty(m + 2 + final, dtype=np.uint8)  # one more line feed after cx
        padded[-1] = C_LF
        cx = padded[:-1]
        cx[0] = C_LF
        cx[1:m + 1] = np.frombuffer(self.raw[a:z].translate(self._cls_bytes), dtype=np.uint8)
        if final:
            cx[-1] = C_LF
        pv = np.left_shift(cx[:-1], 4)
        np.bitwise_or(pv, cx[1:], out=pv)
        # pv[j]: pair (cx[j], cx[j + 1]) (bytes.translate: faster than np.take)
        pv = np.frombuffer(pv.tobytes().translate(_PAIR_BYTES), dtype=np.uint8)
        rows: list[np.ndarray] = []  # local lines that fail a check

        def line_of(j: np.ndarray) -> np.ndarray:  # local line of chunk byte j
            return np.searchsorted(ls, j, side="right") - 1

        j = np.flatnonzero(pv == P_BAD)
        if len(j) > len(ls):  # many bad pairs (comments, other words): one pass per line
            bad = np.maximum.reduceat(pv, ls) == P_BAD  # (lines,) local
        else:
            bad = np.zeros(len(ls), dtype=bool)
            rows.append(line_of(j))

        # A point followed by a non-digit needs a digit before it (`5.` yes, `.`, `-.` no).
        j = np.flatnonzero(pv == P_DOT_END)  # cx[j] is the point
        if j.size:
            rows.append(line_of(j[cx[j - 1] != C_DIGIT] - 1))

        tp = np.flatnonzero((cx >= C_N) | (cx == C_LF))  # letters and line feeds, in cx
        seq = cx[tp]
        is_lf = seq == C_LF
        lf_at = np.flatnonzero(is_lf)

        def tline(k: np.ndarray) -> np.ndarray:  # line of tokens k (a line feed: the one it ends)
            return np.searchsorted(lf_at, k) - 1

        def nxt_line(k: np.ndarray) -> np.ndarray:  # line after a line feed, line of a letter
            return np.searchsorted(lf_at, k, side="right") - 1
        # Letter order per line: N? G? axes+ F? (and line feed after an axis or F only).
        ov = np.take(_ORDER, (seq[:-1] << 4) | seq[1:])
        hit = ov != O_OK
        check: np.ndarray | None = None
        if hit.any():
            k = np.flatnonzero(hit) + 1
            codes = ov[k - 1]
            rows.append(tline(k[codes == O_BAD]))
            if (codes == O_CHECK).any():
                check = tline(k[codes == O_CHECK])
        # One number per word: a letter directly followed by its number, or by blanks and
        # then its number (one blank-to-number pair in the word), and none before the first
        # letter of a line.
        letter = ~is_lf
        spaced = letter & (padded[tp + 1] == C_BLANK)
        bn = np.flatnonzero(pv == P_BLANK_NUM) + 1  # cx index of the number's first byte
        if bn.size:
            seg = np.searchsorted(tp, bn, side="right") - 1
            got = np.bincount(seg, minlength=len(tp))
            wrong = np.flatnonzero(got != spaced)
            rows.append(np.where(letter[wrong], tline(wrong), nxt_line(wrong)))
        else:
            rows.append(tline(np.flatnonzero(spaced)))
        # N and G numbers: digits only; G0*[01]: zeros and a final 0 or 1. (A second point in
        # another number is found when the run's numbers are read: see `multi_dot_lines`.)
        for code, check_g in ((C_N, False), (C_G, True)):
            is_c = seq == code
            if is_c.any():
                k = np.flatnonzero(is_c)
                rows.append(tline(k[~_digits_only(cb, cx, tp[k], check_g)]))
        for r in rows:
            bad[r[(r >= 0) & (r < len(ls))]] = True
        if check is not None:
            for r in np.unique(check).tolist():
                if not bad[r]:
                    bad[r] = _repeats_axis(cx, int(ls[r]) + 1)
        keep = tp > 0  # drop the line feed before the chunk (the previous chunk has it)
        return ~bad, tp[keep] + (a - 1), seq[keep]


def _digits_only(cb: np.ndarray, cx: np.ndarray, at: np.ndarray, g01: bool) -> np.ndarray:
    """(len(at),) bool: the letters at cx indices `at` are followed by digits and then neither
    a digit nor a point; with `g01`, digits reading 0*[01]. (Any value on a line that fails
    another check.)"""
    good = np.zeros(len(at), dtype=bool)
    idx = np.arange(len(at))
    last = len(cx) - 1
    pos = np.minimum(at + 1, last)  # cx index of the first digit (the pair table put one there)
    while idx.size:
        d = cb[np.minimum(pos - 1, len(cb) - 1)]
        after = cx[np.minimum(pos + 1, last)]
        more = after == C_DIGIT
        done = ~more & (after != C_DOT)
        if g01:
            done &= (d == ord("0")) | (d == ord("1"))
            more &= d == ord("0")
        good[idx[done]] = True
        idx, pos = idx[more], pos[more] + 1
    return good


def _repeats_axis(cx: np.ndarray, at: int) -> bool:
    """Whether the line from cx index `at` to its line feed has an axis letter twice."""
    seen = 0
    k = at
    while cx[k] != C_LF:
        c = int(cx[k])
        if c >= C_AXIS:
            bit = 1 << (c - C_AXIS)
            if seen & bit:
                return True
            seen |= bit
        k += 1
    return False


class Lines(Sequence[str]):
    """Line contents (`endings=False`) or endings of a text, cut on access: what
    solver.gcode.tokens.split_lines gives, without making a million strings up front."""

    def __init__(self, text: str, starts: Sequence[int], endings: bool = False) -> None:
        self._text = text
        self._starts = starts
        self._endings = endings

    def __len__(self) -> int:
        return len(self._starts) - 1

    @overload
    def __getitem__(self, i: int) -> str: ...

    @overload
    def __getitem__(self, i: slice) -> list[str]: ...

    def __getitem__(self, i: int | slice) -> str | list[str]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        line = self._text[self._starts[i]:self._starts[i + 1]]
        cut = 2 if line.endswith("\r\n") else 1 if line.endswith("\n") else 0
        if self._endings:
            return line[len(line) - cut:]
        return line[:len(line) - cut]
