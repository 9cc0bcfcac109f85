"""The compiled per-point enumeration (solver/lp/_basic.c) against its numpy reference and HiGHS."""

from __future__ import annotations

import numpy as np
import pytest

import solver.lp.fastpath as fp
from tests.solver.lp.oracles import block_l1_highs
from tests.solver.lp.paths import random_points

SHAPES = [(1, 5), (2, 5), (3, 5), (4, 5), (5, 5), (3, 6), (4, 6), (5, 6), (6, 6), (2, 3)]


def _none(G: int, r: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full((G, r), -1, dtype=np.intp), np.zeros((G, r), dtype=np.int8)


def test_compiled_kernel_is_built() -> None:
    assert fp._basic is not None


@pytest.mark.parametrize(("m", "n"), SHAPES)
def test_compiled_equals_numpy_and_highs(m: int, n: int) -> None:
    rng = np.random.default_rng(10 * m + n)
    p = random_points(rng, 300, m, n)
    M = p.A / p.weights[None, None, :]
    if m < n:
        M[:20, :, rng.integers(0, n)] = 0.0  # an axis that does not reach: fewer bases compete
    cols0, signs0 = _none(300, m)
    y, cols, signs = fp.best_basic_from(M, p.b, cols0, signs0)
    y_np, cols_np, signs_np = fp.best_basic_from_numpy(M, p.b, cols0, signs0)
    l1, l1_np = np.abs(y).sum(axis=1), np.abs(y_np).sum(axis=1)
    np.testing.assert_allclose(l1, l1_np, rtol=1e-10)
    same = np.all(cols == cols_np, axis=1)
    assert same.mean() > 0.99  # ties between bases may go either way, nothing else
    np.testing.assert_allclose(y[same], y_np[same], rtol=1e-9, atol=1e-13)
    np.testing.assert_array_equal(signs[same], signs_np[same])
    np.testing.assert_allclose(np.einsum("gij,gj->gi", M, y), p.b, atol=1e-11)
    # an independent optimum: the L1 LP of every point by HiGHS
    ref = block_l1_highs(M, p.b, np.ones(n))
    assert ref is not None
    np.testing.assert_allclose(l1, np.abs(ref).sum(axis=1), rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize(("m", "n"), [(2, 5), (3, 5), (4, 5), (5, 6)])
def test_a_kept_basis_gives_the_enumeration_bit_for_bit(m: int, n: int) -> None:
    rng = np.random.default_rng(3 * m + n)
    p = random_points(rng, 500, m, n)
    M = p.A / p.weights[None, None, :]
    cols0, signs0 = _none(500, m)
    _, cols, signs = fp.best_basic_from(M, p.b, cols0, signs0)
    b2 = p.b * (1 + 1e-4 * rng.normal(size=p.b.shape))
    b2[:50] = rng.normal(size=(50, m))  # points whose optimal basis changes
    warm = fp.best_basic_from(M, b2, cols, signs)
    cold = fp.best_basic_from(M, b2, cols0, signs0)
    kept = np.all(warm[1] == cols, axis=1)
    assert kept.sum() > 400  # most points kept their basis
    assert (~kept[:50]).any()  # and the changed ones were enumerated again
    same = np.all(warm[1] == cold[1], axis=1)
    np.testing.assert_array_equal(warm[0][same], cold[0][same])
    assert same.mean() > 0.99
    np.testing.assert_allclose(np.abs(warm[0]).sum(1), np.abs(cold[0]).sum(1), rtol=1e-10)


def test_no_basis_and_rank_zero() -> None:
    M = np.zeros((3, 2, 4))
    M[1, :, :2] = [[1.0, 2.0], [2.0, 4.0]]  # rank 1 in 2 rows: every basis singular
    M[2, :, :2] = np.eye(2)
    c = np.array([[1.0, 1.0], [1.0, 2.0], [3.0, -4.0]])
    y, cols, signs = fp.best_basic_from(M, c, *_none(3, 2))
    np.testing.assert_array_equal(cols[:2], -1)
    np.testing.assert_array_equal(y[:2], 0.0)
    np.testing.assert_array_equal(signs[:2], 0)
    np.testing.assert_allclose(y[2], [3.0, -4.0, 0.0, 0.0])
    y0, cols0, _ = fp.best_basic_from(np.zeros((4, 0, 3)), np.zeros((4, 0)), *_none(4, 0))
    assert y0.shape == (4, 3) and not y0.any() and cols0.shape == (4, 0)


def test_bad_arrays_are_refused() -> None:
    assert fp._basic is not None
    M = np.ones((2, 2, 3))
    c = np.ones((2, 2))
    cols, signs = np.full((2, 2), -1, dtype=np.int64), np.zeros((2, 2), dtype=np.int8)
    out = (np.empty((2, 3)), np.empty((2, 2), dtype=np.int64), np.empty((2, 2), dtype=np.int8))
    with pytest.raises(ValueError, match="shape"):
        fp._basic.best_basic(M, np.ones((2, 3)), cols, signs, *out, 1e-12)
    with pytest.raises(TypeError, match="int8"):
        fp._basic.best_basic(M, c, cols, signs.astype(np.int64), *out, 1e-12)
    with pytest.raises(ValueError, match="r <= n"):
        fp._basic.best_basic(np.ones((2, 4, 3)), np.ones((2, 4)), np.full((2, 4), -1),
                             np.zeros((2, 4), dtype=np.int8), np.empty((2, 3)),
                             np.empty((2, 4), dtype=np.int64), np.empty((2, 4), dtype=np.int8),
                             1e-12)  # fmt: skip


GATHER_CASES = [(6, 5, [0, 2, 4]), (3, 5, [0, 1, 2]), (6, 5, [1, 3, 4, 5])]


@pytest.mark.parametrize(("m", "n", "rows"), GATHER_CASES)
def test_gathering_entry_point_equals_gathered_arrays(m: int, n: int, rows: list[int]) -> None:
    """best_basic_rows reads each point's system from the path's arrays: the same y, bases and
    signs as best_basic_from on the system numpy gathers, written to the points' rows only."""
    assert fp._basic is not None
    rng = np.random.default_rng(len(rows) + m)
    N = 400
    A = rng.normal(size=(N, m, n))
    b = rng.normal(size=(N, m))
    S = rng.uniform(0.5, 2.0, size=m)
    w = rng.uniform(0.5, 3.0, size=n)
    sel = np.sort(rng.choice(N, 250, replace=False))
    r = np.array(rows)
    basis = np.full((N, n), -1, dtype=np.int8)
    signs = np.zeros((N, n), dtype=np.int8)
    basis[sel[:100], : r.size] = np.arange(r.size)  # some points with a (maybe stale) basis
    signs[sel[:100], : r.size] = 1
    y = np.full((N, n), np.nan)
    want_b, want_s = basis.copy(), signs.copy()
    M = (S[r][None, :, None] * A[sel][:, r]) / w[None, None, :]
    c = S[r][None, :] * b[sel][:, r]
    ys, cols, sg = fp.best_basic_from(M, c, basis[sel, : r.size].astype(np.intp),
                                      signs[sel, : r.size])  # fmt: skip
    want_b[sel, : r.size] = cols
    want_s[sel, : r.size] = sg
    fp._basic.best_basic_rows(A, b, sel.astype(np.int64), r.astype(np.int64), S, w, basis, signs,
                              y, fp.BASIS_DET_RATIO)  # fmt: skip
    np.testing.assert_array_equal(y[sel], ys)
    others = np.setdiff1d(np.arange(N), sel)
    assert np.isnan(y[others]).all()  # only the points asked for are written
    np.testing.assert_array_equal(basis, want_b)
    np.testing.assert_array_equal(signs, want_s)
    with pytest.raises(ValueError, match="sel"):
        fp._basic.best_basic_rows(A, b, np.array([N], dtype=np.int64), r.astype(np.int64), S, w,
                                  basis, signs, y, fp.BASIS_DET_RATIO)  # fmt: skip
