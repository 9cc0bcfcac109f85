"""Exact splitting of an L1 stage into independent parts; the parts whose optimum is zero are
answered without a solver.

An L1 stage  min sum_j w_j |d_j|  s.t.  Aeq d = beq, G d <= h, lb <= d <= ub  is separable:
the objective and the bounds are per variable, so once the rows that no point of the box can
violate are left out (max over the box of a row of G <= its h: the feasible set is the same),
the variables fall into connected components (two variables are connected when a remaining
row holds both), and the stage is the sum of independent stages, one per component.

A component whose rows all hold at d = 0 (h >= 0, beq = 0), whose bounds contain 0 and whose
weights are all > 0 has the unique optimum d = 0 (any other feasible point costs more). In a
window's L1 stage most variables are such: the X, Y and C corrections of a face pass, tied to
each other only by direction rules that their large programmed steps keep slack, and to
nothing that asks them to move (700-point windows: ~1,240 of ~2,000 variables, 3x less HiGHS
time, the same optimum). Only the other components go to the solver, as one stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from solver.lp.backends import Stage, solve_stage
from solver.lp.sparse_rows import csr, select

try:  # the compiled union-find (solver/lp/_bandqp.c); scipy's components else
    from solver.lp import _bandqp  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only in an unbuilt source tree
    _bandqp = None

# Below this many variables the split is not tried: on the 95 small-window stages of a
# 10^5-line run (100-200 variables) it cost 2.3-2.5 ms against 1.9 ms for HiGHS on the whole
# stage (same solutions); on the 1,000-3,500-variable stages of the face passes it saves
# 2-3x (20.8 -> 6.6 ms).
SPLIT_MIN = 500


@dataclass(frozen=True)
class Split:
    """live: (v,) bool, the variables that go to the solver; stage: the stage over them
    (None when no variable is live: d = 0 is the optimum)."""

    live: np.ndarray
    stage: Stage | None


def _row_max(M: sp.csr_matrix, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """(rows,) max over the box lb <= d <= ub of each row of M (inf where unbounded); M has no
    explicit zeros (0 * inf would be nan)."""
    data = M.data
    cols = M.indices
    contrib = np.where(data > 0, data * ub[cols], data * lb[cols])
    rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
    return np.bincount(rows, weights=contrib, minlength=M.shape[0])


def _without_zeros(M: sp.spmatrix) -> sp.csr_matrix:
    """M as CSR without explicit zeros (new arrays only when it has some: the caller's matrix
    is not changed). The entries kept in their order, as scipy's eliminate_zeros keeps them."""
    out = M if M.format == "csr" else sp.csr_matrix(M)
    nnz = int(out.indptr[-1])
    nonzero = out.data[:nnz] != 0
    if nonzero.all():
        return out
    row_of = np.repeat(np.arange(out.shape[0]), np.diff(out.indptr))
    indptr = np.zeros(out.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(row_of[nonzero], minlength=out.shape[0]), out=indptr[1:])
    return csr(out.data[:nnz][nonzero], out.indices[:nnz][nonzero], indptr, out.shape)


def _edges(M: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of consecutive columns within each row of M: a path through each row's variables
    (enough for connectivity)."""
    cols = M.indices
    same_row = np.ones(cols.size, dtype=bool)
    # a row's first entry does not link to the previous row (empty rows have none)
    same_row[M.indptr[:-1][np.diff(M.indptr) > 0]] = False
    i = np.flatnonzero(same_row)
    return cols[i - 1], cols[i]


def _components(a: np.ndarray, b: np.ndarray, v: int) -> np.ndarray:
    """(v,) int64: a label per variable, the same for those the edges (a, b) connect (the
    compiled union-find where built, 0.05 ms instead of scipy's 0.4 ms on a face pass's
    stage; else scipy's connected components). Labels lie in 0 .. v-1."""
    if _bandqp is not None:
        label = np.arange(v, dtype=np.int64)
        _bandqp.join(np.ascontiguousarray(np.stack([a, b], axis=1), dtype=np.int64), label)
        return label
    graph = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(v, v))
    return np.asarray(connected_components(graph, directed=False)[1], dtype=np.int64)


def split_zero(stage: Stage) -> Split | None:
    """The stage's independent parts minus those with optimum 0, or None when nothing splits
    off (or a row without variables is violated: the solver is left to report infeasibility).

    stage: an L1 stage (weights not None) of v = K * n variables. The returned stage has the
    live variables in their order and the rows that hold a live variable, in their order.
    """
    assert stage.weights is not None
    v = stage.K * stage.n
    lb, ub, w = stage.lb, stage.ub, stage.weights
    G = _without_zeros(stage.G)
    Aeq = _without_zeros(stage.Aeq)
    keep_g = _row_max(G, lb, ub) > stage.h  # rows some point of the box violates
    G = select(G, rows=keep_g)
    h = stage.h[keep_g]
    empty_g = np.diff(G.indptr) == 0
    empty_e = np.diff(Aeq.indptr) == 0
    if np.any(h[empty_g] < 0) or np.any(stage.beq[empty_e] != 0):
        return None
    (ga, gb), (ea, eb) = _edges(G), _edges(Aeq)
    a, b = np.concatenate([ga, ea]), np.concatenate([gb, eb])
    label = _components(a, b, v)
    moving = np.zeros(v, dtype=bool)  # components whose optimum may be nonzero
    moving[label[(w <= 0) | (lb > 0) | (ub < 0)]] = True
    g_first = G.indices[G.indptr[:-1][~empty_g]]
    moving[label[g_first[h[~empty_g] < 0]]] = True
    e_first = Aeq.indices[Aeq.indptr[:-1][~empty_e]]
    moving[label[e_first[stage.beq[~empty_e] != 0]]] = True
    live = moving[label]
    if live.all():
        return None
    if not live.any():
        return Split(live, None)
    g_rows = np.zeros(G.shape[0], dtype=bool)
    g_rows[np.flatnonzero(~empty_g)] = live[g_first]
    e_rows = np.zeros(Aeq.shape[0], dtype=bool)
    e_rows[np.flatnonzero(~empty_e)] = live[e_first]
    reduced = Stage(
        int(live.sum()), 1, w[live], None, None,
        select(Aeq, e_rows, live), stage.beq[e_rows], select(G, g_rows, live), h[g_rows],
        lb[live], ub[live],
    )  # fmt: skip
    return Split(live, reduced)


def solve_l1_split(stage: Stage, backend: str) -> np.ndarray | None:
    """`backends.solve_stage` of an L1 stage, with the parts of optimum 0 split off first
    (`split_zero`) when the stage has SPLIT_MIN variables or more: d (K * n,), None when
    infeasible."""
    if stage.K * stage.n < SPLIT_MIN:
        return solve_stage(stage, backend)
    split = split_zero(stage)
    if split is None:
        return solve_stage(stage, backend)
    d = np.zeros(stage.K * stage.n)
    if split.stage is not None:
        x = solve_stage(split.stage, backend)
        if x is None:
            return None
        d[split.live] = x
    return d
