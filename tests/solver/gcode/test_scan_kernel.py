"""The compiled line scan (solver/gcode/_text.c `scan`) against the numpy passes of TextScan it
replaces: the same simple lines and the same tokens, on the corpus, the bench programs and
random text."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.generate import program_text
from solver.gcode import scan
from solver.gcode.scan import TextScan
from tests.solver.gcode.corpus import corpus_files, read_text, rel

AXIS_SETS = [("X", "Y", "Z", "B", "C"), ("X", "Y", "Z", "A", "C"), ("X", "Y", "Z"),
             ("X", "Y", "Z", "A", "B", "C")]  # fmt: skip


def _same_scan(text: str, axes: tuple[str, ...]) -> None:
    c = TextScan(text, axes, compiled=True)
    p = TextScan(text, axes, compiled=False)
    bad = np.flatnonzero(c.simple != p.simple)
    assert not bad.size, [c.contents()[int(i)] for i in bad[:5]]
    assert c.tok_pos.dtype == p.tok_pos.dtype
    assert np.array_equal(c.tok_pos, p.tok_pos)
    assert np.array_equal(c.tok_code, p.tok_code)


def test_the_compiled_scan_is_built() -> None:
    assert scan._text is not None


@pytest.mark.parametrize("axes", AXIS_SETS)
def test_corpus_programs_scan_the_same(axes: tuple[str, ...]) -> None:
    files = corpus_files()
    assert len(files) > 100  # the shared corpus is there
    for path in files:
        try:
            _same_scan(read_text(path), axes)
        except AssertionError as exc:
            raise AssertionError(f"{rel(path)} {axes}: {exc}") from None


@pytest.mark.parametrize("drilling", ["g81", "g1"])
def test_bench_programs_scan_the_same(drilling: str) -> None:
    text = program_text(20_000, drilling)
    _same_scan(text, AXIS_SETS[0])
    _same_scan(text.replace("\n", "\r\n").rstrip("\n"), AXIS_SETS[0])  # CRLF, no last ending


# lines made of the pieces the scan tells apart: letters of every class (any case), numbers
# with signs, points and blanks, comments, CR, tabs, bytes of no class
pieces = st.sampled_from([
    "N", "G", "F", "X", "Y", "Z", "A", "B", "C", "n", "g", "x", "b", "c", "M", "S", "T",
    "0", "1", "2", "00", "01", "10", "5", "12.5", "-3", "+.25", ".", "-.", "5.", "1.2.3", "--1",
    " ", "  ", "\t", "\r", "(", ")", ";", "%", "é", "\x00",
])
lines = st.lists(pieces, max_size=12).map("".join)


@settings(max_examples=600, deadline=None)
@given(st.lists(lines, max_size=8), st.sampled_from(["\n", "\r\n"]), st.booleans(),
       st.sampled_from(AXIS_SETS))  # fmt: skip
def test_random_text_scans_the_same(
    body: list[str], eol: str, last_eol: bool, axes: tuple[str, ...]
) -> None:
    text = eol.join(body) + (eol if last_eol and body else "")
    _same_scan(text, axes)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["", "N10 ", "n7", "G1 ", "g01", "G00001 ", "G2 "]),
                          st.lists(st.tuples(st.sampled_from("XYZABCxyzabc"),
                                             st.sampled_from(["", " ", "\t"]),
                                             st.sampled_from(["1", "-2.5", ".5", "+3.", "7.25"])),
                                   min_size=1, max_size=4),
                          st.sampled_from(["", " F800", "F 1.5", " f100."])),
                max_size=10))  # fmt: skip
def test_cam_like_lines_scan_the_same(rows: list) -> None:
    # mostly simple lines (the bulk of CAM output), with repeated and reordered axes
    text = "".join(
        head + "".join(f"{a}{sep}{num} " for a, sep, num in words) + feed + "\n"
        for head, words, feed in rows
    )
    for axes in AXIS_SETS:
        _same_scan(text, axes)


def test_every_word_shape_scans_the_same() -> None:
    # each line alone and all together: a letter, blanks, a number of every shape the pair
    # rules tell apart (a point with or without digits around it, signs), what follows
    import itertools

    shapes = [".", "-.", "+.", "5.", ".5", "-5.", "5", "+5", "-", "1.2.3", "5..", "..5", "00",
              "01", "1", "0.1"]  # fmt: skip
    lines = [f"{head}{letter}{sep}{num}{tail}"
             for head, letter, sep, num, tail in itertools.product(
                 ["", " ", "N1 ", "G1 "], ["X", "F", "N", "G", "y"], ["", " ", "\t "], shapes,
                 ["", " ", " Y1", "Y2", "\r", " F1", ";"])]  # fmt: skip
    for line in lines:
        for text in (line + "\n", line):
            _same_scan(text, AXIS_SETS[0])
    _same_scan("\n".join(lines) + "\n", AXIS_SETS[0])


@settings(max_examples=300, deadline=None)
@given(st.lists(lines, min_size=1, max_size=12), st.sampled_from(["\n", "\r\n"]), st.booleans(),
       st.sampled_from(AXIS_SETS), st.integers(1, 13))  # fmt: skip
def test_a_text_scanned_in_two_halves_scans_as_one(
    body: list[str], eol: str, last_eol: bool, axes: tuple[str, ...], split: int
) -> None:
    """The compiled scan of a long text runs in two halves from a line start, side by side: the
    same simple lines, tokens and offsets as one pass and as the numpy passes (a last line
    without an ending, CRLF, any split point)."""
    text = eol.join(body) + (eol if last_eol else "")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scan, "SPLIT_LINES", split)
        halves = TextScan(text, axes, compiled=True)
    one = TextScan(text, axes, compiled=True)
    numpy_scan = TextScan(text, axes, compiled=False)
    for other in (one, numpy_scan):
        assert np.array_equal(halves.simple, other.simple)
        assert np.array_equal(halves.tok_pos, other.tok_pos)
        assert np.array_equal(halves.tok_code, other.tok_code)
        assert np.array_equal(halves.starts, other.starts)


def test_the_bench_program_scans_the_same_in_halves(monkeypatch: pytest.MonkeyPatch) -> None:
    text = program_text(20_000)
    one = TextScan(text, AXIS_SETS[0])
    monkeypatch.setattr(scan, "SPLIT_LINES", 1000)
    halves = TextScan(text, AXIS_SETS[0])
    assert np.array_equal(one.simple, halves.simple) and one.simple.sum() > 10_000
    assert np.array_equal(one.tok_pos, halves.tok_pos)
    assert np.array_equal(one.tok_code, halves.tok_code)
