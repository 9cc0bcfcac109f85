"""Closed-form inverse kinematics of the nominal `wCBXbZYt` machine (the post-processor).

With zero pivots, zero tool offset and an identity setup the nominal chain of kinematics.md is

    T_wt(q) = Rz(-s_C c) Ry(-s_B b) Trans(-s_X x, s_Y y, s_Z z)

so the tool axis in workpiece coordinates, k = Rz(γ) Ry(β) e_z with β = -s_B b, γ = -s_C c, is
(sin β cos γ, sin β sin γ, cos β): it fixes β and γ, and the tip p fixes the linear axes through
(-s_X x, s_Y y, s_Z z) = Ry(β)^T Rz(γ)^T p. Every orientation has two solutions, (β, γ) and
(-β, γ + 180°); the one kept is within the B travel and nearest the previous C (C is unwound
continuously). At the pole (β = 0) γ is free and the previous C is held.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from solver.machine import Machine
from solver.transforms import Array

POLE_TOLERANCE = 1e-12  # |sin β| below which the tool axis counts as on the C axis


def _check(machine: Machine) -> None:
    """The closed form holds only for this topology and zero offsets (raises ValueError)."""
    topo = machine.topology
    if tuple(topo.workpiece_from_base) != ("X", "B", "C") or set(topo.tool_from_base) != {"Y", "Z"}:
        raise ValueError(f"the closed-form inverse is for wCBXbZYt machines, not {topo.text}")
    for letter in ("B", "C"):
        if np.any(np.asarray(machine.axes[letter].pivot) != 0.0):
            raise ValueError(f"the closed-form inverse needs a zero {letter} pivot")
    if np.any(np.asarray(machine.tool_offset) != 0.0):
        raise ValueError("the closed-form inverse needs a zero tool offset")
    if not np.array_equal(machine.setup, np.eye(4)):
        raise ValueError("the closed-form inverse needs an identity setup")


def _rz(g: float) -> Array:
    c, s = np.cos(g), np.sin(g)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(b: float) -> Array:
    c, s = np.cos(b), np.sin(b)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def inverse_kinematics(
    machine: Machine, tool_axis: ArrayLike, tip: ArrayLike, c_start: float = 0.0
) -> Array:
    """Axis commands (N, 5) X, Y, Z mm and B, C deg that put the tool tip at `tip` (N, 3) mm
    with the tool axis `tool_axis` (N, 3) (workpiece coordinates, from tip towards spindle).

    `c_start` (deg): the C the sequence starts from, for the branch choice and at the pole.
    """
    _check(machine)
    k_all = np.atleast_2d(np.asarray(tool_axis, dtype=float))
    p_all = np.atleast_2d(np.asarray(tip, dtype=float))
    s = {a: float(machine.axes[a].direction) for a in machine.axis_names}
    b_lo, b_hi = machine.axes["B"].minimum, machine.axes["B"].maximum
    out = np.zeros((len(k_all), 5))
    c_prev = np.radians(c_start)
    for i, (k_raw, p) in enumerate(zip(k_all, p_all, strict=True)):
        k = k_raw / np.linalg.norm(k_raw)
        beta = float(np.arccos(np.clip(k[2], -1.0, 1.0)))
        if np.hypot(k[0], k[1]) < POLE_TOLERANCE:
            candidates = [(beta, -s["C"] * c_prev)]
        else:
            gamma = float(np.arctan2(k[1], k[0]))
            candidates = [(beta, gamma), (-beta, gamma + np.pi)]
        best: tuple[float, float, float] | None = None
        for bt, gm in candidates:
            b = -s["B"] * bt
            if not (b_lo - 1e-9 <= np.degrees(b) <= b_hi + 1e-9):
                continue
            c = -s["C"] * gm
            # unwind C to the turn nearest the previous C: the table never spins back needlessly
            c += 2.0 * np.pi * np.round((c_prev - c) / (2.0 * np.pi))
            if best is None or abs(c - c_prev) < abs(best[1] - c_prev) - 1e-12:
                best = (b, c, bt)
        if best is None:
            raise ValueError(f"point {i}: tool axis {k} needs a B outside the travel")
        b, c, bt = best
        gm = -s["C"] * c
        v = _ry(bt).T @ _rz(gm).T @ p
        out[i] = (-s["X"] * v[0], s["Y"] * v[1], s["Z"] * v[2], np.degrees(b), np.degrees(c))
        c_prev = c
    return out
