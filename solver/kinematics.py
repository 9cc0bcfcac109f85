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
The compositions use `solver.poses` (column / row updates instead of 4 x 4 products).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver import chain_program
from solver.chain_program import ChainProgram
from solver.machine import Machine
from solver.poses import Poses, rotation_vector_soa
from solver.transforms import Array, inverse, rotation_xyz, translation


@dataclass(frozen=True)
class _AxisModel:
    column: int
    letter: str
    rotary: bool
    base_axis: int  # 0, 1, 2: the base direction the axis moves along or turns about
    direction: float
    pivot: Array  # (3,) mm
    screw: Array  # (6,) unit screw [v, w] of the nominal axis line
    location: Array | None  # (4, 4) Trans(p + delta) R(eps), or None when it is the identity
    sign_in_chain: float  # -1 for workpiece axes (inverted in T_wt), +1 for tool axes
    to_command: float  # internal -> command units (rad -> deg)
    has_components: bool


class Kinematics:
    """Forward kinematics of one machine, nominal and with its calibrated errors."""

    def __init__(self, machine: Machine) -> None:
        self.machine = machine
        self.axes = machine.axis_names
        topo = machine.topology
        self._setup_inv = inverse(machine.setup)
        self._tool = translation(machine.tool_offset)
        self._tool_offset = np.asarray(machine.tool_offset, dtype=float)
        cal = machine.calibration
        models: dict[str, _AxisModel] = {}
        for col, letter in enumerate(self.axes):
            ax = machine.axes[letter]
            u = ax.unit
            p = np.array(ax.pivot, dtype=float)
            screw = (
                np.concatenate([-np.cross(u, p), u])
                if ax.rotary
                else np.concatenate([u, np.zeros(3)])
            )
            loc = cal.location.get(letter, np.zeros(6))
            location: Array | None = translation(p + loc[:3]) @ rotation_xyz(loc[3:])
            if not ax.rotary and not np.any(loc):
                location = None  # p = 0 for linear axes: the identity
            models[letter] = _AxisModel(
                col, letter, ax.rotary, int(np.argmax(u)), float(ax.direction), p, screw,
                location, -1.0 if ax.branch == "workpiece" else 1.0, 1.0 / ax.to_internal,
                bool(cal.components.get(letter)),
            )  # fmt: skip
        self._models = models
        # factor order of T_wt: workpiece axes outermost first (inverted), then tool axes
        self._order = [models[a] for a in reversed(topo.workpiece_from_base)] + [
            models[a] for a in topo.tool_from_base
        ]
        self._wp_from_base = [models[a] for a in topo.workpiece_from_base]
        self._tool_from_base = [models[a] for a in topo.tool_from_base]
        # the axes whose error components are evaluated (one (N, 6) source each, after q)
        self._with_components = [m for m in self._order if m.has_components]
        self._twist_program = self._residual_twist_program()
        self._jacobian_program = self._body_jacobian_program()
        self.compiled = chain_program.COMPILED

    # -- nominal ---------------------------------------------------------------------------
    @staticmethod
    def _apply_nominal(P: Poses, m: _AxisModel, amount: Array) -> None:
        """P @ exp(amount * xi): Trans(p) Rot(amount) Trans(-p), or a translation."""
        if m.rotary:
            P.translate(m.pivot)
            P.rotate(m.base_axis, amount)
            P.translate(-m.pivot)
        else:
            P.translate_along(m.base_axis, amount)

    def nominal_poses(self, q: Array) -> Poses:
        """T_wt nominal for q (N, n) internal units."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        P = Poses.constant(self._setup_inv, q.shape[0])
        for m in self._order:
            self._apply_nominal(P, m, m.sign_in_chain * m.direction * q[:, m.column])
        P.translate(self._tool_offset)
        return P

    def nominal_pose(self, q: Array) -> Array:
        """T_wt nominal, (N, 4, 4), for q (N, n) internal units."""
        return self.nominal_poses(q).matrix()

    # -- actual ----------------------------------------------------------------------------
    def _apply_actual(self, P: Poses, m: _AxisModel, q: Array) -> Array:
        """P @ Trans(p + delta) R(eps) M(q) Trans(-p) E(e(q)); returns the outside mask."""
        if m.location is not None:
            P.apply_constant(m.location)
        if m.rotary:
            P.rotate(m.base_axis, m.direction * q)
            P.translate(-m.pivot)
        else:
            P.translate_along(m.base_axis, m.direction * q)
        if not m.has_components:
            return np.zeros(q.shape[0], dtype=bool)
        e, outside = self.machine.calibration.component_errors(m.letter, q * m.to_command)
        for axis in range(3):
            if np.any(e[:, axis]):
                P.translate_along(axis, e[:, axis])
        for axis in range(3):
            if np.any(e[:, 3 + axis]):
                P.rotate(axis, e[:, 3 + axis])
        return outside

    def actual_poses(self, q: Array) -> tuple[Poses, Array]:
        """T_wt with all errors, and a mask (N,) of points outside a calibrated table."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n_pts = q.shape[0]
        outside = np.zeros(n_pts, dtype=bool)
        T_bw = Poses.identity(n_pts)
        for m in self._wp_from_base:
            outside |= self._apply_actual(T_bw, m, q[:, m.column])
        T_bw.apply_constant(self.machine.setup)
        T_bt = Poses.identity(n_pts)
        for m in self._tool_from_base:
            outside |= self._apply_actual(T_bt, m, q[:, m.column])
        T_bt.translate(self._tool_offset)
        return T_bw.relative(T_bt), outside

    def actual_pose(self, q: Array) -> tuple[Array, Array]:
        """T_wt with all errors, (N, 4, 4), and the outside mask (N,)."""
        P, outside = self.actual_poses(q)
        return P.matrix(), outside

    # -- error and Jacobian ----------------------------------------------------------------
    def residual_twist(self, q_desired: Array, q_command: Array) -> tuple[Array, Array]:
        """twist(T_nom(q_desired)^-1 T_act(q_command)), (N, 6) mm/rad in the DCL frame; outside.

        The compiled kernel when built, else `residual_twist_numpy` (the same operations)."""
        if not self.compiled:
            return self.residual_twist_numpy(q_desired, q_command)
        q_desired = np.atleast_2d(np.asarray(q_desired, dtype=float))
        q_command = np.atleast_2d(np.asarray(q_command, dtype=float))
        n_pts = q_command.shape[0]
        outside = np.zeros(n_pts, dtype=bool)
        sources = [q_desired, q_command]
        for m in self._with_components:
            e, o = self.machine.calibration.component_errors(
                m.letter, q_command[:, m.column] * m.to_command
            )
            sources.append(e)
            outside |= o
        twist = np.empty((n_pts, 6))
        self._twist_program.run(tuple(sources), twist)
        return twist, outside

    def residual_twist_numpy(self, q_desired: Array, q_command: Array) -> tuple[Array, Array]:
        """`residual_twist` in numpy (the reference of the compiled kernel)."""
        T_act, outside = self.actual_poses(q_command)
        D = self.nominal_poses(q_desired).relative(T_act)
        return np.concatenate([D.t, rotation_vector_soa(D.R)]).T.copy(), outside

    def error_twist(self, q: Array) -> tuple[Array, Array]:
        """Volumetric error twist [EXV..ECV] (N, 6) at commands q, and the outside mask."""
        return self.residual_twist(q, q)

    def jacobian(self, q: Array, out: Array | None = None) -> Array:
        """Body Jacobian of T_wt nominal in the DCL frame, (N, 6, n); rotary columns per rad.

        out: (N, 6, n) C-contiguous to write it into (every entry is written), else a new
        array. The compiled kernel when built, else `jacobian_numpy`."""
        if not self.compiled:
            return self.jacobian_numpy(q, out)
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n_pts, n = q.shape[0], len(self.axes)
        J = np.empty((n_pts, 6, n)) if out is None else out
        if not J.flags.c_contiguous:
            return self.jacobian_numpy(q, out)
        if len(self._order) < n:  # an axis outside the chain has no column
            J[...] = 0.0
        self._jacobian_program.run((q,), J.reshape(n_pts, 6 * n))
        return J

    def jacobian_numpy(self, q: Array, out: Array | None = None) -> Array:
        """`jacobian` in numpy (the reference of the compiled kernel)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n_pts = q.shape[0]
        J = np.empty((n_pts, 6, len(self.axes))) if out is None else out
        if len(self._order) < len(self.axes):  # an axis outside the chain has no column
            J[...] = 0.0
        Q = Poses.constant(self._tool, n_pts)  # product of the factors right of the current one
        for m in reversed(self._order):
            v, w = m.screw[:3], m.screw[3:]
            c = m.sign_in_chain * m.direction
            # Ad(Q^-1) xi = [R^T (v - t x w); R^T w]
            v_minus = v[:, None] - np.cross(Q.t, w, axis=0)
            J[:, :3, m.column] = c * Q.transpose_apply(v_minus).T
            J[:, 3:, m.column] = c * Q.transpose_apply(w).T
            amount = c * q[:, m.column]
            if m.rotary:
                Q.pre_translate(-m.pivot)
                Q.pre_rotate(m.base_axis, amount)
                Q.pre_translate(m.pivot)
            else:
                Q.pre_translate_along(m.base_axis, amount)
        return J

    # -- the compiled kernel's programs (each op is one Poses method above) ----------------
    def _apply_nominal_op(self, prog: ChainProgram, reg: int, m: _AxisModel, source: int,
                          scale: float, pre: bool) -> None:  # fmt: skip
        """`_apply_nominal` (or its left-multiplying form in the Jacobian) as program ops."""
        if m.rotary:
            if pre:
                prog.pre_translate(reg, -m.pivot)
                prog.pre_rotate(reg, m.base_axis, source, m.column, scale)
                prog.pre_translate(reg, m.pivot)
            else:
                prog.translate(reg, m.pivot)
                prog.rotate(reg, m.base_axis, source, m.column, scale)
                prog.translate(reg, -m.pivot)
        elif pre:
            prog.pre_translate_along(reg, m.base_axis, source, m.column, scale)
        else:
            prog.translate_along(reg, m.base_axis, source, m.column, scale)

    def _residual_twist_program(self) -> ChainProgram:
        """Registers: 0 nominal T_wt(q_desired), 1 T_bw, 2 T_bt (q_command). Sources:
        0 q_desired, 1 q_command, then e (N, 6) of each axis in `_with_components`."""
        prog = ChainProgram(3)
        prog.constant(0, self._setup_inv)
        for m in self._order:
            self._apply_nominal_op(prog, 0, m, 0, m.sign_in_chain * m.direction, pre=False)
        prog.translate(0, self._tool_offset)
        e_source = {m.letter: 2 + i for i, m in enumerate(self._with_components)}

        def actual(reg: int, m: _AxisModel) -> None:
            if m.location is not None:
                prog.apply_constant(reg, m.location)
            if m.rotary:
                prog.rotate(reg, m.base_axis, 1, m.column, m.direction)
                prog.translate(reg, -m.pivot)
            else:
                prog.translate_along(reg, m.base_axis, 1, m.column, m.direction)
            if m.has_components:
                # only the directions the calibration has: the others are zero, which the
                # numpy path skips (a zero is an exact no-op: t + 0, a rotation by 0)
                present = {c.direction for c in self.machine.calibration.components[m.letter]}
                for axis in range(3):
                    if axis in present:
                        prog.translate_along(reg, axis, e_source[m.letter], axis, 1.0)
                for axis in range(3):
                    if 3 + axis in present:
                        prog.rotate(reg, axis, e_source[m.letter], 3 + axis, 1.0)

        prog.identity(1)
        for m in self._wp_from_base:
            actual(1, m)
        prog.apply_constant(1, self.machine.setup)
        prog.identity(2)
        for m in self._tool_from_base:
            actual(2, m)
        prog.translate(2, self._tool_offset)
        prog.relative(1, 1, 2)
        prog.relative(0, 0, 1)
        prog.twist(0)
        return prog

    def _body_jacobian_program(self) -> ChainProgram:
        """Register 0: Q, the product of the factors right of the current one; source 0 q."""
        prog = ChainProgram(1)
        prog.constant(0, self._tool)
        n = len(self.axes)
        for m in reversed(self._order):
            c = m.sign_in_chain * m.direction
            prog.jacobian_column(0, m.column, n, m.screw, c)
            self._apply_nominal_op(prog, 0, m, 0, c, pre=True)
        return prog

    # -- unit conversion -------------------------------------------------------------------
    def to_internal(self, commands: Array) -> Array:
        """(N, n) mm/deg -> mm/rad."""
        return np.asarray(commands, dtype=float) * self.machine.to_internal()

    def to_commands(self, q: Array) -> Array:
        """(N, n) mm/rad -> mm/deg."""
        return np.asarray(q, dtype=float) / self.machine.to_internal()
