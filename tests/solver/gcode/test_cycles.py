"""Canned cycles of the NIST RS274NGC example (printhor example3.gcode) against rs274.

G87 (back boring, refused) and G84 outside G17 (rs274 2.9 moves another axis, refused) are
commented out; every other G81-G89 in G17/G18/G19, G90/G91, L repeats and continuation lines
stay. (a) the holes appear in rs274's motions in order; (b) with hole-dependent corrections
(L repeats unrolled) the compensated program runs and its holes moved by the corrections.
"""

from __future__ import annotations

import re

import numpy as np

from solver.gcode import KIND_HOLE, read_program
from tests.solver.gcode.corpus import CORPUS, read_text
from tests.solver.gcode.rs274 import run_rs274

EXAMPLE3 = CORPUS / "cbruiz-printhor/libs/async-gcode/assets/example3.gcode"
XYZ = ("X", "Y", "Z")


def _program() -> str:
    text = read_text(EXAMPLE3)
    return re.sub(r"^(n0(?:13|18|33|53)[05] .*|n0[35]00 g84.*)$", r"(\1)", text, flags=re.M)


def _holes_in_order(points: np.ndarray, holes: np.ndarray, tol: float) -> int:
    k = 0
    for q in points:
        if k < len(holes) and np.allclose(q, holes[k], atol=tol):
            k += 1
    return k


def test_example3_holes_match_rs274() -> None:
    text = _program()
    prog = read_program(text, XYZ)
    assert (prog.kind == KIND_HOLE).sum() == len(prog.kind) == 47
    run = run_rs274(text)
    assert run.ok, run.error
    assert _holes_in_order(run.points[:, :3], prog.positions, 1e-4 * 25.4) == 47


def test_example3_compensated_runs_with_holes_moved() -> None:
    text = _program()
    prog = read_program(text, XYZ)
    p = prog.positions
    corr = 0.004 + 0.003 * np.sin(p / 9.0 + np.arange(3))
    out = prog.write(corr, None)
    assert out.added_lines > 0  # the G91 L repeats were unrolled
    run = run_rs274(out.text)
    assert run.ok, run.error
    tol = (1e-4 + 0.5e-5) * 25.4
    assert _holes_in_order(run.points[:, :3], p + corr, tol) == 47
