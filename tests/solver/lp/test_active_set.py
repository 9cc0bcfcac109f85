"""The active-set method for large least-squares stages (solver.lp.active_set): where it answers,
the same minimizer as cvxpy's encoding and Clarabel's path, every rule and bound met; where it
cannot certify one (a binding bound, a singular objective, a row that is not a difference), no
answer; and the plate-drilling stage of a long cycle goes through it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

import solver.lp.active_set as active_set
import solver.lp.backends as backends
from solver.lp.backends import Stage, solve_stage


def _cycle_stage(seed: int, holes: int = 60, row: int = 12, holds: bool = True) -> Stage:
    """A canned cycle's least-squares stage in miniature: per hole X, Y, Z and, shared by all
    holes, two rotary corrections (as one variable each, or per hole tied by holds); per hole
    five residual rows (the hole position and the tool axis); Y monotone (non-decreasing)
    along each row of holes, X stepping by `step` (a rule that only a correction of more than
    that could break), the first hole's variables pinned at 0."""
    rng = np.random.default_rng(seed)
    n = 3
    shared = 2 if not holds else 2 * holes
    v = n * holes + shared
    X, Y, Z = (np.arange(holes) * n + i for i in range(3))
    B = n * holes + (np.zeros(holes, dtype=int) if not holds else 2 * np.arange(holes))
    C = B + 1
    rows, cols, vals = [], [], []
    r = 0
    for k in range(holes):
        for var in (X[k], Y[k], Z[k]):  # position rows: the hole's own axes plus lever arms
            rows += [r, r, r]
            cols += [var, B[k], C[k]]
            vals += [1.0 + 0.1 * rng.random(), rng.normal() * 0.3, rng.normal() * 0.3]
            r += 1
        for _ in range(2):  # tool-axis rows: the rotary corrections only
            rows += [r, r]
            cols += [B[k], C[k]]
            vals += rng.normal(size=2).tolist()
            r += 1
    R = sp.csr_matrix((vals, (rows, cols)), shape=(r, v))
    # errors that wander along a row: the Y correction wants to go back and forth
    t = np.arange(r)
    rr = 0.01 * np.sin(t * (0.3 + 0.2 * rng.random())) + 0.003 * rng.normal(size=r)
    g_rows, g_cols, g_vals, h = [], [], [], []
    q = 0
    for k in range(holes - 1):
        if (k + 1) % row:  # within a row: Y idle (monotone up), X moving by 1 mm
            g_rows += [q, q]
            g_cols += [Y[k], Y[k + 1]]
            g_vals += [1.0, -1.0]  # y_k - y_k+1 <= 0
            h.append(0.0)
            q += 1
            g_rows += [q, q]
            g_cols += [X[k], X[k + 1]]
            g_vals += [1.0, -1.0]  # x_k - x_k+1 <= 1
            h.append(1.0)
            q += 1
    G = sp.csr_matrix((g_vals, (g_rows, g_cols)), shape=(q, v))
    e_rows, e_cols, e_vals = [], [], []
    if holds:
        for k in range(holes - 1):
            for a in (B, C):
                s = float(rng.choice([1.0, -2.0]))
                e_rows += [len(e_rows) // 2] * 2
                e_cols += [a[k], a[k + 1]]
                e_vals += [s, -s]
    Aeq = sp.csr_matrix((e_vals, (e_rows, e_cols)), shape=(len(e_rows) // 2, v))
    lb = np.full(v, -5.0)
    ub = np.full(v, 5.0)
    lb[[X[0], Y[0], Z[0]]] = ub[[X[0], Y[0], Z[0]]] = 0.0
    return Stage(v, 1, None, R, rr, Aeq, np.zeros(Aeq.shape[0]), G, np.array(h), lb, ub)


def _objective(stage: Stage, d: np.ndarray) -> float:
    assert stage.R is not None and stage.r is not None
    return float(np.sum((stage.R @ d - stage.r) ** 2))


def _cvxpy_value(stage: Stage) -> float:
    """The stage's optimal value from cvxpy's own encoding (its default Clarabel settings):
    independent of both backends' forms."""
    import cvxpy as cp

    assert stage.R is not None and stage.r is not None
    x = cp.Variable(stage.K)
    cons = [stage.G @ x <= stage.h, x >= stage.lb, x <= stage.ub]
    if stage.Aeq.shape[0]:
        cons.append(stage.Aeq @ x == stage.beq)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(stage.R @ x - stage.r)), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    return float(prob.value)


def _feasible(stage: Stage, d: np.ndarray, tol: float = 1e-11) -> bool:
    return bool(
        np.all(stage.G @ d - stage.h <= tol)
        and np.all(np.abs(stage.Aeq @ d - stage.beq) <= tol)
        and np.all(d >= stage.lb - tol) and np.all(d <= stage.ub + tol)
    )  # fmt: skip


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("holds", [False, True])
def test_the_active_set_gives_the_minimizer(seed: int, holds: bool) -> None:
    stage = _cycle_stage(seed, holds=holds)
    x = active_set.solve_lsq(stage)
    assert x is not None
    clar = backends._solve_general(stage, "clarabel")
    assert clar is not None
    assert _feasible(stage, x)
    # the minimizer is unique (R has full column rank once the first hole is pinned)
    assert _objective(stage, x) == pytest.approx(_objective(stage, clar), rel=1e-9)
    assert _objective(stage, x) == pytest.approx(_cvxpy_value(stage), rel=1e-6)
    np.testing.assert_allclose(x, clar, atol=1e-6)
    # the rules do bind: without them the minimizer is another point
    free = replace(stage, G=sp.csr_matrix((0, stage.K)), h=np.zeros(0))
    y = active_set.solve_lsq(free)
    assert y is not None and not _feasible(stage, y)
    assert _objective(stage, y) < _objective(stage, x) * (1 - 1e-6)


def _coupled_stage(seed: int) -> Stage:
    """Eight variables in one monotone chain (x_k <= x_k+1), a dense random objective: every
    rule's multiplier depends on all the others, so rules added for a broken minimizer can
    turn out not to bind."""
    rng = np.random.default_rng(seed)
    v = 8
    R = sp.csr_matrix(rng.normal(size=(12, v)))
    r = rng.normal(size=12) * 3
    G = sp.csr_matrix(sp.diags([np.ones(v - 1), -np.ones(v - 1)], [0, 1], shape=(v - 1, v)))
    inf = np.full(v, np.inf)
    empty = sp.csr_matrix((0, v))
    return Stage(v, 1, None, R, r, empty, np.zeros(0), G, np.zeros(v - 1), -inf, inf)


def test_rules_added_too_many_are_dropped_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """A rule that a minimizer breaks need not bind at the optimum: the multipliers take it
    out again (the method's second half), and the answer is still cvxpy's."""
    dropped: list[int] = []
    orig = active_set._multipliers

    def spy(*args):  # type: ignore[no-untyped-def]
        lam = orig(*args)
        if lam is not None:
            dropped.append(int(np.sum(lam < -active_set.DUAL_TOL * args[-1])))
        return lam

    monkeypatch.setattr(active_set, "_multipliers", spy)
    answered = with_drops = 0
    for seed in range(40):
        dropped.clear()
        stage = _coupled_stage(seed)
        x = active_set.solve_lsq(stage)
        if x is None:
            continue  # no convergence within MAX_ROUNDS: the general path would solve it
        answered += 1
        with_drops += any(dropped)
        assert _feasible(stage, x)
        assert _objective(stage, x) == pytest.approx(_cvxpy_value(stage), rel=1e-6)
    assert answered >= 30 and with_drops >= 3


def test_no_answer_where_it_cannot_certify_one() -> None:
    stage = _cycle_stage(1)
    x = active_set.solve_lsq(stage)
    assert x is not None
    # a bound that the minimizer would cross
    ub = stage.ub.copy()
    k = int(np.argmax(np.abs(x) * (stage.lb < stage.ub)))
    ub[k] = x[k] - 1e-3 if x[k] > 0 else ub[k]
    lb = stage.lb.copy()
    lb[k] = x[k] + 1e-3 if x[k] <= 0 else lb[k]
    assert active_set.solve_lsq(replace(stage, lb=lb, ub=ub)) is None
    # a singular objective: a variable no residual row holds
    keep = np.ones(stage.K)
    keep[7] = 0.0
    R = (stage.R @ sp.diags(keep)).tocsr()
    R.eliminate_zeros()
    assert active_set.solve_lsq(replace(stage, R=R)) is None
    # a rule over three variables is not a difference
    G = sp.vstack([stage.G, sp.csr_matrix(([1.0, 1.0, -1.0], ([0, 0, 0], [3, 4, 5])),
                                           shape=(1, stage.K))], format="csr")
    assert active_set.solve_lsq(replace(stage, G=G, h=np.append(stage.h, 1.0))) is None
    # an L1 stage is not for it
    assert active_set.solve_lsq(replace(stage, weights=np.ones(stage.K))) is None


def _answers(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """Whether each call of `active_set.solve_lsq` from now on gave an answer."""
    used: list[bool] = []
    orig = active_set.solve_lsq

    def spy(s: Stage) -> np.ndarray | None:
        y = orig(s)
        used.append(y is not None)
        return y

    monkeypatch.setattr(active_set, "solve_lsq", spy)
    return used


def test_large_stages_go_through_it(monkeypatch: pytest.MonkeyPatch) -> None:
    stage = _cycle_stage(2, holes=7000)  # 21,000 + 14,000 variables, 7,000 - 1 holds
    assert stage.K * stage.n >= backends.LOOSE_BOUNDS_MIN
    used = _answers(monkeypatch)
    d = solve_stage(stage, "highs")
    assert used == [True]  # after the holds were substituted
    monkeypatch.setattr(backends, "LOOSE_BOUNDS_MIN", 10**9)
    monkeypatch.setattr(backends, "SUBSTITUTE_MIN", 10**9)
    ref = solve_stage(stage, "highs")  # Clarabel on the whole stage
    assert d is not None and ref is not None
    assert _feasible(stage, d, 1e-9)
    assert _objective(stage, d) == pytest.approx(_objective(stage, ref), rel=1e-8)


def test_a_plate_program_gets_the_same_corrections_with_and_without_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """End to end: a plate-drilling program (one G81 cycle of 8,000 holes: its least-squares
    stage has 24,015 variables after the holds are substituted) is compensated through the
    active set, and the corrections are those of the interior-point path."""
    import solver.api as api
    from bench.drilling import drilling_text

    machine = api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])
    text = drilling_text(8000)
    used = _answers(monkeypatch)
    options = api.CompensateOptions(include_points=False)
    fast = api.compensate_program(text, machine, "optimized", (), options)
    assert True in used
    monkeypatch.setattr(active_set, "solve_lsq", lambda s: None)
    slow = api.compensate_program(text, machine, "optimized", (), options)
    np.testing.assert_allclose(fast.outcome.correction, slow.outcome.correction, atol=1e-6)
    assert fast.summary.flags == slow.summary.flags
