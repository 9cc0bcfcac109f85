"""The compiled formatter of the writer (solver/gcode/_text.c) against format_number and the
numpy formatter it replaces."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.gcode import runs
from solver.gcode.numbers import format_number
from solver.gcode.scan import NUMBERS_ONLY

_splice = runs._text


def test_compiled_formatter_is_built() -> None:
    assert _splice is not None


entries = st.lists(
    st.tuples(
        st.integers(-(10**15) + 1, 10**15 - 1) | st.integers(-30000, 30000),
        st.sampled_from([4, 5]),
        st.booleans(),  # plus
        st.booleans(),  # lead
        st.sampled_from([0, ord("X"), ord("b")]),  # inserted word letter
        st.booleans(),  # blank before it
        st.integers(0, 6),  # replaced length
    ),
    max_size=12,
)


@settings(max_examples=300, deadline=None)
@given(entries, st.binary(min_size=0, max_size=80))
def test_splice_matches_format_number_and_numpy(items: list, filler: bytes) -> None:
    assert _splice is not None
    region = bytearray()
    p, q, units, res, plus, lead, letter, blank = [], [], [], [], [], [], [], []
    want = bytearray()
    for u, rv, pl, ld, let, bl, length in items:
        region += filler[:7]
        want += filler[:7]
        p.append(len(region))
        region += b"#" * length
        q.append(len(region))
        like = ("+" if pl else "") + (".5" if ld else "0.5")
        text = format_number(u / 10**rv if abs(u) < 10**14 else 0.0, rv, like)
        if abs(u) >= 10**14:  # 15+ digits do not round-trip a float: integers instead
            sign = "-" if u < 0 else ("+" if pl else "")
            ip, fp = divmod(abs(u), 10**rv)
            text = sign + str(ip) + "." + str(fp).zfill(rv)
        prefix = ((" " if bl else "") + chr(let)) if let else ""
        want += (prefix + text).encode()
        units.append(u)
        res.append(rv)
        plus.append(pl)
        lead.append(ld)
        letter.append(let)
        blank.append(bl and bool(let))
    region += filler
    want += filler
    P, Q = np.array(p, dtype=np.int64), np.array(q, dtype=np.int64)
    U, R = np.array(units, dtype=np.int64), np.array(res, dtype=np.int64)
    PL, LD, BL = (np.array(v, dtype=bool) for v in (plus, lead, blank))
    LT = np.array(letter, dtype=np.uint8)
    buf = np.frombuffer(bytes(region), dtype=np.uint8)
    flags = (PL | (LD << 1) | (BL << 2)).astype(np.uint8)
    got = _splice.splice(buf, P, Q, U, R, flags, LT)
    assert got == bytes(want)
    if len(units) and np.abs(U).max() < 10**12:  # numpy's formatter holds 12 integer digits
        mat, start = runs._format(U, R, np.unique(R).tolist(), PL, LD, LT, BL)
        assert runs._splice_numpy(buf, P, Q, mat, start) == got


def test_bad_splices_are_refused() -> None:
    assert _splice is not None
    buf = np.frombuffer(b"X1.0 Y2.0", dtype=np.uint8)
    one = np.ones(1, dtype=np.int64)
    z8 = np.zeros(1, dtype=np.uint8)
    with pytest.raises(ValueError, match="sorted"):
        _splice.splice(buf, np.array([5]), np.array([20]), one, 4 * one, z8, z8)
    with pytest.raises(ValueError, match="range"):
        _splice.splice(buf, one, one, one, 0 * one, z8, z8)
    with pytest.raises(TypeError, match="length of p"):
        _splice.splice(buf, one, np.ones(2, dtype=np.int64), one, 4 * one, z8, z8)
    with pytest.raises(TypeError, match="int64"):
        _splice.splice(buf, one.astype(np.int32), one, one, 4 * one, z8, z8)


plain = st.builds(
    lambda sign, ip, fp, dot: sign + ip + ("." + fp if dot else ""),
    st.sampled_from(["", "-", "+"]),
    st.text("0123456789", max_size=10),
    st.text("0123456789", max_size=9),
    st.booleans(),
).filter(lambda t: any(ch.isdigit() for ch in t))


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["X", "Y", " Z", "\tF", "\nG", "B"]), plain),
                max_size=20))  # fmt: skip
def test_parse_numbers_equals_fromstring(words: list[tuple[str, str]]) -> None:
    assert _splice is not None
    raw = "".join(a + b for a, b in words).encode()
    out = np.empty(len(words))
    count = _splice.parse_numbers(raw, out)
    digits = max((sum(ch.isdigit() for ch in b) for _, b in words), default=0)
    # 15 digits always take the exact path, more may (leading zeros) or go to numpy (-2)
    assert count == len(words) or (digits > 15 and count == -2)
    ref = np.fromstring(raw.translate(NUMBERS_ONLY) + b" 0", sep=" ")[:-1]
    if count >= 0:  # bit for bit, the sign of zero included
        np.testing.assert_array_equal(out.view(np.int64), ref.view(np.int64))
    got = runs._numbers(raw, 0, len(raw), len(words))  # the reader's call, numpy for -2
    assert got is not None
    np.testing.assert_array_equal(got.view(np.int64), ref.view(np.int64))


def test_parse_numbers_refuses_what_is_not_a_plain_number() -> None:
    assert _splice is not None
    out = np.empty(4)
    for bad in (b"X1.2.3", b"X-", b"X.", b"X+-5", b"X5-", b"X1 Y."):
        assert _splice.parse_numbers(bad, out) == -1, bad
    assert _splice.parse_numbers(b"X12345678901234567", out) == -2  # beyond 2^53: numpy reads it
    assert _splice.parse_numbers(b"X1." + b"0" * 23, out) == -2  # 23 decimals
    assert _splice.parse_numbers(b"X1 Y2 Z3", np.empty(2)) == -3  # more than out holds
    assert _splice.parse_numbers(b"", out) == 0
    long = b"X" + b"9" * 15 + b"." + b"9"  # 16 digits: above 2^53 / 10 before the last one
    assert _splice.parse_numbers(long, out) == -2
    assert _splice.parse_numbers(b"X900719925474098.9", out) == 1  # the largest exact one
    assert out[0] == float("900719925474098.9")
    with pytest.raises(TypeError):
        _splice.parse_numbers(b"X1", np.empty(2, dtype=np.float32))


def _simple_line(rng: np.random.Generator) -> str:
    words = []
    if rng.random() < 0.2:
        words.append(str(rng.choice(["N10", "n7", "N 12"])))
    if rng.random() < 0.3:
        words.append(str(rng.choice(["G1", "g0", "G01"])))
    for a in rng.permutation(list("XYZBC"))[: int(rng.integers(1, 6))]:
        a = a.lower() if rng.random() < 0.1 else a
        gap = str(rng.choice(["", "", " ", "\t"]))
        words.append(f"{a}{gap}{rng.uniform(-500, 500):.{int(rng.integers(0, 7))}f}")
    if rng.random() < 0.2:
        words.append(str(rng.choice(["F800", "f1.5"])))
    sep = str(rng.choice([" ", "", "  ", "\t"]))
    tail = str(rng.choice(["", "", " ", "\t ", "\r"]))
    return str(rng.choice(["", "", " "])) + sep.join(words) + tail


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 40))
def test_compiled_axis_words_match_numpy(seed: int, lines: int) -> None:
    """`_text.axis_words` gives `runs._axis_words_numpy`'s arrays on the tokens of any range
    of whole lines (blanks around numbers, CR, lower-case letters, N / G / F words)."""
    from solver.gcode.scan import TextScan

    rng = np.random.default_rng(seed)
    text = "\n".join(_simple_line(rng) for _ in range(lines))
    if rng.random() < 0.5:
        text += "\n"
    axes = ("X", "Y", "Z", "B", "C")
    scan = TextScan(text, axes)
    col_of = runs.axis_columns(axes)
    i0 = int(rng.integers(0, lines))
    i1 = int(rng.integers(i0 + 1, lines + 1))
    t0, t1 = (int(t) for t in scan.token_index([int(scan.starts[i0]), int(scan.starts[i1])]))
    r0 = int(rng.integers(0, 5))
    got = runs._axis_words(scan, t0, t1, r0, col_of)
    want = runs._axis_words_numpy(scan, t0, t1, r0, col_of)
    for name in ("lp", "ns", "ne", "row", "col", "lower"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    assert len(want.lp) > 0


def _parse_both(monkeypatch: pytest.MonkeyPatch, text: str, i0: int, i1: int,
                motion: int = 10, feed: float = 500.0) -> tuple[object, object]:
    from solver.gcode.scan import TextScan

    axes = ("X", "Y", "Z", "B", "C")
    scan = TextScan(text, axes)
    got = runs.parse_run(scan, i0, i1, axes, motion, feed)
    monkeypatch.setattr(runs, "COMPILED_RUNS", False)
    want = runs.parse_run(scan, i0, i1, axes, motion, feed)
    monkeypatch.setattr(runs, "COMPILED_RUNS", True)
    return got, want


def _assert_same_run(got: object, want: object) -> None:
    if isinstance(want, np.ndarray):
        assert isinstance(got, np.ndarray) and np.array_equal(got, want)
        return
    assert isinstance(got, tuple) and isinstance(want, tuple)
    gi, wi = got[0], want[0]
    assert np.array_equal(gi.present, wi.present)
    assert np.array_equal(gi.values, wi.values)
    assert np.array_equal(gi.values.view(np.int64), wi.values.view(np.int64))  # -0.0 too
    assert (gi.t0, gi.t1) == (wi.t0, wi.t1)
    for g, w in zip(got[1:], want[1:], strict=True):
        assert g.dtype == w.dtype and np.array_equal(g, w)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 40))
def test_compiled_run_words_match_numpy(seed: int, lines: int) -> None:
    """`_text.run_words` (parse_run's compiled pass) gives the numpy path's words, motion
    codes, feeds and feed marks on any range of whole simple lines."""
    rng = np.random.default_rng(seed)
    body = [_simple_line(rng) for _ in range(lines)]
    text = "\n".join(body) + ("\n" if rng.random() < 0.5 else "")
    i0 = int(rng.integers(0, lines))
    i1 = int(rng.integers(i0 + 1, lines + 1))
    calls: list[int] = []
    real = runs._text.run_words  # type: ignore[union-attr]

    def spy(*args: object) -> int:
        calls.append(int(real(*args)))
        return calls[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runs._text, "run_words", spy)
        got, want = _parse_both(mp, text, i0, i1, int(rng.choice([0, 10])),
                                float(rng.choice([0.0, 800.0])))
    assert not isinstance(want, np.ndarray)
    _assert_same_run(got, want)
    assert calls == [0]  # the compiled pass decided it


@pytest.mark.parametrize("bad", [
    "X1.2.3 Y2", "X1e9 Y2", "X-1000000000 Y2", "N1000000000 X1", "X" + "9" * 17 + " Y1",
    "X1 Y", "X1-2 Y3", "X.5. Y1",
])
def test_compiled_run_words_leave_irregular_runs_to_numpy(bad: str,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A run with a value too large or a number that is not plain gets exactly the numpy
    path's answer (the lines to go line by line, or the words numpy reads), and the compiled
    pass does not decide it."""
    text = "\n".join(["X1 Y2 Z3", "G1 X2 F100", bad, "X4 Y5", "x5 y6 c7"]) + "\n"
    calls: list[int] = []
    real = runs._text.run_words  # type: ignore[union-attr]

    def spy(*args: object) -> int:
        status = int(real(*args))
        calls.append(status)
        return status

    monkeypatch.setattr(runs._text, "run_words", spy)
    got, want = _parse_both(monkeypatch, text, 0, 5)
    _assert_same_run(got, want)
    assert calls == [-1]  # declined, numpy decided


def test_compiled_run_words_on_a_corpus_like_program(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every run of the bench generator's program reads the same both ways (points included)."""
    from bench.generate import program_text
    from solver.gcode import read_program

    text = program_text(6000)
    axes = ("X", "Y", "Z", "B", "C")
    calls: list[int] = []
    real = runs._text.run_words  # type: ignore[union-attr]

    def spy(*args: object) -> int:
        calls.append(int(real(*args)))
        return calls[-1]

    monkeypatch.setattr(runs._text, "run_words", spy)
    fast = read_program(text, axes)
    assert len(calls) >= 5 and set(calls) == {0}
    monkeypatch.setattr(runs, "COMPILED_RUNS", False)
    slow = read_program(text, axes)
    assert np.array_equal(fast._data.positions, slow._data.positions)
    runs_fast = [b.run for b in fast._data.blocks if b.run is not None]
    runs_slow = [b.run for b in slow._data.blocks if b.run is not None]
    assert len(runs_fast) == len(runs_slow) >= 5
    for a, b in zip(runs_fast, runs_slow, strict=True):
        assert np.array_equal(a.present, b.present) and (a.t0, a.t1) == (b.t0, b.t1)
        assert (a.values is None) == (b.values is None)
        if a.values is not None:
            assert np.array_equal(a.values, b.values)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 50), st.booleans())
