"""Property tests of `solve` on random small paths (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from solver.lp import CompensationLP, solve
from tests.solver.lp.oracles import block_l1_highs, direction_matrix, reversals
from tests.solver.lp.paths import objective, reversing_path


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    policy=st.sampled_from(["monotone", "hold", "free"]),
    bound=st.sampled_from([0.02, 0.05, 1.0]),
    m=st.integers(1, 4),
    n=st.integers(4, 6),
    idle=st.booleans(),
    singular=st.booleans(),
)
def test_solve_invariants(
    seed: int, policy: str, bound: float, m: int, n: int, idle: bool, singular: bool
) -> None:
    rng = np.random.default_rng(seed)
    p = reversing_path(rng, 40, m=m, n=n, bound=bound, policy=policy,
                       idle_axis=0 if idle else None, idle_span=(0.2, 0.5))  # fmt: skip
    if singular:
        A = p.A.copy()
        A[10:15, 0, :] = 0.0  # a pole on a few points
        p = CompensationLP(**{**p.__dict__, "A": A})
    sol = solve(p, "highs")
    # Hard constraints always hold.
    assert np.all(sol.delta >= p.lower) and np.all(sol.delta <= p.upper)
    assert reversals(p.nominal, sol.delta, policy, 1e-9) == 0
    np.testing.assert_allclose(
        sol.residual, np.einsum("kij,kj->ki", p.A, sol.delta) - p.b, atol=1e-15
    )
    met = np.all(np.abs(sol.residual) <= p.row_tol, axis=1)
    np.testing.assert_array_equal(sol.status == 0, met)
    if not singular:
        assert not np.any(sol.status == 1)
    # When the whole coupled problem is exactly feasible, the result is its optimum.
    G, h = direction_matrix(p.nominal, policy)
    ref = block_l1_highs(p.A, p.b, p.weights, p.lower, p.upper, G, h)
    if ref is not None:
        assert np.all(sol.status == 0)
        f, f_ref = objective(p, sol.delta), objective(p, ref)
        assert abs(f - f_ref) <= 1e-9 * max(f_ref, 1e-12)
