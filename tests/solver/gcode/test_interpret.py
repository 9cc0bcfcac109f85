"""Interpreter: modal state, units, offsets, arcs, cycles, refusals, pass-through, directives."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import AlreadyCompensatedError, GcodeError, OptionsError, UnsupportedGcodeError
from solver.gcode import (
    FEED_INVERSE_TIME,
    FEED_PER_MINUTE,
    KIND_ARC,
    KIND_ARC_CHORD,
    KIND_FEED,
    KIND_HOLE,
    KIND_RAPID,
    ReadOptions,
    find_provenance,
    make_provenance,
    read_program,
)

XYZ = ("X", "Y", "Z")
XYZBC = ("X", "Y", "Z", "B", "C")


def test_absolute_incremental_and_modal_continuation() -> None:
    p = read_program("G0 X1 Y2\nG1 Z-1 F100\nX3\nG91 X1 Y1\nZ.5\nG90 X0\n", XYZ)
    want = np.array([[1, 2, 0], [1, 2, -1], [3, 2, -1], [4, 3, -1], [4, 3, -0.5], [0, 3, -0.5]])
    np.testing.assert_allclose(p.positions, want)
    assert p.line.tolist() == [1, 2, 3, 4, 5, 6]
    assert p.kind.tolist() == [KIND_RAPID] + [KIND_FEED] * 5
    assert p.positions.dtype == np.float64 and p.line.dtype == np.int64 and p.kind.dtype == np.int8


def test_inch_converted_rotary_not() -> None:
    p = read_program("G20\nG0 X1 B10\nG21 X1\n", XYZBC)
    np.testing.assert_allclose(p.positions, np.array([[25.4, 0, 0, 10, 0], [1, 0, 0, 10, 0]]))
    assert p.units == "inch"
    assert read_program("G21 G0 X1", XYZ).units == "mm"


def test_g92_g52_g53_offsets() -> None:
    p = read_program("G0 X10\nG92 X0\nG0 X1\nG53 G0 X5\nG92.1\nG0 X1\nG52 X100\nG0 X1\n", XYZ)
    np.testing.assert_allclose(p.positions[:, 0], [10, 11, 5, 1, 101])


def test_axis_letter_missing_on_machine_names_line_and_column() -> None:
    with pytest.raises(GcodeError) as info:
        read_program("G0 X1\nG0 A5\n", XYZBC)
    assert (info.value.line, info.value.column) == (2, 4)
    with pytest.raises(GcodeError) as info:
        read_program("G0 X1\nG1 U5 F1\n", XYZBC)
    assert info.value.line == 2


def test_bad_axes_argument() -> None:
    with pytest.raises(GcodeError):
        read_program("G0 X1", ("Z", "X"))
    with pytest.raises(OptionsError):
        ReadOptions(arcs="spline")


@pytest.mark.parametrize("plane", ["G17", "G18", "G19"])
def test_arc_planes_ijk_and_r_agree(plane: str) -> None:
    # A quarter circle of radius 10 from the first plane axis to the second, in each plane.
    u, v, iu, iv = {"G17": ("X", "Y", "I", "J"), "G18": ("Z", "X", "K", "I"),
                    "G19": ("Y", "Z", "J", "K")}[plane]
    ijk = f"{plane} G0 {u}10 {v}0\nG3 {u}0 {v}10 {iu}-10 {iv}0 F100\n"
    rform = f"{plane} G0 {u}10 {v}0\nG3 {u}0 {v}10 R10 F100\n"
    a = read_program(ijk, XYZ, ReadOptions(arcs="linearize", arc_tolerance=0.001))
    b = read_program(rform, XYZ, ReadOptions(arcs="linearize", arc_tolerance=0.001))
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
    chords = a.positions[1:]
    assert (a.kind[1:] == KIND_ARC_CHORD).all() and (a.line[1:] == 2).all()
    idx = [XYZ.index(u), XYZ.index(v)]
    r = np.hypot(chords[:, idx[0]], chords[:, idx[1]])
    np.testing.assert_allclose(r, 10, atol=1e-9)  # chord ends on the circle
    # chord sagitta within tolerance: midpoints at least r - tol from the center
    pts = np.vstack([a.positions[:1], chords])[:, idx]
    mid = (pts[1:] + pts[:-1]) / 2
    assert (10 - np.hypot(mid[:, 0], mid[:, 1]) <= 0.001 + 1e-12).all()


def test_helix_full_circle_and_turns_keep() -> None:
    p = read_program("G0 X10 Y0 Z0\nG2 X10 Y0 Z-3 I-10 J0 P2 F50\nG3 J-1\n", XYZ,
                     ReadOptions(arcs="keep"))
    np.testing.assert_allclose(p.positions[1], [10, 0, -3])
    assert p.kind.tolist() == [KIND_RAPID, KIND_ARC, KIND_ARC]  # G3 alone: a full circle
    lin = read_program("G0 X10 Y0 Z0\nG2 X10 Y0 Z-3 I-10 J0 F50\n", XYZ)
    z = lin.positions[1:, 2]
    assert np.all(np.diff(z) < 0) and z[-1] == -3  # the helix axis moves linearly


def test_arc_radius_mismatch_and_reject_mode() -> None:
    with pytest.raises(GcodeError) as info:
        read_program("G0 X0 Y0\nG2 X10 Y0 I3 J0 F1\n", XYZ)
    assert info.value.line == 2
    with pytest.raises(UnsupportedGcodeError):
        read_program("G0 X0 Y0\nG2 X10 Y0 I5 J0 F1\n", XYZ, ReadOptions(arcs="reject"))


def test_canned_cycle_holes_sticky_words_and_repeats() -> None:
    text = "G0 X0 Y0 Z5\nG81 X1 Y1 R2 Z-1 F100\nX2\nG91 X1 L3\nG80\n"
    p = read_program(text, XYZ)
    assert (p.kind[1:] == KIND_HOLE).all()
    # G90 holes at the bottom; G91 repeats: R relative to the initial level 5, bottom to R.
    np.testing.assert_allclose(p.positions[1:], [[1, 1, -1], [2, 1, -1], [3, 1, 6], [4, 1, 6],
                                                 [5, 1, 6]])
    assert p.line.tolist() == [1, 2, 3, 4, 4, 4]


def test_cycle_needs_r_and_rotary_refused() -> None:
    with pytest.raises(GcodeError):
        read_program("G81 X1 Z-1 F1\n", XYZ)
    with pytest.raises(GcodeError):
        read_program("G81 X1 Z-1 R1 B5 F1\n", XYZBC)


@pytest.mark.parametrize(
    ("line", "fragment"),
    [
        ("G1 X[#1+2] F1", "expression"),
        ("G1 Z#<depth> F1", "expression"),
        ("o100 while [#1 LT 3]", "O-word"),
        ("o<sub> call", "O-word"),
        ("M98 P100", "M98"),
        ("G43.4 H1", "TCP"),
        ("G43.5 H1", "TCP"),
        ("G68.2 X0 Y0 Z0 I0 J0 K0", "tilted"),
        ("M128", "TCP"),
        ("TRAORI", "TRAORI"),
        ("M428", "TCP"),
        ("G10 L2 P1 X0", "G10"),
        ("G28", "G28"),
        ("G38.2 Z-1 F1", "probing"),
        ("G41 D1", "cutter"),
        ("#5221 = 3", "#5221"),
        ("G76 P1 Z-1", "G76"),
        ("G5.2 X1 P1", "NURBS"),
    ],
)
def test_refused_constructs_name_the_line(line: str, fragment: str) -> None:
    with pytest.raises(UnsupportedGcodeError) as info:
        read_program(f"G0 X0\n{line}\nG0 X1\n", XYZ)
    assert info.value.line == 2
    assert fragment.lower() in info.value.detail.lower()
    p = read_program(f"G0 X0\n{line}\nG0 X1\n", XYZ, ReadOptions(passthrough_unsupported=True))
    assert p.passthrough[0].line == 2


def test_passthrough_taints_later_lines_but_not_sub_definitions() -> None:
    p = read_program("G0 X0\nG1 X#1 F1\nG0 X2\n", XYZ, ReadOptions(passthrough_unsupported=True))
    assert [x.line for x in p.passthrough] == [2, 3]  # line 3's start is unknown
    assert p.line.tolist() == [1]
    text = "o100 sub\nG1 X#1 F1\no100 endsub\nG0 X2\n"
    p = read_program(text, XYZ, ReadOptions(passthrough_unsupported=True))
    assert [x.line for x in p.passthrough] == [1, 2, 3]
    assert p.line.tolist() == [4]
    p = read_program("G0 X0\nM428\nG1 X5 F1\nM429\nG0 X1\n", XYZ,
                     ReadOptions(passthrough_unsupported=True))
    assert [x.line for x in p.passthrough] == [2, 3, 4, 5] and p.line.tolist() == [1]


def test_parameter_assignment_alone_is_harmless() -> None:
    assert read_program("#1 = 5\nG0 X1\n", XYZ).line.tolist() == [2]


def test_program_end_and_percent() -> None:
    p = read_program("%\nG0 X1\n%\nG0 X[#1]\n", XYZ)
    assert p.line.tolist() == [2]
    p = read_program("G0 X1\nM30\nthis is not g-code\n", XYZ)
    assert p.line.tolist() == [1]


def test_feed_modes_and_inverse_time_requires_f() -> None:
    p = read_program("G93 G1 X1 F2\nG94 G1 X2 F100\n", XYZ)
    assert p.feed_mode.tolist() == [FEED_INVERSE_TIME, FEED_PER_MINUTE]
    with pytest.raises(GcodeError) as info:
        read_program("G93 G1 X1 F2\nX2\n", XYZ)
    assert info.value.line == 2
    with pytest.raises(GcodeError):
        read_program("G1 X1\n", XYZ)  # zero feed rate, as rs274


def test_directives() -> None:
    text = ("(VECOMP PROCESS=face_milling)\nG0 X1\n(vecomp process=flank_milling "
            "CONE_AXIS=0,-0.5,0.866)\n; VECOMP PROCESS=custom RELEVANT=EZV,EAV,EBV\n")
    p = read_program(text, XYZ)
    assert [(d.line, d.params) for d in p.directives] == [
        (1, {"process": "face_milling"}),
        (3, {"process": "flank_milling", "cone_axis": "0,-0.5,0.866"}),
        (4, {"process": "custom", "relevant": "EZV,EAV,EBV"}),
    ]
    with pytest.raises(GcodeError) as info:
        read_program("G0 X1\n(VECOMP PROCES=face)\n", XYZ)
    assert info.value.line == 2


def test_provenance_refused_unless_forced() -> None:
    prov = make_provenance("0.1.0", "demo machine", "ab12", "optimized")
    assert prov == ("(VECOMP-COMPENSATED version=0.1.0 machine=demo_machine calibration=ab12 "
                    "strategy=optimized)")
    text = read_program("G0 X1\r\nG0 X2\r\n", XYZ).write(np.zeros((2, 3)), prov).text
    assert text == prov + "\r\nG0 X1\r\nG0 X2\r\n"
    assert find_provenance(text) == 1
    with pytest.raises(AlreadyCompensatedError) as info:
        read_program(text, XYZ)
    assert info.value.line == 1
    assert read_program(text, XYZ, ReadOptions(force=True)).line.tolist() == [2, 3]


def test_refusals_inside_motions_pass_through_too() -> None:
    opt = ReadOptions(arcs="reject", passthrough_unsupported=True)
    p = read_program("G0 X0 Y0\nG2 X2 Y0 I1 J0 F1\nG0 X5\n", XYZ, opt)
    assert [x.line for x in p.passthrough] == [2, 3] and p.line.tolist() == [1]
    p = read_program("G0 Z5\nG87 X1 Y1 R2 Z-1 I1 J0 K-3 F1\n", XYZ,
                     ReadOptions(passthrough_unsupported=True))
    assert [x.line for x in p.passthrough] == [2]


def test_absurd_values_and_piece_counts_are_errors_not_crashes() -> None:
    with pytest.raises(GcodeError) as info:
        read_program("G1 X" + "9" * 400 + " F1\n", XYZ)
    assert (info.value.line, info.value.column) == (1, 4)
    with pytest.raises(GcodeError) as info:
        read_program("G0 X0 Y0\nG2 X1e9 Y0 R5e8 F1\n".replace("1e9", "9" * 12)
                     .replace("5e8", "5" * 12), XYZ)
    assert info.value.line == 2
    with pytest.raises(GcodeError):
        read_program("G0 X0\nG1 X1000000 F1\n", XYZ, ReadOptions(max_segment=0.001))
