"""The closed-form post-processor against the core's forward kinematics."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from solver.api import load_machine
from solver.demo.inverse import inverse_kinematics
from solver.kinematics import Kinematics
from solver.machine import Machine


def _random_commands(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([
        rng.uniform(-300, 300, (n, 3)), rng.uniform(-30, 120, n), rng.uniform(-720, 720, n)
    ])  # fmt: skip


def _round_trip(machine: Machine, q: np.ndarray, c_start: float = 0.0) -> tuple[float, np.ndarray]:
    k = Kinematics(machine)
    T = k.nominal_pose(k.to_internal(q))
    out = inverse_kinematics(machine, T[:, :3, 2], T[:, :3, 3], c_start=c_start)
    T2 = k.nominal_pose(k.to_internal(out))
    # tool axis (third column) and tip: the roll about the tool axis is not a machine DOF
    return float(np.abs(T2[:, :3, 2:] - T[:, :3, 2:]).max()), out


def test_round_trip_tool_axis_and_tip(machine: Machine) -> None:
    q = _random_commands(np.random.default_rng(7), 400)
    err, out = _round_trip(machine, q)
    assert err < 1e-9
    lo, hi = machine.limits()
    assert np.all(out[:, 3] >= lo[3] - 1e-9) and np.all(out[:, 3] <= hi[3] + 1e-9)


def test_round_trip_commands_one_point_at_a_time(machine: Machine) -> None:
    # starting from the original C, the nearest branch is the original commands themselves
    rng = np.random.default_rng(8)
    q = _random_commands(rng, 100)
    q[:, 3] = rng.uniform(1.0, 120.0, 100)  # B > 0: the other branch (-B) would need C + 180
    for row in q:
        err, out = _round_trip(machine, row[None, :], c_start=row[4])
        assert err < 1e-9
        np.testing.assert_allclose(out[0], row, atol=1e-9)


def test_c_is_unwound_continuously(machine: Machine) -> None:
    # a tool axis circling the C axis: C must grow through 360 deg without jumps
    phi = np.radians(np.arange(0.0, 721.0, 5.0))
    axes = np.column_stack([np.sin(0.5) * np.cos(phi), np.sin(0.5) * np.sin(phi),
                            np.full_like(phi, np.cos(0.5))])  # fmt: skip
    out = inverse_kinematics(machine, axes, np.tile([10.0, 20.0, 30.0], (len(phi), 1)))
    assert np.all(np.abs(np.diff(out[:, 4])) < 5.0 + 1e-9)
    assert out[-1, 4] - out[0, 4] == pytest.approx(720.0)


def test_pole_holds_the_previous_c(machine: Machine) -> None:
    out = inverse_kinematics(machine, [[0.0, 0.0, 1.0]], [[1.0, 2.0, 3.0]], c_start=30.0)
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    # the table turned by C = 30 deg: the tip in machine axes is the tip rotated back by C
    np.testing.assert_allclose(out[0], [c + 2 * s, -s + 2 * c, 3.0, 0.0, 30.0], atol=1e-12)


def test_other_axis_directions(machine_data: dict[str, Any]) -> None:
    data = copy.deepcopy(machine_data)
    for a, s in (("X", 1), ("B", 1), ("C", 1), ("Y", -1)):
        data["axes"][a]["direction"] = s
    data["axes"]["B"]["min"], data["axes"]["B"]["max"] = -120, 30
    m = load_machine(data)
    q = _random_commands(np.random.default_rng(9), 200)
    q[:, 3] = -q[:, 3] + 0.0
    q[:, 3] = np.clip(q[:, 3], -120, 30)
    err, _ = _round_trip(m, q)
    assert err < 1e-9


@pytest.mark.parametrize("change", ["pivot", "offset", "topology"])
def test_refuses_machines_without_the_closed_form(machine_data: dict[str, Any],
                                                  change: str) -> None:  # fmt: skip
    data = copy.deepcopy(machine_data)
    if change == "pivot":
        data["axes"]["B"]["pivot"] = [0.0, 0.0, 50.0]
    elif change == "offset":
        data["tool"]["offset"] = [0.0, 0.0, -100.0]
    else:
        data["topology"] = "wCBYbXZt"  # B and C on the Y slide: another chain
    with pytest.raises(ValueError):
        inverse_kinematics(load_machine(data), [[0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0]])
