"""The reader and writer on every corpus program, with LinuxCNC's rs274 as the oracle.

(a) for every program rs274 and vecomp both accept, vecomp's points equal rs274's motion end
    points to its print precision (canned cycles: the holes appear, in order, among them);
(b) the compensated program (non-zero corrections) still runs through rs274 and every motion end
    point is the nominal point plus the reported correction, within print and write rounding.
rs274 is required (CI installs linuxcnc-uspace): these tests fail, not skip, without it.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from solver.errors import GcodeError
from solver.gcode import KIND_HOLE, Program, ReadOptions, read_program
from tests.solver.gcode.corpus import (
    AXES,
    CORPUS,
    corpus_files,
    encode,
    read_text,
    rel,
    without_tcp,
)
from tests.solver.gcode.rs274 import RS274, Rs274Run, run_rs274

FILES = corpus_files()
IDS = [rel(p) for p in FILES]


def _accepts(path: Path) -> bool:
    try:
        read_program(without_tcp(read_text(path)), AXES, ReadOptions(arcs="keep"))
    except GcodeError:
        return False
    return True


#: Programs vecomp accepts (the refused ones are checked in test_refusal_reasons).
ACCEPTED = [p for p in FILES if _accepts(p)]
ACCEPTED_IDS = [rel(p) for p in ACCEPTED]
_G53_RE = re.compile(r"g\s*0*53(?![\d.])", re.I)


def test_corpus_and_rs274_present() -> None:
    assert len(FILES) >= 250, f"corpus missing under {CORPUS}"
    assert RS274 is not None, "rs274 missing: apt-get install linuxcnc-uspace"


#: Read modes of test (b): arcs as chords, arcs kept, and chords plus 2 mm / 2 deg pieces.
MODES = {
    "linearize": ReadOptions(arcs="linearize"),
    "keep": ReadOptions(arcs="keep"),
    "subdivide": ReadOptions(arcs="linearize", max_segment=2.0),
}


@cache
def _read(path: Path, arcs: str) -> Program | None:
    try:
        return read_program(without_tcp(read_text(path)), AXES, MODES[arcs])
    except GcodeError:
        return None


@cache
def _closing_percent_as_m2(text: str) -> str:
    """vecomp reads a lone closing `%` (no opening one) as the end of the program, as the
    CAMotics files that use it intend; rs274 rejects it, so give rs274 the same program with
    that line as M2 (line count unchanged)."""
    lines = text.split("\n")
    stripped = [ln.strip() for ln in lines]
    if "%" not in stripped:
        return text
    first = stripped.index("%")
    if not any(ln and not ln.startswith(("(", ";")) for ln in stripped[:first]):
        return text  # a leading % opens the program: rs274 accepts that form
    lines[first] = lines[first].replace("%", "M2", 1)
    return "\n".join(lines)


def _oracle(path: Path) -> tuple[Rs274Run, str]:
    """rs274 on the program; a program rs274 rejects only for lacking M2 / % gets one."""
    text = _closing_percent_as_m2(without_tcp(read_text(path)))
    run = run_rs274(text)
    if not run.ok and "no percent sign or program end" in run.error:
        return run_rs274(text + "\nM2\n"), "\nM2\n"
    return run, ""


def _tolerance(run: Rs274Run, write_rounding: bool) -> float:
    """rs274 prints 4 decimals in program units, points and G92 offsets separately (two
    roundings of 0.5e-4 when an offset is set); the writer rounds to 4 (mm) / 5 (inch)."""
    if run.inch:
        return (1.0e-4 + (0.5e-5 if write_rounding else 0.0)) * 25.4 + 1e-9
    return (1.0e-4 + (0.5e-4 if write_rounding else 0.0)) + 1e-9


def _compare(prog: Program, expected: np.ndarray, run: Rs274Run, source: str, tol: float) -> None:
    """`source` is the program vecomp read (its lines are what `prog.line` numbers)."""
    got = run.points.copy()
    if (prog.kind == KIND_HOLE).any():
        # A cycle makes several motions per hole; the holes must appear among them in order.
        k = 0
        for q in got:
            if k < len(expected) and np.allclose(q, expected[k], atol=tol):
                k += 1
        assert k == len(expected), f"hole {k} (line {prog.line[min(k, len(prog.line) - 1)]})"
        return
    assert len(got) == len(expected), (len(got), len(expected))
    lines = source.split("\n")
    g53 = np.array([bool(_G53_RE.search(lines[n - 1])) for n in prog.line], dtype=bool)
    if g53.any():
        # rs274 prints machine coordinates minus the tool length offset; vecomp takes G53
        # words as machine positions with the tool offset in the machine description.
        got[g53, :3] += run.tool[g53]
    err = np.abs(got - expected).max(axis=1) if len(got) else np.zeros(0)
    bad = np.flatnonzero(err > tol)
    assert bad.size == 0, (
        f"point {bad[0]} line {prog.line[bad[0]]}: vecomp {expected[bad[0]]} rs274 {got[bad[0]]}")


@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_zero_corrections_give_identical_bytes(path: Path) -> None:
    text = read_text(path)
    try:
        prog = read_program(text, AXES)
    except GcodeError as e:
        assert e.line is None or e.line >= 1
        return
    out = prog.write(np.zeros_like(prog.positions), None).text
    assert encode(out) == path.read_bytes()


def _corrections(p: np.ndarray) -> np.ndarray:
    c = np.empty_like(p)
    c[:, :3] = 0.003 + 0.002 * np.sin(p[:, :3] / 7.0 + np.arange(3))
    c[:, 3:] = 0.002 + 0.001 * np.cos(p[:, 3:] / 11.0)
    return c


def _accepted_by_both(path: Path, arcs: str) -> tuple[Program, Rs274Run, str]:
    prog = _read(path, arcs)
    if prog is None:
        pytest.skip("refused by vecomp (listed in test_refusal_reasons)")
    run, suffix = _oracle(path)
    if not run.ok:
        pytest.skip(f"rs274 rejects it: {run.error[:80]}")
    return prog, run, suffix


@pytest.mark.parametrize("path", ACCEPTED, ids=ACCEPTED_IDS)
def test_a_end_points_equal_rs274(path: Path) -> None:
    prog, run, _ = _accepted_by_both(path, "keep")
    _compare(prog, prog.positions, run, without_tcp(read_text(path)), _tolerance(run, False))


@pytest.mark.parametrize("arcs", list(MODES))
@pytest.mark.parametrize("path", ACCEPTED, ids=ACCEPTED_IDS)
def test_b_compensated_program_runs_and_moves_by_the_corrections(path: Path, arcs: str) -> None:
    prog, _, suffix = _accepted_by_both(path, arcs)
    corr = _corrections(prog.positions)
    if (prog.kind == KIND_HOLE).any():
        corr[:, 3:] = 0.0  # canned cycles refuse rotary corrections (no rotary words there)
    result = prog.write(corr, None)
    run = run_rs274(_closing_percent_as_m2(result.text) + suffix)
    assert run.ok, run.error
    _compare(prog, prog.positions + corr, run, without_tcp(read_text(path)),
             _tolerance(run, True))
    if arcs == "keep" and (prog.kind == 2).any():
        assert result.arc_deviations and all(d.deviation < 0.01 for d in result.arc_deviations)


def test_enough_programs_are_checked_against_rs274() -> None:
    both = [p for p in FILES if _read(p, "keep") is not None and _oracle(p)[0].ok]
    assert len(both) >= 90, len(both)


BAD = sorted((CORPUS / "LinuxCNC-linuxcnc/tests/interp/bad").glob("*.ngc"))


@pytest.mark.parametrize("path", BAD, ids=[p.name for p in BAD])
def test_programs_rs274_rejects_are_rejected(path: Path) -> None:
    """tests/interp/bad: refused (naming the line) or, with pass-through, listed."""
    text = read_text(path)
    assert not run_rs274(text).ok
    with pytest.raises(GcodeError) as info:
        read_program(text, AXES)
    assert info.value.line is not None and info.value.line >= 1
    try:
        prog = read_program(text, AXES, ReadOptions(passthrough_unsupported=True))
    except GcodeError:
        return
    assert prog.passthrough, "accepted with pass-through but nothing listed"


#: Why corpus programs are refused (reason text fragment -> least count): keeps the note honest.
EXPECTED_REFUSALS = {
    "O-word statement": 60,
    "parameter or expression": 30,
    "G10": 15,
    "M98": 10,
}


def test_refusal_reasons() -> None:
    reasons: dict[str, int] = {}
    for path in FILES:
        try:
            read_program(read_text(path), AXES)
        except GcodeError as e:
            assert e.line is not None, (rel(path), e)
            for key in EXPECTED_REFUSALS:
                if key in e.detail:
                    reasons[key] = reasons.get(key, 0) + 1
    for key, least in EXPECTED_REFUSALS.items():
        assert reasons.get(key, 0) >= least, (key, reasons)
