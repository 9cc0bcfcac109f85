"""Bounds: binding bounds go to the general solver; unmeetable equations get status 2."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from solver.errors import OptionsError
from solver.lp import CompensationLP, solve
from tests.solver.lp.oracles import block_l1_highs
from tests.solver.lp.paths import random_points


def _with(p: CompensationLP, **kw: object) -> CompensationLP:
    return CompensationLP(**{**p.__dict__, **kw})


def test_binding_bounds_still_compensated_match_highs() -> None:
    rng = np.random.default_rng(3)
    p = random_points(rng, 300, 2, 5)
    unb = solve(p)
    # Bounds at 60 % of the unbounded optimum's largest correction: other bases remain.
    lim = 0.6 * np.max(np.abs(unb.delta), axis=1, keepdims=True) * np.ones((1, 5))
    q = _with(p, lower=-lim, upper=lim)
    sol = solve(q)
    bound_met = np.flatnonzero((sol.status == 0) & sol.general)
    assert bound_met.size >= 20
    for k in np.concatenate([bound_met[:60], np.flatnonzero(~sol.general)[:20]]):
        r = block_l1_highs(q.A[k : k + 1], q.b[k : k + 1], q.weights, q.lower[k : k + 1],
                           q.upper[k : k + 1])  # fmt: skip
        assert r is not None
        f, f_ref = np.sum(q.weights * np.abs(sol.delta[k])), np.sum(q.weights * np.abs(r[0]))
        assert abs(f - f_ref) <= 1e-9 * f_ref
    assert sol.general.sum() > 0
    assert np.all(sol.delta >= q.lower) and np.all(sol.delta <= q.upper)
    assert sol.at_bound[sol.general].any()


def test_tight_bounds_give_status_2_with_the_least_residual() -> None:
    rng = np.random.default_rng(8)
    N, m, n = 40, 3, 5
    p = random_points(rng, N, m, n)
    lim = np.full((N, n), 0.004)
    q = _with(p, lower=-lim, upper=lim)
    sol = solve(q)
    assert sol.general.all()
    assert np.sum(sol.status == 2) >= 30
    S = q.row_scale
    for k in range(N):
        # Independent bounded least squares (BVLS) of the scaled residual.
        ref = lsq_linear(S[:, None] * q.A[k], S * q.b[k], bounds=(-lim[k], lim[k]),
                         method="bvls", tol=1e-14)  # fmt: skip
        ours = float(np.sum((S * sol.residual[k]) ** 2))
        theirs = float(np.sum((S * (q.A[k] @ ref.x - q.b[k])) ** 2))
        assert ours <= theirs * (1 + 1e-7) + 1e-18
        assert ours >= theirs * (1 - 1e-7) - 1e-18
        unmet = bool(np.any(np.abs(q.A[k] @ ref.x - q.b[k]) > q.row_tol * 10))
        assert sol.status[k] == (2 if unmet else 0)
        if unmet:  # a full-rank point misses its equations only at a bound
            assert sol.at_bound[k].any()
    # Phase 2: among the least-residual corrections the least 1-norm, checked by HiGHS on
    # {d : A d = A d_ours (the unique least residual), bounds}.
    target = np.einsum("kij,kj->ki", q.A, sol.delta)
    ref2 = block_l1_highs(q.A, target, q.weights, q.lower, q.upper)
    assert ref2 is not None
    f = np.sum(q.weights * np.abs(sol.delta))
    f_ref = np.sum(q.weights * np.abs(ref2))
    assert abs(f - f_ref) <= 1e-7 * f_ref


def test_zero_width_bounds_are_not_reported_at_bound() -> None:
    rng = np.random.default_rng(2)
    p = random_points(rng, 10, 2, 4)
    lo = np.full((10, 4), -1.0)
    hi = np.full((10, 4), 1.0)
    lo[:, 0] = hi[:, 0] = 0.0  # axis 0 locked
    sol = solve(_with(p, lower=lo, upper=hi))
    assert np.all(sol.delta[:, 0] == 0.0)
    assert not sol.at_bound[:, 0].any()
    assert np.all(sol.status == 0)


@pytest.mark.parametrize(
    "change",
    [
        {"weights": np.array([1.0, -1.0, 1.0, 1.0])},
        {"row_scale": np.array([0.0, 1.0])},
        {"row_tol": np.array([-1.0, 1.0])},
        {"idle_policy": "sometimes"},
        {"A": np.zeros((10, 2))},
        {"b": np.zeros((10, 3))},
        {"lower": np.full((10, 4), 2.0), "upper": np.full((10, 4), 1.0)},
        {"lower": np.full((10, 4), np.nan)},
        {"nominal": np.full((10, 4), np.nan)},
        {"A": np.zeros((10, 7, 4))},
    ],
)
def test_bad_inputs_raise_options_error(change: dict[str, object]) -> None:
    p = random_points(np.random.default_rng(0), 10, 2, 4)
    with pytest.raises(OptionsError):
        solve(_with(p, **change))


def test_bad_parameters_raise_options_error() -> None:
    p = random_points(np.random.default_rng(0), 10, 2, 4)
    with pytest.raises(OptionsError):
        solve(p, rank_tol=0.0)
    with pytest.raises(OptionsError):
        solve(p, window=0)


def test_singular_point_with_binding_bounds_is_constrained() -> None:
    rng = np.random.default_rng(4)
    p = random_points(rng, 20, 3, 5)
    A = p.A.copy()
    A[:, 1, :] = 0.0  # every point at the pole
    loose = solve(_with(p, A=A))
    assert np.all(loose.status == 1)
    # Bounds far below what rows 0 and 2 need: the residual exceeds the least-squares one.
    lim = np.full((20, 5), 1e-4)
    tight = solve(_with(p, A=A, lower=-lim, upper=lim))
    assert np.all(tight.status == 2)
    worse = np.sum(tight.residual**2, axis=1) > np.sum(loose.residual**2, axis=1)
    assert np.all(worse)


@pytest.mark.parametrize("where", [0, 1_234_567, -1])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["A", "b", "nominal"])
def test_non_finite_inputs_are_refused_wherever_they_are(where: int, bad: float,
                                                         field: str) -> None:
    """One NaN or infinity anywhere in A, b or nominal is an OptionsError naming it, also in
    a path long enough for the batched check (its first, a middle and its last batch)."""
    from solver.lp.problem import CompensationLP, validate

    N, m, n = 60_000, 6, 5  # A: 1.8 million entries, two batches of the check
    A = np.zeros((N, m, n))
    b = np.zeros((N, m))
    nominal = np.zeros((N, n))
    arrays = {"A": A, "b": b, "nominal": nominal}
    flat = arrays[field].reshape(-1)
    flat[where % flat.size] = bad
    problem = CompensationLP(A, b, np.ones(m), np.zeros(m), np.ones(n), np.full((N, n), -1.0),
                             np.full((N, n), 1.0), nominal)
    with pytest.raises(OptionsError, match=f"{field} must be finite"):
        validate(problem)
    flat[where % flat.size] = 0.0
    validate(problem)  # and accepted once it is finite
