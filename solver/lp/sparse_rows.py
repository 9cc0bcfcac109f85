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


def _assembled(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
               shape: tuple[int, int]) -> sp.csr_matrix:  # fmt: skip
    """The CSR matrix scipy's constructor makes of int32 arrays that need no conversion, by
    setting its attributes (0.4 us instead of 18 us: a window builds ~20 such matrices)."""
    M = sp.csr_matrix.__new__(sp.csr_matrix)
    M.data, M.indices, M.indptr = data, indices, indptr
    M._shape = shape
    M.maxprint = _MAXPRINT
    return M


def _assembly_matches() -> bool:
    """Whether `_assembled` gives what scipy's constructor gives: the same attributes, the
    same arrays, a valid matrix (checked once, on import: another scipy may lay its matrices
    out otherwise, and then the constructor is used)."""
    data = np.array([1.0, -2.0, 3.0])
    indices = np.array([0, 2, 1], dtype=np.int32)
    indptr = np.array([0, 2, 2, 3], dtype=np.int32)
    try:
        ref = sp.csr_matrix((data, indices, indptr), shape=(3, 4))
        got = _assembled(data, indices, indptr, (3, 4))
        if set(vars(got)) != set(vars(ref)) or type(got) is not type(ref):
            return False
        for name, value in vars(ref).items():
            mine = vars(got)[name]
            if isinstance(value, np.ndarray):
                if not (isinstance(mine, np.ndarray) and value.dtype == mine.dtype
                        and np.array_equal(value, mine)):  # fmt: skip
                    return False
            elif mine != value:
                return False
        got.check_format(full_check=True)
        return bool(np.array_equal(got.toarray(), ref.toarray())) and got.shape == ref.shape
    except Exception:  # any other layout: the constructor
        return False


_MAXPRINT = getattr(sp.csr_matrix((1, 1)), "maxprint", 50)
FAST_ASSEMBLY = _assembly_matches()


def csr(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int]
        ) -> sp.csr_matrix:  # fmt: skip
    """A CSR matrix over the given arrays (no check beyond scipy's constructor).

    Index arrays go in as int32 where the matrix fits it, the type scipy would convert them
    to: given int64 it first scans both for their extremes (half the constructor's time on a
    window's small matrices). Float64 data and int32 indices of the right lengths are then
    what the constructor would keep as they are, and the matrix is assembled directly
    (`FAST_ASSEMBLY`: where this scipy's matrices are laid out as expected)."""
    if max(shape[0], shape[1], data.size) < _INT32_LIMIT:
        indices = indices.astype(np.int32, copy=False)
        indptr = indptr.astype(np.int32, copy=False)
        if (FAST_ASSEMBLY and data.dtype == np.float64 and data.ndim == 1
                and indices.ndim == 1 and indptr.ndim == 1
                and indptr.size == shape[0] + 1 and indices.size == data.size
                and int(indptr[-1]) == data.size and int(indptr[0]) == 0):  # fmt: skip
            return _assembled(data, indices, indptr, (int(shape[0]), int(shape[1])))
    return sp.csr_matrix((data, indices, indptr), shape=shape)


def vstack(blocks: list[sp.csr_matrix]) -> sp.csr_matrix:
    """sp.vstack(blocks, format="csr") of CSR blocks with one column count: the same
    arrays (scipy concatenates CSR blocks too), without its block machinery (70 -> ~8 us)."""
    ncols = blocks[0].shape[1]
    if any(b.shape[1] != ncols for b in blocks):
        raise ValueError("blocks of different column counts")
    parts: list[np.ndarray] = [np.zeros(1, dtype=np.int64)]
    datas, indexes = [], []
    off = 0
    for b in blocks:
        p = b.indptr.astype(np.int64)
        lo, hi = int(p[0]), int(p[-1])
        parts.append(p[1:] - lo + off)
        datas.append(b.data[lo:hi])
        indexes.append(b.indices[lo:hi])
        off += hi - lo
    indptr = np.concatenate(parts)
    data = np.concatenate(datas).astype(float, copy=False)
    indices = np.concatenate(indexes)
    return csr(data, indices, indptr, (sum(b.shape[0] for b in blocks), ncols))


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
