"""The compiled kinematic-chain kernel (solver/_chain.c) against the numpy chain and a naive
product of 4 x 4 matrices."""

from __future__ import annotations

import numpy as np
import pytest

from solver import chain_program
from solver.chain_program import ChainProgram
from solver.kinematics import Kinematics
from solver.machine import machine_from_dict
from solver.transforms import rotation_vector
from tests.solver.conftest import random_commands, random_machine_dict
from tests.solver.test_kinematics import TOPOLOGIES, _naive_pose


def test_compiled_kernel_is_built() -> None:
    # `pip install` builds it; without it every chain falls back to numpy (slower, same values)
    assert chain_program.COMPILED
    rng = np.random.default_rng(0)
    assert Kinematics(machine_from_dict(random_machine_dict(rng))).compiled


@pytest.mark.parametrize("topology", TOPOLOGIES)
@pytest.mark.parametrize("spread", [1e-4, 1.0, 150.0])
def test_twist_matches_numpy_chain(topology: str, spread: float) -> None:
    """Small residuals (the series branch of the rotation vector), large ones (atan2) and
    rotations near pi (the symmetric-part branch)."""
    rng = np.random.default_rng(7)
    m = machine_from_dict(random_machine_dict(rng, topology))
    k = Kinematics(m)
    cmd = random_commands(rng, m, 3000)
    q = k.to_internal(cmd)
    q2 = k.to_internal(cmd + rng.normal(0.0, spread, cmd.shape))
    got, out_c = k.residual_twist(q, q2)
    ref, out_n = k.residual_twist_numpy(q, q2)
    np.testing.assert_array_equal(out_c, out_n)
    # the two differ only by the last bits of sin / cos
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-13)
    if spread == 150.0 and any(m.axes[a].rotary for a in k.axes):
        angle = np.linalg.norm(got[:, 3:], axis=1)
        assert np.count_nonzero(angle > np.arccos(-0.99)) > 10  # the near-pi branch


@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_twist_equals_naive_product(topology: str) -> None:
    rng = np.random.default_rng(3)
    m = machine_from_dict(random_machine_dict(rng, topology))
    k = Kinematics(m)
    cmd = random_commands(rng, m, 30)
    twist, _ = k.error_twist(k.to_internal(cmd))
    for i in range(len(cmd)):
        D = np.linalg.inv(_naive_pose(m, cmd[i], False)) @ _naive_pose(m, cmd[i], True)
        np.testing.assert_allclose(twist[i, :3], D[:3, 3], atol=1e-10)
        np.testing.assert_allclose(twist[i, 3:], rotation_vector(D[:3, :3]), atol=1e-13)


@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_jacobian_matches_numpy_chain(topology: str) -> None:
    rng = np.random.default_rng(5)
    m = machine_from_dict(random_machine_dict(rng, topology))
    k = Kinematics(m)
    q = k.to_internal(random_commands(rng, m, 2000))
    np.testing.assert_allclose(k.jacobian(q), k.jacobian_numpy(q), rtol=1e-12, atol=1e-12)
    out = np.full((2000, 6, len(k.axes)), np.nan)
    k.jacobian(q, out=out)
    assert np.isfinite(out).all()  # every entry written
    strided = np.full((2000, 6, 2 * len(k.axes)), np.nan)[:, :, ::2]
    k.jacobian(q, out=strided)  # not contiguous: the numpy chain writes it
    np.testing.assert_allclose(strided, out, rtol=1e-12, atol=1e-12)


def test_program_ops_match_pose_methods() -> None:
    """Each opcode against its definition as a 4 x 4 product, one op at a time."""
    rng = np.random.default_rng(11)
    N = 50
    x = rng.normal(size=(N, 3))
    T0 = np.eye(4)
    T0[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    T0[:3, 3] = rng.normal(size=3)
    C = np.eye(4)
    C[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    C[:3, 3] = [0.0, 2.0, -1.0]
    v = np.array([1.5, 0.0, -0.25])

    def rot(axis: int, a: float) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        i, j = ((1, 2), (2, 0), (0, 1))[axis]
        R = np.eye(4)
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        return R

    def trans(t: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = t
        return T

    e = np.eye(3)
    cases = [
        (lambda p: p.translate(0, v), lambda k: T0 @ trans(v)),
        (lambda p: p.translate_along(0, 1, 0, 2, 0.5), lambda k: T0 @ trans(0.5 * x[k, 2] * e[1])),
        (lambda p: p.rotate(0, 2, 0, 1, -2.0), lambda k: T0 @ rot(2, -2.0 * x[k, 1])),
        (lambda p: p.apply_constant(0, C), lambda k: T0 @ C),
        (lambda p: p.pre_translate(0, v), lambda k: trans(v) @ T0),
        (lambda p: p.pre_translate_along(0, 0, 0, 0, 3.0),
         lambda k: trans(3.0 * x[k, 0] * e[0]) @ T0),
        (lambda p: p.pre_rotate(0, 1, 0, 2, 1.0), lambda k: rot(1, x[k, 2]) @ T0),
    ]  # fmt: skip
    for build, want in cases:
        prog = ChainProgram(2)
        prog.constant(0, T0)
        build(prog)
        prog.identity(1)
        prog.relative(1, 1, 0)  # I^-1 T = T: the pose itself, as a twist of itself
        out = np.empty((N, 6))
        prog.twist(1)
        prog.run((x,), out)
        for k in range(N):
            W = want(k)
            np.testing.assert_allclose(out[k, :3], W[:3, 3], atol=1e-14)
            np.testing.assert_allclose(out[k, 3:], rotation_vector(W[:3, :3]), atol=1e-12)


def test_bad_programs_are_refused() -> None:
    x = np.zeros((4, 3))
    out = np.zeros((4, 6))
    prog = ChainProgram(1)
    prog.rotate(0, 0, 1, 0, 1.0)  # source 1 does not exist
    with pytest.raises(ValueError, match="op 0"):
        prog.run((x,), out)
    prog = ChainProgram(1)
    prog.translate_along(0, 0, 0, 3, 1.0)  # column 3 of a 3-column source
    with pytest.raises(ValueError, match="op 0"):
        prog.run((x,), out)
    prog = ChainProgram(1)
    prog.twist(0, at=1)  # 1 + 6 > 6 columns
    with pytest.raises(ValueError, match="op 0"):
        prog.run((x,), out)
    prog = ChainProgram(1)
    prog.twist(0)
    with pytest.raises(ValueError, match="rows"):
        prog.run((np.zeros((5, 3)),), out)
    with pytest.raises(TypeError, match="out"):
        prog.run((x,), np.zeros((4, 6), dtype=np.float32))
    with pytest.raises(ValueError):
        ChainProgram(9)
