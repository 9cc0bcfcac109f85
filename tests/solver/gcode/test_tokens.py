"""Tokenizer: spans, every lexical form of the corpus, errors with line and column, fuzzing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.errors import GcodeError, UnsupportedGcodeError, VecompError
from solver.gcode import ReadOptions, read_program
from solver.gcode.tokens import split_lines, tokenize_line


def _words(text: str) -> list[tuple[str, str, str]]:
    tl = tokenize_line(text, 1)
    return [(w.letter, w.number, text[w.num_start:w.end]) for w in tl.words]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("G1 X  16.339 Y-2", [("G", "1"), ("X", "16.339"), ("Y", "-2")]),
        ("x.5 y0. z+1", [("X", ".5"), ("Y", "0."), ("Z", "+1")]),
        ("N10.5 G0X1Y2", [("N", "10.5"), ("G", "0"), ("X", "1"), ("Y", "2")]),
        ("\tG1\tX1 (comment X9) Y2 ; Z3", [("G", "1"), ("X", "1"), ("Y", "2")]),
        ("x - 1.5", [("X", "- 1.5")]),
        ("(Ärger über ümlaute) G0 X1", [("G", "0"), ("X", "1")]),
    ],
)
def test_words_and_number_spans(text: str, expected: list[tuple[str, str]]) -> None:
    got = _words(text)
    assert [(a, b) for a, b, _ in got] == expected
    assert all(number == span for _, number, span in got)  # the span is exactly the number


def test_markers() -> None:
    assert tokenize_line("/G1 X1", 1).block_delete
    assert tokenize_line("  %", 1).percent
    assert tokenize_line("o100 sub", 1).oword
    assert tokenize_line("N5 O<name> call", 1).oword
    assert tokenize_line("G1 X[#1+2]", 1).expression_col == 3  # 0-based, at the word
    assert tokenize_line("G1 Z#<depth>", 1).expression_col == 3
    assert tokenize_line("G0 X EXISTS[#1]", 1).expression_col == 3


@pytest.mark.parametrize(
    ("text", "column", "error"),
    [
        ("G1 X1 (open", 7, GcodeError),
        ("G1 X", 4, GcodeError),
        ("G1 X1 $", 7, GcodeError),
        ("G0 @1.5 ^0", 4, UnsupportedGcodeError),
        ("G1 X\u0661\u0662 F1", 4, GcodeError),  # only ASCII digits are numbers
    ],
)
def test_errors_name_line_and_column(text: str, column: int, error: type[GcodeError]) -> None:
    with pytest.raises(error) as info:
        tokenize_line(text, 7)
    assert info.value.line == 7 and info.value.column == column


@given(st.text(alphabet=st.sampled_from("ab\r\n xé"), max_size=40))
def test_split_lines_round_trip(text: str) -> None:
    contents, endings = split_lines(text)
    assert "".join(c + e for c, e in zip(contents, endings, strict=True)) == text
    assert all("\n" not in c for c in contents)


_ALPHABET = st.sampled_from(list("GXYZABCIJKRFNMPLOUVW0123456789.+- \t()[]#<>;%/\r\n@^=é$\u0661²"))
_LINES = st.lists(
    st.one_of(
        st.text(alphabet=_ALPHABET, max_size=30),
        st.sampled_from(["G1 X1 F100", "G91", "G2 X1 Y1 I.5 J.5", "G81 R1 Z-1 X2", "G20",
                         "G0 Z5", "G3 X0 Y0 R2", "G92 X0", "(VECOMP PROCESS=drilling)", "M2"]),
    ),
    max_size=40,  # long enough for the vectorized runs (solver.gcode.runs.MIN_RUN lines)
)


@settings(max_examples=600, deadline=None)
@given(_LINES, st.sampled_from(["\n", "\r\n"]), st.booleans())
def test_fuzz_never_crashes_and_round_trips(lines: list[str], eol: str, passthrough: bool) -> None:
    text = eol.join(lines)
    try:
        prog = read_program(text, ("X", "Y", "Z", "A", "B", "C"),
                            ReadOptions(passthrough_unsupported=passthrough))
    except VecompError as e:
        assert isinstance(e, GcodeError)
        assert e.line is None or 1 <= e.line <= max(1, len(text.split("\n")))
        return
    assert prog.positions.shape == (len(prog.line), 6)
    assert np.isfinite(prog.positions).all()
    assert prog.write(np.zeros_like(prog.positions), None).text == text
    corr = np.random.default_rng(len(text)).uniform(-0.1, 0.1, size=prog.positions.shape)
    try:
        out = prog.write(corr, None).text
    except GcodeError:
        return  # e.g. a canned cycle that cannot take the correction: refused, not crashed
    again = read_program(out, ("X", "Y", "Z", "A", "B", "C"),
                         ReadOptions(passthrough_unsupported=passthrough, arcs="keep"))
    if not prog.passthrough:
        assert again.positions.shape[0] >= prog.positions.shape[0]
