"""Pose programs for the compiled kinematic-chain kernel (`solver/_chain.c`).

`Kinematics` describes its chain as a list of pose operations; `ChainProgram` holds such a list
in the kernel's encoding (int32 ops (n_ops, 5), float64 constants (n_ops, 16)) and runs it over
the points of a batch with the GIL released. Every opcode is the per-point form of one method of
`solver.poses.Poses` with the same floating-point operations in the same order, so the numpy
implementation stays the reference (tests/solver/test_chain_program.py compares both).

When the extension was not built (a source tree without `pip install`), `COMPILED` is False and
`Kinematics` uses numpy; `vecomp --version` says which.
"""

from __future__ import annotations

import numpy as np

from solver.transforms import Array

try:
    from solver import _chain  # type: ignore[attr-defined]

    COMPILED = True
except ImportError:  # pragma: no cover - exercised only in an unbuilt source tree
    _chain = None
    COMPILED = False

IDENTITY = 0
CONST = 1
TRANSLATE = 2
TRANSLATE_ALONG = 3
ROTATE = 4
APPLY_CONST = 5
PRE_TRANSLATE = 6
PRE_TRANSLATE_ALONG = 7
PRE_ROTATE = 8
RELATIVE = 9
JACOBIAN_COLUMN = 10
TWIST = 11

MAX_REGS = 8


class ChainProgram:
    """A pose program being built, then run: `n_regs` pose registers, per-point operands
    read from `sources` (a tuple of (N, cols) float64 arrays given to `run`)."""

    def __init__(self, n_regs: int) -> None:
        if not 1 <= n_regs <= MAX_REGS:
            raise ValueError(f"n_regs must be 1..{MAX_REGS}")
        self.n_regs = n_regs
        self._ops: list[tuple[int, int, int, int, int]] = []
        self._consts: list[Array] = []
        self._frozen: tuple[Array, Array] | None = None

    def _add(self, code: int, reg: int, a: int = 0, b: int = 0, c: int = 0,
             consts: Array | tuple[float, ...] = ()) -> None:  # fmt: skip
        row = np.zeros(16)
        vals = np.asarray(consts, dtype=float).reshape(-1)
        row[: vals.size] = vals
        self._ops.append((code, reg, a, b, c))
        self._consts.append(row)
        self._frozen = None

    # -- the operations (see solver/_chain.c) ----------------------------------------------
    def identity(self, reg: int) -> None:
        self._add(IDENTITY, reg)

    def constant(self, reg: int, T: Array) -> None:
        """reg = T (4, 4)."""
        self._add(CONST, reg, consts=np.concatenate([T[:3, :3].reshape(-1), T[:3, 3]]))

    def translate(self, reg: int, v: Array) -> None:
        """reg @ Trans(v), v (3,) mm."""
        self._add(TRANSLATE, reg, consts=v)

    def translate_along(self, reg: int, axis: int, source: int, col: int, scale: float) -> None:
        """reg @ Trans(scale * sources[source][:, col] e_axis)."""
        self._add(TRANSLATE_ALONG, reg, axis, source, col, (scale,))

    def rotate(self, reg: int, axis: int, source: int, col: int, scale: float) -> None:
        """reg @ Rot(e_axis, scale * sources[source][:, col]) (rad)."""
        self._add(ROTATE, reg, axis, source, col, (scale,))

    def apply_constant(self, reg: int, T: Array) -> None:
        """reg @ T, T (4, 4)."""
        self._add(APPLY_CONST, reg, consts=T)

    def pre_translate(self, reg: int, v: Array) -> None:
        """Trans(v) @ reg."""
        self._add(PRE_TRANSLATE, reg, consts=v)

    def pre_translate_along(self, reg: int, axis: int, source: int, col: int,
                            scale: float) -> None:  # fmt: skip
        """Trans(scale * x e_axis) @ reg."""
        self._add(PRE_TRANSLATE_ALONG, reg, axis, source, col, (scale,))

    def pre_rotate(self, reg: int, axis: int, source: int, col: int, scale: float) -> None:
        """Rot(e_axis, scale * x) @ reg."""
        self._add(PRE_ROTATE, reg, axis, source, col, (scale,))

    def relative(self, dst: int, a: int, b: int) -> None:
        """dst = a^-1 @ b."""
        self._add(RELATIVE, dst, a, b)

    def jacobian_column(self, reg: int, col: int, n_axes: int, screw: Array, c: float) -> None:
        """Column col of the (6, n_axes) block of out: c Ad(reg^-1) screw = c [R^T (v - t x w);
        R^T w], screw = [v, w] (6,)."""
        self._add(JACOBIAN_COLUMN, reg, col, n_axes, 0, np.concatenate([screw, [c]]))

    def twist(self, reg: int, at: int = 0) -> None:
        """out[:, at:at + 6] = [t, rotation vector of R] of reg."""
        self._add(TWIST, reg, at)

    # -- running ---------------------------------------------------------------------------
    def arrays(self) -> tuple[Array, Array]:
        """The encoded program: ops (n_ops, 5) int32, consts (n_ops, 16) float64."""
        if self._frozen is None:
            ops = np.array(self._ops, dtype=np.int32).reshape(-1, 5)
            consts = np.array(self._consts, dtype=float).reshape(-1, 16)
            self._frozen = (ops, consts)
        return self._frozen

    def run(self, sources: tuple[Array, ...], out: Array) -> None:
        """Runs the program on every point: sources (N, cols) float64, out (N, width) float64
        C-contiguous, written in place. The GIL is released while it runs."""
        if _chain is None:
            raise RuntimeError("the compiled kernel solver._chain is not built")
        ops, consts = self.arrays()
        srcs = tuple(np.ascontiguousarray(s, dtype=float) for s in sources)
        _chain.run(ops, consts, srcs, out, self.n_regs)
