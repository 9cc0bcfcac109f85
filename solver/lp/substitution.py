"""Difference equalities substituted out of a stage before the interior-point solver.

A stage's equality rows of the form s x_i - s x_j = c (a hold between two points of a window:
a canned cycle's rotary axes over all its holes, 2 rows per hole) tie variables into chains.
Each chain is one variable plus known offsets: x_i = y_chain + o_i. Written that way the
problem is the same, with fewer variables and no such rows: an interior-point solver spends
its iterations on the rows it is given (measured on a 30,000-hole cycle's least-squares stage:
150,015 variables and 60,000 holds, 2.2-2.3 s -> 1.4-1.45 s, the optimum the same to 2.5e-9
relative, the holds then exact).

Only chains that form trees are substituted (a cycle of difference rows may be inconsistent,
and that is for the solver to find): `substitute` returns None if the rows contain a cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.sparse.linalg import spsolve

from solver.lp.sparse_rows import select

if TYPE_CHECKING:  # backends imports this module
    from solver.lp.backends import Stage

# Feasibility of the rows and bounds that substitution turns into constants (absolute, in the
# rows' units, relative to 1 + |rhs|): what an interior-point solver at 1e-12 would accept.
CONST_TOL = 1e-12


@dataclass(frozen=True)
class Substitution:
    """x = T y + offset. stage: the stage in y, None when the constant rows are infeasible.

    T: (v, c) 0/1 CSR (each variable's chain), offset: (v,)."""

    stage: Stage | None
    T: sp.csr_matrix
    offset: np.ndarray

    def expand(self, y: np.ndarray) -> np.ndarray:
        """(v,) the stage's variables from the reduced ones (c,)."""
        out: np.ndarray = self.T @ y + self.offset
        return out


def difference_rows(Aeq: sp.csr_matrix) -> np.ndarray:
    """(q,) bool: rows s x_i - s x_j = c (two stored entries, opposite and equal in size)."""
    counts = np.diff(Aeq.indptr)
    two = counts == 2
    out = np.zeros(Aeq.shape[0], dtype=bool)
    if not two.any():
        return out
    first = Aeq.indptr[:-1][two]
    a, b = Aeq.data[first], Aeq.data[first + 1]
    out[two] = (a == -b) & (a != 0) & (Aeq.indices[first] != Aeq.indices[first + 1])
    return out


def substitute(stage: Stage, rows: np.ndarray) -> Substitution | None:
    """The least-squares stage with its difference rows `rows` (bool over Aeq's rows,
    `difference_rows`) substituted; None when they contain a cycle."""
    assert stage.weights is None, "an L1 stage keeps |x_i| per variable: not substituted"
    v = stage.K * stage.n
    Aeq = stage.Aeq.tocsr()
    sel = np.flatnonzero(rows)
    first = Aeq.indptr[sel]
    i, j = Aeq.indices[first], Aeq.indices[first + 1]
    c = stage.beq[sel] / Aeq.data[first]  # x_i - x_j = c
    graph = sp.coo_matrix((np.ones(sel.size), (i, j)), shape=(v, v)).tocsr()
    n_chains, label = csgraph.connected_components(graph, directed=False)
    if v - n_chains != sel.size:
        return None  # a cycle (or a repeated row) among the differences
    # offsets from each chain's first variable: o_i - o_j = c on the rows, o_root = 0 (a
    # tree: one solution; holds have c = 0, and then so has every offset)
    offset = np.zeros(v)
    if np.any(c != 0):
        root = np.full(n_chains, v)
        np.minimum.at(root, label, np.arange(v))
        e = np.arange(sel.size)
        M = sp.csc_matrix(
            (np.concatenate([np.ones(sel.size), -np.ones(sel.size), np.ones(n_chains)]),
             (np.concatenate([e, e, sel.size + np.arange(n_chains)]),
              np.concatenate([i, j, root]))), shape=(v, v),
        )  # fmt: skip
        offset = np.asarray(spsolve(M, np.concatenate([c, np.zeros(n_chains)])), dtype=float)
    T = sp.csr_matrix((np.ones(v), (np.arange(v), label)), shape=(v, n_chains))

    def moved(M: sp.csr_matrix, rhs: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        return (M @ T).tocsr(), rhs - M @ offset

    R = r = None
    if stage.R is not None and stage.r is not None:
        R, r = moved(stage.R.tocsr(), stage.r)
    Aeq2, beq2 = moved(select(Aeq, rows=~rows), stage.beq[~rows])
    G2, h2 = moved(stage.G.tocsr(), stage.h)
    lb = np.full(n_chains, -np.inf)
    ub = np.full(n_chains, np.inf)
    np.maximum.at(lb, label, stage.lb - offset)
    np.minimum.at(ub, label, stage.ub - offset)
    infeasible = False
    # rows whose variables all fell into one chain are constants now
    for M, rhs, eq in ((Aeq2, beq2, True), (G2, h2, False)):
        M.eliminate_zeros()
        empty = np.diff(M.indptr) == 0
        left = rhs[empty]
        tol = CONST_TOL * (1.0 + np.abs(left))
        if (np.any(np.abs(left) > tol) if eq else np.any(left < -tol)):
            infeasible = True
    keep_eq = np.diff(Aeq2.indptr) > 0
    keep_g = np.diff(G2.indptr) > 0
    crossed = lb > ub
    if np.any(lb[crossed] - ub[crossed] > CONST_TOL * (1.0 + np.abs(ub[crossed]))):
        infeasible = True
    mid = 0.5 * (lb[crossed] + ub[crossed])  # crossed within the tolerance: pinned
    lb[crossed] = ub[crossed] = mid
    if infeasible:
        return Substitution(None, T, offset)
    reduced = replace(
        stage, K=n_chains, n=1, R=R, r=r,
        Aeq=select(Aeq2, rows=keep_eq), beq=beq2[keep_eq],
        G=select(G2, rows=keep_g), h=h2[keep_g], lb=lb, ub=ub,
    )  # fmt: skip
    return Substitution(reduced, T, offset)
