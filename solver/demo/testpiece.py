"""The seed paper's test piece as post-processed G-code for the demo `wCBXbZYt` machine.

Four features on one workpiece, after Givi & Mayer (2015), Table 2 (dimensions in their spirit,
not copied). Workpiece coordinates in mm, origin on the intersection of the B and C axes, z up:

- face: an inclined flat face (normal at B = 45°, C = 0°), zig-zag with a Ø20 flat-end mill;
- holes: three holes Ø8 x 12 deep normal to an inclined face (B = 30°, C = 90°), G81 cycles;
- slot: a curved slot 3 mm deep along a great circle of a hemisphere R40 through its pole, Ø10
  ball-end mill normal to the sphere: B sweeps -20° .. +40° through B = 0 at C = 30°;
- cone: the flank of a cone frustum (half-angle 35°, base R30, axis tilted 25°) with a Ø16
  flat-end mill along the generators, one turn. The tilt is below the half-angle, so the tool
  axes enclose the C axis: C turns through a full 360° while B swings from 10° to 60°, the
  largest swing that keeps 10° clear of the pole (the slot alone is meant to cross it).

Every feature opens with its inline process directive; the commands come from the closed-form
inverse kinematics of the nominal machine (solver.demo.inverse).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.demo.inverse import inverse_kinematics
from solver.machine import Machine
from solver.transforms import Array

SAFE_DISTANCE = 25.0  # mm: approach / retract distance along the tool axis
SLOT_B_RANGE = (-20.0, 40.0)  # deg, step SLOT_B_STEP: B = 0 is one of the points
SLOT_B_STEP = 1.0
SLOT_C = 30.0  # deg: the paper's C of its B sweep
CONE_TILT = 25.0  # deg of the cone axis from z, about -x
CONE_AXIS = (0.0, -float(np.sin(np.radians(CONE_TILT))), float(np.cos(np.radians(CONE_TILT))))
CONE_HALF_ANGLE = 35.0  # deg
CONE_STEP = 2.0  # deg of the angle around the cone axis


@dataclass(frozen=True)
class Feature:
    """One feature: its process, directive and the physical lines (1-based, inclusive) of its
    working moves (cutting moves and drilled holes, not the approach and retract)."""

    name: str
    process: str
    directive: str
    tool: str
    lines: tuple[int, int]
    cone_axis: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class PieceProgram:
    """The test piece's G-code (uncompensated) and its features."""

    program: str
    features: tuple[Feature, ...]

    def feature(self, name: str) -> Feature:
        return next(f for f in self.features if f.name == name)


def _unit(v: Array) -> Array:
    out: Array = np.asarray(v, dtype=float) / np.linalg.norm(v)
    return out


def _direction(b_deg: float, c_deg: float) -> Array:
    """Tool axis (workpiece coordinates) at B, C for this machine: Rz(C) Ry(B) e_z."""
    b, c = np.radians(b_deg), np.radians(c_deg)
    return np.array([np.sin(b) * np.cos(c), np.sin(b) * np.sin(c), np.cos(b)])


class _Writer:
    """Accumulates program lines; converts tool poses to axis commands with a continuous C."""

    def __init__(self, machine: Machine) -> None:
        self.machine = machine
        self.lines: list[str] = []
        self.c = 0.0
        self.feed: float | None = None

    def add(self, text: str) -> int:
        self.lines.append(text)
        return len(self.lines)

    def commands(self, axis: Array, tip: Array) -> Array:
        q = inverse_kinematics(self.machine, axis, tip, c_start=self.c)
        self.c = float(q[-1, 4])
        return q

    @staticmethod
    def words(q: Array) -> str:
        return " ".join(f"{a}{v:.4f}" for a, v in zip("XYZBC", q, strict=True))

    def move(self, code: str, axis: Array, tip: Array, feed: float | None = None) -> list[int]:
        """G0 / G1 moves to the tips (M, 3) with tool axes (M, 3); the line numbers."""
        out = []
        for q in self.commands(np.atleast_2d(axis), np.atleast_2d(tip)):
            text = f"{code} {self.words(q)}"
            if code == "G1" and feed is not None and feed != self.feed:
                text += f" F{feed:.0f}."
                self.feed = feed
            out.append(self.add(text))
        return out

    def approach(self, axis: Array, tip: Array) -> None:
        self.move("G0", axis, tip + SAFE_DISTANCE * axis)
        self.feed = None  # the first feed move states its feed

    def retract(self, axis: Array, tip: Array) -> None:
        self.move("G0", axis, tip + SAFE_DISTANCE * axis)

    def start(self, directive: str, comment: str, tool: int, speed: int) -> None:
        """A feature's header: its process directive, a comment, tool change and spindle."""
        self.add(directive)
        self.add(f"({comment})")
        self.add(f"T{tool} M6")
        self.add(f"S{speed} M3")

    def cut(self, axes: Array, tips: Array, feed: float) -> list[int]:
        """Approach, G1 through every pose, retract; the line numbers of the G1 moves."""
        self.approach(axes[0], tips[0])
        lines = self.move("G1", axes, tips, feed=feed)
        self.retract(axes[-1], tips[-1])
        return lines


