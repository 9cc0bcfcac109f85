"""Batched rigid transforms as (..., 4, 4) homogeneous matrices, and twists (mm, rad).

A twist here is a 6-vector [vx, vy, vz, wx, wy, wz]: translation first, rotation second, as in
the volumetric error twist [EXV, EYV, EZV, EAV, EBV, ECV] of `kinematics.md`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[Any]

_UNIT = {"x": 0, "y": 1, "z": 2}


def identity(batch: tuple[int, ...] = ()) -> Array:
    """Identity transforms of shape batch + (4, 4)."""
    out = np.zeros((*batch, 4, 4))
    out[..., [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    return out


def translation(v: Array) -> Array:
    """Trans(v) for v of shape (..., 3) in mm -> (..., 4, 4)."""
    v = np.asarray(v, dtype=float)
    out = identity(v.shape[:-1])
    out[..., :3, 3] = v
    return out


def rotation_about(axis: int, angle: Array) -> Array:
    """Exact rotation about base axis 0=x, 1=y, 2=z by `angle` (rad, shape (...)) -> (..., 4, 4)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = identity(angle.shape)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rotation_xyz(abc: Array) -> Array:
    """R(a, b, c) = Rot_x(a) Rot_y(b) Rot_z(c) for abc of shape (..., 3) in rad -> (..., 4, 4)."""
    abc = np.asarray(abc, dtype=float)
    return (
        rotation_about(0, abc[..., 0])
        @ rotation_about(1, abc[..., 1])
        @ rotation_about(2, abc[..., 2])
    )


def inverse(T: Array) -> Array:
    """Inverse of rigid transforms (..., 4, 4), using R^T rather than a general inverse."""
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def rotation_vector(R: Array) -> Array:
    """Rotation vector (matrix logarithm) of rotation matrices (..., 3, 3) -> (..., 3), rad.

    Uses atan2 of the skew part and the trace, which keeps full relative precision for the
    micro-radian rotations of error twists (arccos of the trace alone would not); angles near pi
    fall back to the symmetric part.
    """
    w = 0.5 * np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    s = np.linalg.norm(w, axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    theta = np.arctan2(s, c)
    small = s < 1e-300
    factor = np.where(small, 1.0, theta / np.where(small, 1.0, s))
    # theta / sin(theta) -> 1 + theta^2 / 6 for tiny angles; w is then already the rotation vector
    factor = np.where(s < 1e-8, 1.0 + theta * theta / 6.0, factor)
    out = w * factor[..., None]
    near_pi = c < -0.99
    if np.any(near_pi):
        out[near_pi] = _rotation_vector_near_pi(R[near_pi], theta[near_pi], w[near_pi])
    return out


def _rotation_vector_near_pi(R: Array, theta: Array, w: Array) -> Array:
    """Rotation vectors near pi, from the symmetric part (R + R^T)/2 = c I + (1 - c) k k^T."""
    out = np.empty((*R.shape[:-2], 3))
    for idx in range(R.shape[0]):
        B = 0.5 * (R[idx] + R[idx].T) - np.cos(theta[idx]) * np.eye(3)
        col = int(np.argmax(np.diag(B)))
        k = B[:, col] / np.sqrt(max(B[col, col], 1e-300))
        k = k / np.linalg.norm(k)
        if np.dot(k, w[idx]) < 0:
            k = -k
        out[idx] = k * theta[idx]
    return out


def twist_from_transform(T: Array) -> Array:
    """Error twist of small transforms (..., 4, 4): [translation, rotation vector] (mm, rad)."""
    return np.concatenate([T[..., :3, 3], rotation_vector(T[..., :3, :3])], axis=-1)
