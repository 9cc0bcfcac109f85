"""The whole-text scan finds exactly the simple lines, and the vectorized paths it feeds (reading
and writing runs) give byte for byte what the line-by-line paths give, errors included."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import solver.gcode.interpret as interpret
import solver.gcode.runs as runs
import solver.gcode.scan as scan
from solver.errors import GcodeError
from solver.gcode import Program, ReadOptions, read_program
from solver.gcode.scan import TextScan
from solver.gcode.tokens import split_lines

AX5 = ("X", "Y", "Z", "B", "C")

# The per-line regex the run path used before the scan (any axis letter), the reference here;
# the scan lets numbers with several points through (`X1.2.3`, found when the run is read).
_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)"
_LOOSE_NUM = r"[+-]?\.?\d(?:\.?\d)*\.?"


def _simple_re(num: str) -> re.Pattern[str]:
    return re.compile(
        r"[ \t]*(?:[Nn]\d+[ \t]*)?(?:[Gg]0*[01][ \t]*)?(?:[XYZABCxyzabc][ \t]*" + num
        + r"[ \t]*)+(?:[Ff][ \t]*" + num + r"[ \t]*)?\r?", re.A)


_SIMPLE_RE = _simple_re(_NUM)
_SCAN_RE = _simple_re(_LOOSE_NUM)


def _reference_simple(content: str, ending: str, axes: tuple[str, ...],
                      pattern: re.Pattern[str] = _SCAN_RE) -> bool:
    line = content + ("\r" if ending == "\r\n" else "")
    if pattern.fullmatch(line) is None:
        return False
    letters = [c.upper() for c in content if c.isalpha() and c.upper() in "XYZABC"]
    return all(a in axes for a in letters) and len(letters) == len(set(letters))


_PIECES = ["X", "Y", "Z", "A", "B", "C", "x", "y", "b", "N", "n", "G", "g", "F", "f", "M",
           "(", ")", ";", "#", "[", "]", "O", "/", "%", " ", "\t", "\r", ".", "+", "-", "0", "1",
           "5", "9", "e", "é", "G1 ", "G0", "G01", "G10", "G1.", "N10", "X1 ", "Y-2.5", "Z.5",
           "B5.", "C+1", "F100", "1.2.3", "X 1", "x - 1"]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(st.sampled_from(_PIECES), max_size=8).map("".join), min_size=1,
                max_size=30),
       st.sampled_from(["\n", "\r\n", ""]), st.sampled_from([1, 7, 64, 1 << 18]))
def test_scan_finds_exactly_the_simple_lines(lines: list[str], end: str, chunk: int) -> None:
    text = "\n".join(lines) + end
    contents, endings = split_lines(text)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scan, "_CHUNK", chunk)
        got = TextScan(text, AX5)
    assert got.lines == len(contents)
    want = [_reference_simple(c, e, AX5) for c, e in zip(contents, endings, strict=True)]
    assert got.simple.tolist() == want
    old = [_reference_simple(c, e, AX5, _SIMPLE_RE) for c, e in zip(contents, endings,
                                                                      strict=True)]
    assert all(g or not o for g, o in zip(want, old, strict=True))  # the old lines, and more
    assert got.starts.tolist() == np.cumsum([0] + [len(c) + len(e) for c, e in
                                                   zip(contents, endings, strict=True)]).tolist()
    assert list(got.contents()) == contents and list(got.endings()) == endings
    assert got.contents()[-1:] == contents[-1:] and got.endings()[::2] == endings[::2]
    # tokens (filled in place from a count made first): letters of the classes N, G, F and the
    # axes, line feeds, one after a last line without one, and the sentinel
    cls = scan._class_table(AX5)
    raw = scan.text_bytes(text)
    want_pos = [i for i, c in enumerate(raw) if cls[c] >= scan.C_N or c == 10]
    want_pos += [len(raw)] * ((1 if raw and raw[-1] != 10 else 0) + 1)
    assert got.tok_pos.dtype == np.int32 and got.tok_pos.tolist() == want_pos
    assert got.tok_code.tolist() == [cls[raw[i]] if i < len(raw) else scan.C_LF
                                     for i in want_pos]


@pytest.mark.parametrize("line, simple", [
    ("X1 Y2 Z3 B4 C5", True), ("G1 X-0.5 Y.5 Z5. B+1 c-.25 F100", True), ("x1", True),
    ("X 1", True), ("X\t-1.5", True), ("N10G1X1F2", True), ("G001 X1", True), ("  X1  ", True),
    ("X - 1", False), ("X1.2.3", True), ("X1..2", False), ("X.", False), ("X-.", False),
    ("X+-1", False),
    ("G10 X1", False), ("G1. X1", False), ("G 1 X1", False), ("N 1 X1", False),
    ("N1.5 X1", False), ("F100", False), ("G1", False), ("X1 F1 Y2", False), ("F1 X1", False),
    ("X1 X2", False), ("Y1 X2", True), ("Y1 X2 y3", False), ("A1", False), ("X1 (c)", False),
    ("X#1", False), ("X[1]", False), ("O100 sub", False), ("/X1", False), ("X1 ;c", False),
    ("X1 2", False), ("X1e5", False), ("", False), ("   ", False), ("X1\r\r", False),
])
def test_scan_examples(line: str, simple: bool) -> None:
    text = f"G1 F100\n{line}\nX0\n"
    assert TextScan(text, AX5).simple.tolist() == [False, simple, True]


# ------------------------------------------------------------------ fast path vs line path
_NUMBER_STYLES = [".5", "-.25", "+1", "0.", "+.125", "-0.5", "5.", "-0", "0", "+0.0", "007",
                  "-.0001", "123456.5"]
_OTHER_LINES = [
    "(comment)", "X1 (inline comment) Y2", "; note", "#1 = 5", "G1 X[#1+2]", "G91", "G90",
    "G20", "G21", "G0", "G1 F200", "M3 S1000", "G4 P0.5", "", "  ", "G94", "G93 G1 X1 F2",
    "G94 F300", "G92 X0 Y0", "G92.1", "G17", "N5 G1 X1 A2", "X1 X2", "G1 Y2 X1", "X2000000000",
    "G1 X1 F0", "G81 X1 Y1 Z-1 R1 F100", "G80", "G2 X1 Y1 I1 J0", "o100 sub\nG1 X5\no100 endsub",
    "(tool \u00e9t\u00e9 \u2013 \U0001f600)", "X1 ; \u00fcber", "X1.2.3",
]


def _number(rng: np.random.Generator) -> str:
    kind = int(rng.integers(0, 6))
    v = float(rng.uniform(-999, 999))
    if kind == 0:
        return str(int(v))
    if kind == 1:
        return f"{v:.3f}"
    if kind == 2:
        return f"{v / 10:.4f}"
    if kind == 3:
        return f"{v / 100:.6f}"  # more decimals than the resolution
    return _NUMBER_STYLES[int(rng.integers(0, len(_NUMBER_STYLES)))]


def _simple_line(rng: np.random.Generator) -> str:
    letters = [a for a in "XYZBC" if rng.random() < 0.6] or ["X"]
    if rng.random() < 0.2:
        rng.shuffle(letters)
    words = [(a.lower() if rng.random() < 0.1 else a) + (" " if rng.random() < 0.1 else "")
             + _number(rng) for a in letters]
    sep = str(rng.choice([" ", " ", " ", "", "  ", "\t"]))
    prefix = str(rng.choice(["", "", "", "G1 ", "G0 ", "G01 ", "g1", "N10 ", "n20 G1 ", " "]))
    feed = str(rng.choice(["", "", "", "", " F500", "F250.5", " f100 "]))
    return prefix + sep.join(words) + feed


def _program(seed: int) -> str:
    rng = np.random.default_rng(seed)
    units = str(rng.choice(["G20", "G21"]))
    dist = str(rng.choice(["G90", "G91"]))
    lines = [f"{units} {dist} G1 F500"]
    for _ in range(int(rng.integers(1, 6))):
        if rng.random() < 0.65:
            lines += [_simple_line(rng) for _ in range(int(rng.integers(16, 40)))]
        else:
            lines += [_OTHER_LINES[int(rng.integers(0, len(_OTHER_LINES)))]
                      for _ in range(int(rng.integers(1, 3)))]
            if rng.random() < 0.7:
                lines.append("G80 G1 F300")  # back to a motion mode a run can use
    lines.append("M2")
    eol = str(rng.choice(["\n", "\r\n"]))
    return eol.join(lines) + (eol if rng.random() < 0.8 else "")


def _read_both(text: str, opt: ReadOptions) -> tuple[Program | str, Program | str]:
    def read() -> Program | str:
        try:
            return read_program(text, AX5, opt)
        except GcodeError as e:
            return f"{type(e).__name__}: {e}"

    fast = read()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(interpret, "MIN_RUN", 10**12)
        slow = read()
    return fast, slow


def _write(p: Program, corr: np.ndarray) -> tuple[str, int, int, int] | str:
    try:
        r = p.write(corr, None)
    except GcodeError as e:
        return f"{type(e).__name__}: {e}"
    return r.text, r.changed_lines, r.inserted_words, r.added_lines


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.booleans(), st.sampled_from(["zero", "all", "some"]))
def test_fast_path_equals_line_path(seed: int, passthrough: bool, corr_kind: str) -> None:
    text = _program(seed)
    opt = ReadOptions(passthrough_unsupported=passthrough)
    fast, slow = _read_both(text, opt)
    if isinstance(fast, str) or isinstance(slow, str):
        assert fast == slow
        return
    for name in ("positions", "line", "kind", "feed_mode"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    assert fast.passthrough == slow.passthrough
    assert fast.directives == slow.directives
    rng = np.random.default_rng(seed)
    corr = rng.uniform(-0.05, 0.05, size=fast.positions.shape)
    if corr_kind == "zero":
        corr[:] = 0.0
    elif corr_kind == "some":
        corr[:, rng.integers(0, 5, size=2)] = 0.0
        corr[rng.random(len(corr)) < 0.5] = 0.0
    assert _write(fast, corr) == _write(slow, corr)
    if corr_kind == "zero":
        assert _write(fast, corr)[0] == text


def _text_of(program: list[str]) -> str:
    return "\n".join(program) + "\n"


def _same(text: str, axes: tuple[str, ...] = AX5, seed: int = 0) -> Program:
    fast, slow = _read_both(text, ReadOptions())
    assert not isinstance(fast, str) and not isinstance(slow, str), (fast, slow)
    np.testing.assert_array_equal(fast.positions, slow.positions)
    corr = np.random.default_rng(seed).uniform(-0.05, 0.05, size=fast.positions.shape)
    assert _write(fast, corr) == _write(slow, corr)
    return fast


def _run(n: int, fmt: str = "X{0:.3f} Y{1:.3f} Z{2:.3f} B{3:.3f} C{4:.3f}") -> list[str]:
    v = np.random.default_rng(n).uniform(-50, 50, size=(n, 5))
    return [fmt.format(*row) for row in v]


def test_run_with_huge_value_is_cut_there() -> None:
    body = _run(40)
    body[25] = "X2000000000 Y1"  # goes line by line, as the line path reads it
    prog = _same(_text_of(["G21 G90 G1 F500", *body, "M2"]))
    assert prog.positions[prog.line == 27][0, 0] == 2e9  # the header's G1 is a point too


@pytest.mark.parametrize("bad", ["X1.2.3 Y1", "Y1 X1.2.3", "X.5.5", "C1.2.", "N1.5 X1", "G1. X1"])
def test_run_with_two_point_number_fails_as_line_path(bad: str) -> None:
    for at in (0, 20, 39):
        body = _run(40)
        body[at] = bad
        fast, slow = _read_both(_text_of(["G21 G90 G1 F500", *body, "M2"]), ReadOptions())
        if isinstance(fast, str) or isinstance(slow, str):
            assert fast == slow  # `X1.2.3`: the line path's error
            continue
        np.testing.assert_array_equal(fast.positions, slow.positions)
        corr = np.full(fast.positions.shape, 0.01)
        assert _write(fast, corr) == _write(slow, corr)


def test_run_with_g1_without_feed_fails_as_line_path() -> None:
    body = _run(40, "G0 X{0:.3f} Y{1:.3f}")
    body[30] = "G1 X1 Y2"
    fast, slow = _read_both(_text_of(["G21 G90", *body, "M2"]), ReadOptions())
    assert isinstance(fast, str) and fast == slow and "zero feed" in fast


def test_runs_with_every_style() -> None:
    styles = ["x{0:.4f} y{1:.4f}", "X {0:.3f}  Y {1:.3f}\tZ{2:.2f}", "X{0:+.3f}Y{1:+.3f}",
              "N{5} G01 X{0:.1f} Y{1:.0f}.", "  G1 Z{2:.4f} B{3:.4f} C{4:.4f} F100  "]
    for k, fmt in enumerate(styles):
        v = np.random.default_rng(k).uniform(-2, 2, size=(30, 5)).round(3)
        body = [fmt.format(*row, 10 * (i + 1)) for i, row in enumerate(v)]
        body += [re.sub(r"(?<=[A-Za-z ])(-?)0\.(?=\d)", r"\1.", line) for line in body]  # X-.5
        for dist in ("G90", "G91"):
            for units in ("G20", "G21"):
                _same(_text_of([f"{units} {dist} G1 F500", *body, "M2"]), seed=k)
                _same("\r\n".join([f"{units} {dist} G1 F500", *body]), seed=k)


def test_writer_keeps_more_decimals_by_line_path() -> None:
    body = _run(30, "X{0:.6f} Y{1:.3f}")  # more decimals than 0.0001: the line path writes
    _same(_text_of(["G21 G90 G1 F500", *body, "M2"]))


def test_fast_format_matches_format_number() -> None:
    from solver.gcode.numbers import format_number

    rng = np.random.default_rng(3)
    units = np.concatenate([rng.integers(-10**14, 10**14, 2000), np.arange(-200000, 200000, 7),
                            [0, 1, -1, 9999, 10000, -10000, 10**14 - 1]])
    for res in (4, 5):
        for like in ("1.0", "+1.0", ".5", "-.5", "+.5"):
            e = len(units)
            plus = np.full(e, like.startswith("+"))
            lead = np.full(e, like.lstrip("+-").startswith("."))
            mat, start = runs._format(units, np.full(e, res), [res], plus, lead,
                                      np.zeros(e, np.uint8), np.zeros(e, bool))
            got = [bytes(mat[i, start[i]:]).decode() for i in range(e)]
            want = [format_number(float(u) * 10.0 ** -res, res, like) for u in units.tolist()]
            assert got == want


def test_write_after_release_scan_is_the_same() -> None:
    """Program.release_scan frees the scan while the points are compensated; the write makes it
    again and gives the same text (runs, line path, G91, inch, G92, no final newline)."""
    rng = np.random.default_rng(5)
    v = rng.uniform(-2, 2, size=(40, 5)).round(3)
    body = [f"G1 X{a:.3f} Y{b:.3f} Z{c:.3f} B{d:.3f} C{e:.3f}" for a, b, c, d, e in v]
    for head in (["G21 G90 G1 F500"], ["G20 G91 G1 F500"], ["G21 G90 G92 X1 G1 F500"]):
        text = "\n".join([*head, *body[:20], "(a comment) G1 X1", *body[20:]])
        prog = read_program(text, AX5)
        corr = rng.uniform(-1e-3, 1e-3, size=prog.positions.shape)
        want = prog.write(corr, "(provenance)")
        prog.release_scan()
        assert prog._data.scan is None
        for _ in range(2):  # the scan is made for each write and freed after it
            got = prog.write(corr, "(provenance)")
            assert got.text == want.text and got.inserted_words == want.inserted_words
            assert prog._data.scan is None
