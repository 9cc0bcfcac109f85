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


GRAM_SHAPES = [(1, 1), (1, 5), (2, 5), (3, 5), (4, 5), (5, 5), (3, 8), (8, 8)]


@pytest.mark.parametrize(("m", "n"), GRAM_SHAPES)
def test_gram_det_equals_numpy(m: int, n: int) -> None:
    """det(M M^T) against numpy's det of the einsum Gram matrix, to rounding relative to
    |M|_F^(2m) (the scale the certification compares it with), also for rank-deficient,
    zero, badly scaled and row-swapping (pivoting) matrices."""
    rng = np.random.default_rng(100 * m + n)
    M = rng.normal(size=(600, m, n)) * rng.uniform(1e-3, 1e3, size=(600, 1, 1))
    M[:20] = 0.0
    if m > 1:
        M[20:60, -1] = 0.5 * M[20:60, 0]  # rank deficient
        M[60:100, 0] *= 1e-4  # a small first pivot: rows exchanged
    ref = np.linalg.det(np.einsum("gin,gjn->gij", M, M))
    got = fp._gram_det(M)
    scale = np.sum(M * M, axis=(1, 2)) ** m
    assert np.all(np.abs(got - ref) <= 1e-13 * np.maximum(scale, 1e-300))
    assert np.all(got[:20] == 0.0)
    # the certification's test decides the same on these
    assert np.array_equal(got > 1e-10 * scale, ref > 1e-10 * scale)


def test_gram_det_refuses_bad_arrays() -> None:
    with pytest.raises(ValueError):
        fp._svd.gram_det(np.zeros((4, 3, 2)), np.zeros(4))  # m > n
    with pytest.raises(ValueError):
        fp._svd.gram_det(np.zeros((4, 2, 3)), np.zeros(3))
    with pytest.raises(TypeError):
        fp._svd.gram_det(np.zeros((4, 2, 3), dtype=np.float32), np.zeros(4))
    # beyond the kernel's size, numpy
    M = np.random.default_rng(0).normal(size=(5, 9, 9))
    np.testing.assert_allclose(fp._gram_det(M), np.linalg.det(np.einsum("gin,gjn->gij", M, M)))
