"""Large windows take their determined points out of the L1 stages: the same optimum as the
whole LP (checked against it, and through the global two-phase oracle of test_chains)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import solver.lp.window as window
from solver.lp import solve
from tests.solver.lp.paths import objective
from tests.solver.lp.test_chains import _relaxed_path


@pytest.mark.parametrize("seed", range(4))
def test_fixing_determined_points_keeps_the_optimum(seed: int, monkeypatch: pytest.MonkeyPatch
                                                     ) -> None:  # fmt: skip
    p, A, b = _relaxed_path(seed)
    used: list[bool] = []
    orig = window._l1_determined

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        d = orig(*args, **kwargs)
        used.append(d is not None)
        return d

    monkeypatch.setattr(window, "_l1_determined", spy)
    fixed = solve(p)
    assert any(used)  # the large window went through the fixing
    monkeypatch.setattr(window, "FIX_MIN", 10**9)  # the whole LP only
    whole = solve(p)
    S = p.row_scale
    res_f = S * (np.einsum("kij,kj->ki", A, fixed.delta) - b)
    res_w = S * (np.einsum("kij,kj->ki", A, whole.delta) - b)
    assert float(np.sum(res_f**2)) == pytest.approx(float(np.sum(res_w**2)), rel=1e-9)
    assert objective(p, fixed.delta) == pytest.approx(objective(p, whole.delta), rel=1e-9)
    np.testing.assert_array_equal(fixed.status, whole.status)


def test_fixed_values_that_break_a_rule_are_given_up(monkeypatch: pytest.MonkeyPatch) -> None:
    # the arguments of a real call, then the same with every target moved by 1: no monotone
    # chain admits the determined values then, so the fixing answers None (the whole LP decides)
    p = _relaxed_path(0)[0]
    seen: list[tuple[Any, ...]] = []
    orig = window._l1_determined

    def spy(*args):  # type: ignore[no-untyped-def]
        seen.append(args)
        return orig(*args)

    monkeypatch.setattr(window, "_l1_determined", spy)
    solve(p)
    args = list(seen[0])
    assert orig(*args) is not None
    rhs = np.asarray(args[3])  # (data, idx, Ept, rhs, ...)
    args[3] = rhs + np.where(np.arange(rhs.size) % 2 == 0, 1.0, -1.0)
    assert orig(*args) is None


def test_a_window_whose_points_are_all_determined(monkeypatch: pytest.MonkeyPatch) -> None:
    # every axis reached at every point (square systems): the L1 stage has no free variable
    # left, which the fixing answers alone (an empty LP is not asked for)
    from solver.lp import CompensationLP

    rng = np.random.default_rng(8)
    N, n = 150, 2
    nominal = np.zeros((N, n))
    nominal[:5, 0] = np.arange(5.0)
    nominal[5:, 0] = 4.0  # idle from here on: monotone
    nominal[:, 1] = np.cumsum(rng.uniform(0.5, 1.0, N))
    A = np.zeros((N, n, n))
    A[:, 0, 0] = 1.0
    A[:, 1, 1] = rng.uniform(0.5, 1.5, N)
    A[:, 1, 0] = rng.uniform(-0.5, 0.5, N)
    b = np.stack([0.01 * np.sin(np.arange(N) / 3.0), 0.01 * rng.normal(size=N)], axis=1)
    box = np.full((N, n), 0.05)
    p = CompensationLP(A, b, np.ones(n), np.full(n, 1e-9), np.ones(n), -box, box, nominal,
                       True, "monotone")  # fmt: skip
    fixed = solve(p)
    assert fixed.general.any()
    monkeypatch.setattr(window, "FIX_MIN", 10**9)
    whole = solve(p)
    assert objective(p, fixed.delta) == pytest.approx(objective(p, whole.delta), rel=1e-9)
    np.testing.assert_allclose(fixed.delta, whole.delta, atol=1e-9)
