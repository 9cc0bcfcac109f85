"""Direction constraints: rules, no reversal after solve, hold / free / monotone policies."""

from __future__ import annotations

import numpy as np
import pytest

from solver.lp import solve
from solver.lp.direction import step_rules, violations
from solver.lp.fastpath import fast_path
from tests.solver.lp.oracles import reversals
from tests.solver.lp.paths import reversing_path

TOL = 1e-9


def test_monotone_rule_inherits_previous_then_following_direction() -> None:
    nominal = np.array([[0.0, 5.0, 1.0], [0.0, 4.0, 1.0], [0.0, 4.0, 1.0], [0.0, 4.0, 2.0]])
    # axis 0 never moves (hold); axis 1: down, idle, idle (idle steps continue down);
    # axis 2: idle, idle, up (leading idle steps take the following direction: up).
    r = step_rules(nominal, "monotone")
    np.testing.assert_array_equal(r.hold[:, 0], [True, True, True])
    np.testing.assert_array_equal(r.sign[:, 1], [-1, -1, -1])
    np.testing.assert_array_equal(r.const[:, 1], [-1, 0, 0])
    np.testing.assert_array_equal(r.sign[:, 2], [1, 1, 1])
    assert not r.hold[:, 1:].any()
    free = step_rules(nominal, "free")
    np.testing.assert_array_equal(free.sign[:, 2], [0, 0, 1])
    assert not free.hold.any()
    hold = step_rules(nominal, "hold")
    np.testing.assert_array_equal(hold.hold[:, 2], [True, True, False])


def test_violation_check_follows_the_sign_rule() -> None:
    nominal = np.array([[0.0], [1.0], [1.0], [0.5]])
    r = step_rules(nominal, "monotone")
    ok = np.array([[0.0], [-1.0], [-0.5], [-0.5]])  # steps 0, +0.5 (idle creeps on), -0.5
    assert not violations(r, ok).any()
    bad = np.array([[0.0], [-1.0], [-1.1], [-1.1]])  # the idle step moves backwards
    np.testing.assert_array_equal(violations(r, bad)[:, 0], [False, True, False])


@pytest.mark.parametrize("policy", ["monotone", "hold", "free"])
@pytest.mark.parametrize("seed", range(4))
def test_no_reversal_remains_after_solve(policy: str, seed: int) -> None:
    p = reversing_path(np.random.default_rng(seed), 200, policy=policy, idle_axis=seed % 5)
    fast = fast_path(p.A, p.b, p.row_scale, p.weights)
    before = reversals(p.nominal, fast.delta, policy, TOL)
    sol = solve(p)
    assert reversals(p.nominal, sol.delta, policy, TOL) == 0
    if before:
        assert sol.general.any()
        assert sol.reversal_held.any()
    assert np.all(sol.delta >= p.lower) and np.all(sol.delta <= p.upper)
    # Full-rank points: compensated exactly when every row is within tolerance, else the
    # direction rules forced a residual (status 2), never "singular".
    met = np.all(np.abs(sol.residual) <= p.row_tol, axis=1)
    np.testing.assert_array_equal(sol.status == 0, met)
    assert not np.any(sol.status == 1)
    assert np.all(sol.general[sol.status == 2])


def test_hold_keeps_idle_axes_constant_and_free_lets_them_move() -> None:
    idle = 2
    p = reversing_path(np.random.default_rng(3), 150, policy="hold", idle_axis=idle)
    held = solve(p)
    assert np.ptp(held.delta[:, idle]) <= 2 * TOL
    free = solve(type(p)(**{**p.__dict__, "idle_policy": "free"}))
    assert np.ptp(free.delta[:, idle]) > 1e-3  # the per-point optimum uses the idle axis
    # "free" imposes less, so its optimum can only be cheaper.
    w = p.weights
    assert np.sum(np.abs(free.delta) * w) <= np.sum(np.abs(held.delta) * w) * (1 + 1e-9)


def test_direction_constraints_off_gives_the_per_point_optimum() -> None:
    p = reversing_path(np.random.default_rng(9), 120)
    q = type(p)(**{**p.__dict__, "direction_constraints": False})
    sol = solve(q)
    fast = fast_path(q.A, q.b, q.row_scale, q.weights)
    np.testing.assert_array_equal(sol.delta, fast.delta)
    assert not sol.general.any() and not sol.reversal_held.any()