def test_compiled_run_positions_match_numpy(seed: int, k: int, incremental: bool) -> None:
    """`_text.run_positions` gives the numpy path's positions bit for bit (G90 with scale and
    offset, G91 summed step after step, absent words, signed zeros)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 7))
    present = rng.random((k, n)) < 0.6
    values = np.where(present, np.round(rng.uniform(-500, 500, (k, n)), int(rng.integers(0, 6))),
                      0.0)
    values[rng.random((k, n)) < 0.05] = -0.0
    info = runs.RunInfo(present, values, 0, 0)
    start = rng.uniform(-100, 100, n) * (rng.random(n) < 0.8)
    scale = rng.choice([1.0, 25.4, 1 / 3], n)
    offset = rng.uniform(-10, 10, n) * (rng.random(n) < 0.5)
    got = runs.run_positions(info, start, scale, offset, incremental)
    want = runs._run_positions_numpy(info, start, scale, offset, incremental)
    assert np.array_equal(got.view(np.int64), want.view(np.int64))


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 40))
def test_compiled_chunk_text_matches_numpy(seed: int, lines: int) -> None:
    """`_text.chunk_text` writes a chunk's edits as `_chunk_text`'s numpy code does: replaced
    numbers in any style ('+', '.5', '-.5', blanks before the number), inserted words after a
    line's last axis word (a blank or not, lower case or not), signs, resolutions 1..6."""
    from solver.gcode.scan import TextScan

    rng = np.random.default_rng(seed)
    styles = ["+1.5", ".25", "-.75", "-0.5", "12", "+.5", "-3.", "+0.125"]

    def line() -> str:
        if rng.random() < 0.5:
            return _simple_line(rng)
        # every word in one of the rarer number styles
        words = [f"{a}{rng.choice(['', ' '])}{rng.choice(styles)}"
                 for a in rng.permutation(list("XYZBC"))[: int(rng.integers(1, 6))]]
        return str(rng.choice(["", " ", "\t"])) + str(rng.choice([" ", ""])).join(words)

    body = [line() for _ in range(lines)]
    text = "\n".join(body) + "\n"
    axes = ("X", "Y", "Z", "B", "C")
    scan = TextScan(text, axes)
    simple = np.flatnonzero(scan.simple[:lines])
    if simple.size == 0:
        return
    # a range of consecutive simple lines (what a run is)
    i0 = int(rng.choice(simple))
    i1 = i0
    while i1 < lines and scan.simple[i1]:
        i1 += 1
    col_of = runs.axis_columns(axes)
    t0, t1 = (int(t) for t in scan.token_index([int(scan.starts[i0]), int(scan.starts[i1])]))
    wd = runs._axis_words(scan, t0, t1, 0, col_of)
    rows, n = i1 - i0, len(axes)
    present = np.zeros((rows, n), dtype=bool)
    present[wd.row, wd.col] = True
    changed = present & (rng.random((rows, n)) < 0.5)
    inserted = ~present & (rng.random((rows, n)) < 0.3)
    res = rng.integers(1, 7, n)
    units = rng.integers(-10**9, 10**9, (rows, n)) * (rng.random((rows, n)) < 0.9)
    letters = np.array([ord(a) for a in axes], dtype=np.uint8)
    a, z = int(scan.starts[i0]), int(scan.starts[i1])
    got = runs._chunk_text(scan, i0, 0, a, z, wd, changed, inserted, units, res, letters)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runs, "COMPILED_CHUNKS", False)
        want = runs._chunk_text(scan, i0, 0, a, z, wd, changed, inserted, units, res, letters)
        if changed.any() or inserted.any():
            mp.setattr(runs, "_text", None)  # the numpy formatter as well
            assert runs._chunk_text(scan, i0, 0, a, z, wd, changed, inserted, units, res,
                                    letters) == want
    assert got == want


