"""The numpy selections of CSR matrices give scipy's fancy-indexing results entry for entry
(the solvers must see bit-identical input)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solver.lp.sparse_rows import nonempty, select


def _same(a: sp.csr_matrix, b: sp.csr_matrix) -> None:
    assert a.shape == b.shape
    assert np.array_equal(a.indptr, b.indptr)
    assert np.array_equal(a.indices, b.indices)
    assert np.array_equal(a.data, b.data)


@pytest.mark.parametrize("seed", range(10))
def test_select_matches_scipy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(0, 30)), int(rng.integers(1, 40))
    dense = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.2)
    M = sp.csr_matrix(dense)
    if M.nnz:
        M.data[rng.random(M.nnz) < 0.1] = 0.0  # explicit zeros stay where they are
    rows = rng.random(m) < 0.6
    cols = rng.random(n) < 0.5
    _same(select(M, rows=rows), sp.csr_matrix(M[rows]))
    _same(select(M, cols=cols), sp.csr_matrix(M[:, cols]))
    _same(select(M, rows, cols), sp.csr_matrix(M[rows][:, cols]))
    _same(select(M), M)
    assert nonempty(M).tolist() == (np.diff(M.indptr) > 0).tolist()


def test_select_of_nothing() -> None:
    M = sp.csr_matrix(np.arange(12.0).reshape(3, 4))
    out = select(M, np.zeros(3, dtype=bool), np.zeros(4, dtype=bool))
    assert out.shape == (0, 0) and out.nnz == 0
    assert select(M, cols=np.zeros(4, dtype=bool)).shape == (3, 0)
