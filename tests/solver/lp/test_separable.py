"""Splitting the zero-optimum parts off an L1 stage keeps its optimum: checked against the
whole stage solved by HiGHS in split form (d = p - q, scipy's linprog, written here from the
mathematical statement), on random chain stages built to have every kind of part."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

import solver.lp.separable as separable
from solver.lp.backends import Stage, solve_stage
from solver.lp.separable import solve_l1_split, split_zero


@pytest.fixture(autouse=True)
def _always_split(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every stage of these tests goes through the split, whatever its size."""
    monkeypatch.setattr(separable, "SPLIT_MIN", 0)


def _linprog_l1(stage: Stage) -> tuple[float, np.ndarray] | None:
    """(optimal value, d) of min sum w |d| over the whole stage, split variables, HiGHS."""
    v = stage.K * stage.n
    assert stage.weights is not None
    G = sp.csr_matrix(stage.G)
    A = sp.csr_matrix(stage.Aeq)
    res = linprog(
        np.concatenate([stage.weights, stage.weights]),
        A_ub=sp.hstack([G, -G]) if G.shape[0] else None,
        b_ub=stage.h if G.shape[0] else None,
        A_eq=sp.hstack([A, -A]) if A.shape[0] else None,
        b_eq=stage.beq if A.shape[0] else None,
        bounds=[(0, None)] * (2 * v),
        method="highs",
    )
    if res.status == 2:
        return None
    assert res.status == 0
    d = res.x[:v] - res.x[v:]
    return float(res.fun), d


def _bounded(stage: Stage) -> Stage:
    """The stage's bounds as rows, so that the split-form oracle sees them."""
    v = stage.K * stage.n
    eye = sp.identity(v, format="csr")
    fu, fl = np.isfinite(stage.ub), np.isfinite(stage.lb)
    G = sp.vstack([stage.G, eye[fu], -eye[fl]], format="csr")
    h = np.concatenate([stage.h, stage.ub[fu], -stage.lb[fl]])
    return Stage(stage.K, stage.n, stage.weights, None, None, stage.Aeq, stage.beq, G, h,
                 np.full(v, -np.inf), np.full(v, np.inf))  # fmt: skip


