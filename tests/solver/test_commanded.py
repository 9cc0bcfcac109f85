"""The lines first_commanded_lines walks are exactly those of split_lines, one at a time."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from solver.commanded import _lines, first_commanded_lines
from solver.gcode.tokens import split_lines


@given(st.text(alphabet="\n\rX1 ;", max_size=40))
def test_lines_are_split_lines_contents(text: str) -> None:
    assert list(_lines(text)) == split_lines(text)[0]


def test_crlf_and_a_last_line_without_ending() -> None:
    text = "G21\r\nG0 Z5\r\n\r\nG0 X1 Y2\rB3\nC4"
    assert list(_lines(text)) == ["G21", "G0 Z5", "", "G0 X1 Y2\rB3", "C4"]
    assert first_commanded_lines(text, ("X", "Y", "Z", "B", "C")) == {
        "Z": 2, "X": 4, "Y": 4, "B": 4, "C": 5,
    }  # fmt: skip
