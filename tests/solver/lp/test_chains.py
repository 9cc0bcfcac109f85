"""Eliminating zero-cost chain variables is exact: checked against feasibility LPs (HiGHS)
of the whole chain, and through the window solver against the unreduced phase 1."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from solver.lp import CompensationLP
from solver.lp.chains import reduce_chains


def _random_chain(rng: np.random.Generator, K: int, n: int) -> tuple[np.ndarray, ...]:
    """Dyadic data (multiples of 1/8), so that every sum below is exact in floating point."""
    def dy(size: tuple[int, ...], lo: int, hi: int) -> np.ndarray:
        return rng.integers(lo, hi, size=size) / 8.0

    kind = rng.integers(0, 5, size=(K - 1, n))  # free, >= l, <= u, hold, both
    a, b = dy((K - 1, n), -8, 4), dy((K - 1, n), 0, 12)
    lo = np.where((kind == 1) | (kind == 4), a, -np.inf)
    hi = np.where((kind == 2) | (kind == 4), a + b, np.inf)
    lo[kind == 3] = 0.0
    hi[kind == 3] = 0.0
    lb = dy((K, n), -24, 0)
    ub = lb + dy((K, n), 0, 40)
    open_lo = rng.random((K, n)) < 0.2
    open_hi = rng.random((K, n)) < 0.2
    lb[open_lo] = -np.inf
    ub[open_hi] = np.inf
    costed = rng.random((K, n)) < 0.4
    return lo, hi, lb, ub, costed


def _completes(lo, hi, lb, ub, kept, x) -> bool:  # type: ignore[no-untyped-def]
    """Whether the chain has values for the eliminated variables, given the kept ones x
    (a feasibility LP over the whole chain, kept variables fixed)."""
    K, n = lb.shape
    lbv, ubv = lb.reshape(-1).copy(), ub.reshape(-1).copy()
    sel = kept.reshape(-1)
    if np.any(x < lbv[sel]) or np.any(x > ubv[sel]):
        return False
    lbv[kept.reshape(-1)] = x
    ubv[kept.reshape(-1)] = x
    rows, rhs = [], []
    for k in range(K - 1):
        for i in range(n):
            e = np.zeros(K * n)
            e[(k + 1) * n + i], e[k * n + i] = 1.0, -1.0
            if np.isfinite(hi[k, i]):
                rows.append(e)
                rhs.append(hi[k, i])
            if np.isfinite(lo[k, i]):
                rows.append(-e)
                rhs.append(-lo[k, i])
    res = linprog(np.zeros(K * n), A_ub=np.array(rows) if rows else None,
                  b_ub=np.array(rhs) if rhs else None,
                  bounds=np.column_stack([lbv, ubv]), method="highs")  # fmt: skip
    return bool(res.status == 0)


def _reduced_ok(red, x) -> bool:  # type: ignore[no-untyped-def]
    tol = 1e-12
    return bool(
        np.all(x >= red.lb - tol) and np.all(x <= red.ub + tol)
        and np.all(red.G @ x <= red.h + tol) and np.all(np.abs(red.H @ x - red.g) <= tol)
    )  # fmt: skip


def test_the_reduced_chains_are_the_projection_of_the_whole_ones() -> None:
    # reduce_chains wants a feasible chain (the window solver checks that first, exactly)
    seen: list[bool] = []
    chains = 0
    for seed in range(200):
        rng = np.random.default_rng(seed)
        K, n = int(rng.integers(1, 9)), int(rng.integers(1, 3))
        lo, hi, lb, ub, costed = _random_chain(rng, K, n)
        if not _completes(lo, hi, lb, ub, np.zeros((K, n), dtype=bool), np.zeros(0)):
            continue
        chains += 1
        red = reduce_chains(lo, hi, lb, ub, costed)
        kept = red.kept
        assert kept[0].all() and kept[-1].all() and np.all(kept | ~costed)
        v = int(kept.sum())
        for _ in range(40):
            # kept values on a 1/16 grid around the bounds: both sides of every derived limit
            x = rng.integers(-40, 40, size=v) / 16.0
            whole = _completes(lo, hi, lb, ub, kept, x)
            assert _reduced_ok(red, x) == whole, (seed, x)
            seen.append(whole)
    # both answers must have come up often, or one side would go untested
    assert chains > 50 and 0.05 < np.mean(seen) < 0.95, (chains, np.mean(seen))


def test_a_hold_run_becomes_one_equality_and_free_steps_none() -> None:
    lo = np.array([[0.0], [0.0], [-np.inf]])
    hi = np.array([[0.0], [0.0], [np.inf]])
    lb = np.full((4, 1), -1.0)
    ub = np.full((4, 1), 1.0)
    costed = np.array([[True], [False], [True], [True]])
    red = reduce_chains(lo, hi, lb, ub, costed)
    assert red.H.shape[0] == 1 and red.G.shape[0] == 0
    np.testing.assert_array_equal(red.H.toarray(), [[-1.0, 1.0, 0.0]])


def _relaxed_path(seed: int) -> tuple[CompensationLP, np.ndarray, np.ndarray]:
    """An idle stretch whose only reaching axis may not reverse (monotone), with an oscillating
    target: the window is relaxed, and most of its variables carry no cost (zero columns)."""
    rng = np.random.default_rng(seed)
    N, m, n = 160, 2, 4
    nominal = np.zeros((N, n))
    nominal[:10, 0] = np.arange(10.0)  # axis 0 moves, then idles (monotone: may creep up)
    nominal[10:, 0] = 9.0
    nominal[:, 1] = np.cumsum(rng.uniform(0.5, 2.0, N) * np.where(np.arange(N) % 30 < 15, 1, -1))
    nominal[:, 2] = np.where(np.arange(N) < 45, 0.0, 1.0)  # one step in the middle
    A = np.zeros((N, m, n))
    A[:, 0, 0] = 1.0
    A[:, 1, 1] = rng.uniform(0.5, 1.5, N)
    some = rng.random(N) < 0.2
    A[some, 1, 2] = rng.uniform(0.5, 1.5, int(some.sum()))  # axis 2 reaches row 1 at some points
    A[some, 1, 3] = rng.uniform(-1.0, 1.0, int(some.sum()))
    b = np.zeros((N, m))
    b[:, 0] = 0.01 * np.sin(np.arange(N) / 4.0) + 0.002 * rng.normal(size=N)
    b[:, 1] = 0.01 * rng.normal(size=N)
    box = np.full((N, n), 0.05)
    p = CompensationLP(A, b, np.array([1.0, 2.0]), np.full(m, 1e-9), np.array([1.0, 1.0, 3.0, 2.0]),
                       -box, box, nominal, True, "monotone")  # fmt: skip
    return p, A, b


def test_a_relaxed_window_with_zero_cost_variables_is_the_global_lexicographic_optimum() -> None:
    import cvxpy as cp

    from solver.lp import solve
    from tests.solver.lp.oracles import direction_matrix

    for seed in range(3):
        p, A, b = _relaxed_path(seed)
        sol = solve(p)
        assert sol.general.any()
        N, m, n = A.shape
        G, h = direction_matrix(p.nominal, "monotone")
        S = p.row_scale
        # the oracle: one global two-phase problem over the whole path (cvxpy, Clarabel)
        d = cp.Variable(N * n)
        Ablk = np.zeros((N * m, N * n))
        for k in range(N):
            Ablk[k * m:(k + 1) * m, k * n:(k + 1) * n] = S[:, None] * A[k]
        r = Ablk @ d - np.repeat(S[None, :], N, 0).ravel() * b.ravel()
        cons = [G @ d <= h, d >= p.lower.ravel(), d <= p.upper.ravel()]
        ph1 = cp.Problem(cp.Minimize(cp.sum_squares(r)), cons)
        ph1.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        f1_ref = ph1.value
        ours = Ablk @ sol.delta.ravel() - np.repeat(S[None, :], N, 0).ravel() * b.ravel()
        assert f1_ref > 1e-6  # relaxed indeed
        assert float(ours @ ours) == pytest.approx(f1_ref, rel=1e-7)
        w = np.tile(p.weights, N)
        # phase 2: least weighted 1-norm with the residual vector of phase 1 (unique), as an
        # exact LP (HiGHS) in (d, t), |d| <= t
        v = N * n
        Ar = Ablk @ np.asarray(d.value)
        eye = np.eye(v)
        lp = linprog(
            np.concatenate([np.zeros(v), w]),
            A_ub=np.block([[G.toarray(), np.zeros((G.shape[0], v))], [eye, -eye], [-eye, -eye]]),
            b_ub=np.concatenate([h, np.zeros(2 * v)]),
            A_eq=np.hstack([Ablk, np.zeros((N * m, v))]), b_eq=Ar,
            bounds=[*zip(p.lower.ravel(), p.upper.ravel(), strict=True), *[(0, None)] * v],
            method="highs",
        )
        assert lp.status == 0, lp.message
        assert float(w @ np.abs(sol.delta.ravel())) == pytest.approx(lp.fun, rel=1e-7)


def test_long_chains_keep_the_rounding_of_their_segments() -> None:
    # 10^5 forward steps of a few mm (a long window): the derived step bound between two kept
    # points near the end is the sum of their own steps, to the last bits (a prefix sum over
    # the whole window would be off by ~1e-10 there)
    import math

    rng = np.random.default_rng(40)
    K = 100_001
    steps = rng.uniform(1.0, 9.0, K - 1)
    lo = -steps[:, None]  # moving forward: x_{k+1} - x_k >= -step
    hi = np.full((K - 1, 1), np.inf)
    lb, ub = np.full((K, 1), -1.0), np.full((K, 1), 1.0)
    costed = np.zeros((K, 1), dtype=bool)
    costed[[K - 301, K - 101]] = True
    red = reduce_chains(lo, hi, lb, ub, costed)
    kept = np.flatnonzero(red.kept[:, 0])
    assert kept.tolist() == [0, K - 301, K - 101, K - 1]
    G = red.G.toarray()
    row = np.flatnonzero((G[:, 2] == -1.0) & (G[:, 1] == 1.0))  # x_p - x_q <= -L
    assert row.size == 1
    L = -red.h[row[0]]
    exact = -math.fsum(steps[K - 301 : K - 101])
    # extended precision where numpy has it (x86: 80-bit); float64 alone leaves ~1e-13 here
    extended = np.finfo(np.longdouble).eps < 1e-18
    assert abs(L - exact) <= (1e-14 if extended else 1e-9) * abs(exact)


def _ranges(red, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(v, 2) min and max of each variable over the reduced rows and the bounds lb, ub
    (HiGHS), or an empty array when infeasible."""
    v = lb.size
    A_ub = red.G.toarray() if red.G.shape[0] else None
    A_eq = red.H.toarray() if red.H.shape[0] else None
    out = np.zeros((v, 2))
    for j in range(v):
        for s, col in ((1.0, 0), (-1.0, 1)):
            c = np.zeros(v)
            c[j] = s
            res = linprog(c, A_ub=A_ub, b_ub=red.h if A_ub is not None else None, A_eq=A_eq,
                          b_eq=red.g if A_eq is not None else None,
                          bounds=np.column_stack([lb, ub]), method="highs")  # fmt: skip
            if res.status == 2:
                return np.zeros(0)
            out[j, col] = s * res.fun if res.status == 0 else s * -np.inf
    return out


