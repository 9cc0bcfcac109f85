"""Large least-squares stages solved first without their bounds: the same optimum as with
them (and as cvxpy's encoding), whether the bounds bind or not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import solver.lp.backends as backends
from solver.lp.backends import solve_stage
from tests.solver.lp.test_substitution import _objective, _stage


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("binding", [False, True])
def test_the_bounds_left_out_first_give_the_bounded_optimum(
    seed: int, binding: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    stage, _ = _stage(seed)
    inf = np.full_like(stage.lb, np.inf)
    free = solve_stage(replace(stage, lb=-inf, ub=inf), "cvxpy")  # the minimizer, unbounded
    assert free is not None
    some = np.random.default_rng(seed).random(free.size) < 0.4
    lb, ub = np.where(some, free - 0.5, -inf), np.where(some, free + 0.5, inf)
    if binding:  # every 7th variable kept below its unbounded optimum: the answer is refused
        ub[::7] = free[::7] - 0.05
        lb[::7] = np.minimum(lb[::7], ub[::7] - 1.0)
    stage = replace(stage, lb=lb, ub=ub)
    answers: list[bool] = []
    orig = backends._without_loose_bounds

    def spy(s):  # type: ignore[no-untyped-def]
        y = orig(s)
        answers.append(y is not None)
        return y

    monkeypatch.setattr(backends, "_without_loose_bounds", spy)
    monkeypatch.setattr(backends, "SUBSTITUTE_MIN", 10**9)
    monkeypatch.setattr(backends, "LOOSE_BOUNDS_MIN", 1)
    d = solve_stage(stage, "highs")
    assert answers == [not binding]  # used where the bounds do not bind, refused where they do
    monkeypatch.setattr(backends, "LOOSE_BOUNDS_MIN", 10**9)
    bounded = solve_stage(stage, "highs")
    ref = solve_stage(stage, "cvxpy")
    if ref is None:  # the tightened bounds may leave no feasible point: then none of them has one
        assert binding and d is None and bounded is None
        return
    assert d is not None and bounded is not None
    assert _objective(stage, d) == pytest.approx(_objective(stage, bounded), rel=1e-8)
    assert _objective(stage, d) == pytest.approx(_objective(stage, ref), rel=1e-7)
    assert np.all(d >= stage.lb) and np.all(d <= stage.ub)
    assert np.max(stage.G @ d - stage.h) <= 1e-8


def test_a_singular_objective_keeps_its_bounds(monkeypatch: pytest.MonkeyPatch) -> None:
    # fewer residual rows than variables: without bounds the minimizers would be unbounded, so
    # the stage is not tried without them (no Clarabel call is spent on it)
    stage, x = _stage(0)
    assert stage.R is not None and stage.r is not None
    stage = replace(stage, R=stage.R[:40], r=stage.r[:40], lb=x - 1.0, ub=x + 1.0)
    calls: list[int] = []
    orig = backends._clarabel

    def spy(qp):  # type: ignore[no-untyped-def]
        calls.append(qp.nd)
        return orig(qp)

    monkeypatch.setattr(backends, "_clarabel", spy)
    monkeypatch.setattr(backends, "SUBSTITUTE_MIN", 10**9)
    monkeypatch.setattr(backends, "LOOSE_BOUNDS_MIN", 1)
    assert backends._without_loose_bounds(stage) is None and calls == []
    d = solve_stage(stage, "highs")
    ref = solve_stage(stage, "cvxpy")
    assert d is not None and ref is not None and len(calls) >= 1
    assert _objective(stage, d) == pytest.approx(_objective(stage, ref), rel=1e-7, abs=1e-12)
