"""The numpy selections of CSR matrices give scipy's fancy-indexing results entry for entry
(the solvers must see bit-identical input)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from solver.lp import sparse_rows
from solver.lp.sparse_rows import csr, nonempty, select, vstack


def _same(a: sp.csr_matrix, b: sp.csr_matrix) -> None:
    assert a.shape == b.shape
    assert np.array_equal(a.indptr, b.indptr)
    assert np.array_equal(a.indices, b.indices)
    assert np.array_equal(a.data, b.data)
    assert a.indptr.dtype == b.indptr.dtype and a.indices.dtype == b.indices.dtype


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


@pytest.mark.parametrize("seed", range(10))
def test_csr_is_the_constructors_matrix(seed: int) -> None:
    """Assembled directly or not, `csr` gives the matrix scipy's constructor gives: its
    attributes, arrays and dtypes, a valid format, the same products and conversions."""
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(0, 30)), int(rng.integers(1, 40))
    ref = sp.csr_matrix(rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.3))
    for index_type in (np.int64, np.int32):
        got = csr(ref.data, ref.indices.astype(index_type), ref.indptr.astype(index_type),
                  (np.int64(m), n))  # fmt: skip
        want = sp.csr_matrix((ref.data, ref.indices.astype(index_type),
                              ref.indptr.astype(index_type)), shape=(m, n))  # fmt: skip
        _same(got, want)
        assert type(got) is type(want) and set(vars(got)) == set(vars(want))
        assert isinstance(got.shape[0], int) and got.shape == want.shape
        got.check_format(full_check=True)
        x = rng.normal(size=n)
        assert np.array_equal(got @ x, want @ x)
        assert np.array_equal(got.toarray(), want.toarray())
        _same(got.tocsc().tocsr(), want.tocsc().tocsr())
        assert (got - want).nnz == 0


def test_csr_assembly_is_checked_against_the_constructor(monkeypatch: pytest.MonkeyPatch) -> None:
    """On this scipy the direct assembly matches the constructor; a layout it does not match
    (here: an attribute missing) turns it off."""
    assert sparse_rows._assembly_matches()
    real = sparse_rows._assembled

    def without_maxprint(*args: object) -> sp.csr_matrix:
        M = real(*args)  # type: ignore[arg-type]
        del M.maxprint
        return M

    monkeypatch.setattr(sparse_rows, "_assembled", without_maxprint)
    assert not sparse_rows._assembly_matches()
    monkeypatch.setattr(sparse_rows, "FAST_ASSEMBLY", False)
    M = csr(np.ones(2), np.array([0, 1]), np.array([0, 1, 2]), (2, 2))
    assert hasattr(M, "maxprint") and M.toarray().tolist() == [[1.0, 0.0], [0.0, 1.0]]


@pytest.mark.parametrize("seed", range(20))
def test_vstack_is_scipys(seed: int) -> None:
    """The same arrays as sp.vstack(format="csr"), and after tocsc as format="csc", also for
    row slices and empty blocks."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 30))
    blocks = []
    for _ in range(int(rng.integers(1, 5))):
        B = sp.csr_matrix(rng.normal(size=(int(rng.integers(0, 12)), n))
                          * (rng.random((1, n)) < 0.4))  # fmt: skip
        if B.shape[0] > 2 and rng.random() < 0.5:
            B = B[1:]
        blocks.append(B)
    got = vstack(blocks)
    _same(got, sp.vstack(blocks, format="csr"))
    want_csc = sp.vstack(blocks, format="csc")
    got_csc = got.tocsc()
    assert np.array_equal(got_csc.indptr, want_csc.indptr)
    assert np.array_equal(got_csc.indices, want_csc.indices)
    assert np.array_equal(got_csc.data, want_csc.data)
    with pytest.raises(ValueError):
        vstack([blocks[0], sp.csr_matrix((1, n + 1))])
