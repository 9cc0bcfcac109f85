"""Batched rigid poses stored component-major: rotation R (3, 3, N) and translation t (3, N).

Right-multiplying by a rotation about a base axis mixes two columns of R; left-multiplying mixes
two rows of R and of t; translations only touch t. Done as whole-vector operations on the
contiguous length-N component arrays, these are the same floating-point operations as the matrix
products (minus the multiplications by 0 and 1) and several times faster than stacked 4 x 4
matmuls for N ~ 10^5..10^6.
"""

from __future__ import annotations

import numpy as np

from solver.transforms import Array

_PLANE = ((1, 2), (2, 0), (0, 1))  # rotation about x mixes (y, z), about y (z, x), about z (x, y)


class Poses:
    """N poses: R (3, 3, N), t (3, N) in mm."""

    __slots__ = ("R", "t")

    def __init__(self, R: Array, t: Array) -> None:
        self.R = R
        self.t = t

    @classmethod
    def identity(cls, n: int) -> Poses:
        R = np.zeros((3, 3, n))
        R[0, 0] = R[1, 1] = R[2, 2] = 1.0
        return cls(R, np.zeros((3, n)))

    @classmethod
    def constant(cls, T: Array, n: int) -> Poses:
        R = np.repeat(T[:3, :3, None], n, axis=2)
        return cls(R, np.repeat(T[:3, 3, None], n, axis=1))

    def __len__(self) -> int:
        return int(self.t.shape[1])

    def matrix(self) -> Array:
        """(N, 4, 4) homogeneous matrices."""
        out = np.zeros((len(self), 4, 4))
        out[:, :3, :3] = np.moveaxis(self.R, 2, 0)
        out[:, :3, 3] = self.t.T
        out[:, 3, 3] = 1.0
        return out

    def rotation_matrices(self) -> Array:
        """(N, 3, 3)."""
        return np.ascontiguousarray(np.moveaxis(self.R, 2, 0))

    def translations(self) -> Array:
        """(N, 3) mm."""
        return np.ascontiguousarray(self.t.T)

    # -- right multiplication: self @ X ----------------------------------------------------
    def translate(self, v: Array) -> None:
        """self @ Trans(v), v (3,) constant."""
        for k in range(3):
            if v[k] != 0.0:
                self.t += self.R[:, k] * v[k]

    def translate_along(self, axis: int, dist: Array) -> None:
        """self @ Trans(dist * e_axis), dist (N,) mm: adds a scaled column of R to t."""
        self.t += self.R[:, axis] * dist

    def rotate(self, axis: int, angle: Array) -> None:
        """self @ Rot(base axis, angle), angle (N,) rad."""
        i, j = _PLANE[axis]
        c, s = np.cos(angle), np.sin(angle)
        ci, cj = self.R[:, i].copy(), self.R[:, j].copy()
        self.R[:, i] = c * ci + s * cj
        self.R[:, j] = c * cj - s * ci

    def apply_constant(self, T: Array) -> None:
        """self @ T for a constant T (4, 4)."""
        R = self.R
        for k in range(3):
            if T[k, 3] != 0.0:
                self.t += R[:, k] * T[k, 3]
        out = np.empty_like(R)
        for b in range(3):
            col = out[:, b]
            col[...] = R[:, 0] * T[0, b]
            for k in (1, 2):
                if T[k, b] != 0.0:
                    col += R[:, k] * T[k, b]
        self.R = out

    # -- left multiplication: X @ self -----------------------------------------------------
    def pre_translate(self, v: Array) -> None:
        """Trans(v) @ self, v (3,) constant."""
        self.t += v[:, None]

    def pre_translate_along(self, axis: int, dist: Array) -> None:
        """Trans(dist * e_axis) @ self, dist (N,) mm."""
        self.t[axis] += dist

    def pre_rotate(self, axis: int, angle: Array) -> None:
        """Rot(base axis, angle) @ self, angle (N,) rad: mixes rows of R and t."""
        i, j = _PLANE[axis]
        c, s = np.cos(angle), np.sin(angle)
        ri, rj = self.R[i].copy(), self.R[j].copy()
        self.R[i] = c * ri - s * rj
        self.R[j] = s * ri + c * rj
        ti, tj = self.t[i].copy(), self.t[j].copy()
        self.t[i] = c * ti - s * tj
        self.t[j] = s * ti + c * tj

    # -- whole poses -----------------------------------------------------------------------
    def relative(self, other: Poses) -> Poses:
        """self^-1 @ other = (R^T R', R^T (t' - t))."""
        R1, R2 = self.R, other.R
        R = np.empty_like(R2)
        for a in range(3):
            for b in range(3):
                R[a, b] = R1[0, a] * R2[0, b] + R1[1, a] * R2[1, b] + R1[2, a] * R2[2, b]
        d = other.t - self.t
        t = np.stack([R1[0, a] * d[0] + R1[1, a] * d[1] + R1[2, a] * d[2] for a in range(3)])
        return Poses(R, t)

    def transpose_apply(self, v: Array) -> Array:
        """R^T v for v (3, N) or (3,): (3, N)."""
        vv = v if v.ndim == 2 else v[:, None]
        return np.stack(
            [self.R[0, a] * vv[0] + self.R[1, a] * vv[1] + self.R[2, a] * vv[2] for a in range(3)]
        )


def rotation_vector_soa(R: Array) -> Array:
    """Rotation vectors (3, N) of rotations R (3, 3, N); see transforms.rotation_vector."""
    from solver.transforms import rotation_vector

    w = 0.5 * np.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    if np.all(s < 1e-3) and np.all(c > 0):
        # small angles, the case of error twists: theta / sin(theta) by its series (exact to
        # double precision below 1e-3 rad with three terms)
        s2 = s * s
        factor = 1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0
        return w * factor
    return rotation_vector(np.moveaxis(R, 2, 0)).T
