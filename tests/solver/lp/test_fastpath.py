"""The fast path is the exact per-point LP optimum: checked against HiGHS and cvxpy."""

from __future__ import annotations

import itertools

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.lp import solve
from solver.lp.fastpath import fast_path
from tests.solver.lp.oracles import block_l1_highs
from tests.solver.lp.paths import random_points

SHAPES = [(m, n) for m, n in itertools.product(range(1, 7), range(1, 7)) if m <= n]


def _point_objectives(w: np.ndarray, delta: np.ndarray) -> np.ndarray:
    return np.sum(np.abs(delta) * w[None, :], axis=1)


@pytest.mark.parametrize(("m", "n"), SHAPES)
def test_fast_path_equals_highs_per_point(m: int, n: int) -> None:
    # 21 shapes x 200 points = 4200 random full-rank problems.
    rng = np.random.default_rng(100 * m + n)
    p = random_points(rng, 200, m, n)
    fast = fast_path(p.A, p.b, p.row_scale, p.weights)
    assert np.all(fast.rank == m)
    # Row scaling does not change the solution set of a full-rank system; HiGHS gets it unscaled.
    ref = block_l1_highs(p.A, p.b, p.weights)
    assert ref is not None
    ours = _point_objectives(p.weights, fast.delta)
    theirs = _point_objectives(p.weights, ref)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-14)
    res = np.einsum("kij,kj->ki", p.A, fast.delta) - p.b
    assert np.max(np.abs(res)) < 1e-12


@pytest.mark.parametrize(("m", "n"), [(3, 5), (2, 5), (4, 6), (1, 3)])
def test_fast_path_equals_cvxpy_reference(m: int, n: int) -> None:
    rng = np.random.default_rng(7 * m + n)
    K = 250
    p = random_points(rng, K, m, n)
    d = cp.Variable((K, n))
    cons = [cp.sum(cp.multiply(p.A[:, j, :], d), axis=1) == p.b[:, j] for j in range(m)]
    prob = cp.Problem(cp.Minimize(cp.sum(cp.multiply(p.weights, cp.abs(d)))), cons)
    prob.solve(
        solver=cp.CLARABEL,
        canon_backend=cp.SCIPY_CANON_BACKEND,
        tol_gap_abs=1e-12,
        tol_gap_rel=1e-12,
        tol_feas=1e-12,
    )
    assert prob.status == cp.OPTIMAL
    fast = fast_path(p.A, p.b, p.row_scale, p.weights)
    ours = _point_objectives(p.weights, fast.delta)
    theirs = _point_objectives(p.weights, np.asarray(d.value))
    # Interior-point accuracy: per point ~1e-10, the sum to 1e-9 relative.
    assert abs(ours.sum() - theirs.sum()) <= 1e-9 * theirs.sum()
    np.testing.assert_allclose(ours, theirs, rtol=1e-7, atol=1e-12)
    assert np.all(ours <= theirs * (1 + 1e-9) + 1e-13)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(1, 5),
    extra=st.integers(0, 3),
)
def test_one_norm_never_exceeds_minimum_two_norm_solution(seed: int, m: int, extra: int) -> None:
    n = min(6, m + extra)
    rng = np.random.default_rng(seed)
    p = random_points(rng, 50, m, n)
    sol = solve(p)
    assert np.all(sol.status == 0)
    assert not sol.general.any()
    w = p.weights
    for k in range(50):
        # The weighted minimum-2-norm solution of the same equalities: x = W^-1 pinv(A W^-1) b.
        x = np.linalg.pinv(p.A[k] / w[None, :]) @ p.b[k] / w
        # rounding of either solution grows with the conditioning of the point's system
        rtol = 1e-13 * max(1.0, float(np.linalg.cond(p.A[k] / w[None, :])))
        assert np.sum(w * np.abs(sol.delta[k])) <= np.sum(w * np.abs(x)) * (1 + rtol) + 1e-15
        assert np.allclose(p.A[k] @ sol.delta[k], p.b[k], atol=1e-12)


