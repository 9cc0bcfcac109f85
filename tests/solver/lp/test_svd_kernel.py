"""The compiled batched SVD (solver/lp/_svd.c) against LAPACK and matrices of known spectrum."""

from __future__ import annotations

import numpy as np
import pytest

import solver.lp.fastpath as fp
from solver.lp.fastpath import small_svd


def test_compiled_kernel_is_built() -> None:
    assert fp._svd is not None


SHAPES = [(1, 5), (2, 5), (3, 5), (5, 5), (6, 5), (4, 6), (6, 6), (3, 1)]


@pytest.mark.parametrize(("m", "n"), SHAPES)
def test_equals_lapack(m: int, n: int) -> None:
    rng = np.random.default_rng(m * 10 + n)
    M = rng.normal(size=(500, m, n)) * rng.uniform(0.1, 10.0, size=(1, 1, n))
    M[:20] = 0.0
    M[20:40, -1] = M[20:40, 0]  # a repeated row: rank deficient
    U, s = small_svd(M)
    assert U is not None
    s0 = np.linalg.svd(M, compute_uv=False)
    np.testing.assert_allclose(s, s0, rtol=0, atol=1e-13 * max(1.0, float(s0.max())))
    assert np.all(np.diff(s, axis=1) <= 0)  # descending
    _, s_only = small_svd(M, compute_uv=False)
    np.testing.assert_array_equal(s_only, s)
    # U^T M = diag(s) V^T: rows of norm s, mutually orthogonal, for the nonzero singular values
    UtM = np.einsum("gik,gij->gkj", U, M)
    gram = np.einsum("gkj,glj->gkl", UtM, UtM)
    want = np.einsum("gk,kl->gkl", s**2, np.eye(s.shape[1]))
    np.testing.assert_allclose(gram, want, atol=1e-12 * max(1.0, float(s0.max()) ** 2))
    live = s > 1e-12 * s[:, :1]
    UtU = np.einsum("gik,gil->gkl", U, U)
    pair = live[:, :, None] & live[:, None, :]
    np.testing.assert_allclose(UtU[pair], np.broadcast_to(np.eye(s.shape[1]), UtU.shape)[pair],
                               atol=1e-12)  # fmt: skip


def test_small_singular_values_to_relative_accuracy() -> None:
    rng = np.random.default_rng(1)
    G, m, n = 200, 3, 5
    Q1 = np.linalg.qr(rng.normal(size=(G, m, m)))[0]
    Q2 = np.linalg.qr(rng.normal(size=(G, n, n)))[0][:, :, :m]
    sig = np.array([2.0, 1e-4, 1e-10])
    M = np.einsum("gik,k,gjk->gij", Q1, sig, Q2)
    _, s = small_svd(M, compute_uv=False)
    np.testing.assert_allclose(s, np.broadcast_to(sig, s.shape), rtol=1e-5)


def test_bad_arrays_are_refused() -> None:
    assert fp._svd is not None
    with pytest.raises(ValueError, match="min"):
        fp._svd.svd(np.ones((2, 3, 5)), None, np.empty((2, 2)))
    with pytest.raises(TypeError, match="float64"):
        fp._svd.svd(np.ones((2, 3, 5), dtype=np.float32), None, np.empty((2, 3)))
    with pytest.raises(ValueError, match="up to"):
        fp._svd.svd(np.ones((2, 9, 5)), None, np.empty((2, 5)))