def _chain_stage(rng: np.random.Generator, K: int, n: int) -> Stage:
    """K points x n axes, feasible by construction at a point x0 that is 0 but for a few
    segments of some axes. Per axis a chain of step rows  -s (d_{k+1} - d_k) <= h  (the
    direction rule's form) holding at x0 with slack 0 (binding), small, or large (no point of
    the box violates it); equality rows coupling two axes of a point, rhs taken at x0 (0 where
    x0 is 0); boxes around x0 and 0, a few leaving 0 out; a few zero weights."""
    v = K * n
    moved = np.zeros((K, n))
    for _ in range(int(rng.integers(1, 4))):
        k0 = int(rng.integers(0, K - 10))
        moved[k0 : k0 + int(rng.integers(3, 10)), int(rng.integers(0, n))] = rng.normal(0, 0.3)
    x0 = moved.reshape(-1)
    rows, cols, vals, h = [], [], [], []
    r = 0
    for k in range(K - 1):
        for i in range(n):
            if rng.random() < 0.15:
                continue
            sgn = rng.choice([-1.0, 1.0])
            j1, j0 = (k + 1) * n + i, k * n + i
            slack = rng.choice([0.0, 0.05 * rng.random(), 5.0])
            rows += [r, r]
            cols += [j1, j0]
            vals += [-sgn, sgn]
            h.append(-sgn * (x0[j1] - x0[j0]) + slack)
            r += 1
    G = sp.csr_matrix((vals, (rows, cols)), shape=(r, v))
    erows, ecols, evals = [], [], []
    for q, k in enumerate(rng.choice(K, size=max(1, K // 12), replace=False)):
        cc = rng.choice(n, size=2, replace=False)
        erows += [q, q]
        ecols += [int(k) * n + int(cc[0]), int(k) * n + int(cc[1])]
        evals += list(rng.normal(size=2))
    Aeq = sp.csr_matrix((evals, (erows, ecols)), shape=(len(erows) // 2, v))
    lb = np.minimum(x0, 0.0) - rng.uniform(0.2, 1.0, v)
    ub = np.maximum(x0, 0.0) + rng.uniform(0.2, 1.0, v)
    off = np.flatnonzero(x0 > 0.05)[:3]
    lb[off] = 0.5 * x0[off]  # boxes that leave 0 out
    weights = np.tile(rng.uniform(0.5, 2.0, n), K)
    weights[rng.random(v) < 0.01] = 0.0
    return Stage(K, n, weights, None, None, Aeq, Aeq @ x0, G, np.array(h), lb, ub)


@pytest.mark.parametrize("seed", range(12))
def test_split_keeps_the_optimum(seed: int) -> None:
    rng = np.random.default_rng(seed)
    stage = _chain_stage(rng, K=int(rng.integers(90, 200)), n=5)
    ref = _linprog_l1(_bounded(stage))
    d = solve_l1_split(stage, "highs")
    if ref is None:
        assert d is None
        return
    assert d is not None
    fun, _ = ref
    w = stage.weights
    assert w is not None
    assert float(np.sum(w * np.abs(d))) == pytest.approx(fun, rel=1e-9, abs=1e-11)
    assert np.all(stage.G @ d <= stage.h + 1e-9)
    assert np.allclose(stage.Aeq @ d, stage.beq, atol=1e-9)
    assert np.all(d >= stage.lb) and np.all(d <= stage.ub)


@pytest.mark.parametrize("seed", range(12))
def test_split_off_variables_are_zero_at_every_optimum(seed: int) -> None:
    """A split-off variable is 0 at *the* optimum: fixing it to +-1e-3 (where its box allows)
    must cost strictly more than the optimum (or be infeasible)."""
    rng = np.random.default_rng(100 + seed)
    stage = _chain_stage(rng, K=int(rng.integers(90, 200)), n=5)
    split = split_zero(stage)
    ref = _linprog_l1(_bounded(stage))
    if ref is None:
        assert solve_l1_split(stage, "highs") is None
        return
    assert split is not None and (~split.live).any()
    fun, _ = ref
    for j in rng.choice(np.flatnonzero(~split.live), size=8):
        for eps in (1e-3, -1e-3):
            if not stage.lb[j] <= eps <= stage.ub[j]:
                continue
            lb, ub = stage.lb.copy(), stage.ub.copy()
            lb[j] = ub[j] = eps
            moved = Stage(stage.K, stage.n, stage.weights, None, None, stage.Aeq, stage.beq,
                          stage.G, stage.h, lb, ub)  # fmt: skip
            other = _linprog_l1(_bounded(moved))
            # its component alone costs w_j * 1e-3 >= 5e-4 more; the others are unchanged
            assert other is None or other[0] > fun + 1e-4


def test_live_parts_are_those_that_must_move() -> None:
    """Two chains of three variables: one whose rows hold at 0, one with a row that 0
    violates; an equality with rhs 0 on the first keeps it splittable."""
    G = sp.csr_matrix(np.array([
        [1.0, -1.0, 0, 0, 0, 0],   # d0 - d1 <= 1   (holds at 0)
        [0, 1.0, -1.0, 0, 0, 0],   # d1 - d2 <= 0   (holds at 0, binds)
        [0, 0, 0, 1.0, -1.0, 0],   # d3 - d4 <= -0.5 (0 violates it)
        [0, 0, 0, 0, 1.0, -1.0],   # d4 - d5 <= 9   (box: never violated)
    ]))  # fmt: skip
    Aeq = sp.csr_matrix(np.array([[1.0, 2.0, 0, 0, 0, 0]]))
    stage = Stage(6, 1, np.ones(6), None, None, Aeq, np.array([0.0]), G,
                  np.array([1.0, 0.0, -0.5, 9.0]), np.full(6, -2.0), np.full(6, 2.0))  # fmt: skip
    split = split_zero(stage)
    assert split is not None and split.stage is not None
    assert split.live.tolist() == [False, False, False, True, True, False]
    assert split.stage.G.shape == (1, 2)  # d4 - d5 <= 9 left out: no box point violates it
    d = solve_l1_split(stage, "highs")
    ref = _linprog_l1(_bounded(stage))
    assert d is not None and ref is not None
    assert float(np.sum(np.abs(d))) == pytest.approx(ref[0], abs=1e-12)


def test_zero_weight_box_without_zero_and_violated_empty_rows() -> None:
    v = 3
    G = sp.csr_matrix((0, v))
    Aeq = sp.csr_matrix((0, v))
    base = dict(K=v, n=1, R=None, r=None, Aeq=Aeq, beq=np.zeros(0), G=G, h=np.zeros(0))
    lb, ub = np.full(v, -1.0), np.full(v, 1.0)
    all_zero = split_zero(Stage(weights=np.ones(v), lb=lb, ub=ub, **base))
    assert all_zero is not None and all_zero.stage is None and not all_zero.live.any()
    w0 = split_zero(Stage(weights=np.array([1.0, 0.0, 1.0]), lb=lb, ub=ub, **base))
    assert w0 is not None and w0.live.tolist() == [False, True, False]
    lb2 = np.array([-1.0, 0.25, -1.0])
    off = split_zero(Stage(weights=np.ones(v), lb=lb2, ub=ub, **base))
    assert off is not None and off.live.tolist() == [False, True, False]
    d = solve_l1_split(Stage(weights=np.ones(v), lb=lb2, ub=ub, **base), "highs")
    assert d is not None and d.tolist() == [0.0, 0.25, 0.0]
    # a row that lost every variable and is violated: left to the solver (infeasible)
    bad = Stage(v, 1, np.ones(v), None, None, sp.csr_matrix((1, v)), np.array([1.0]), G,
                np.zeros(0), lb, ub)  # fmt: skip
    assert split_zero(bad) is None


def test_infeasible_live_part_is_reported() -> None:
    rng = np.random.default_rng(7)
    stage = _chain_stage(rng, K=120, n=5)
    # an equality no box point meets, on a point whose other rows hold at 0
    v = stage.K * stage.n
    extra = sp.csr_matrix(([1.0], ([0], [3 * 5 + 1])), shape=(1, v))
    bad = Stage(stage.K, stage.n, stage.weights, None, None,
                sp.vstack([stage.Aeq, extra], format="csr"),
                np.concatenate([stage.beq, [stage.ub[3 * 5 + 1] + 1.0]]),
                stage.G, stage.h, stage.lb, stage.ub)  # fmt: skip
    assert _linprog_l1(_bounded(bad)) is None
    assert solve_l1_split(bad, "highs") is None


def test_a_row_the_box_can_violate_is_kept() -> None:
    """d0 - d1 <= 1.99 over the box [-1, 1]^2 is not redundant (its maximum there is 2): with
    d0 = 1 and d1 + d2 = -1 (d2 ten times dearer) it binds, d1 = -0.99, d2 = -0.01. d3 is a
    part of its own, split off at 0."""
    G = sp.csr_matrix(np.array([[1.0, -1.0, 0.0, 0.0]]))
    Aeq = sp.csr_matrix(np.array([[1.0, 0, 0, 0], [0, 1.0, 1.0, 0]]))
    stage = Stage(4, 1, np.array([1.0, 1.0, 10.0, 1.0]), None, None, Aeq,
                  np.array([1.0, -1.0]), G, np.array([1.99]), np.full(4, -1.0),
                  np.full(4, 1.0))  # fmt: skip
    split = split_zero(stage)
    assert split is not None and split.stage is not None
    assert split.live.tolist() == [True, True, True, False]
    x = solve_stage(split.stage, "highs")
    assert x is not None
    assert x.tolist() == pytest.approx([1.0, -0.99, -0.01], abs=1e-12)


def test_rows_without_variables_anywhere_in_the_matrix() -> None:
    """Empty rows (after the fixed variables of a window went to the right-hand side), also
    the last ones, split like any other stage: rows holding at 0 are dropped, d = 0 where
    nothing moves, and the live part is solved."""
    G = sp.csr_matrix(np.array([[1.0, -1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    Aeq = sp.csr_matrix(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]))
    stage = Stage(3, 1, np.ones(3), None, None, Aeq, np.array([0.5, 0.0]), G,
                  np.array([0.0, 0.0, 1.0]), np.full(3, -1.0), np.full(3, 1.0))  # fmt: skip
    split = split_zero(stage)
    assert split is not None and split.live.tolist() == [False, False, True]
    assert split.stage is not None
    x = solve_stage(split.stage, "highs")
    assert x is not None and x.tolist() == [0.5]
    # a violated empty row: left to the solver, which reports infeasibility
    bad = Stage(3, 1, np.ones(3), None, None, Aeq, np.array([0.5, 0.0]), G,
                np.array([0.0, -1.0, 1.0]), np.full(3, -1.0), np.full(3, 1.0))  # fmt: skip
    assert split_zero(bad) is None
    assert solve_l1_split(bad, "highs") is None


def test_components_compiled_and_scipy_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled union-find and scipy's connected components give the same partition."""
    rng = np.random.default_rng(2)
    v = 300
    a = rng.integers(0, v, 150)
    b = rng.integers(0, v, 150)
    fast = separable._components(a, b, v)
    monkeypatch.setattr(separable, "_bandqp", None)
    slow = separable._components(a, b, v)
    # the same sets: label pairs map one to one
    pairs = set(zip(fast.tolist(), slow.tolist(), strict=True))
    assert len(pairs) == len(set(fast.tolist())) == len(set(slow.tolist()))


@pytest.mark.parametrize("seed", range(8))
def test_without_zeros_is_scipys_eliminate_zeros(seed: int) -> None:
    """The same arrays as scipy's eliminate_zeros on a copy, from CSR or another format, and
    the caller's matrix left as it was."""
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(0, 25)), int(rng.integers(1, 30))
    M = sp.csr_matrix(rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.4))
    if M.nnz:
        M.data[rng.random(M.nnz) < 0.3] = 0.0  # explicit zeros
    before = (M.indptr.copy(), M.indices.copy(), M.data.copy())
    for given in (M, M.tocoo()):
        want = M.copy()
        want.eliminate_zeros()
        got = separable._without_zeros(given)
        assert got.format == "csr" and got.shape == want.shape
        assert np.array_equal(got.indptr, want.indptr)
        assert np.array_equal(got.indices, want.indices)
        assert np.array_equal(got.data, want.data)
    assert all(np.array_equal(a, b) for a, b in zip(before, (M.indptr, M.indices, M.data),
                                                    strict=True))  # fmt: skip