def test_rank_deficient_points_get_status_1_and_the_least_squares_residual() -> None:
    rng = np.random.default_rng(5)
    N, m, n = 60, 3, 5
    p = random_points(rng, N, m, n)
    A = p.A.copy()
    b = p.b.copy()
    A[:20, 1, :] = 0.0  # an all-zero row: the kinematic pole
    # A rotated deficiency: row 2 is a combination of rows 0 and 1, with an inconsistent b.
    A[20:40, 2, :] = 0.7 * A[20:40, 0, :] - 1.3 * A[20:40, 1, :]
    b[20:40, 2] = 0.7 * b[20:40, 0] - 1.3 * b[20:40, 1] + 0.01
    q = type(p)(**{**p.__dict__, "A": A, "b": b})
    sol = solve(q)
    assert np.all(sol.status[:40] == 1)
    assert np.all(sol.status[40:] == 0)
    S = q.row_scale
    for k in range(40):
        # Independent least squares of the scaled system: the minimal residual is unique.
        x, *_ = np.linalg.lstsq(S[:, None] * A[k], S * b[k], rcond=None)
        np.testing.assert_allclose(sol.residual[k], A[k] @ x - b[k], atol=1e-12)
    # The zero row is the only unmet one; the other rows are still satisfied.
    assert np.max(np.abs(sol.residual[:20][:, [0, 2]])) < 1e-12
    np.testing.assert_allclose(sol.residual[:20, 1], -b[:20, 1], atol=1e-15)


def test_rank_deficient_optimum_is_least_one_norm_among_least_squares_solutions() -> None:
    rng = np.random.default_rng(11)
    N, m, n = 40, 3, 5
    p = random_points(rng, N, m, n)
    A = p.A.copy()
    A[:, 2, :] = 2.0 * A[:, 0, :] + 0.5 * A[:, 1, :]
    q = type(p)(**{**p.__dict__, "A": A})
    sol = solve(q)
    S = q.row_scale
    # Minimizers of ||S(A d - b)|| are {d : A d = A x_ls}; the least-1-norm one by HiGHS.
    target = np.stack(
        [A[k] @ np.linalg.lstsq(S[:, None] * A[k], S * q.b[k], rcond=None)[0] for k in range(N)]
    )
    ref = block_l1_highs(A[:, :2, :], target[:, :2], q.weights)
    assert ref is not None
    np.testing.assert_allclose(
        _point_objectives(q.weights, sol.delta), _point_objectives(q.weights, ref), rtol=1e-9
    )


def test_all_zero_matrix_gives_zero_correction() -> None:
    rng = np.random.default_rng(1)
    p = random_points(rng, 5, 2, 4)
    q = type(p)(**{**p.__dict__, "A": np.zeros_like(p.A)})
    sol = solve(q)
    assert np.all(sol.delta == 0)
    assert np.all(sol.status == 1)


def test_more_rows_than_axes_is_least_squares() -> None:
    rng = np.random.default_rng(21)
    p = random_points(rng, 30, 6, 5)
    sol = solve(p)
    assert np.all(sol.status == 1)  # rank 5 < 6 rows with a generic right-hand side
    S = p.row_scale
    for k in range(30):
        x = np.linalg.lstsq(S[:, None] * p.A[k], S * p.b[k], rcond=None)[0]
        np.testing.assert_allclose(sol.delta[k], x, atol=1e-12)  # unique: full column rank


@pytest.mark.parametrize("N", [1, 2])
def test_tiny_paths(N: int) -> None:
    rng = np.random.default_rng(N)
    p = random_points(rng, N, 2, 3)
    q = type(p)(**{**p.__dict__, "direction_constraints": True, "nominal": rng.normal(size=(N, 3))})
    sol = solve(q)
    assert sol.delta.shape == (N, 3) and sol.status.shape == (N,)
    assert sol.status.dtype == np.int8


