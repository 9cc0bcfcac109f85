"""Kinematics against independent computations: finite differences, closed forms, a naive chain."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from solver.kinematics import Kinematics
from solver.machine import Machine, machine_from_dict
from solver.transforms import inverse, rotation_vector
from tests.solver.conftest import demo_dict, random_commands, random_machine_dict

TOPOLOGIES = ["wCBXbZYt", "wCAYbXZt", "wXYbZt", "wbXYZBCt", "wZbXYACt", "wYbXZBt", "wCYbXZt"]


def _naive_pose(machine: Machine, commands: np.ndarray, with_errors: bool) -> np.ndarray:
    """T_wt of one point written out literally from kinematics.md with scipy rotations."""

    def trans(v: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = v
        return T

    def rot(rotvec: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
        return T

    def rxyz(a: float, b: float, c: float) -> np.ndarray:
        return rot(np.array([a, 0, 0])) @ rot(np.array([0, b, 0])) @ rot(np.array([0, 0, c]))

    def axis_T(letter: str) -> np.ndarray:
        ax = machine.axes[letter]
        col = machine.axis_names.index(letter)
        qc = commands[col]
        p = np.array(ax.pivot)
        cal = machine.calibration
        loc = cal.location[letter] if with_errors else np.zeros(6)
        e = (
            cal.component_errors(letter, np.array([qc]))[0][0]
            if with_errors
            else np.zeros(6)
        )
        if ax.rotary:
            M = rot(ax.unit * ax.direction * np.deg2rad(qc))
        else:
            M = trans(ax.unit * ax.direction * qc)
        E = trans(e[:3]) @ rxyz(*e[3:])
        return trans(p + loc[:3]) @ rxyz(*loc[3:]) @ M @ trans(-p) @ E

    T_bw = np.eye(4)
    for a in machine.topology.workpiece_from_base:
        T_bw = T_bw @ axis_T(a)
    T_bw = T_bw @ machine.setup
    T_bt = np.eye(4)
    for a in machine.topology.tool_from_base:
        T_bt = T_bt @ axis_T(a)
    T_bt = T_bt @ trans(machine.tool_offset)
    return np.linalg.inv(T_bw) @ T_bt


@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_poses_equal_naive_chain(topology: str) -> None:
    rng = np.random.default_rng(1)
    m = machine_from_dict(random_machine_dict(rng, topology))
    k = Kinematics(m)
    cmd = random_commands(rng, m, 20)
    nom = k.nominal_pose(k.to_internal(cmd))
    act, _ = k.actual_pose(k.to_internal(cmd))
    for i in range(len(cmd)):
        np.testing.assert_allclose(nom[i], _naive_pose(m, cmd[i], False), atol=1e-10)
        np.testing.assert_allclose(act[i], _naive_pose(m, cmd[i], True), atol=1e-10)


def _fd_jacobian(k: Kinematics, q: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """Five-point central differences of the body twist of T_nom (truncation ~h^4)."""
    T0inv = inverse(k.nominal_pose(q))
    n = q.shape[1]
    J = np.zeros((q.shape[0], 6, n))

    def body(dq: np.ndarray) -> np.ndarray:
        T = T0inv @ k.nominal_pose(q + dq)
        return np.concatenate([T[:, :3, 3], rotation_vector(T[:, :3, :3])], axis=1)

    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        J[:, :, i] = (-body(2 * e) + 8 * body(e) - 8 * body(-e) + body(-2 * e)) / (12 * h)
    return J


@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_jacobian_equals_finite_differences(topology: str) -> None:
    rng = np.random.default_rng(2)
    m = machine_from_dict(random_machine_dict(rng, topology))
    k = Kinematics(m)
    q = k.to_internal(random_commands(rng, m, 30))
    J = k.jacobian(q)
    Jfd = _fd_jacobian(k, q)
    scale = np.maximum(1.0, np.abs(J))
    assert np.max(np.abs(J - Jfd) / scale) < 1e-9
    # written into a given (here NaN-filled) array: every entry, the same values
    out = np.full(J.shape, np.nan)
    assert k.jacobian(q, out=out) is out
    assert np.array_equal(out, J)


def test_zero_errors_give_zero_twist() -> None:
    rng = np.random.default_rng(3)
    d = random_machine_dict(rng)
    d["errors"] = {}
    k = Kinematics(machine_from_dict(d))
    t, outside = k.error_twist(k.to_internal(random_commands(rng, k.machine, 100)))
    assert np.max(np.abs(t)) < 1e-12
    assert not outside.any()


@given(
    gamma=st.floats(-1e-3, 1e-3),
    y=st.floats(-300, 300),
    others=st.lists(st.floats(-100, 100), min_size=4, max_size=4),
)
@settings(max_examples=50, deadline=None)
def test_ec0y_squareness_closed_form(gamma: float, y: float, others: list[float]) -> None:
    """EC0Y = gamma: Delta T = Trans(-y) Rz(gamma) Trans(y) whatever the other axes."""
    d = demo_dict()
    d["errors"] = {"EC0Y": gamma}
    k = Kinematics(machine_from_dict(d))
    x, z, b, c = others
    cmd = np.array([[x, y, z, b, c]])
    t, _ = k.error_twist(k.to_internal(cmd))
    expected = [-y * np.sin(gamma), y * (np.cos(gamma) - 1), 0, 0, 0, gamma]
    np.testing.assert_allclose(t[0], expected, atol=1e-12)


def test_ex0c_offset_closed_form() -> None:
    """EX0C = dx: the C axis line is shifted; tip error is -R_wt^T applied to the shift seen from
    the workpiece: Delta T translation = -(Rot_C(-c) ... ) computed by hand for B = 0."""
    d = demo_dict()
    dx = 0.01
    d["errors"] = {"EX0C": dx}
    k = Kinematics(machine_from_dict(d))
    c_deg = 30.0
    cmd = np.array([[100.0, 50.0, -20.0, 0.0, c_deg]])
    t, _ = k.error_twist(k.to_internal(cmd))
    # T_C act = Trans(dx e_x) M_C: workpiece displaced by +dx along base x, so the tool seen from
    # the workpiece moves by -dx along base x, which in the (unrotated) tool frame is (-dx, 0, 0).
    np.testing.assert_allclose(t[0], [-dx, 0, 0, 0, 0, 0], atol=1e-12)


def test_eaV_row_vanishes_at_b_zero(demo_machine: Machine) -> None:
    k = Kinematics(demo_machine)
    rng = np.random.default_rng(4)
    cmd = random_commands(rng, demo_machine, 50)
    cmd[:, 3] = 0.0
    J = k.jacobian(k.to_internal(cmd))
    assert np.max(np.abs(J[:, 3, :])) < 1e-15
    cmd[:, 3] = 10.0
    J = k.jacobian(k.to_internal(cmd))
    assert np.min(np.max(np.abs(J[:, 3, :]), axis=1)) > 0.1


def test_outside_calibration_is_flagged() -> None:
    d = demo_dict()
    d["errors"] = {"EZX": {"positions": [-100, 0, 100], "values": [0.001, 0.0, 0.002]}}
    k = Kinematics(machine_from_dict(d))
    cmd = np.array([[50.0, 0, 0, 0, 0], [150.0, 0, 0, 0, 0], [-101.0, 0, 0, 0, 0]])
    t, outside = k.error_twist(k.to_internal(cmd))
    assert outside.tolist() == [False, True, True]
    # X is on the workpiece branch (direction -1), so the tool relative to the workpiece sees -EZX
    np.testing.assert_allclose(t[:, 2], [-0.001, -0.002, -0.001], atol=1e-12)


def test_batched_matches_pointwise(demo_machine: Machine) -> None:
    k = Kinematics(demo_machine)
    rng = np.random.default_rng(5)
    q = k.to_internal(random_commands(rng, demo_machine, 64))
    t_all, _ = k.error_twist(q)
    J_all = k.jacobian(q)
    for i in range(0, 64, 7):
        t_i, _ = k.error_twist(q[i : i + 1])
        np.testing.assert_array_equal(t_all[i], t_i[0])
        np.testing.assert_array_equal(J_all[i], k.jacobian(q[i : i + 1])[0])
