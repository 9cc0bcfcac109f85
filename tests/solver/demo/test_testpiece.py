"""The generated test piece: G-code the reader accepts, features where the geometry says."""

from __future__ import annotations

import numpy as np

from solver.demo import testpiece as tp
from solver.demo.testpiece import PieceProgram
from solver.gcode import KIND_HOLE, read_program
from solver.machine import Machine
from tests.solver.demo.naive import NaiveDemo, axes_dict


def _points(piece: PieceProgram, machine: Machine, name: str) -> tuple[np.ndarray, np.ndarray]:
    prog = read_program(piece.program, machine.axis_names)
    a, b = piece.feature(name).lines
    sel = (prog.line >= a) & (prog.line <= b)
    return prog.positions[sel], prog.kind[sel]


def _tool(naive: NaiveDemo, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool axes and tips (M, 3) in workpiece coordinates, from the independent model."""
    T = np.array([naive.pose(axes_dict(r)) for r in q])
    return T[:, :3, 2], T[:, :3, 3]


def test_directives_and_structure(piece: PieceProgram, machine: Machine) -> None:
    text = piece.program
    assert [f.name for f in piece.features] == ["face", "holes", "slot", "cone"]
    for f in piece.features:
        assert f.directive in text
        # the directive comes before the feature's working lines
        assert text.splitlines().index(f.directive) + 1 < f.lines[0]
    assert "CONE_AXIS=0,-0.4226183,0.9063078" in text
    prog = read_program(text, machine.axis_names)
    lo, hi = machine.limits()
    assert np.all(prog.positions >= lo) and np.all(prog.positions <= hi)


def test_holes_are_g81_cycles_at_the_right_depth(
    piece: PieceProgram, machine: Machine, naive: NaiveDemo
) -> None:
    lines = piece.program.splitlines()
    first, last = piece.feature("holes").lines
    assert last == first + 2 and lines[first - 1].startswith("G98 G81 ")
    q, kind = _points(piece, machine, "holes")
    assert len(q) == 3 and np.all(kind == KIND_HOLE)
    axes, tips = _tool(naive, q)
    n = np.array([0.0, np.sin(np.radians(30)), np.cos(np.radians(30))])
    np.testing.assert_allclose(axes, np.tile(n, (3, 1)), atol=1e-12)
    # hole bottoms: 12 mm below the inclined face through (0, 70, 5), 25 mm apart along x
    depth = (tips - [0.0, 70.0, 5.0]) @ n
    np.testing.assert_allclose(depth, -12.0, atol=1e-4)
    np.testing.assert_allclose(np.diff(tips[:, 0]), 25.0, atol=1e-4)


def test_face_lies_in_its_plane(piece: PieceProgram, machine: Machine, naive: NaiveDemo) -> None:
    q, _ = _points(piece, machine, "face")
    axes, tips = _tool(naive, q)
    n = np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5)])
    np.testing.assert_allclose(axes, np.tile(n, (len(q), 1)), atol=1e-12)
    np.testing.assert_allclose((tips - [60.0, 0.0, 10.0]) @ n, 0.0, atol=1e-4)


def test_slot_runs_over_the_pole_normal_to_the_sphere(
    piece: PieceProgram, machine: Machine, naive: NaiveDemo
) -> None:
    q, _ = _points(piece, machine, "slot")
    b = q[:, 3]
    assert np.any(b == 0.0) and b.min() == tp.SLOT_B_RANGE[0] and b.max() == tp.SLOT_B_RANGE[1]
    assert np.all(np.diff(b) > 0) and np.all(q[:, 4] == tp.SLOT_C)
    axes, tips = _tool(naive, q)
    radial = tips - [-50.0, 0.0, 0.0]
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), 37.0, atol=1e-4)
    np.testing.assert_allclose(radial / 37.0, axes, atol=1e-5)


def test_cone_flank_one_turn_with_large_rotary_motion(
    piece: PieceProgram, machine: Machine, naive: NaiveDemo
) -> None:
    q, _ = _points(piece, machine, "cone")
    a = np.array(tp.CONE_AXIS)
    axes, tips = _tool(naive, q)
    # the cutter lies along the generators: at the half-angle from the cone axis
    np.testing.assert_allclose(np.degrees(np.arccos(axes @ a)), tp.CONE_HALF_ANGLE, atol=1e-4)
    b_min = tp.CONE_HALF_ANGLE - tp.CONE_TILT
    assert q[:, 3].min() == np.float64(round(b_min, 4))  # 10 deg clear of the pole
    assert abs(q[:, 3].max() - (tp.CONE_HALF_ANGLE + tp.CONE_TILT)) < 1e-3
    # C makes one full turn, monotone and without jumps
    assert abs(abs(q[-1, 4] - q[0, 4]) - 360.0) < 1e-3
    steps = np.diff(q[:, 4])
    assert np.all(np.sign(steps) == np.sign(steps[0])) and np.all(np.abs(steps) < 10.0)
    # the tool axis line keeps the tool radius off the flank: distance of the tip to the cone
    # surface line through the base circle point, measured along the flank normal
    base = np.array([0.0, -60.0, 0.0])
    rel = tips + 2.0 * axes - base  # back up to the base circle level
    along = rel @ a
    radial = rel - along[:, None] * a
    np.testing.assert_allclose(along, 8.0 * np.sin(np.radians(tp.CONE_HALF_ANGLE)), atol=1e-4)
    expected = 30.0 + 8.0 * np.cos(np.radians(tp.CONE_HALF_ANGLE))
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), expected, atol=1e-4)