def test_sigma_floor_leaves_the_ill_conditioned_row_and_cancels_the_others() -> None:
    # rows: a well-conditioned pair and a row reachable only through a tiny column entry, as EAV
    # near B = 0 (needs 1 / 0.01 = 100x its size); with sigma_floor 0.05 the point is singular,
    # that row is left and the others are cancelled at the least 1-norm (HiGHS on the kept rows)
    rng = np.random.default_rng(7)
    N, n = 50, 5
    A = np.zeros((N, 4, n))
    A[:, 0, :3] = rng.normal(size=(N, 3))
    A[:, 1, 2:] = rng.normal(size=(N, 3))
    A[:, 2, 4] = 0.01 * rng.choice([-1.0, 1.0], N)
    A[:, 2, 3] = 1e-4 * rng.normal(size=N)  # a little coupling, so no row is exactly singular
    A[:, 3] = 0.0  # a row the process does not keep
    A[:, 1, 4] += 0.5
    b = rng.normal(size=(N, 4)) * [1.0, 1.0, 1.0, 0.0]
    S, w = np.ones(4), np.array([1.0, 1.0, 1.0, 2.0, 2.0])
    free = fast_path(A, b, S, w)
    assert np.all(free.rank == 3)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", A, free.delta), b, atol=1e-10)
    fast = fast_path(A, b, S, w, sigma_floor=0.05)
    assert np.all(fast.rank == 2)
    res = np.einsum("kij,kj->ki", A, fast.delta) - b
    assert np.max(np.abs(res[:, :2])) < 1e-12
    ref = block_l1_highs(A[:, :2], b[:, :2], w)
    assert ref is not None
    np.testing.assert_allclose(
        _point_objectives(w, fast.delta), _point_objectives(w, ref), rtol=1e-9, atol=1e-14
    )
    # the whole solve reports it singular, not constrained
    from solver.lp.problem import CompensationLP

    box = np.full((N, n), 10.0)
    p = CompensationLP(A, b, S, np.full(4, 1e-9), w, -box, box, np.zeros((N, n)),
                       direction_constraints=False)  # fmt: skip
    sol = solve(p, sigma_floor=0.05)
    assert np.all(sol.status == 1)
    np.testing.assert_allclose(sol.delta, fast.delta, atol=1e-12)


def _mixed_points(rng: np.random.Generator, N: int) -> tuple[np.ndarray, ...]:
    """Points of every kind the factorization tells apart: certified full rank on all or some
    rows, numerically rank-deficient (SVD-reduced), and below the compensability floor
    (row-selected), in random order."""
    n, m = 5, 4
    A = rng.normal(size=(N, m, n))
    kind = rng.integers(0, 4, N)
    A[kind == 1, 3] = 0.0  # a row the process does not keep
    A[kind == 2, 2] = A[kind == 2, 0] + A[kind == 2, 1]  # dependent rows
    weak = kind == 3
    A[weak, 2] = 0.0
    A[weak, 2, 4] = 0.01  # reachable only through a tiny entry: below sigma_floor 0.05
    b = rng.normal(size=(N, m))
    S, w = np.array([1.0, 1.0, 2.0, 0.5]), np.array([1.0, 1.0, 1.0, 3.0, 3.0])
    return A, b, S, w


