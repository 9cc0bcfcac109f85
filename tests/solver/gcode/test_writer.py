"""Writer: number style, G91 without drift, inserted words, arcs, cycles, G92, subdivision.

The main property: reading the written program again gives nominal + corrections at every
point (to the written resolution), whatever the mode; rs274 checks the same on the corpus.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.errors import GcodeError, UnsupportedGcodeError
from solver.gcode import KIND_PIECE, Program, ReadOptions, read_program

XYZ = ("X", "Y", "Z")
XYZBC = ("X", "Y", "Z", "B", "C")
_NUM_RE = re.compile(r"[A-Za-z]\s*([+-]?\s*(?:\d+\.?\d*|\.\d+))")


def _reread(text: str, axes: tuple[str, ...], arcs: str = "keep") -> Program:
    return read_program(text, axes, ReadOptions(arcs=arcs))


def _assert_moved_by(prog: Program, corr: np.ndarray, text: str, axes: tuple[str, ...],
                     tol: float = 0.5e-4 * 25.4 + 1e-9) -> None:
    again = _reread(text, axes)
    assert again.positions.shape == prog.positions.shape
    np.testing.assert_allclose(again.positions, prog.positions + corr, atol=tol, rtol=0)


def _numbers(text: str) -> list[str]:
    code = re.sub(r"\([^)]*\)|;.*", "", text)
    return [m.replace(" ", "") for m in _NUM_RE.findall(code)]


def test_style_kept_decimals_sign_leading_dot() -> None:
    p = read_program("G1 X1 Y-2.5 Z+.5 F100\n", XYZ)
    out = p.write(np.array([[0.00012, 0.00001, -0.1]]), None)
    assert out.text == "G1 X1.0001 Y-2.5 Z+.4000 F100\n"
    assert out.changed_lines == 1 and out.inserted_words == 0


def test_more_decimals_kept_and_never_minus_zero_or_exponent() -> None:
    p = read_program("G1 X0.0001 Y0.123456 Z0 F1\n", XYZ)
    out = p.write(np.array([[-0.00014, 1e-7, -1e-9]]), None).text
    assert out == "G1 X0.0000 Y0.123456 Z0 F1\n"
    out = p.write(np.array([[-0.00014, 1e-6, 3e-5]]), None).text
    assert out == "G1 X0.0000 Y0.123457 Z0 F1\n"  # 0.00003 rounds to the written Z0
    out = p.write(np.array([[0, 0, -6e-5]]), None).text
    assert out == "G1 X0.0001 Y0.123456 Z-0.0001 F1\n"
    assert all("e" not in n.lower() and not re.fullmatch(r"-0\.?0*", n) for n in _numbers(out))


def test_inch_program_written_in_inches() -> None:
    p = read_program("G20\nG1 X1 Y2. F10\n", XYZ)
    out = p.write(np.array([[0.0254, -0.00254, 0.0]]), None).text
    assert out == "G20\nG1 X1.00100 Y1.99990 F10\n"


def test_inserted_word_after_last_axis_word_and_counted() -> None:
    p = read_program("G1 X1 F100\nY2 (keep) ; end\ng1 x3y4\n", XYZ)
    corr = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0, 0.02]])
    out = p.write(corr, None)
    assert out.text == "G1 X1 F100\nY2 X1.0100 (keep) ; end\ng1 x3y4z0.0200\n"
    assert out.inserted_words == 2 and out.changed_lines == 2
    _assert_moved_by(p, corr, out.text, XYZ)


def test_g91_steps_follow_differences_without_drift() -> None:
    rng = np.random.default_rng(1)
    lines = ["G91 G1 F100"] + [f"X{rng.uniform(-5, 5):.3f} Y{rng.uniform(-5, 5):.3f}"
                               for _ in range(500)]
    text = "\n".join(lines) + "\n"
    p = read_program(text, XYZ)
    corr = rng.uniform(-0.05, 0.05, size=p.positions.shape)
    corr[:, 2] = 0.0
    out = p.write(corr, None).text
    # Every point ends at nominal + correction: rounding does not accumulate over 500 steps.
    _assert_moved_by(p, corr, out, XYZ, tol=0.5e-4 + 1e-9)
    assert "G91" in out.splitlines()[0]


def test_g92_absorbs_the_applied_correction() -> None:
    text = "G0 X10 Y0\nG92 X0\nG0 X1\nG92.1\nG0 X2\n"
    p = read_program(text, XYZ)
    corr = np.array([[0.5, 0, 0], [0.2, 0, 0], [0.1, 0, 0]])
    out = p.write(corr, None).text
    assert out.splitlines()[2] == "G0 X0.7000"  # G92 at X10.5 made the origin 0.5 too high
    _assert_moved_by(p, corr, out, XYZ, tol=1e-9)


def test_g53_words_are_machine_coordinates() -> None:
    p = read_program("G92 X5\nG53 G0 X1\nG0 X1\n", XYZ)
    out = p.write(np.array([[0.1, 0, 0], [0.1, 0, 0]]), None).text
    assert out == "G92 X5\nG53 G0 X1.1000\nG0 X1.1000\n"


def test_rotary_axes_and_all_axes_inserted() -> None:
    p = read_program("G0 X1 Y2 Z3\nG1 B10 F100\n", XYZBC)
    corr = np.array([[0, 0, 0, 0.001, 0.002], [0.01, 0, 0, 0.001, 0.002]])
    out = p.write(corr, None)
    assert out.text == "G0 X1 Y2 Z3 B0.0010 C0.0020\nG1 B10.0010 X1.0100 F100\n"
    _assert_moved_by(p, corr, out.text, XYZBC)


def test_linearized_arc_replaced_by_chords_feed_kept() -> None:
    text = "G0 X10 Y0\nG3 X0 Y10 I-10 J0 F200 (arc)\nG1 X-5\n"
    p = read_program(text, XYZ)
    n = len(p.positions) - 2
    corr = np.full(p.positions.shape, 0.01)
    out = p.write(corr, None)
    lines = out.text.splitlines()
    assert lines[1].startswith("G1 X") and "F200" in lines[1] and "(arc)" in lines[1]
    assert not re.search(r"[IJR]", lines[1].split("(")[0].replace("F200", ""))
    assert all(line.startswith("G1 X") for line in lines[2:1 + n])
    assert out.added_lines == n - 1 and len(lines) == 3 + n + 1 - 2 + 0 + (n - 1) - (n - 1)
    _assert_moved_by(p, corr, out.text, XYZ)


def test_modal_arc_continuation_linearized_too() -> None:
    text = "G0 X10 Y0\nG3 X0 Y10 I-10 J0 F200\nX-10 Y0 I0 J-10\nG1 X-12\n"
    p = read_program(text, XYZ)
    corr = np.full(p.positions.shape, 0.02)
    _assert_moved_by(p, corr, p.write(corr, None).text, XYZ)


@pytest.mark.parametrize("form", ["I-10 J0", "R10", "I0 J10 G90.1"])
def test_kept_arc_consistent_and_deviation_reported(form: str) -> None:
    if "G90.1" in form:
        text = f"G0 X10 Y0\nG3 X0 Y10 {form} F200\n"
        text = text.replace("I0 J10 G90.1", "I0 J0 G90.1")
    else:
        text = f"G0 X10 Y0\nG3 X0 Y10 {form} F200\n"
    p = read_program(text, XYZ, ReadOptions(arcs="keep"))
    corr = np.array([[0.01, -0.01, 0], [0.03, 0.02, 0.01]])
    out = p.write(corr, None)
    again = read_program(out.text, XYZ, ReadOptions(arcs="keep"))  # radius check passes
    np.testing.assert_allclose(again.positions, p.positions + corr, atol=0.5e-4)
    assert len(out.arc_deviations) == 1 and 0 < out.arc_deviations[0].deviation < 0.05


def test_cycle_r_and_bottom_move_together_sticky_words_inserted() -> None:
    text = "G0 X0 Y0 Z5\nG81 X1 Y1 R2 Z-1 F100\nX2\nG80\n"
    p = read_program(text, XYZ)
    corr = np.array([[0, 0, 0], [0.01, 0, -0.02], [0.01, 0, -0.03]])
    out = p.write(corr, None)
    assert out.text.splitlines()[1] == "G81 X1.0100 Y1 R1.9800 Z-1.0200 F100"
    assert out.text.splitlines()[2] == "X2.0100 R1.9700 Z-1.0300"
    _assert_moved_by(p, corr, out.text, XYZ)


@pytest.mark.parametrize("hole_z", [-0.02, 0.03])
@pytest.mark.parametrize("g91", [False, True])
def test_g98_retracts_to_the_higher_level_of_the_corrected_program(hole_z: float, g91: bool
                                                                   ) -> None:  # fmt: skip
    """G98 retracts to the higher of the initial level and R. With the tool at R before the
    cycle the nominal levels tie, and the corrections decide which is higher: the move after
    the cycle (no Z word: it starts at the retract level) must still land at nominal +
    correction, in rs274 as in our reader (found by the random-program test: seed 1572)."""
    from tests.solver.gcode.rs274 import run_rs274

    cycle = "G91 G98 G81 X10 R0 Z-7 F100\nG90 X20" if g91 else "G98 G81 X10 Y0 R2 Z-5 F100\nX20"
    text = f"G21 G90 G94\nG0 X0 Y0 Z2\n{cycle}\nG80\nG91 G1 X5 F100\nG90\nM2\n"
    p = read_program(text, XYZ)
    corr = np.zeros(p.positions.shape)
    corr[0, 2] = 0.01  # the initial level
    corr[1:3, 2] = hole_z  # the holes (R moves with them)
    corr[3] = [0.004, -0.003, 0.005]
    out = p.write(corr, None).text
    _assert_moved_by(p, corr, out, XYZ, tol=1e-9)
    run = run_rs274(out)
    assert run.ok, run.error
    target = p.positions[3] + corr[3]
    assert np.min(np.max(np.abs(run.points[:, :3] - target), axis=1)) < 1e-9, out


def test_cycle_repeats_unrolled_when_their_corrections_differ() -> None:
    p = read_program("G0 X0 Y0 Z5\nG91 G81 X1 R-2 Z-1 L3 F100\nG90 G0 Z5\n", XYZ)
    corr = np.zeros(p.positions.shape)
    corr[2, 0] = 0.01
    corr[3, 2] = -0.02
    out = p.write(corr, None)
    assert out.text.splitlines()[1:5] == ["G91 G81 X1 R-2 Z-1 F100", "X1.0100",
                                          "X0.9900 R-2.0200", "G90 G0 Z5"]
    assert out.added_lines == 2
    _assert_moved_by(p, corr, out.text, XYZ)
    rows = p.positions[1:4] + corr[1:4]
    again = read_program(out.text, XYZ)
    np.testing.assert_allclose(again.positions[1:4], rows, atol=1e-9)


def test_cycle_rotary_correction_refused() -> None:
    p = read_program("G0 X0 Y0 Z5 B0\nG81 X1 R2 Z-1 F100\n", XYZBC)
    corr = np.zeros(p.positions.shape)
    corr[1, 3] = 0.01
    with pytest.raises(UnsupportedGcodeError) as info:
        p.write(corr, None)
    assert info.value.line == 2


def test_subdivision_pieces_and_inverse_time_feed() -> None:
    text = "G0 X0 Y0\nG93 G1 X10 F2\nG94 G1 X11 F100\n"
    p = read_program(text, XYZ, ReadOptions(max_segment=2.5))
    assert p.line.tolist() == [1, 2, 2, 2, 2, 3]
    assert (p.kind[1:4] == KIND_PIECE).all()
    corr = np.full(p.positions.shape, 0.001)
    out = p.write(corr, None).text
    lines = out.splitlines()
    assert lines[1] == "G93 G1 X2.5010 F8.0000"  # Y, Z already carry their correction
    assert all(line.endswith("F8.0000") for line in lines[2:5])  # same total time: 4 x 1/8
    _assert_moved_by(p, corr, out, XYZ)


def test_corrections_shape_and_finite_checked() -> None:
    p = read_program("G0 X1\n", XYZ)
    with pytest.raises(GcodeError):
        p.write(np.zeros((2, 3)), None)
    with pytest.raises(GcodeError):
        p.write(np.array([[np.nan, 0, 0]]), None)


def test_crlf_and_missing_final_newline_kept() -> None:
    text = "G0 X1\r\nG1 X2 F1\r\nG2 X4 Y0 I1 J0"
    p = read_program(text, XYZ)
    out = p.write(np.full(p.positions.shape, 0.01), None).text
    assert "\r\n" in out and "\n" not in out.replace("\r\n", "") and not out.endswith("\n")


_MOVE = st.tuples(
    st.sampled_from(["G0", "G1", ""]),
    st.sampled_from(["", "G90", "G91"]),
    st.lists(st.tuples(st.sampled_from("XYZBC"), st.floats(-500, 500).map(lambda v: round(v, 3))),
             min_size=0, max_size=3, unique_by=lambda t: t[0]),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(_MOVE, min_size=1, max_size=25), st.booleans(), st.integers(0, 2**31))
def test_generated_programs_move_by_the_corrections(moves: list, inch: bool, seed: int) -> None:
    lines = ["G20" if inch else "G21", "F100"]
    for motion, dist, words in moves:
        lines.append(" ".join(x for x in [dist, motion or "G1", *(f"{a}{v:g}" for a, v in words)]
                              if x))
    text = "\n".join(lines) + "\n"
    p = read_program(text, XYZBC)
    corr = np.random.default_rng(seed).uniform(-0.1, 0.1, size=p.positions.shape)
    out = p.write(corr, None).text
    _assert_moved_by(p, corr, out, XYZBC)
    assert all("e" not in n.lower() for n in _numbers(out))


def test_absent_axis_returns_when_the_correction_goes_back_to_zero() -> None:
    p = read_program("G1 X1 Y1 F100\nY2\nY3\n", XYZ)
    corr = np.array([[0.01, 0, 0], [0.01, 0, 0], [0, 0, 0]])
    out = p.write(corr, None).text
    assert out == "G1 X1.0100 Y1 F100\nY2\nY3 X1.0000\n"
    _assert_moved_by(p, corr, out, XYZ)


@pytest.mark.parametrize("units", ["G20", "G21"])
@pytest.mark.parametrize("dist", ["G90", "G91"])
@pytest.mark.parametrize("arcs", ["linearize", "keep"])
def test_arcs_and_pieces_in_every_mode_move_by_the_corrections(units: str, dist: str,
                                                               arcs: str) -> None:
    if dist == "G90":
        body = "G0 X1 Y0 Z0\nG2 X0 Y-1 I-1 J0 Z-.1 F10\nG1 X-2 Y-3 B30\nG18 G3 Z-1 X-2 R1\n"
    else:
        body = "G0 X1 Y0 Z0\nG91\nG2 X-1 Y-1 I-1 J0 Z-.1 F10\nG1 X-2 Y-2 B30\nG18 G3 Z-.9 X0 R1\n"
    text = f"{units} G17\n{body}M2\n"
    opt = ReadOptions(arcs=arcs, max_segment=0.4)
    p = read_program(text, XYZBC, opt)
    assert (p.kind == KIND_PIECE).any()
    rng = np.random.default_rng(3)
    corr = rng.uniform(-0.01, 0.01, size=p.positions.shape)
    out = p.write(corr, None).text
    again = read_program(out, XYZBC, ReadOptions(arcs="keep"))
    tol = (0.5e-5 * 25.4 if units == "G20" else 0.5e-4) + 1e-9
    np.testing.assert_allclose(again.positions, p.positions + corr, atol=tol, rtol=0)


def test_write_result_lists_passed_through_lines() -> None:
    text = "G0 X0\nG1 X#1 F1\nG0 X2\n"
    p = read_program(text, XYZ, ReadOptions(passthrough_unsupported=True))
    out = p.write(np.full(p.positions.shape, 0.01), None)
    assert out.text == "G0 X0.0100 Y0.0100 Z0.0100\nG1 X#1 F1\nG0 X2\n"
    assert [x.line for x in out.passthrough] == [2, 3]


def _mixed_program(rng: np.random.Generator) -> str:
    """Random G0/G1, arcs (helical, all planes), G90/G91, G92, canned cycles with L repeats."""
    lines = ["G21" if rng.random() < 0.5 else "G20", "F100"]
    for _ in range(int(rng.integers(1, 30))):
        r = rng.random()
        if r < 0.3:
            axes = rng.choice(list("XYZBC"), int(rng.integers(1, 4)), replace=False)
            words = " ".join(f"{a}{rng.uniform(-50, 50):.3f}" for a in axes)
            lines.append(f"{rng.choice(['G0', 'G1', ''])} {words}".strip())
        elif r < 0.4:
            lines.append(str(rng.choice(["G90", "G91"])))
        elif r < 0.55:
            i, j = rng.uniform(-5, 5, 2)
            helix = "" if rng.random() < 0.3 else f" Z{rng.uniform(-1, 1):.3f}"
            lines.append(f"{rng.choice(['G2', 'G3'])} I{i:.3f} J{j:.3f}{helix}")
        elif r < 0.65:
            lines.append(f"G{rng.choice([17, 18, 19])}")
        elif r < 0.75:
            lines.append(f"G92 X{rng.uniform(-5, 5):.2f}")
        elif r < 0.8:
            lines.append("G92.1")
        else:
            reps = f" L{rng.integers(1, 4)}" if rng.random() < 0.5 else ""
            lines.append(f"G81 X{rng.uniform(-5, 5):.3f} R{rng.uniform(1, 2):.3f} "
                         f"Z{rng.uniform(-2, 0):.3f}{reps}")
            lines.append("G80")
    return "\n".join(lines) + "\n"


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from(["linearize", "keep"]), st.booleans())
def test_mixed_programs_move_by_the_corrections(seed: int, arcs: str, pieces: bool) -> None:
    rng = np.random.default_rng(seed)
    text = _mixed_program(rng)
    try:
        p = read_program(text, XYZBC, ReadOptions(arcs=arcs, max_segment=3.0 if pieces else None))
    except GcodeError:
        return  # e.g. a random arc in a plane whose start makes the radius check fail
    corr = rng.uniform(-0.05, 0.05, size=p.positions.shape)
    corr[:, 3:] = 0.0  # canned cycles take no rotary corrections
    _assert_moved_by(p, corr, p.write(corr, None).text, XYZBC)