@settings(max_examples=500, deadline=None)
@given(st.lists(st.sampled_from(["v", "V", "e", "E", "c", "C", "o", "O", "m", "M", "p", "P",
                                 "-", "n", "N", "s", "S", "a", "A", "t", "T", "d", "D", "_", " ",
                                 "(", "x", "\xe9", "\n", "vecomp-", "COMPENSATED", "Vecomp-Comp",
                                 "ensAted", "ensated", "tA"]),
                max_size=30),
       st.sampled_from([b"vecomp-compensated", b"v", b"-c", b"ta", b"ab", b""]))  # fmt: skip
def test_contains_ci_is_in_lowered(pieces: list[str], pattern: bytes) -> None:
    """`_text.contains_ci(raw, pattern)` says what `pattern in raw.lower()` says (any mix of
    ASCII cases, a pattern at the very end, overlapping candidates, bytes of no case)."""
    raw = "".join(pieces).encode("latin-1")
    assert _splice.contains_ci(raw, pattern) == (pattern in raw.lower())


def test_the_provenance_search_finds_any_case(monkeypatch: pytest.MonkeyPatch) -> None:
    from solver.gcode import comments

    lines = ["G1 X1", "(Vecomp-Compensated version=1)", "G1 X2"]
    for text, want in (("\n".join(lines), 2), ("G1 X1\n(VECOMP-COMPENSATED)", 2),
                       ("G1 X1\n(vecomp compensated)\n", None), ("G1 X1\n", None)):
        assert comments.find_provenance(text) == want
        with monkeypatch.context() as mp:
            mp.setattr(comments, "_text", None)  # the bytes.lower() path
            assert comments.find_provenance(text) == want
