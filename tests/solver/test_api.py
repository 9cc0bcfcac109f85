"""The public core API end to end: programs in, programs and reports out."""

from __future__ import annotations

import re

import numpy as np
import pytest

from solver import api
from solver.commanded import first_commanded_lines
from solver.errors import OptionsError, ProcessError
from solver.gcode.program import KIND_HOLE

PROGRAM = """G21 G90
G0 Z50
G92 X0
G0 X100 Y200 B20 C30
(VECOMP PROCESS=face_milling)
G1 Z-5 F500
G1 X110 Y195 B21 C31
G1 X120 Y190 B22 C32
M30
"""


@pytest.fixture
def machine() -> api.Machine:
    return api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])


def test_first_commanded_lines_ignore_offset_lines() -> None:
    first = first_commanded_lines(PROGRAM, ("X", "Y", "Z", "B", "C"))
    assert first == {"Z": 2, "X": 4, "Y": 4, "B": 4, "C": 4}


def test_points_before_every_axis_is_known_are_left_alone(machine: api.Machine) -> None:
    opts = api.CompensateOptions(provenance=False, idle_axes="free")
    out = api.compensate_program(PROGRAM, machine, options=opts)
    lines = out.program.split("\n")
    assert lines[1] == "G0 Z50"  # no X/Y/B/C word invented for axes the program never set
    first = out.points[0]
    assert first.line == 2 and first.cause == "unknown_position"
    assert all(v == 0.0 for v in first.correction.values())
    assert "uncompensable" in first.flags
    # once every axis is known the relevant error is cancelled
    assert out.points[-1].cause is None
    assert out.summary.points == len(out.points) == 5


def test_written_words_are_nominal_plus_correction(machine: api.Machine) -> None:
    out = api.compensate_program(PROGRAM, machine, options=api.CompensateOptions(provenance=False))
    text_lines = out.program.split("\n")
    for p in out.points[1:]:
        words = dict(re.findall(r"([XYZBC])(-?[0-9.]+)", text_lines[p.line - 1]))
        for axis, value in words.items():
            expected = p.axes[axis] + p.correction[axis]
            assert abs(float(value) - expected) <= 0.5e-4 + 1e-12, (p.line, axis)


def test_operations_override_directives_and_are_validated(machine: api.Machine) -> None:
    ops = [api.Operation(process="drilling", lines=(6, 8))]
    out = api.compensate_program(PROGRAM, machine, operations=ops)
    assert [p.process for p in out.points] == ["all", "all", "drilling", "drilling", "drilling"]
    with pytest.raises(ProcessError, match="outside"):
        api.compensate_program(PROGRAM, machine, operations=[api.Operation(lines=(5, 99))])
    with pytest.raises(ProcessError, match="overlaps"):
        api.compensate_program(PROGRAM, machine, operations=[
            api.Operation(lines=(1, 5)), api.Operation(lines=(5, 6))])
    with pytest.raises(OptionsError, match="strategy"):
        api.compensate_program(PROGRAM, machine, strategy="best")