def test_a_factorization_reused_for_another_rhs_is_that_rhs_own_fast_path() -> None:
    from solver.lp.fastpath import factorize, solve_factored

    rng = np.random.default_rng(21)
    A, b1, S, w = _mixed_points(rng, 400)
    b2 = b1 + rng.normal(size=b1.shape)
    fac = factorize(A, S, w, sigma_floor=0.05)
    assert fac.special.size and fac.selected.any() and not fac.selected.all()
    solve_factored(fac, b1)  # a solve leaves nothing behind for the next one
    again = solve_factored(fac, b2)
    fresh = fast_path(A, b2, S, w, sigma_floor=0.05)
    np.testing.assert_array_equal(again.delta, fresh.delta)
    np.testing.assert_array_equal(again.f, fresh.f)
    np.testing.assert_array_equal(again.rank, fresh.rank)
    idx = np.arange(400)
    np.testing.assert_array_equal(again.E[idx], fresh.E[idx])
    # on the full-rank points it is the per-point L1 optimum (HiGHS)
    full = np.flatnonzero(fresh.rank == 4)
    ref = block_l1_highs(A[full], b2[full], w)
    assert ref is not None
    np.testing.assert_allclose(_point_objectives(w, again.delta[full]),
                               _point_objectives(w, ref), rtol=1e-9, atol=1e-14)  # fmt: skip
    # only the points asked for are solved; the reduced right-hand side is there for all
    want = rng.random(400) < 0.5
    part = solve_factored(fac, b2, want)
    np.testing.assert_array_equal(part.delta[want], fresh.delta[want])
    assert not part.delta[~want].any()
    np.testing.assert_array_equal(part.f, fresh.f)


def test_free_residual_is_the_residual_of_the_certified_optimum() -> None:
    from solver.lp.fastpath import factorize, free_residual

    rng = np.random.default_rng(22)
    A, b, S, w = _mixed_points(rng, 300)
    fac = factorize(A, S, w, sigma_floor=0.05)
    cert = np.setdiff1d(np.arange(300), fac.special)
    assert cert.size > 50
    fast = fast_path(A, b, S, w, sigma_floor=0.05)
    res = np.einsum("kij,kj->ki", A[cert], fast.delta[cert]) - b[cert]
    np.testing.assert_allclose(free_residual(fac, b, cert), res, atol=1e-12)
    with pytest.raises(ValueError):
        free_residual(fac, b, fac.special[:3])


def test_a_solve_given_the_factorization_is_the_same_solve() -> None:
    from dataclasses import replace

    from solver.errors import OptionsError
    from solver.lp.fastpath import factorize
    from tests.solver.lp.paths import reversing_path

    rng = np.random.default_rng(23)
    p = reversing_path(rng, 300, bound=0.2, idle_axis=2, idle_span=(0.3, 0.6))
    plain = solve(p, sigma_floor=0.05)
    fac = factorize(p.A, p.row_scale, p.weights, sigma_floor=0.05)
    given_fac = solve(p, sigma_floor=0.05, factor=fac)
    np.testing.assert_array_equal(given_fac.delta, plain.delta)
    np.testing.assert_array_equal(given_fac.status, plain.status)
    # with kept points (their optimum is not recomputed), statuses still match a plain solve
    keep = np.where((np.arange(300) % 3 == 0)[:, None], plain.delta, np.nan)
    a = solve(p, sigma_floor=0.05, keep=keep)
    b = solve(p, sigma_floor=0.05, keep=keep, factor=fac)
    np.testing.assert_array_equal(a.delta, b.delta)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.status, plain.status)
    # the direction rules given too (computed once by the caller): the same solve again
    from solver.lp.direction import step_rules

    rules = step_rules(p.nominal, p.idle_policy, p.direction_constraints, p.hold_steps)
    both = solve(p, sigma_floor=0.05, factor=fac, rules=rules)
    np.testing.assert_array_equal(both.delta, plain.delta)
    np.testing.assert_array_equal(both.reversal_held, plain.reversal_held)
    short = step_rules(p.nominal[:-1], p.idle_policy, p.direction_constraints)
    with pytest.raises(OptionsError):
        solve(p, rules=short)
    with pytest.raises(OptionsError):
        solve(p, sigma_floor=0.01, factor=fac)  # another floor
    with pytest.raises(OptionsError):
        solve(replace(p, weights=p.weights * 2), sigma_floor=0.05, factor=fac)


