"""Row and column selections of CSR matrices in plain numpy.

scipy.sparse's fancy indexing validates and converts on every call (0.1-0.3 ms each); a
window's stages make several such selections of small matrices, thousands of times per
program. These give the same matrices (same entries, same order within each row), so the
solvers see bit-identical input.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

_INT32_LIMIT = 2**31 - 1


def csr(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int]
        ) -> sp.csr_matrix:  # fmt: skip
    """A CSR matrix over the given arrays (no check beyond scipy's constructor).

    Index arrays go in as int32 where the matrix fits it, the type scipy would convert them
    to: given int64 it first scans both for their extremes (half the constructor's time on a
    window's small matrices)."""
    if max(shape[0], shape[1], data.size) < _INT32_LIMIT:
        indices = indices.astype(np.int32, copy=False)
        indptr = indptr.astype(np.int32, copy=False)
    return sp.csr_matrix((data, indices, indptr), shape=shape)


def select(
    M: sp.csr_matrix, rows: np.ndarray | None = None, cols: np.ndarray | None = None
) -> sp.csr_matrix:
    """M[rows][:, cols] for bool masks rows (M.shape[0],) and cols (M.shape[1],) (None: all),
    columns renumbered in order."""
    indptr, indices, data = M.indptr, M.indices, M.data
    nrows, ncols = M.shape
    if rows is not None:
        r = np.flatnonzero(rows)
        counts = np.diff(indptr)[r]
        total = int(counts.sum())
        new_ptr = np.zeros(r.size + 1, dtype=np.int64)
        np.cumsum(counts, out=new_ptr[1:])
        idx = np.repeat(indptr[r] - new_ptr[:-1], counts) + np.arange(total)
        indptr, indices, data = new_ptr, indices[idx], data[idx]
        nrows = r.size
    if cols is not None:
        keep = cols[indices]
        row_of = np.repeat(np.arange(nrows), np.diff(indptr))
        counts = np.bincount(row_of[keep], minlength=nrows)
        new_ptr = np.zeros(nrows + 1, dtype=np.int64)
        np.cumsum(counts, out=new_ptr[1:])
        number = np.cumsum(cols) - 1
        indptr, indices, data = new_ptr, number[indices[keep]], data[keep]
        ncols = int(np.count_nonzero(cols))
    return csr(data, indices, indptr, (nrows, ncols))


def nonempty(M: sp.csr_matrix) -> np.ndarray:
    """(rows,) bool: the rows of M with at least one stored entry."""
    out: np.ndarray = np.diff(M.indptr) > 0
    return out
