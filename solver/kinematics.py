"""Batched forward kinematics, volumetric error twist and body Jacobian (kinematics.md).

All functions take axis values in INTERNAL units, shape (N, n) with columns in the machine's
canonical axis order (mm for linear axes, rad for rotary axes), and work on all N points at once.

Nominal chain as a product of exponentials: each nominal axis transform is
Trans(p) M(q) Trans(-p) = exp(s q xi) with the unit screw xi = [u, 0] (linear) or
[-u x p, u] (rotary), so

    T_wt(q) = setup^-1 * prod_{workpiece axes, outermost first} exp(-s q xi)
                       * prod_{tool axes, from the base} exp(s q xi) * Trans(tool_offset)

and the body Jacobian column of axis i is c_i Ad(Q_i^-1) xi_i, Q_i being the product of the
factors to the right of axis i's factor and c_i = -s_i (workpiece) or +s_i (tool).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.machine import Machine
from solver.transforms import (
    Array,
    adjoint_inverse_apply,
    error_transform,
    identity,
    inverse,
    rotation_xyz,
    translation,
    twist_from_transform,
)


def _rodrigues(u: Array, angle: Array) -> Array:
    """Exact rotation about unit vector u (3,) by angles (N,) rad -> (N, 4, 4)."""
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    out = identity(angle.shape)
    out[:, :3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    return out


@dataclass(frozen=True)
class _AxisModel:
    column: int
    rotary: bool
    direction: float
    unit: Array  # (3,)
    pivot: Array  # (3,) mm
    screw: Array  # (6,) unit screw [v, w]
    location: Array  # (4, 4) Trans(p + delta) R(eps) Trans(-p)-free part, see _actual
    sign_in_chain: float  # -1 for workpiece axes (inverted in T_wt), +1 for tool axes
    to_command: float  # internal -> command units (rad -> deg)
    letter: str


class Kinematics:
    """Forward kinematics of one machine, nominal and with its calibrated errors."""

    def __init__(self, machine: Machine) -> None:
        self.machine = machine
        self.axes = machine.axis_names
        topo = machine.topology
        self._setup_inv = inverse(machine.setup)
        self._tool = translation(machine.tool_offset)
        cal = machine.calibration
        models: dict[str, _AxisModel] = {}
        for col, letter in enumerate(self.axes):
            ax = machine.axes[letter]
            u = ax.unit
            p = np.array(ax.pivot)
            screw = np.concatenate([-np.cross(u, p), u]) if ax.rotary else np.concatenate(
                [u, np.zeros(3)]
            )
            loc = cal.location.get(letter, np.zeros(6))
            location = translation(p + loc[:3]) @ rotation_xyz(loc[3:])
            models[letter] = _AxisModel(
                col, ax.rotary, float(ax.direction), u, p, screw, location,
                -1.0 if ax.branch == "workpiece" else 1.0,
                1.0 / ax.to_internal, letter,
            )  # fmt: skip
        self._models = models
        # factor order of T_wt: workpiece axes outermost first (inverted), then tool axes
        self._order = [models[a] for a in reversed(topo.workpiece_from_base)] + [
            models[a] for a in topo.tool_from_base
        ]
        self._wp_from_base = [models[a] for a in topo.workpiece_from_base]
        self._tool_from_base = [models[a] for a in topo.tool_from_base]

    # -- nominal ---------------------------------------------------------------------------
    def _motion(self, m: _AxisModel, q: Array) -> Array:
        """Nominal M(q) conjugated by the pivot: exp(s q xi), (N, 4, 4)."""
        if m.rotary:
            R = _rodrigues(m.unit, m.direction * q)
            # Trans(p) R Trans(-p): translation p - R p
            R[:, :3, 3] = m.pivot - R[:, :3, :3] @ m.pivot
            return R
        return translation(np.outer(m.direction * q, m.unit))

    def nominal_pose(self, q: Array) -> Array:
        """T_wt nominal, (N, 4, 4), for q (N, n) internal units."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        T = np.broadcast_to(self._setup_inv, (q.shape[0], 4, 4)).copy()
        for m in self._order:
            G = self._motion(m, q[:, m.column])
            T = T @ (inverse(G) if m.sign_in_chain < 0 else G)
        return T @ self._tool

    # -- actual ----------------------------------------------------------------------------
    def _actual_axis(self, m: _AxisModel, q: Array) -> tuple[Array, Array]:
        """T_i(q) = Trans(p + delta) R(eps) M(q) Trans(-p) E(e(q)), and the outside mask."""
        if m.rotary:
            M = _rodrigues(m.unit, m.direction * q)
            M[:, :3, 3] = -(M[:, :3, :3] @ m.pivot)  # M(q) Trans(-p)
        else:
            M = translation(np.outer(m.direction * q, m.unit))
        e, outside = self.machine.calibration.component_errors(m.letter, q * m.to_command)
        return m.location @ M @ error_transform(e), outside

    def actual_pose(self, q: Array) -> tuple[Array, Array]:
        """T_wt with all errors, (N, 4, 4), and a mask (N,) of points outside a calibrated table."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n_pts = q.shape[0]
        outside = np.zeros(n_pts, dtype=bool)
        T_bw = identity((n_pts,))
        for m in self._wp_from_base:
            T, o = self._actual_axis(m, q[:, m.column])
            T_bw = T_bw @ T
            outside |= o
        T_bw = T_bw @ self.machine.setup
        T_bt = identity((n_pts,))
        for m in self._tool_from_base:
            T, o = self._actual_axis(m, q[:, m.column])
            T_bt = T_bt @ T
            outside |= o
        return inverse(T_bw) @ T_bt @ self._tool, outside

    # -- error and Jacobian ----------------------------------------------------------------
    def residual_twist(self, q_desired: Array, q_command: Array) -> tuple[Array, Array]:
        """twist(T_nom(q_desired)^-1 T_act(q_command)), (N, 6) mm/rad in the DCL frame; outside."""
        T_act, outside = self.actual_pose(q_command)
        return twist_from_transform(inverse(self.nominal_pose(q_desired)) @ T_act), outside

    def error_twist(self, q: Array) -> tuple[Array, Array]:
        """Volumetric error twist [EXV..ECV] (N, 6) at commands q, and the outside mask."""
        return self.residual_twist(q, q)

    def jacobian(self, q: Array) -> Array:
        """Body Jacobian of T_wt nominal in the DCL frame, (N, 6, n); rotary columns per rad."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n_pts = q.shape[0]
        J = np.zeros((n_pts, 6, len(self.axes)))
        Q = np.broadcast_to(self._tool, (n_pts, 4, 4)).copy()  # product right of the factor
        for m in reversed(self._order):
            xi = np.broadcast_to(m.screw, (n_pts, 6))
            J[:, :, m.column] = (m.sign_in_chain * m.direction) * adjoint_inverse_apply(Q, xi)
            G = self._motion(m, q[:, m.column])
            Q = (inverse(G) if m.sign_in_chain < 0 else G) @ Q
        return J

    # -- unit conversion -------------------------------------------------------------------
    def to_internal(self, commands: Array) -> Array:
        """(N, n) mm/deg -> mm/rad."""
        return np.asarray(commands, dtype=float) * self.machine.to_internal()

    def to_commands(self, q: Array) -> Array:
        """(N, n) mm/rad -> mm/deg."""
        return np.asarray(q, dtype=float) / self.machine.to_internal()
