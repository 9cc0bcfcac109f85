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


def _square_rows(rng: np.random.Generator, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two rows on two axes at every point (square, full rank: every point determined), the
    second axis moving forward; nominal (N, 2) gets its axis 1 here."""
    N = nominal.shape[0]
    nominal[:, 1] = np.cumsum(rng.uniform(0.5, 1.0, N))
    A = np.zeros((N, 2, 2))
    A[:, 0, 0] = 1.0
    A[:, 1, 1] = rng.uniform(0.5, 1.5, N)
    A[:, 1, 0] = rng.uniform(-0.5, 0.5, N)
    b = np.stack([0.01 * np.sin(np.arange(N) / 3.0), 0.01 * rng.normal(size=N)], axis=1)
    return A, b


def _l1_calls(p: Any, monkeypatch: pytest.MonkeyPatch) -> list[tuple[Any, ...]]:
    """The arguments of every `_l1_determined` call made while solving p."""
    seen: list[tuple[Any, ...]] = []
    orig = window._l1_determined

    def spy(*args):  # type: ignore[no-untyped-def]
        seen.append(args)
        return orig(*args)

    monkeypatch.setattr(window, "_l1_determined", spy)
    solve(p)
    return seen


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
    orig = window._l1_determined
    seen = _l1_calls(p, monkeypatch)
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
    A, b = _square_rows(rng, nominal)
    box = np.full((N, n), 0.05)
    p = CompensationLP(A, b, np.ones(n), np.full(n, 1e-9), np.ones(n), -box, box, nominal,
                       True, "monotone")  # fmt: skip
    fixed = solve(p)
    assert fixed.general.any()
    monkeypatch.setattr(window, "FIX_MIN", 10**9)
    whole = solve(p)
    assert objective(p, fixed.delta) == pytest.approx(objective(p, whole.delta), rel=1e-9)
    np.testing.assert_allclose(fixed.delta, whole.delta, atol=1e-9)


@pytest.mark.parametrize("miss, kept", [(5e-10, True), (5e-9, False)])
def test_a_rule_missed_within_dir_tol_by_the_fixed_values_is_absorbed(
    miss: float, kept: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The fixed values come from an interior-point phase 1: a rule from a fixed variable to a
    # free one pinned by its bounds (a point before any position is known: bounds 0) can miss
    # by ~1e-10, as on a 100,000-hole cycle. Within DIR_TOL the fixing still answers, the rule
    # kept to DIR_TOL as everywhere else; beyond it, it gives up as before (the whole LP decides).
    from solver.lp import CompensationLP
    from solver.lp.direction import DIR_TOL

    rng = np.random.default_rng(8)
    N, n = 150, 2
    nominal = np.zeros((N, n))
    nominal[120:, 0] = np.arange(1.0, 31.0)  # idle, then up: the idle steps may only go up
    A, b = _square_rows(rng, nominal)
    box = np.full((N, n), 0.05)
    lower, upper = -box, box.copy()
    A[0] = 0.0  # the first point: no equations, no correction
    lower[0] = upper[0] = 0.0
    p = CompensationLP(A, b, np.ones(n), np.full(n, 1e-9), np.ones(n), lower, upper, nominal,
                       True, "monotone")  # fmt: skip
    orig = window._l1_determined
    seen = _l1_calls(p, monkeypatch)
    args = next(list(a) for a in seen if np.asarray(a[1])[0] == 0)  # the window from point 0
    d0 = orig(*args)
    assert d0 is not None and d0[0] == 0.0 and d0[1] == 0.0
    # targets of point 1 that fix its axis-0 correction just below point 0's (the rule: up)
    Ept, rhs, row_point = args[2], np.array(args[3]), np.asarray(args[4])
    rows = np.flatnonzero(row_point == 1)
    x1 = np.array([-miss, d0[3]])
    rhs[rows] = Ept[rows][:, 2:4] @ x1
    args[3] = rhs
    d = orig(*args)
    if not kept:
        assert d is None
        return
    assert d is not None
    assert d[2] == pytest.approx(-miss, rel=1e-6) and d[0] == 0.0
    assert d[0] - d[2] <= DIR_TOL
