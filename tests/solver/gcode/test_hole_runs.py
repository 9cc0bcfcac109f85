"""Runs of simple canned-cycle hole lines, read at once (Interpreter._hole_lines) and written
at once (Writer._hole_run_compiled, the compiled `_text.holes`): the same points and the same
text as line by line (the interpreter's `_cycle`, the writer's `_cycle_simple` and
`_cycle_text`), and what rs274 executes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import solver.gcode.interpret as interpret
import solver.gcode.writer as writer
from solver.errors import GcodeError
from solver.gcode import KIND_HOLE, Program, read_program
from solver.gcode.runs import MIN_RUN
from tests.solver.gcode.rs274 import run_rs274
from tests.solver.gcode.test_cycle_writer import _num as _cycle_num

AX5 = ("X", "Y", "Z", "B", "C")
AX3 = ("X", "Y", "Z")
#: plane, its two hole axes, its drill axis
PLANES = {"G17": ("X", "Y", "Z"), "G18": ("Z", "X", "Y"), "G19": ("Y", "Z", "X")}


def _num(rng: np.random.Generator, lo: float, hi: float) -> str:
    """test_cycle_writer's number styles, and now and then one at the inch resolution."""
    if rng.random() < 0.125:
        return f"{rng.uniform(lo, hi):.5f}"
    return _cycle_num(rng, lo, hi)


def _hole(rng: np.random.Generator, plane: str, low: bool) -> str:
    ha, hb, _ = PLANES[plane]
    letters = [a for a in (ha, hb) if rng.random() < 0.85] or [ha]
    if rng.random() < 0.2:
        rng.shuffle(letters)
    words = [(a.lower() if low else a) + ("\t" if rng.random() < 0.05 else "")
             + _num(rng, -100, 100) for a in letters]
    sep = str(rng.choice([" ", " ", " ", "", "  ", "\t"]))
    prefix = str(rng.choice(["", "", "", "", "N10 ", "n20", " "]))
    return prefix + sep.join(words)


def _program(seed: int, five: bool) -> str:
    """Cycles of 1..60 hole lines, now and then interrupted by lines the run path leaves to
    the line path (F, bottom or R words, comments, G91, G98 / G99, an L repeat)."""
    rng = np.random.default_rng(seed)
    units = str(rng.choice(["G20", "G21"]))
    plane = str(rng.choice(["G17", "G17", "G18", "G19"]))
    ha, hb, dr = PLANES[plane]
    lines = [f"{units} G90 {plane} G94", "G0 X0 Y0 Z0" + (" B0 C0" if five else ""),
             f"G0 {dr}50"]
    if rng.random() < 0.3:
        lines.append(f"G92 {ha}1.5 {hb}-2 {dr}3")
    for _ in range(int(rng.integers(1, 4))):
        ret = str(rng.choice(["G98", "G99"]))
        cyc = str(rng.choice(["G81", "G82 P0.5", "G83 Q1", "G73 Q.5", "G85", "G89 P.2"]))
        r = str(rng.choice(["R2.", "R5", "R.5", "R60", "R2.00005"]))
        bottom = str(rng.choice(["-10.", "-20.507085", "-3.25"]))
        lines.append(f"{ret} {cyc} {ha}{_num(rng, -50, 50)} {hb}{_num(rng, -50, 50)} "
                     f"{dr}{bottom} {r} F150.")
        low = rng.random() < 0.15
        for _ in range(int(rng.integers(1, 61))):
            if rng.random() < 0.04:
                lines.append(str(rng.choice(["(comment)", "G91", "G90", f"{ha}1 R1", "R3",
                                             "G99", "G98", f"{dr}-4 L2", f"{ha}2 F90",
                                             f"{ha}3 {dr}-6", f"{ha}2 {hb}2 (c)"])))
            else:
                lines.append(_hole(rng, plane, low))
        lines.append("G80")
        if rng.random() < 0.5:  # a move that keeps the drill axis where the cycle left it
            lines.append(str(rng.choice([f"G0 {ha}5", f"G1 {hb}-3 F100", f"G0 {ha}1 {hb}2"])))
        lines.append(f"G0 {dr}50")
        if rng.random() < 0.2:
            lines.append("G92.1")
    lines.append("M2")
    eol = str(rng.choice(["\n", "\r\n"]))
    return eol.join(lines) + eol