def test_the_fast_path_does_not_depend_on_the_thread_count(monkeypatch: pytest.MonkeyPatch) -> None:
    import solver.lp.fastpath as fp
    from solver.lp.fastpath import factorize, solve_factored

    monkeypatch.setattr(fp, "CHUNK", 64)  # many batches to share out
    rng = np.random.default_rng(24)
    A, b, S, w = _mixed_points(rng, 1000)
    runs = []
    for threads in ("1", "3"):
        monkeypatch.setenv("VECOMP_LP_THREADS", threads)
        fac = factorize(A, S, w, sigma_floor=0.05)
        runs.append((fac, solve_factored(fac, b)))
    (f1, r1), (f3, r3) = runs
    np.testing.assert_array_equal(f1.rank, f3.rank)
    np.testing.assert_array_equal(f1.special, f3.special)
    np.testing.assert_array_equal(f1.rhs_map, f3.rhs_map)
    np.testing.assert_array_equal(r1.delta, r3.delta)
    np.testing.assert_array_equal(r1.f, r3.f)


@pytest.mark.parametrize(("m", "n"), [(2, 5), (3, 5), (4, 5), (3, 6)])
def test_the_previous_basis_gives_the_optimum_of_a_nearby_rhs(m: int, n: int) -> None:
    import solver.lp.fastpath as fp

    rng = np.random.default_rng(30 + 7 * m + n)
    p = random_points(rng, 400, m, n)
    M = p.A / p.weights[None, None, :]
    _, cols, xb = fp._best_basic(M, p.b)
    signs = np.sign(xb).astype(np.int8)
    b2 = p.b * (1 + 1e-4 * rng.normal(size=p.b.shape))  # the next step's small change
    b2[:40] = rng.normal(size=(40, m))  # and some points whose basis changes
    calls: list[int] = []
    orig = fp._best_basic

    def counted(Mr: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, ...]:
        calls.append(Mr.shape[0])
        return orig(Mr, c)

    fp._best_basic = counted  # type: ignore[assignment]
    try:
        y, cols2, signs2 = fp.best_basic_from_numpy(M, b2, cols, signs)
    finally:
        fp._best_basic = orig
    assert sum(calls) < 100  # most points kept their basis (one solve, no enumeration)
    ref = block_l1_highs(p.A, b2, p.weights)
    assert ref is not None
    delta = y / p.weights[None, :]
    ours, theirs = _point_objectives(p.weights, delta), _point_objectives(p.weights, ref)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", p.A, delta), b2, atol=1e-10)
    # what it hands on is the basis of what it returns
    on = np.take_along_axis(y, cols2, axis=1)
    np.testing.assert_array_equal(np.sign(on).astype(np.int8), signs2)


def test_the_lazy_right_hand_sides_are_the_stored_ones() -> None:
    from solver.lp.fastpath import ReducedRHS, factorize, solve_factored

    rng = np.random.default_rng(31)
    A, b, S, w = _mixed_points(rng, 500)
    fac = factorize(A, S, w, sigma_floor=0.05)
    full = solve_factored(fac, b)
    lazy = solve_factored(fac, b, lazy_rhs=True)
    assert isinstance(lazy.f, ReducedRHS) and isinstance(full.f, np.ndarray)
    np.testing.assert_array_equal(lazy.delta, full.delta)
    idx = rng.permutation(500)[:123]
    np.testing.assert_allclose(lazy.f[idx], full.f[idx], rtol=0, atol=1e-15)
    # values set for some points take their place, the others are untouched
    lazy.f[idx[:5]] = np.ones((5, 4))
    got = lazy.f[idx]
    np.testing.assert_array_equal(got[:5], np.ones((5, 4)))
    np.testing.assert_allclose(got[5:], full.f[idx[5:]], rtol=0, atol=1e-15)


