"""The vectorized path for runs of simple lines gives exactly what the line-by-line path gives."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import solver.gcode.interpret as interpret
from solver.errors import GcodeError
from solver.gcode import Program, ReadOptions, read_program
from tests.solver.gcode.corpus import AXES, corpus_files, read_text, rel

AX5 = ("X", "Y", "Z", "B", "C")


def _both(text: str, axes: tuple[str, ...], monkeypatch: pytest.MonkeyPatch,
          opt: ReadOptions | None = None) -> tuple[Program, Program]:
    fast = read_program(text, axes, opt)
    with monkeypatch.context() as m:
        m.setattr(interpret, "MIN_RUN", 10**12)
        slow = read_program(text, axes, opt)
    return fast, slow


def _same(fast: Program, slow: Program, corr: np.ndarray) -> None:
    np.testing.assert_array_equal(fast.positions, slow.positions)
    np.testing.assert_array_equal(fast.line, slow.line)
    np.testing.assert_array_equal(fast.kind, slow.kind)
    a = fast.write(corr, None)
    b = slow.write(corr, None)
    assert a.text == b.text
    assert (a.inserted_words, a.changed_lines) == (b.inserted_words, b.changed_lines)


FILES = corpus_files()


@pytest.mark.parametrize("path", FILES, ids=[rel(p) for p in FILES])
def test_corpus_fast_equals_line_path(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = read_text(path)
    try:
        fast, slow = _both(text, AXES, monkeypatch)
    except GcodeError:
        return
    rng = np.random.default_rng(7)
    corr = rng.uniform(-0.02, 0.02, size=fast.positions.shape)
    with contextlib.suppress(GcodeError):  # refused at write time (cycles) by both alike
        _same(fast, slow, corr)
    _same(fast, slow, np.zeros_like(corr))


_WORD = st.tuples(
    st.sampled_from("XYZBCxyzbc"),
    st.one_of(st.integers(-999, 999).map(str),
              st.floats(-999, 999).map(lambda v: f"{v:.3f}"),
              st.floats(-9, 9).map(lambda v: f"{v:.6f}"),
              st.sampled_from([".5", "-.25", "+1", "0.", "+.125"])),
)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.lists(_WORD, min_size=1, max_size=5, unique_by=lambda w: w[0].upper()),
             min_size=20, max_size=60),
    st.sampled_from(["G90", "G91"]), st.sampled_from(["G20", "G21"]),
    st.sampled_from([" ", ""]), st.booleans(), st.integers(0, 2**31),
)
def test_generated_runs_fast_equals_line_path(lines: list, dist: str, units: str, sep: str,
                                              zero: bool, seed: int) -> None:
    body = [sep.join(f"{a}{v}" for a, v in words) for words in lines]
    text = "\n".join([f"{units} {dist} G1 F500", *body, "M2"]) + "\n"
    with pytest.MonkeyPatch.context() as mp:
        fast, slow = _both(text, AX5, mp)
    rng = np.random.default_rng(seed)
    corr = np.zeros(fast.positions.shape) if zero else rng.uniform(
        -0.05, 0.05, size=fast.positions.shape)
    if not zero and seed % 3 == 0:
        corr[:, 3] = 0.0  # some axes uncorrected: no inserted words for them
    _same(fast, slow, corr)


@pytest.mark.parametrize(
    "line",
    ["x1.0 Y2.0", "X1.0 y2.0", "g1 X1.0 Y2.0", "n10 X1 Y2", "G1 X1 Y2 f300", "x1 y2", "X1 Y2"],
)
def test_inserted_words_on_mixed_case_lines_take_the_same_case_on_both_paths(
    line: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A word inserted on a line is lower case when any word letter of the line is (the line
    path's rule), on the vectorized path too; `x1.0 Y2.0` gets `z`, `X1 Y2` gets `Z`."""
    text = "\n".join(["G21 G90 G1 F500", *[line] * 40, "M2"]) + "\n"
    fast, slow = _both(text, AX5, monkeypatch)
    corr = np.zeros(fast.positions.shape)
    corr[:, 2] = 0.01 * np.arange(1, len(corr) + 1)  # Z has no word: inserted on every line
    _same(fast, slow, corr)
    out = fast.write(corr, None).text.splitlines()[5]
    lower = any(ch.islower() for ch in line if ch.isalpha())
    mine, other = ("z0.0", "Z0.0") if lower else ("Z0.0", "z0.0")
    assert mine in out and other not in out, out