def _read(text: str, axes: tuple[str, ...], runs: bool) -> Program:
    with pytest.MonkeyPatch.context() as mp:
        if not runs:
            mp.setattr(interpret, "MIN_RUN", 10**9)  # every line by the line path
        return read_program(text, axes)


def _corrections(prog: Program, kind: str, seed: int, axes: tuple[str, ...]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    corr = rng.uniform(-0.05, 0.05, size=prog.positions.shape)
    if kind == "zero":
        corr[:] = 0.0
    elif kind == "grid":  # on the 0.0001 grid: many words keep their text
        corr = np.round(corr * 1e3) * 1e-4
        corr[rng.random(len(corr)) < 0.3] = 0.0
    elif kind == "depth":  # only the drill axis, as the bench's 3+2 holes mostly get
        keep = corr.copy()
        corr[:] = 0.0
        d = prog.drill_axes()
        hole = d >= 0
        corr[hole, d[hole]] = keep[hole, d[hole]]
    # rotary corrections are refused in cycles (tested below)
    corr[:, [k for k, a in enumerate(axes) if a in "ABC"]] = 0.0
    return corr


def _write(prog: Program, corr: np.ndarray, fast: bool,
           compiled: bool) -> tuple[str, int, int, int] | str:
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(writer, "FAST_CYCLES", fast)
        mp.setattr(writer, "COMPILED_HOLES", compiled)
        try:
            r = prog.write(corr, None)
        except GcodeError as e:
            return f"write {type(e).__name__}: {e}"
    return r.text, r.changed_lines, r.inserted_words, r.added_lines


def _hole_runs(prog: Program) -> int:
    return sum(1 for b in prog._data.blocks if b.cycle is not None and b.run is not None)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.booleans())
def test_hole_runs_read_the_points_of_the_line_path(seed: int, five: bool) -> None:
    text = _program(seed, five)
    axes = AX5 if five else AX3
    try:
        fast = _read(text, axes, True)
    except GcodeError as e:
        with pytest.raises(GcodeError, match=str(e.line)):
            _read(text, axes, False)
        return
    slow = _read(text, axes, False)
    assert _hole_runs(slow) == 0
    for name in ("positions", "line", "kind", "feed_mode"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
    assert np.array_equal(fast.drill_axes(), slow.drill_axes())


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from(["zero", "all", "grid", "depth"]),
       st.booleans())
def test_hole_runs_write_the_text_of_the_line_path(seed: int, kind: str, five: bool) -> None:
    text = _program(seed, five)
    axes = AX5 if five else AX3
    try:
        prog = _read(text, axes, True)
    except GcodeError:
        return  # the reading test covers refusals
    line_prog = _read(text, axes, False)
    corr = _corrections(prog, kind, seed, axes)
    compiled = _write(prog, corr, True, True)
    loop = _write(prog, corr, True, False)  # `_cycle_simple` hole by hole
    general = _write(prog, corr, False, False)  # `_cycle_text` hole by hole
    by_lines = _write(line_prog, corr, True, True)  # one block per hole line
    assert compiled == loop == general == by_lines
    if kind == "zero" and not isinstance(compiled, str):
        assert compiled[0] == text


def test_the_bench_like_cycles_are_runs() -> None:
    """The property tests above exercise the run paths: a plain cycle of holes is one run."""
    holes = "\n".join(f"X{-100 + 4 * i:.4f} Y{-60 + (i % 7) * 3.5:.4f}" for i in range(40))
    text = (f"G21 G90 G17\nG0 X0 Y0 Z50 B30 C90\nG98 G81 X-104 Y-60 Z-15. R2. F150.\n{holes}\n"
            "G80\nM2\n")
    prog = read_program(text, AX5)
    runs = [b for b in prog._data.blocks if b.cycle is not None and b.run is not None]
    assert len(runs) == 1 and runs[0].count == 40 >= MIN_RUN
    assert (prog.kind == KIND_HOLE).sum() == 41