def test_refinement_of_rank_4_stacks_with_a_singular_basis() -> None:
    """`_refined` solves r > 3 stacks by LAPACK alone; a stack holding an exactly singular
    basis (a point without one) takes the guarded path: that point is left as it was, the
    others are refined exactly as the guarded path refines them."""
    from solver.lp import fastpath as fp

    rng = np.random.default_rng(3)
    G, r, n = 6, 4, 5
    Mr = rng.normal(size=(G, r, n))
    cols = np.tile(np.arange(r), (G, 1))
    c = rng.normal(size=(G, r))
    x0 = np.linalg.solve(Mr[:, :, :r], c[..., None])[..., 0] + 1e-6  # a perturbed start
    refined = fp._refined(Mr, c, cols, x0)
    assert np.allclose(np.einsum("gij,gj->gi", Mr[:, :, :r], refined), c, atol=1e-12)
    Ms = Mr.copy()
    Ms[2, :, 1] = 0.0  # point 2's basis is singular
    out = fp._refined(Ms, c, cols, x0)
    _, dx = fp._det_solve(Ms[:, :, :r], c - np.einsum("gij,gj->gi", Ms[:, :, :r], x0))
    expected = x0 + np.where(np.isfinite(dx), dx, 0.0)
    assert np.array_equal(out, expected)
    assert np.array_equal(out[2], x0[2])


def test_rank4_bases_are_lapack_determinants_and_solutions() -> None:
    """The Laplace/Cramer closed forms of every 4-column basis against LAPACK's det and
    solve on the same bases; a zero determinant gives inf, as `_det_solve` does."""
    from solver.lp import fastpath as fp

    rng = np.random.default_rng(9)
    G, n = 500, 5
    Mr = rng.normal(size=(G, 4, n))
    Mr[:50, :, 2] = Mr[:50, :, 0]  # bases holding columns 0 and 2 are singular there
    c = rng.normal(size=(G, 4))
    combos = np.array(list(itertools.combinations(range(n), 4)))
    det, x = fp._rank4_bases(Mr, c, combos)
    for q, basis in enumerate(combos):
        B = Mr[:, :, basis]
        ref_det = np.linalg.det(B)
        np.testing.assert_allclose(det[q], ref_det, rtol=1e-10, atol=1e-12)
        ok = np.abs(ref_det) > 1e-8
        ref_x = np.linalg.solve(B[ok], c[ok][..., None])[..., 0]
        np.testing.assert_allclose(x[q][:, ok].T, ref_x, rtol=1e-8, atol=1e-10)
        if {0, 2} <= set(basis.tolist()):
            assert np.all(det[q, :50] == 0.0) or np.all(np.abs(det[q, :50]) < 1e-12)


def test_reduced_rhs_of_many_points_is_computed_in_chunks_with_the_same_values() -> None:
    """Asked for more than CHUNK points at once, ReducedRHS works chunk by chunk (memory): the
    values are those of small requests and of the definition (S b)[rows] / T S b, and values
    set for some points take their place in both."""
    from solver.lp import fastpath as fp

    rng = np.random.default_rng(5)
    N = fp.CHUNK + 3000
    A, b, S, w = _mixed_points(rng, N)
    fac = fp.factorize(A, S, w, sigma_floor=0.05)
    rhs = fp.ReducedRHS(fac, b)
    set_at = np.array([3, fp.CHUNK + 7, N - 1])
    rhs[set_at] = np.full((3, b.shape[1]), 7.5)
    whole = rhs[np.arange(N)]
    small = np.concatenate([rhs[np.arange(s, min(s + 999, N))] for s in range(0, N, 999)])
    np.testing.assert_array_equal(whole, small)
    Sb = S[None, :] * b
    expected = np.zeros_like(b)
    special = np.zeros(N, dtype=bool)
    special[fac.special] = True
    for k in range(N):
        rows = np.flatnonzero(A[k].any(axis=1))
        expected[k, : rows.size] = Sb[k, rows]
    for j, k in enumerate(fac.special.tolist()):
        r = fac.rhs_map.shape[1]
        expected[k] = 0.0
        expected[k, :r] = fac.rhs_map[j] @ Sb[k]
    expected[set_at] = 7.5
    np.testing.assert_allclose(whole, expected, rtol=1e-13, atol=1e-15)
