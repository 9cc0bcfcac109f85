"""The writer's path for simple canned-cycle continuation lines (Writer._cycle_simple) gives
exactly what the general cycle writer (Writer._cycle_text) gives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import solver.gcode.writer as writer
from solver.errors import GcodeError
from solver.gcode import KIND_HOLE, ReadOptions, read_program

AX5 = ("X", "Y", "Z", "B", "C")
AX3 = ("X", "Y", "Z")


def _num(rng: np.random.Generator, lo: float, hi: float) -> str:
    v = float(rng.uniform(lo, hi))
    style = int(rng.integers(0, 7))
    if style == 0:
        return f"{v:.4f}"
    if style == 1:
        return f"{v:.2f}"
    if style == 2:
        return str(int(v)) + "."
    if style == 3:
        return f"{v:+.3f}"
    if style == 4:
        return f"{v / 100:.4f}".replace("0.", ".", 1)  # `.25`, `-.25`
    if style == 5:
        return f"{v:.6f}"  # more decimals than the resolution
    return str(int(v))


def _continuation(rng: np.random.Generator) -> str:
    letters = [a for a in "XY" if rng.random() < 0.8] or ["X"]
    if rng.random() < 0.3:
        letters.append("Z")
    if rng.random() < 0.2:
        rng.shuffle(letters)
    low = rng.random() < 0.15
    words = [(a.lower() if low else a) + (" " if rng.random() < 0.1 else "")
             + (_num(rng, -25, -2) if a == "Z" else _num(rng, -100, 100)) for a in letters]
    sep = str(rng.choice([" ", " ", "", "  ", "\t"]))
    prefix = str(rng.choice(["", "", "", "N10 ", "n20", " "]))
    feed = str(rng.choice(["", "", "", " F120", "f90."]))
    return prefix + sep.join(words) + feed


def _program(seed: int) -> str:
    rng = np.random.default_rng(seed)
    units = str(rng.choice(["G20", "G21"]))
    lines = [f"{units} G90 G17 G94", "G0 X0 Y0 Z50 B0 C0"]
    if rng.random() < 0.3:
        lines.append("G92 X1.5 Y-2 Z3")
    for _ in range(int(rng.integers(1, 4))):
        ret = str(rng.choice(["G98", "G99"]))
        cyc = str(rng.choice(["G81", "G82 P0.5", "G83 Q1", "G73 Q.5", "G85"]))
        r = str(rng.choice(["R2.", "R5", "R.5", "R60"]))
        lines.append(f"{ret} {cyc} X{_num(rng, -50, 50)} Y{_num(rng, -50, 50)} Z-10. {r} F150.")
        for _ in range(int(rng.integers(1, 30))):
            if rng.random() < 0.08:
                lines.append(str(rng.choice(["(comment)", "G91", "G90", "X1 R1", "R3",
                                             "G99", "G98", "Z-4 L2", "X2 Y2 (c)"])))
            else:
                lines.append(_continuation(rng))
        lines.append("G80")
        lines.append("G0 Z50")
        if rng.random() < 0.3:
            lines.append("G92.1")
    lines.append("M2")
    eol = str(rng.choice(["\n", "\r\n"]))
    return eol.join(lines) + eol


def _write(text: str, axes: tuple[str, ...], corr_kind: str, seed: int,
           fast: bool) -> tuple[str, int, int, int] | str:
    try:
        prog = read_program(text, axes, ReadOptions())
    except GcodeError as e:
        return f"read {type(e).__name__}: {e}"
    rng = np.random.default_rng(seed)
    corr = rng.uniform(-0.05, 0.05, size=prog.positions.shape)
    if corr_kind == "zero":
        corr[:] = 0.0
    elif corr_kind == "held":  # the same correction through each cycle, as the core gives
        hole = prog.kind == KIND_HOLE
        idx = np.maximum.accumulate(np.where(~hole, np.arange(len(hole)), 0))
        corr[hole] = corr[idx[hole]]
    elif corr_kind == "grid":  # corrections on the 0.0001 grid: many words keep their text
        corr = np.round(corr * 1e3) * 1e-4
        corr[rng.random(len(corr)) < 0.3] = 0.0
    # rotary corrections are refused in cycles (tested below)
    corr[:, [k for k, a in enumerate(axes) if a in "ABC"]] = 0.0
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(writer, "FAST_CYCLES", fast)
        try:
            r = prog.write(corr, None)
        except GcodeError as e:
            return f"write {type(e).__name__}: {e}"
    return r.text, r.changed_lines, r.inserted_words, r.added_lines


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from(["zero", "all", "held", "grid"]),
       st.booleans())
def test_simple_cycle_lines_equal_general_writer(seed: int, corr_kind: str, five: bool) -> None:
    text = _program(seed)
    axes = AX5 if five else AX3
    fast = _write(text, axes, corr_kind, seed, True)
    slow = _write(text, axes, corr_kind, seed, False)
    assert fast == slow
    if corr_kind == "zero" and not isinstance(fast, str):
        assert fast[0] == text


def test_rotary_correction_in_cycle_is_refused_the_same() -> None:
    text = "G21 G90 G0 X0 Y0 Z50 B0 C0\nG98 G81 X1 Y1 Z-5 R2 F100\nX2 Y2\nX3 Y3\nG80\nM2\n"
    prog = read_program(text, AX5)
    corr = np.zeros_like(prog.positions)
    corr[2, 3] = 0.01  # on the second hole, a continuation line
    for fast in (True, False):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(writer, "FAST_CYCLES", fast)
            with pytest.raises(GcodeError, match="line 3"):
                prog.write(corr, None)


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize(
    ("units", "bottom", "r_word"),
    [("G20", "Z-20.507085", "R.250005"), ("G21", "Z-20.50705", "R2.00005")],
)
def test_sticky_words_off_the_resolution_stay_without_corrections(
    fast: bool, units: str, bottom: str, r_word: str
) -> None:
    """A bottom (or R) word with more decimals than the resolution is sticky for the lines
    after it: with zero corrections nothing is inserted there, although rounding it to the
    resolution lands exactly half a unit away (found by the property test above)."""
    text = "\n".join([
        f"{units} G90 G17 G94", "G0 X0 Y0 Z50 B0 C0",
        f"G98 G81 X1. Y2. Z-10. {r_word} F150.", f"X-66.346 Y-55.794 {bottom}", "X94.5784",
        "X15 Y-.8635", "G80", "G0 Z50", "M2",
    ]) + "\n"  # fmt: skip
    out = _write(text, AX5, "zero", 0, fast)
    assert not isinstance(out, str)
    assert out[0] == text
    assert out[1:] == (0, 0, 0)