@pytest.mark.parametrize("plane", ["G17", "G18", "G19"])
@pytest.mark.parametrize("units", ["G21", "G20"])
@pytest.mark.parametrize("retract", ["G98", "G99"])
def test_corrected_hole_runs_execute_in_rs274(plane: str, units: str, retract: str) -> None:
    """rs274 runs the corrected program: every hole bottom (its motions in order) is the
    nominal hole plus its correction, to the written resolution, and between holes the tool
    goes back to the corrected R plane (G99) or to the corrected initial level (G98; it is
    above R here)."""
    ha, hb, dr = PLANES[plane]
    inch = units == "G20"
    k = 48
    holes = "\n".join(f"{ha}{-2 + 0.1 * i:.4f} {hb}{(i % 6) * 0.25:.4f}" if inch
                      else f"{ha}{-50 + 2.5 * i:.4f} {hb}{(i % 6) * 6.35:.4f}"
                      for i in range(k))  # fmt: skip
    r_word, bottom, initial = ("R.1", "-.6", ".4") if inch else ("R2.", "-15.", "10.")
    text = (f"{units} G90 {plane} G94\nG0 X0 Y0 Z0\nG0 {dr}{initial}\n"
            f"{retract} G81 {ha}0 {hb}0 {dr}{bottom} {r_word} F150.\n{holes}\nG80\nM2\n")
    prog = read_program(text, AX3)
    assert _hole_runs(prog) == 1
    p = prog.positions
    rng = np.random.default_rng(3)
    corr = rng.uniform(-0.02, 0.02, size=p.shape)  # every hole its own, depth included
    out = prog.write(corr, None)
    assert out.changed_lines >= k
    run = run_rs274(out.text)
    assert run.ok, run.error
    hole = np.flatnonzero(prog.kind == KIND_HOLE)
    assert hole.size == k + 1
    want = (p + corr)[hole]
    unit = 1e-5 * 25.4 if inch else 1e-4
    tol = 0.5 * unit + (0.5e-4 * 25.4 if run.inch else 0.5e-4) + 1e-9  # writer + rs274 print
    d = "XYZ".index(dr)
    calls = np.array(run.calls)
    at = []  # the feed moves that reach the hole bottoms, in order
    for j in np.flatnonzero(calls == "STRAIGHT_FEED"):
        if len(at) < len(want) and np.allclose(run.points[j, :3], want[len(at)], atol=tol):
            at.append(j)
    assert len(at) == len(want)
    # before each bottom the tool comes down to the hole's corrected R plane, after it goes
    # back up to that plane (G99) or to the corrected initial level (G98)
    at_ = np.array(at)
    assert np.all(calls[at_ - 1] == "STRAIGHT_TRAVERSE")
    assert np.all(calls[at_ + 1] == "STRAIGHT_TRAVERSE")
    r_level = 0.1 * 25.4 if inch else 2.0
    r_holes = r_level + corr[hole, d]  # sticky R words: within a unit of each hole's own
    assert np.all(np.abs(run.points[at_ - 1, d] - r_holes) <= tol + unit)
    if retract == "G99":
        assert np.all(np.abs(run.points[at_ + 1, d] - r_holes) <= tol + unit)
    else:
        level = float(initial) * (25.4 if inch else 1.0) + corr[1, d]
        assert np.all(np.abs(run.points[at_ + 1, d] - level) <= tol)


def test_a_rotary_correction_names_the_hole_of_the_run() -> None:
    holes = "\n".join(f"X{i}. Y{i % 3}." for i in range(30))
    text = f"G21 G90 G17\nG0 X0 Y0 Z50 B0 C0\nG98 G81 X-1 Y0 Z-5 R2 F100\n{holes}\nG80\nM2\n"
    prog = read_program(text, AX5)
    assert _hole_runs(prog) == 1
    corr = np.zeros_like(prog.positions)
    corr[21, 3] = 0.01  # B on the 20th hole of the run: line 4 + 19
    for compiled in (True, False):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(writer, "COMPILED_HOLES", compiled)
            with pytest.raises(GcodeError, match="line 23"):
                prog.write(corr, None)
