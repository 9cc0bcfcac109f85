"""Window repair equals one global coupled LP over the whole path (HiGHS as the oracle)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.lp import solve
from solver.lp.fastpath import fast_path
from tests.solver.lp.oracles import block_l1_highs, direction_matrix, reversals
from tests.solver.lp.paths import objective, reversing_path


def _instances(policy: str, count: int, N: int = 300) -> list[int]:
    """Seeds whose per-point optima reverse an axis and whose global LP is feasible."""
    seeds = []
    for seed in range(200):
        p = reversing_path(np.random.default_rng(seed), N, policy=policy)
        fast = fast_path(p.A, p.b, p.row_scale, p.weights)
        if reversals(p.nominal, fast.delta, policy, 1e-9) == 0:
            continue
        G, h = direction_matrix(p.nominal, policy)
        if block_l1_highs(p.A, p.b, p.weights, p.lower, p.upper, G, h) is None:
            continue
        seeds.append(seed)
        if len(seeds) == count:
            break
    assert len(seeds) == count
    return seeds


@pytest.mark.parametrize("policy", ["monotone", "hold", "free"])
def test_window_repair_matches_global_coupled_lp(policy: str) -> None:
    for seed in _instances(policy, 3):
        p = reversing_path(np.random.default_rng(seed), 300, policy=policy)
        G, h = direction_matrix(p.nominal, policy)
        ref = block_l1_highs(p.A, p.b, p.weights, p.lower, p.upper, G, h)
        assert ref is not None
        sol = solve(p)
        f, f_ref = objective(p, sol.delta), objective(p, ref)
        assert abs(f - f_ref) <= 1e-9 * f_ref, (seed, f, f_ref)
        assert np.all(sol.status == 0)
        assert sol.general.any() and sol.reversal_held.any()
        assert reversals(p.nominal, sol.delta, policy, 1e-9) == 0