def test_volumetric_error_matches_kinematics(machine: api.Machine) -> None:
    from solver.kinematics import Kinematics

    pts = np.array([[100.0, 200.0, -100.0, 20.0, 30.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    twist, jac = api.volumetric_error(machine, pts)
    k = Kinematics(machine)
    t2, _ = k.error_twist(k.to_internal(pts))
    np.testing.assert_array_equal(twist, t2)
    assert jac.shape == (2, 6, 5) and np.all(jac[1, 3] == 0.0)
    with pytest.raises(OptionsError, match="non-finite"):
        api.volumetric_error(machine, [[np.nan, 0, 0, 0, 0]])
    with pytest.raises(OptionsError, match="shape"):
        api.volumetric_error(machine, [[0, 0, 0]])


def test_process_catalog_lists_table_1() -> None:
    cat = {p["name"]: p for p in api.process_catalog()}
    assert cat["face_milling"]["relevant"] == ["EZV", "EAV", "EBV"]
    assert cat["flank_milling"]["relevant"] == ["EZV", "EBV", "ECV"]
    F = np.array(cat["drilling"]["filtration"])
    assert F.shape == (5, 6) and np.all(F.sum(axis=1) == 1) and F[:, 5].sum() == 0


CYCLE_PROGRAM = """G21 G90 G94
G0 X0 Y0 Z50 B0 C0
G0 X50 Y50 Z20 B30 C90
(VECOMP PROCESS=drilling)
G98 G81 X50 Y50 Z-15 R2 F150
X60 Y50
X70 Y55
G80
G0 Z50
G1 X80 B31 C91 F500
M2
"""


@pytest.mark.parametrize("strategy", ["optimized", "regular"])
def test_tilted_drilling_cycles_are_written_and_run(machine: api.Machine, strategy: str) -> None:
    """Cycle lines cannot carry rotary words: holes keep the rotary correction in force when the
    cycle starts, their linear corrections are written, and the result runs through rs274 with
    each hole at nominal + correction."""
    from tests.solver.gcode.rs274 import run_rs274

    out = api.compensate_program(CYCLE_PROGRAM, machine, strategy,
                                 options=api.CompensateOptions(provenance=False))
    holes = [p for p in out.points if p.line in (5, 6, 7)]
    before = next(p for p in out.points if p.line == 3)
    assert len(holes) == 3 and abs(before.correction["C"]) > 1e-4
    for p in holes:
        assert p.correction["B"] == before.correction["B"]
        assert p.correction["C"] == before.correction["C"]
        assert abs(p.correction["X"]) > 1e-3  # the hole position is corrected
    run = run_rs274(out.program)
    assert run.ok, run.error
    for p in holes:
        target = np.array([p.axes[a] + p.correction[a] for a in ("X", "Y")])
        assert np.any(np.all(np.abs(run.points[:, :2] - target) < 1e-4 + 0.5e-4, axis=1))


def _alternating_cycle(holes: int, plane: str = "G17") -> str:
    """A drilling cycle whose holes alternate between two far-apart positions at one depth
    (G17: X, drilling along Z; G18: X, drilling along Y)."""
    if plane == "G17":
        first, fmt = "G98 G81 X-100 Y0 Z-15 R2 F150", "X{x} Y0"
        setup = "G0 X-100 Y0 Z20 B30 C90"
    else:
        first, fmt = "G98 G81 X-100 Z0 Y-15 R2 F150", "X{x} Z0"
        setup = "G0 X-100 Z0 Y20 B30 C90"
    lines = [fmt.format(x=100 if i % 2 else -100) for i in range(1, holes)]
    return "\n".join(["G21 G90 G94", "G0 X0 Y0 Z50 B0 C0", plane, setup,
                      "(VECOMP PROCESS=drilling)", first, *lines, "G80", "G0 Z50",
                      "G1 X80 B31 C91 F500", "M2", ""])  # fmt: skip


@pytest.mark.parametrize("plane, drill", [("G17", "Z"), ("G18", "Y")])
def test_the_drill_axis_is_free_between_holes(machine: api.Machine, plane: str, drill: str
                                              ) -> None:  # fmt: skip
    """Between two holes of a cycle the drill axis retracts and plunges: its rule there is
    none (exactly the hole-to-hole steps of that axis), so each hole takes its own depth
    correction. The holes alternate between two depth errors: under a rule they would have had
    to be monotone. rs274 runs the result with no new reversal of any axis."""
    from solver.api import _cycle_holds
    from solver.gcode import read_program
    from tests.solver.gcode.rs274 import run_rs274

    text = _alternating_cycle(8, plane)
    prog = read_program(text, machine.axis_names)
    _, _, free = _cycle_holds(machine, prog.kind, prog.drill_axes())
    assert free is not None
    holes = np.flatnonzero(prog.kind == KIND_HOLE)
    expected = np.zeros_like(free)
    expected[holes[:-1], machine.axis_names.index(drill)] = True  # hole k -> hole k + 1
    np.testing.assert_array_equal(free, expected)
    out = api.compensate_program(text, machine, "optimized",
                                 options=api.CompensateOptions(provenance=False))
    depth = np.array([p.correction[drill] for p in out.points if p.line >= 6 and p.line <= 13])
    assert depth.size == 8
    steps = np.diff(depth)
    assert np.all(np.abs(steps) > 1e-4) and np.all(steps[1:] * steps[:-1] < 0)  # alternates
    before, after = run_rs274(text), run_rs274(out.program)
    assert before.ok and after.ok, (before.error, after.error)

    def reversals(points: np.ndarray) -> np.ndarray:
        d = np.diff(points[:, :3], axis=0)
        count = np.zeros(3, dtype=int)
        for i in range(3):
            s = np.sign(d[np.abs(d[:, i]) > 1e-9, i])
            count[i] = int(np.sum(s[1:] != s[:-1]))
        return count

    np.testing.assert_array_equal(reversals(after.points), reversals(before.points))


def test_the_program_written_beside_the_outcome_is_the_one_its_corrections_give(
    machine: api.Machine,
) -> None:
    """The optimized strategy writes the program on a thread while the outcome, records and
    summary are computed: the text is what writing the outcome's corrections gives."""
    from bench.generate import program_text
    from solver.gcode import make_provenance, read_program

    text = program_text(3000)
    res = api.compensate_program(text, machine, "optimized", ())
    prog = read_program(text, machine.axis_names)
    provenance = make_provenance(api.__version__, machine.name, machine.calibration.digest(),
                                 "optimized")  # fmt: skip
    direct = prog.write(res.outcome.correction, provenance)
    assert res.program == direct.text
    assert res.inserted_words == direct.inserted_words
    assert len(res.points) == len(res.outcome.correction)


@pytest.mark.parametrize("fail_in", ["write", "summary"])
def test_an_error_beside_the_background_write_is_raised(
    machine: api.Machine, monkeypatch: pytest.MonkeyPatch, fail_in: str
) -> None:
    """An error of the write (on its thread) or of the summary (beside it) comes out of
    compensate_program, the write thread joined either way."""
    import threading

    from solver.errors import GcodeError
    from solver.gcode import Program

    def boom(*_args: object, **_kw: object) -> None:
        raise GcodeError(f"{fail_in} failed", line=3)

    if fail_in == "write":
        monkeypatch.setattr(Program, "write", boom)
    else:
        monkeypatch.setattr(api, "_summary", boom)
    with pytest.raises(GcodeError, match=f"{fail_in} failed"):
        api.compensate_program(PROGRAM, machine, "optimized", ())
    assert not any(t.name == "vecomp-write" for t in threading.enumerate())