@pytest.mark.parametrize("seed", range(8))
def test_solver_bounds_leave_the_feasible_set_unchanged(seed: int) -> None:
    """Each variable's range over the reduced chains is the same with the implied bounds left
    out as with all of them, and some bounds are left out."""
    from solver.lp.chains import solver_bounds

    rng = np.random.default_rng(300 + seed)
    dropped = 0
    for _ in range(6):
        lo, hi, lb, ub, costed = _random_chain(rng, int(rng.integers(4, 9)), 2)
        red = reduce_chains(lo, hi, lb, ub, costed)
        if np.any(red.lb > red.ub):
            continue
        olb, oub = solver_bounds(red)
        dropped += int(np.sum(olb != red.lb) + np.sum(oub != red.ub))
        full = _ranges(red, red.lb, red.ub)
        opened = _ranges(red, olb, oub)
        assert full.shape == opened.shape
        assert np.allclose(full, opened, atol=1e-9, rtol=0)
    assert dropped > 0


def test_solver_bounds_keep_one_end_of_every_implication_cycle() -> None:
    """Held steps imply each bound both ways (x1 = x0 = x2 with equal boxes): the bound of the
    highest-indexed variable is kept, so the chain stays bounded."""
    from solver.lp.chains import solver_bounds

    K = 3
    lo = np.zeros((K - 1, 1))
    hi = np.zeros((K - 1, 1))
    lb = np.full((K, 1), -1.0)
    ub = np.full((K, 1), 1.0)
    red = reduce_chains(lo, hi, lb, ub, np.ones((K, 1), dtype=bool))
    olb, oub = solver_bounds(red)
    assert np.isfinite(olb).sum() >= 1 and np.isfinite(oub).sum() >= 1
    assert np.isfinite(olb[-1]) and np.isfinite(oub[-1])
    assert np.allclose(_ranges(red, olb, oub), _ranges(red, red.lb, red.ub))


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_solver_bounds_of_a_monotone_chain_keep_one_bound_each_way(direction: float) -> None:
    """A monotone idle axis (x_{k+1} - x_k >= 0, or <= 0) with equal boxes: every upper and
    every lower bound but one is implied along the chain, whichever its direction; the
    feasible ranges stay those of the full bounds. A second, free axis keeps its bounds."""
    from solver.lp.chains import solver_bounds

    K = 7
    lo = np.zeros((K - 1, 2))
    hi = np.zeros((K - 1, 2))
    if direction > 0:
        hi[:, 0] = np.inf
    else:
        lo[:, 0] = -np.inf
    lo[:, 1], hi[:, 1] = -np.inf, np.inf
    lb = np.full((K, 2), -1.0)
    ub = np.full((K, 2), 1.0)
    red = reduce_chains(lo, hi, lb, ub, np.ones((K, 2), dtype=bool))
    olb, oub = solver_bounds(red)
    chain = np.arange(0, 2 * K, 2)  # axis 0's variables, k-major numbering
    assert np.isfinite(olb[chain]).sum() == 1 and np.isfinite(oub[chain]).sum() == 1
    first, last = (chain[0], chain[-1]) if direction > 0 else (chain[-1], chain[0])
    assert np.isfinite(olb[first]) and np.isfinite(oub[last])
    assert np.all(np.isfinite(olb[1::2])) and np.all(np.isfinite(oub[1::2]))
    assert np.allclose(_ranges(red, olb, oub), _ranges(red, red.lb, red.ub))


