"""`solve_local`: a later solve that keeps most points, on the sub-path it changes, against
the whole-path `solve` with the same keep (the reference: it is what the compensation ran
before)."""

from __future__ import annotations

import copy
import itertools
from dataclasses import replace

import numpy as np
import pytest

from solver.lp import CompensationLP, LocalSolution, LPSolution, local, solve, solve_local
from solver.lp.direction import restricted, step_rules, violations
from solver.lp.fastpath import Factorization, factorize, solve_factored
from tests.solver.lp.paths import reversing_path


def _second_step(
    runs: list[int], seed: int = 3
) -> tuple[CompensationLP, np.ndarray, np.ndarray, Factorization]:
    """A 6,000-point path solved once, then, as the compensation's second step, the repair
    windows numbered `runs` of that solve to solve again with a right-hand side 1 % larger
    there (their per-point optima break the rules again), everything else kept with its
    first status."""
    rng = np.random.default_rng(seed)
    p = reversing_path(rng, 6000, bound=0.2, idle_axis=2, idle_span=(0.45, 0.55))
    A = p.A.copy()
    A[::7, 1] = 2.0 * A[::7, 0]  # rank-deficient points: special ones in the factorization
    # small errors: the first solve repairs windows of 20 to 1,400 points, as on a program
    p = replace(p, A=A, b=0.01 * p.b)
    fac = factorize(p.A, p.row_scale, p.weights)
    first = solve(p, factor=fac)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], first.general.astype(int), [0]])))
    windows = list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))
    assert len(windows) > 8
    reopen = np.zeros(6000, dtype=bool)
    for r in runs:
        reopen[windows[r][0] : windows[r][1]] = True
    b = p.b.copy()
    b[reopen] *= 1.01
    keep = np.where(reopen[:, None], np.nan, first.delta)
    return replace(p, b=b), keep, first.status, fac


def _assert_same(got: LocalSolution, whole: LPSolution, problem: CompensationLP) -> None:
    for name in ("delta", "status", "reversal_held", "general"):
        np.testing.assert_array_equal(getattr(got, name), getattr(whole, name), err_msg=name)
    np.testing.assert_array_equal(got.beyond, np.abs(whole.residual) > problem.row_tol)


def test_the_sub_path_gives_the_whole_paths_solution_bit_for_bit() -> None:
    p, keep, status, fac = _second_step([1, 4, -2])
    rules = step_rules(p.nominal, p.idle_policy, p.direction_constraints)
    reopened = ~np.all(np.isfinite(keep), axis=1)
    fac.basis[reopened] = -1  # no basis to try first there: the solve finds and keeps one
    fac.signs[reopened] = 0
    fac_whole, fac_local = copy.deepcopy(fac), copy.deepcopy(fac)
    whole = solve(p, keep=keep, keep_status=status, factor=fac_whole, rules=rules)
    mine = keep.copy()
    got = solve_local(p, "highs", keep=mine, keep_status=status, factor=fac_local, rules=rules)
    assert got is not None and got.delta is mine  # in the caller's buffer
    _assert_same(got, whole, p)
    np.testing.assert_array_equal(got.before, keep[got.idx])
    # the repair solved the reopened windows again, and the bases it learnt are taken back
    # as the whole solve keeps them
    assert reopened.sum() > 100 and got.general[reopened].mean() > 0.9
    assert (fac_whole.basis[reopened] >= 0).any()
    np.testing.assert_array_equal(fac_local.basis, fac_whole.basis)
    np.testing.assert_array_equal(fac_local.signs, fac_whole.signs)


def test_a_kept_point_that_breaks_a_rule_is_repaired_as_in_the_whole_solve() -> None:
    p, keep, status, fac = _second_step([1])
    rules = step_rules(p.nominal, p.idle_policy, p.direction_constraints)
    # far from the reopened points: a kept value that reverses its step
    moving = np.flatnonzero(np.abs(np.diff(p.nominal[:, 0])) > 1e-3) + 1
    k = int(moving[(moving > 2000) & np.all(np.isfinite(keep[moving]), axis=1)
                      & np.all(np.isfinite(keep[moving - 1]), axis=1)][0])
    keep[k, 0] = np.clip(keep[k - 1, 0] - 2 * (p.nominal[k, 0] - p.nominal[k - 1, 0]),
                         p.lower[k, 0], p.upper[k, 0])  # fmt: skip
    assert violations(rules, keep[k - 1 : k + 1])[0, 0]
    whole = solve(p, keep=keep, keep_status=status, factor=copy.deepcopy(fac), rules=rules)
    got = solve_local(p, "highs", keep=keep.copy(), keep_status=status,
                      factor=copy.deepcopy(fac), rules=rules)  # fmt: skip
    assert got is not None
    _assert_same(got, whole, p)
    assert got.delta[k, 0] != keep[k, 0]  # moved by the repair
    assert not violations(rules, got.delta).any()


