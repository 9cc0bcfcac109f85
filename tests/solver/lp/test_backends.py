"""All four backends agree on window problems with binding bounds and direction constraints."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solver.errors import OptionsError
from solver.lp import BACKENDS, solve
from solver.lp.backends import Stage, solve_stage
from tests.solver.lp.oracles import block_l1_highs, direction_matrix
from tests.solver.lp.paths import objective, reversing_path


def _random_window(seed: int) -> tuple[Stage, np.ndarray, np.ndarray]:
    """A feasible window stage whose optimum has binding bounds and direction rows.

    Built around a random feasible point d0: equalities through d0, a third of the direction
    rows and of the bounds tight at d0, the rest with slack. Returns the stage and the
    (K, m, n) / (K, m) equalities for the independent oracle.
    """
    rng = np.random.default_rng(seed)
    K = int(rng.integers(5, 16))
    n = int(rng.integers(3, 6))
    m = int(rng.integers(1, n))
    A = rng.normal(size=(K, m, n))
    d0 = rng.normal(size=(K, n)) * 0.05
    b = np.einsum("kij,kj->ki", A, d0)
    nominal = np.cumsum(rng.normal(size=(K, n)) * 0.03, axis=0)
    G, h0 = direction_matrix(nominal, "monotone")
    slack = np.where(rng.random(G.shape[0]) < 0.33, 0.0, rng.uniform(0, 0.05, G.shape[0]))
    gd0 = G @ d0.reshape(-1)
    h = np.maximum(h0, gd0) + slack  # d0 feasible; tight rows where slack == 0
    tight = rng.random((K, n)) < 0.33
    lb = np.where(tight, d0, d0 - rng.uniform(0.0, 0.1, (K, n)))
    ub = np.where(rng.random((K, n)) < 0.33, d0, d0 + rng.uniform(0.0, 0.1, (K, n)))
    Aeq = sp.block_diag(list(A), format="csr")
    stage = Stage(
        K, n, np.tile(rng.uniform(0.5, 2.0, n), K), None, None, Aeq, b.reshape(-1),
        sp.csr_matrix(G), h, lb.reshape(-1), ub.reshape(-1),
    )  # fmt: skip
    return stage, A, b


def _l1(stage: Stage, d: np.ndarray) -> float:
    assert stage.weights is not None
    return float(stage.weights @ np.abs(d))


@pytest.mark.parametrize("seed", range(8))
def test_backends_agree_on_window_lp(seed: int) -> None:
    stage, A, b = _random_window(seed)
    K, n = stage.K, stage.n
    assert stage.weights is not None
    ref = block_l1_highs(
        A,
        b,
        stage.weights[:n],
        stage.lb.reshape(K, n),
        stage.ub.reshape(K, n),
        stage.G,
        stage.h,
    )
    assert ref is not None
    f_ref = _l1(stage, ref.reshape(-1))
    for backend in BACKENDS:
        d = solve_stage(stage, backend)
        assert d is not None, backend
        assert np.max(np.abs(stage.Aeq @ d - stage.beq)) < 1e-9, backend
        assert np.max(stage.G @ d - stage.h) < 1e-9, backend
        assert np.all(d >= stage.lb - 1e-12) and np.all(d <= stage.ub + 1e-12), backend
        assert abs(_l1(stage, d) - f_ref) <= 1e-9 * f_ref, (backend, _l1(stage, d), f_ref)


@pytest.mark.parametrize("seed", range(3))
def test_backends_agree_on_phase_one_least_squares(seed: int) -> None:
    stage, _, _ = _random_window(100 + seed)
    # Phase 1 of the relaxed problem: residual of an inconsistent right-hand side.
    rng = np.random.default_rng(seed)
    r = stage.beq + rng.normal(size=stage.beq.size) * 0.02
    lsq = Stage(
        stage.K, stage.n, None, sp.csr_matrix(stage.Aeq), r, sp.csr_matrix((0, stage.K * stage.n)),
        np.zeros(0), stage.G, stage.h, stage.lb, stage.ub,
    )  # fmt: skip
    values = {}
    for backend in BACKENDS:
        d = solve_stage(lsq, backend)
        assert d is not None
        values[backend] = float(np.sum((lsq.R @ d - r) ** 2))
    f = values["clarabel"]
    for backend, v in values.items():
        # OSQP's ADMM reaches ~2e-8 relative on these QPs (eps 1e-10), the others 1e-9.
        rtol = 5e-8 if backend == "osqp" else 1e-9
        assert abs(v - f) <= rtol * f + 1e-14, (backend, values)


def test_every_backend_reports_infeasibility() -> None:
    stage, _, _ = _random_window(3)
    v = stage.K * stage.n
    row = sp.csr_matrix(([1.0], ([0], [0])), shape=(1, v))
    # d_0 == ub_0 + 1 contradicts the bounds.
    bad = Stage(
        stage.K, stage.n, stage.weights, None, None, sp.vstack([stage.Aeq, row], format="csr"),
        np.concatenate([stage.beq, [stage.ub[0] + 1.0]]), stage.G, stage.h, stage.lb, stage.ub,
    )  # fmt: skip
    for backend in BACKENDS:
        assert solve_stage(bad, backend) is None, backend


def test_full_solve_agrees_across_backends() -> None:
    p = reversing_path(np.random.default_rng(42), 40, bound=0.06)
    results = {be: solve(p, be) for be in BACKENDS}
    f = objective(p, results["highs"].delta)
    for be, sol in results.items():
        assert abs(objective(p, sol.delta) - f) <= 1e-9 * f, be
        assert np.array_equal(sol.status, results["highs"].status), be


def test_unknown_backend_is_an_options_error() -> None:
    p = reversing_path(np.random.default_rng(0), 5)
    with pytest.raises(OptionsError):
        solve(p, "gurobi")