def test_difference_rows_as_scipy_builds_them() -> None:
    """The rows written straight into CSR form are the matrix scipy's COO constructor gives
    (entries, order, canonical form): the solvers see the same input."""
    from solver.lp.chains import _difference_rows

    rng = np.random.default_rng(4)
    v = 300
    parts = []
    for _ in range(3):
        minus = rng.integers(0, v, 80)
        plus = (minus + rng.integers(1, v, 80)) % v
        parts.append((minus, plus, rng.normal(size=80)))
    M, rhs = _difference_rows(parts, v)
    minus = np.concatenate([p[0] for p in parts])
    plus = np.concatenate([p[1] for p in parts])
    t = np.arange(minus.size)
    ref = sp.coo_matrix((np.concatenate([np.ones(t.size), -np.ones(t.size)]),
                         (np.concatenate([t, t]), np.concatenate([plus, minus]))),
                        shape=(t.size, v)).tocsr()  # fmt: skip
    assert M.has_canonical_format
    assert np.array_equal(M.indptr, ref.indptr) and np.array_equal(M.indices, ref.indices)
    assert np.array_equal(M.data, ref.data)
    assert np.array_equal(rhs, np.concatenate([p[2] for p in parts]))


def _both(monkeypatch: pytest.MonkeyPatch, *args: np.ndarray):  # type: ignore[no-untyped-def]
    from solver.lp import chains

    compiled = reduce_chains(*args)
    monkeypatch.setattr(chains, "COMPILED", False)
    with np.errstate(invalid="ignore"):  # NaN bounds in the NaN case
        reference = reduce_chains(*args)
    monkeypatch.setattr(chains, "COMPILED", True)
    return compiled, reference


