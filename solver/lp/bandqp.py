"""Least-squares stages on a banded interior-point method (`_bandqp`), before Clarabel.

A window's phase 1 after `chains.reduce_chains` is

    min ||R x - r||^2   s.t.   H x = 0 (holds: x_j = x_i),   G x <= h,   lb <= x <= ub

where every row of H and G links two variables and R links the few costed variables of one
point. Numbered along the path, the normal-equation matrix R^T R + G^T W G of an interior-point
method is then banded (width ~6 on the face passes) but for a few variables: a hold chain
merged into one variable (a drilling section's rotary holds) or a rule over a long eliminated
stretch. Those become "hubs", solved by their Schur complement. An iteration then costs a band
L D L^T instead of Clarabel's sparse LDL of the whole KKT system: on the 33 face-pass stages
of a 10^5-line run 6.0 ms per stage (31 iterations) plus ~0.5 ms here, against 17.5 ms on
Clarabel, with an objective at least as low as Clarabel's on every one (by 7e-12 to 5e-10
relative). The objective is scaled to a largest entry of 1 (the same minimizer) and the gap
tested in its own units, as Clarabel's tolerances (1e-12).

`solve_lsq(stage)` returns the minimizer, or None whenever it does not apply or does not
certify its answer (another structure, too many hubs, a pinned or crossed bound, no
convergence, a constraint violated beyond 1e-9 in the stage's own rows): the caller then solves
the stage on Clarabel as before, which also decides infeasibility. It never answers
"infeasible" itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

try:  # the compiled method (solver/lp/_bandqp.c); without it every stage goes to Clarabel
    from solver.lp import _bandqp  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only in an unbuilt source tree
    _bandqp = None

# Band half-width the hubs are chosen for, and the most hubs (each costs a band solve per
# factorization and a row of the dense Schur complement).
BAND = 8
MAX_HUBS = 24
# at most this many entries in the hubs' dense columns (B^-1 E and E: 2 x 8 bytes each)
MAX_HUB_ENTRIES = 2_000_000
TOL = 1e-12
MAX_ITER = 80
# dynamic regularization: a pivot below EPS times its diagonal becomes DELTA times it
EPS = 1e-13
DELTA = 1e-10
# The answer is taken only if it meets every row of the stage to this (absolute, the rows'
# units), as Clarabel's AlmostSolved is.
FEAS_TOL = 1e-9


@dataclass(frozen=True)
class Banded:
    """The stage in the merged, permuted variables y (x = y[group]) of `_bandqp.solve`."""

    group: np.ndarray  # (v,) int64: the y of each x, permuted
    pr: np.ndarray  # (p,) int64, pc (p,) int64, pv (p,): entries of P's lower triangle
    pc: np.ndarray
    pv: np.ndarray
    ci: np.ndarray  # (m, 2) int64: the variables of each row of C y <= d (-1: none)
    cv: np.ndarray  # (m, 2): their coefficients
    d: np.ndarray  # (m,)
    c: np.ndarray  # (ny,)
    nb: int  # the band variables 0 .. nb-1, then the hubs
    bw: int  # the band's half-width
    scale: float  # the objective was divided by it
    fconst: float  # its constant r^T r, divided too


def prepare(R: sp.csr_matrix, r: np.ndarray, H: sp.csr_matrix, g: np.ndarray,
            G: sp.csr_matrix, h: np.ndarray, lb: np.ndarray,
            ub: np.ndarray) -> Banded | None:  # fmt: skip
    """The banded data of the stage, or None when its structure is another one."""
    v = lb.size
    H = H.tocsr()
    G = G.tocsr()
    if H.shape[0]:
        if np.any(np.diff(H.indptr) != 2) or np.any(g != 0):
            return None
        hv = H.data.reshape(-1, 2)
        if np.any(hv[:, 0] != -hv[:, 1]) or np.any(hv[:, 0] == 0):
            return None
        label = np.arange(v, dtype=np.int64)
        _bandqp.join(np.ascontiguousarray(H.indices.reshape(-1, 2), dtype=np.int64), label)
        # each set's label is its first member: numbered in that order, the path's
        roots = np.flatnonzero(label == np.arange(v))
        group = np.searchsorted(roots, label)
    else:
        group = np.arange(v, dtype=np.int64)
    ny = int(group.max(initial=-1)) + 1
    # bounds per group: the tightest of its members
    ylb = np.empty(ny)
    yub = np.empty(ny)
    ylb[group] = lb
    yub[group] = ub
    if ny < v:  # merged groups: their members' tightest (ufunc.at on those members only)
        merged = np.bincount(group, minlength=ny)[group] > 1
        np.maximum.at(ylb, group[merged], lb[merged])
        np.minimum.at(yub, group[merged], ub[merged])
    if np.any(ylb >= yub):
        return None  # pinned or crossed: left to Clarabel
    # inequality rows in y
    gcount = np.diff(G.indptr)
    if np.any(gcount > 2) or np.any(gcount == 0):
        return None
    gi = np.full((G.shape[0], 2), -1, dtype=np.int64)
    gv = np.zeros((G.shape[0], 2))
    rows = np.repeat(np.arange(G.shape[0]), gcount)
    slot = np.arange(G.indices.size) - G.indptr[rows]
    gi[rows, slot] = group[G.indices]
    gv[rows, slot] = G.data
    same = gi[:, 1] == gi[:, 0]  # both members merged into one group
    gv[same, 0] += gv[same, 1]
    gv[same, 1] = 0.0
    gi[same, 1] = -1
    gh = h.astype(float, copy=True)
    const = gv[:, 0] == 0.0
    if np.any(const):
        if np.any(gh[const] < 0.0):
            return None  # 0 <= h broken: Clarabel decides
        keep = ~const
        gi, gv, gh = gi[keep], gv[keep], gh[keep]
    up = np.flatnonzero(np.isfinite(yub))
    lo = np.flatnonzero(np.isfinite(ylb))
    ci = np.concatenate([gi, np.stack([up, np.full(up.size, -1)], axis=1),
                         np.stack([lo, np.full(lo.size, -1)], axis=1)])  # fmt: skip
    cv = np.concatenate([gv, np.stack([np.ones(up.size), np.zeros(up.size)], axis=1),
                         np.stack([-np.ones(lo.size), np.zeros(lo.size)], axis=1)])  # fmt: skip
    d = np.concatenate([gh, yub[up], -ylb[lo]])
    if d.size == 0:
        return None
    # objective in y: P = 2 Ry^T Ry as lower-triangle entries (repeats summed by the kernel),
    # c = -2 Ry^T r
    P_row, P_col, P_val, c = _normal_entries(R.tocsr(), r, group, ny)
    # hubs: variables that couple beyond the band, most such couplings first; then band
    # variables first, in path order, then the hubs (compiled: 0.77 -> 0.49 ms a prepare)
    pr = np.empty(P_row.size, dtype=np.int64)
    pc = np.empty(P_row.size, dtype=np.int64)
    ci_perm = np.empty(ci.shape, dtype=np.int64)
    perm = np.empty(ny, dtype=np.int64)
    status, nb, bw, scale = _bandqp.layout(
        P_row, P_col, np.ascontiguousarray(P_val, dtype=float),
        np.ascontiguousarray(ci, dtype=np.int64), ny, BAND, MAX_HUBS, pr, pc, ci_perm, perm,
    )  # fmt: skip
    if status != 0 or (ny - nb) * ny > MAX_HUB_ENTRIES:
        return None  # too many hubs, or their dense columns would take too much memory
    ci = ci_perm
    # the objective scaled to a largest entry of 1 (the minimizer is the same): with P's
    # entries at 1e4 against the rules' 1, the method diverged on 8 of 40 random chain stages
    # (P's largest entry: on its diagonal, which is positive semidefinite)
    if not (scale > 0.0 and np.isfinite(scale)):
        return None
    cy = np.empty(ny)
    cy[perm] = c / scale
    return Banded(perm[group], np.ascontiguousarray(pr, dtype=np.int64),
                  np.ascontiguousarray(pc, dtype=np.int64),
                  np.ascontiguousarray(P_val / scale),
                  np.ascontiguousarray(ci, dtype=np.int64), np.ascontiguousarray(cv),
                  np.ascontiguousarray(d), cy, nb, bw, scale,
                  float(r @ r) / scale)  # fmt: skip


def _normal_entries(R: sp.csr_matrix, r: np.ndarray, group: np.ndarray,
                    ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """2 R^T R over the groups as entries (row >= col; an entry may repeat: they add), and
    -2 R^T r (ny,). Every pair of entries of a row gives one: 2 v_a v_b at (g_a, g_b), twice
    that where two entries of the row fall into one group (both halves on the diagonal)."""
    count = np.diff(R.indptr)
    q = int(np.sum(count * (count + 1) // 2))
    rows = np.empty(q, dtype=np.int64)
    cols = np.empty(q, dtype=np.int64)
    vals = np.empty(q)
    c = np.empty(ny)
    _bandqp.normal_entries(R.indptr.astype(np.int64), R.indices.astype(np.int64),
                           np.ascontiguousarray(R.data, dtype=float),
                           np.ascontiguousarray(r, dtype=float), group, rows, cols, vals,
                           c)  # fmt: skip
    return rows, cols, vals, c


def solve_banded(b: Banded) -> tuple[np.ndarray | None, int]:
    """y of the banded problem, or None unless the method converged; and its iterations."""
    y = np.zeros(b.c.size)
    # the gap's tolerance in the objective's own units, as Clarabel's (1e-12)
    status, iterations, _, _, _ = _bandqp.solve(b.pr, b.pc, b.pv, b.ci, b.cv, b.d, b.c, b.nb,
                                                b.bw, TOL, TOL / b.scale, b.fconst, MAX_ITER,
                                                y, EPS, DELTA)  # fmt: skip
    return (y if status == 0 else None), iterations


def solve_lsq(R: sp.csr_matrix, r: np.ndarray, H: sp.csr_matrix, g: np.ndarray,
              G: sp.csr_matrix, h: np.ndarray, lb: np.ndarray,
              ub: np.ndarray) -> np.ndarray | None:  # fmt: skip
    """min ||R x - r||^2 s.t. H x = g, G x <= h, lb <= x <= ub: x (v,), or None (see the
    module docstring)."""
    if _bandqp is None:
        return None
    b = prepare(R, r, H, g, G, h, lb, ub)
    if b is None:
        return None
    y, _ = solve_banded(b)
    if y is None or not np.all(np.isfinite(y)):
        return None
    x = y[b.group]
    viol = max(float(np.max(G @ x - h, initial=0.0)), float(np.max(lb - x, initial=0.0)),
               float(np.max(x - ub, initial=0.0)))  # fmt: skip
    if H.shape[0]:
        viol = max(viol, float(np.max(np.abs(H @ x - g))))
    return x if viol <= FEAS_TOL else None