def test_a_window_at_a_stretchs_end_leaves_the_decision_to_the_whole_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Stretches cut to the reopened windows themselves (no margin, no point beyond): their
    repair reaches the ends, where the whole path's would check the frozen neighbours
    outside: None, and the factor keeps the bases it had (the whole-path solve that follows
    starts from them)."""
    p, keep, status, fac = _second_step([1, 4])
    rules = step_rules(p.nominal, p.idle_policy, p.direction_constraints)
    before = copy.deepcopy(fac)
    monkeypatch.setattr(local, "MARGIN", 0)
    monkeypatch.setattr(local, "_widen_left", lambda lo, rules: lo)
    monkeypatch.setattr(local, "_widen_right", lambda hi, rules, N: hi)
    mine = keep.copy()
    assert solve_local(p, "highs", keep=mine, keep_status=status, factor=fac,
                       rules=rules) is None  # fmt: skip
    np.testing.assert_array_equal(fac.basis, before.basis)
    np.testing.assert_array_equal(mine, keep)  # left as it was
    monkeypatch.undo()
    assert solve_local(p, "highs", keep=keep, keep_status=status, factor=fac,
                       rules=rules) is not None  # fmt: skip


def test_too_much_to_solve_again_is_left_to_the_whole_path() -> None:
    p, keep, status, fac = _second_step(list(range(12)))
    rules = step_rules(p.nominal, p.idle_policy, p.direction_constraints)
    assert solve_local(p, "highs", keep=keep, keep_status=status, factor=fac,
                       rules=rules) is None  # fmt: skip
    everything_kept = np.where(np.isfinite(keep), keep, 0.0)
    assert solve_local(p, "highs", keep=everything_kept, keep_status=status, factor=fac,
                       rules=rules) is None  # fmt: skip


def test_a_stretch_takes_in_the_idle_run_it_reaches() -> None:
    """A point to solve inside an idle stretch of axis 2 (a window there spans the run): the
    stretch covers the run and one point beyond each end."""
    rng = np.random.default_rng(5)
    p = reversing_path(rng, 8000, idle_axis=2, idle_span=(0.5, 0.6))
    rules = step_rules(p.nominal, p.idle_policy, p.direction_constraints)
    idle = np.flatnonzero((rules.sign[:, 2] != 0) & (rules.const[:, 2] == 0))
    first, last = int(idle[0]), int(idle[-1])
    spans = local._stretches(np.array([(first + last) // 2]), rules, 8000)
    assert spans == [(first - 1, last + 2)]


def test_restricted_rules_keep_neighbours_and_drop_jumps() -> None:
    rng = np.random.default_rng(2)
    p = reversing_path(rng, 50, idle_axis=1, idle_span=(0.2, 0.4))
    rules = step_rules(p.nominal, p.idle_policy, p.direction_constraints)
    idx = np.array([3, 4, 5, 9, 10, 30])
    sub = restricted(rules, idx)
    for j, (a, c) in enumerate(itertools.pairwise(idx.tolist())):
        if c == a + 1:
            np.testing.assert_array_equal(sub.sign[j], rules.sign[a])
            np.testing.assert_array_equal(sub.const[j], rules.const[a])
            np.testing.assert_array_equal(sub.hold[j], rules.hold[a])
        else:
            assert not sub.sign[j].any() and not sub.hold[j].any()
    assert sub.sign.dtype == np.int8


def test_a_factorizations_subset_is_that_of_the_points_alone() -> None:
    rng = np.random.default_rng(4)
    p = reversing_path(rng, 400)
    A = p.A.copy()
    A[::5, 1] = 2.0 * A[::5, 0]
    A[::11, 2] = 0.0
    fac = factorize(A, p.row_scale, p.weights)
    idx = np.flatnonzero(rng.random(400) < 0.4)
    part = fac.subset(idx)
    alone = factorize(A[idx], p.row_scale, p.weights)
    assert part.special.size > 10
    np.testing.assert_array_equal(part.special, alone.special)
    np.testing.assert_array_equal(part.rank, alone.rank)
    whole = solve_factored(fac, p.b).delta[idx]
    np.testing.assert_array_equal(solve_factored(part, p.b[idx]).delta, whole)
    np.testing.assert_array_equal(solve_factored(alone, p.b[idx]).delta, whole)
    np.testing.assert_array_equal(part.E[np.arange(idx.size)], fac.E[idx])
