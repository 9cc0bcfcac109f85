"""Difference equalities substituted out of least-squares stages: the same optimum as the stage
solved whole (Clarabel) and as cvxpy's independent encoding, the holds then exact."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import solver.lp.backends as backends
from solver.lp.backends import Stage, solve_stage
from solver.lp.substitution import difference_rows, substitute


def _stage(seed: int, cycle: bool = False, broken: bool = False) -> tuple[Stage, np.ndarray]:
    """A random LSQ stage of 80 variables: chains of holds x_k - x_k+1 = c (some rows scaled
    by -2 or 3), two general equalities, difference inequalities (some inside a chain),
    bounds; built around a feasible point x*, returned with it."""
    rng = np.random.default_rng(seed)
    v = 80
    x = rng.normal(size=v)
    rows, cols, vals, rhs = [], [], [], []
    r = 0
    for start in (0, 20, 50):
        for k in range(start, start + 12):
            s = float(rng.choice([1.0, -2.0, 3.0]))
            rows += [r, r]
            cols += [k, k + 1]
            vals += [s, -s]
            rhs.append(s * (x[k] - x[k + 1]) if seed % 2 else 0.0)
            r += 1
    if cycle:  # a redundant difference closes a cycle
        rows += [r, r]
        cols += [0, 5]
        vals += [1.0, -1.0]
        rhs.append(0.0)
        r += 1
    if not seed % 2:  # holds with c = 0: make x* satisfy them
        for start in (0, 20, 50):
            x[start : start + 13] = x[start]
    for _ in range(2):  # general equalities over three variables
        c = rng.choice(v, 3, replace=False)
        rows += [r] * 3
        cols += c.tolist()
        vals += rng.normal(size=3).tolist()
        r += 1
    Aeq = sp.csr_matrix((vals, (rows, cols)), shape=(r, v))
    Aeq.sum_duplicates()
    beq = Aeq @ x
    pairs = [(int(a), int(b)) for a, b in rng.choice(v, (40, 2)) if a != b] + [(2, 7), (55, 60)]
    G = sp.csr_matrix(
        (np.tile([1.0, -1.0], len(pairs)),
         (np.repeat(np.arange(len(pairs)), 2), np.array(pairs).reshape(-1))),
        shape=(len(pairs), v),
    )  # fmt: skip
    h = G @ x + rng.uniform(0.0, 0.5, len(pairs)) * (rng.random(len(pairs)) < 0.6)
    if broken:
        h[-1] = (G @ x)[-1] - 0.1  # inside chain 50..62: x55 - x60 is fixed by the holds
    lb = np.where(rng.random(v) < 0.3, x - rng.uniform(0, 0.2, v), -np.inf)
    ub = np.where(rng.random(v) < 0.3, x + rng.uniform(0, 0.2, v), np.inf)
    R = sp.random(v + 20, v, density=0.05, random_state=seed, format="csr") + sp.eye(v + 20, v)
    rr = rng.normal(size=v + 20)
    return Stage(v, 1, None, R.tocsr(), rr, Aeq, beq, G, h, lb, ub), x


def _objective(stage: Stage, d: np.ndarray) -> float:
    assert stage.R is not None and stage.r is not None
    return float(np.sum((stage.R @ d - stage.r) ** 2))


@pytest.mark.parametrize("seed", range(6))
def test_substituted_stage_has_the_same_optimum(seed: int, monkeypatch: pytest.MonkeyPatch
                                                ) -> None:  # fmt: skip
    stage, _ = _stage(seed)
    pairs = difference_rows(stage.Aeq.tocsr())
    assert np.count_nonzero(pairs) == 36
    monkeypatch.setattr(backends, "SUBSTITUTE_MIN", 1)
    sub = substitute(stage, pairs)
    assert sub is not None and sub.stage is not None
    assert sub.stage.K == 80 - 36 and sub.stage.Aeq.shape[0] == 2
    d = solve_stage(stage, "highs")
    monkeypatch.setattr(backends, "SUBSTITUTE_MIN", 10**9)
    whole = solve_stage(stage, "highs")
    ref = solve_stage(stage, "cvxpy")
    assert d is not None and whole is not None and ref is not None
    f, f_whole, f_ref = _objective(stage, d), _objective(stage, whole), _objective(stage, ref)
    assert f == pytest.approx(f_whole, rel=1e-8) and f == pytest.approx(f_ref, rel=1e-7)
    A = stage.Aeq.tocsr()
    assert np.max(np.abs(A[pairs] @ d - stage.beq[pairs])) <= 1e-12  # the holds: exact
    assert np.max(np.abs(A @ d - stage.beq)) <= 1e-8
    assert np.max(stage.G @ d - stage.h) <= 1e-8
    assert np.all(d >= stage.lb) and np.all(d <= stage.ub)


def test_a_cycle_of_differences_is_left_to_the_solver() -> None:
    stage, _ = _stage(0, cycle=True)
    assert substitute(stage, difference_rows(stage.Aeq.tocsr())) is None


def test_a_rule_inside_a_chain_that_cannot_hold_is_infeasible(monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:  # fmt: skip
    stage, _ = _stage(2, broken=True)
    sub = substitute(stage, difference_rows(stage.Aeq.tocsr()))
    assert sub is not None and sub.stage is None
    monkeypatch.setattr(backends, "SUBSTITUTE_MIN", 1)
    assert solve_stage(stage, "highs") is None
    assert solve_stage(stage, "cvxpy") is None  # the independent encoding agrees


def test_offsets_follow_the_constants_of_the_rows() -> None:
    stage, _ = _stage(1)  # odd seed: holds with nonzero constants
    pairs = difference_rows(stage.Aeq.tocsr())
    sub = substitute(stage, pairs)
    assert sub is not None
    y = np.random.default_rng(0).normal(size=sub.T.shape[1])
    d = sub.expand(y)
    A = stage.Aeq.tocsr()
    np.testing.assert_allclose(A[pairs] @ d, stage.beq[pairs], atol=1e-12)
