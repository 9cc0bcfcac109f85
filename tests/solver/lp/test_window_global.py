"""Window repair equals one global coupled LP over the whole path (HiGHS as the oracle)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from solver.lp import CompensationLP, solve
from solver.lp.fastpath import fast_path
from tests.solver.lp.oracles import block_l1_highs, direction_matrix, reversals
from tests.solver.lp.paths import objective, reversing_path


def _path(seed: int, policy: str, N: int = 300) -> CompensationLP:
    # Axis seed % 5 stands still on the middle third (an idle stretch between two motions).
    return reversing_path(
        np.random.default_rng(seed), N, policy=policy, idle_axis=seed % 5, idle_span=(0.3, 0.6)
    )


def _instances(policy: str, count: int) -> list[int]:
    """Seeds whose per-point optima reverse an axis and whose global LP is feasible."""
    seeds = []
    for seed in range(200):
        p = _path(seed, policy)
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
        p = _path(seed, policy)
        G, h = direction_matrix(p.nominal, policy)
        ref = block_l1_highs(p.A, p.b, p.weights, p.lower, p.upper, G, h)
        assert ref is not None
        sol = solve(p)
        f, f_ref = objective(p, sol.delta), objective(p, ref)
        assert abs(f - f_ref) <= 1e-9 * f_ref, (seed, f, f_ref)
        assert np.all(sol.status == 0)
        assert sol.general.any() and sol.reversal_held.any()
        assert reversals(p.nominal, sol.delta, policy, 1e-9) == 0


def test_idle_policies_differ_on_an_idle_stretch() -> None:
    seed = _instances("free", 1)[0]
    f = {pol: objective(_path(seed, pol), solve(_path(seed, pol)).delta) for pol in
         ("free", "monotone", "hold")}  # fmt: skip
    # Each policy constrains at least as much as the previous one.
    assert f["free"] <= f["monotone"] * (1 + 1e-9)
    assert f["monotone"] <= f["hold"] * (1 + 1e-9)


def _free_stretch(p: CompensationLP, axis: int) -> np.ndarray:
    """(N-1, n) bool: the idle steps of `axis` (its idle stretch) marked free."""
    free = np.zeros((p.nominal.shape[0] - 1, p.nominal.shape[1]), dtype=bool)
    free[:, axis] = np.abs(np.diff(p.nominal[:, axis])) <= 1e-12
    assert free[:, axis].sum() > 50
    return free


@pytest.mark.parametrize("policy", ["monotone", "hold"])
def test_free_steps_match_the_global_lp_without_their_rules(policy: str) -> None:
    """Steps marked free (a canned cycle's drill axis between holes) carry no rule: the repair
    equals the global LP whose rule matrix leaves exactly those steps out, and is no worse than
    the same path with the idle stretch under its policy."""
    for seed in _instances(policy, 3):
        p = _path(seed, policy)
        free = _free_stretch(p, seed % 5)
        G, h = direction_matrix(p.nominal, policy, free)
        ref = block_l1_highs(p.A, p.b, p.weights, p.lower, p.upper, G, h)
        assert ref is not None
        sol = solve(replace(p, free_steps=free))
        f, f_ref = objective(p, sol.delta), objective(p, ref)
        assert abs(f - f_ref) <= 1e-9 * f_ref, (seed, f, f_ref)
        assert np.all(G @ sol.delta.reshape(-1) <= h + 1e-9)
        f_policy = objective(p, solve(p).delta)
        assert f <= f_policy * (1 + 1e-9)


def test_free_steps_leave_the_idle_stretch_unconstrained() -> None:
    """Under "hold" an idle stretch keeps one correction; marked free, its corrections follow
    their own optimum there (they differ from step to step)."""
    seed = _instances("hold", 1)[0]
    p = _path(seed, "hold")
    axis = seed % 5
    free = _free_stretch(p, axis)
    held = solve(p).delta[:, axis]
    loose = solve(replace(p, free_steps=free)).delta[:, axis]
    idle = np.flatnonzero(free[:, axis])
    assert np.ptp(held[idle]) <= 1e-9  # one value over the held stretch
    assert np.ptp(loose[idle]) > 1e-6