def _identical(a, b) -> None:  # type: ignore[no-untyped-def]
    assert np.array_equal(a.kept, b.kept)
    for x, y in ((a.G, b.G), (a.H, b.H)):
        assert x.shape == y.shape
        assert np.array_equal(x.indptr, y.indptr) and np.array_equal(x.indices, y.indices)
        assert np.array_equal(x.data, y.data)
    for x, y in ((a.h, b.h), (a.g, b.g), (a.lb, b.lb), (a.ub, b.ub)):
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True)


@pytest.mark.parametrize("seed", range(30))
def test_the_compiled_elimination_is_the_numpy_one_bit_for_bit(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`_chains.reduce` against the numpy form: the same kept set, rows in the same order, the
    same bounds to the last bit, on non-dyadic data (sums that round), infinite steps and
    bounds, hold runs and windows of 1 and 2 points."""
    from solver.lp import chains

    assert chains._chains is not None
    rng = np.random.default_rng(seed)
    K = int(rng.choice([1, 2, 3, 17, 200]))
    n = int(rng.integers(1, 6))
    lo, hi, lb, ub, costed = _random_chain(rng, max(K, 2), n)
    lo, hi, lb, ub, costed = lo[: K - 1], hi[: K - 1], lb[:K], ub[:K], costed[:K]
    jitter = rng.uniform(0.9, 1.1, size=lo.shape)
    lo, hi = lo * jitter + 1e-3 * rng.normal(size=lo.shape), hi * jitter
    lb, ub = lb + 1e-7 * rng.normal(size=lb.shape), ub * 1.01
    compiled, reference = _both(monkeypatch, lo, hi, lb, ub, costed)
    _identical(compiled, reference)


def test_the_compiled_elimination_keeps_nan_as_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    lo, hi, lb, ub, costed = _random_chain(rng, 40, 3)
    lo, hi = np.where(np.isinf(lo), -1.0, lo), np.where(np.isinf(hi), 2.0, hi)
    costed[:] = False
    costed[20] = True
    lb[5, 1] = np.nan
    ub[30, 2] = np.nan
    compiled, reference = _both(monkeypatch, lo, hi, lb, ub, costed)
    _identical(compiled, reference)
    assert np.isnan(compiled.lb).any() and np.isnan(compiled.ub).any()


def test_the_compiled_elimination_refuses_bad_arrays() -> None:
    from solver.lp import chains

    K, n = 5, 2
    z = np.zeros((K - 1, n))
    b = np.zeros((K, n))
    kept = np.ones((K, n), dtype=np.uint8)
    number = np.arange(K * n, dtype=np.int64).reshape(K, n)
    out = [np.zeros(K * n), np.zeros(K * n)]
    rows = [np.zeros(n * (K - 1), dtype=np.int64), np.zeros(n * (K - 1), dtype=np.int64),
            np.zeros(n * (K - 1)), np.zeros(2 * n * (K - 1), dtype=np.int64),
            np.zeros(2 * n * (K - 1), dtype=np.int64), np.zeros(2 * n * (K - 1))]  # fmt: skip
    assert chains._chains.reduce(z, z, b, b, kept, number, *out, *rows) == (8, 0)  # holds
    with pytest.raises(ValueError):  # a number beyond new_lb
        chains._chains.reduce(z, z, b, b, kept, number + 100, *out, *rows)
    with pytest.raises(ValueError):  # too few rows for the output
        chains._chains.reduce(z, z, b, b, kept, number, *out, *[r[:3] for r in rows])
    with pytest.raises(TypeError):
        chains._chains.reduce(z.astype(np.float32), z, b, b, kept, number, *out, *rows)