def _face(w: _Writer) -> Feature:
    n = _direction(45.0, 0.0)
    origin = np.array([60.0, 0.0, 10.0])
    u = _unit(np.cross([0.0, 1.0, 0.0], n))  # down the slope, in the plane
    v = np.array([0.0, 1.0, 0.0])
    along = np.arange(-30.0, 30.0 + 1e-9, 5.0)
    tips: list[Array] = []
    for i, a in enumerate((-15.0, 0.0, 15.0)):
        row = along if i % 2 == 0 else along[::-1]
        tips.extend(origin + a * u + b * v for b in row)
    tips_arr = np.array(tips)
    axes = np.broadcast_to(n, tips_arr.shape)
    directive = "(VECOMP PROCESS=face_milling)"
    w.start(directive, "T1: flat-end mill D20, face", 1, 6000)
    lines = w.cut(axes, tips_arr, 800.0)
    return Feature("face", "face_milling", directive, "flat-end mill D20", (lines[0], lines[-1]))


def _holes(w: _Writer) -> Feature:
    n = _direction(30.0, 90.0)
    origin = np.array([0.0, 70.0, 5.0])
    u = np.array([1.0, 0.0, 0.0])
    entries = np.array([origin + x * u for x in (-25.0, 0.0, 25.0)])
    depth, clearance = 12.0, 3.0
    directive = "(VECOMP PROCESS=drilling)"
    w.start(directive, "T2: twist drill D8, three holes 12 deep", 2, 3000)
    w.approach(n, entries[0])
    q = w.commands(np.broadcast_to(n, entries.shape), entries)
    # the machine Z runs along the tool axis once B and C are set: depth and R are Z values
    z_entry = q[0, 2]
    first = w.add(
        f"G98 G81 X{q[0, 0]:.4f} Y{q[0, 1]:.4f} Z{z_entry - depth:.4f} "
        f"R{z_entry + clearance:.4f} F120."
    )
    last = first
    for row in q[1:]:
        last = w.add(f"X{row[0]:.4f} Y{row[1]:.4f}")
    w.add("G80")
    w.retract(n, entries[-1])
    return Feature("holes", "drilling", directive, "twist drill D8", (first, last))


def slot_tool_axes() -> Array:
    """Tool axes (M, 3) along the slot: normals of the hemisphere at B = -20 .. 40 deg."""
    b = np.arange(SLOT_B_RANGE[0], SLOT_B_RANGE[1] + 1e-9, SLOT_B_STEP)
    return np.array([_direction(x, SLOT_C) for x in b])


def _slot(w: _Writer) -> Feature:
    center, radius, depth = np.array([-50.0, 0.0, 0.0]), 40.0, 3.0
    axes = slot_tool_axes()
    tips = center + (radius - depth) * axes  # the ball's tip on the slot bottom
    directive = "(VECOMP PROCESS=slot_milling)"
    w.start(directive, "T3: ball-end mill D10, slot over the pole of the hemisphere R40", 3, 9000)
    lines = w.cut(axes, tips, 600.0)
    return Feature("slot", "slot_milling", directive, "ball-end mill D10", (lines[0], lines[-1]))


def cone_path() -> tuple[Array, Array]:
    """Tool axes and tips (M, 3) of one turn around the frustum's flank (workpiece mm)."""
    a = np.array(CONE_AXIS)
    u = np.array([1.0, 0.0, 0.0])
    v = np.cross(a, u)
    theta = np.radians(CONE_HALF_ANGLE)
    base, base_radius, tool_radius, below = np.array([0.0, -60.0, 0.0]), 30.0, 8.0, 2.0
    phi = np.radians(np.arange(0.0, 360.0 + 1e-9, CONE_STEP))
    r = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    normal = np.cos(theta) * r + np.sin(theta) * a  # outward normal of the flank
    axes = np.cos(theta) * a - np.sin(theta) * r  # along the generator, towards the apex
    # the cutter's side touches the flank; its tip reaches 2 mm below the base circle
    tips = base + base_radius * r + tool_radius * normal - below * axes
    return axes, tips


def _cone(w: _Writer) -> Feature:
    axes, tips = cone_path()
    cone = ",".join(f"{x:.7g}" for x in CONE_AXIS)
    directive = f"(VECOMP PROCESS=flank_milling CONE_AXIS={cone})"
    w.start(directive, "T4: flat-end mill D16, flank of the cone frustum, one turn", 4, 7000)
    lines = w.cut(axes, tips, 500.0)
    return Feature(
        "cone", "flank_milling", directive, "flat-end mill D16", (lines[0], lines[-1]),
        CONE_AXIS,
    )  # fmt: skip


def make_test_piece(machine: Machine) -> PieceProgram:
    """The four features' program for `machine` (a wCBXbZYt machine with zero pivots)."""
    w = _Writer(machine)
    w.add("%")
    w.add("(test piece after Givi and Mayer 2015: face, holes, slot, cone; mm, degrees)")
    w.add("G21 G90 G94 G17")
    features = (_face(w), _holes(w), _slot(w), _cone(w))
    w.add("M5")
    w.add("M30")
    w.add("%")
    return PieceProgram("\n".join(w.lines) + "\n", features)

