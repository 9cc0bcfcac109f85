"""Large least-squares stages whose rules are difference rows, by a primal-dual active set.

A long canned cycle's least-squares stage (after its holds are substituted out: 300,015
variables, 200,011 direction rules at 100,000 holes) has few binding rules: about 1,000, two
per row of holes, where the Y correction of a row must not creep back. An interior-point
solver pays for every row in every iteration (Clarabel: 2.8 s). Here the stage

    min ||R x - r||^2   s.t.   Aeq x = beq,  G x <= h,  lb <= x <= ub

with every row of Aeq and G a difference s x_i - s x_j (rules between consecutive points of an
axis) is solved with a working set W of rules taken as equalities:

1. W's rows (and Aeq's) are substituted out (`substitution.substitute`: one variable per chain
   of tied variables, plus offsets); the reduced problem, without the other rules and without
   bounds, is one sparse linear solve (normal equations), pinned variables (lb == ub) held.
2. Rules that the minimizer breaks join W; rules of W whose multiplier pulls the wrong way
   (< 0) leave it. The multipliers come from the stationarity conditions
   R^T (R x - r) + Aeq^T mu + G_W^T lambda = 0 on the variables that are not pinned (a pinned
   variable's bound multiplier takes the rest), solved in least squares.
3. When nothing joins or leaves, the point is checked: every rule and bound holds, lambda >= 0,
   and the stationarity residual is within rounding. Those are the KKT conditions of the
   stage: the point is its minimizer (the exact one, not an interior-point approximation).

Anything else gives None, and the caller solves the stage as before (Clarabel): a row that is
not a difference, a bound that the minimizer would cross, a singular reduced system (fewer
residual rows than free variables: a face pass at the pole), a cycle of tied rules, no
convergence within MAX_ROUNDS. Measured on the 100,000-hole cycle's stage: 3 rounds, 1.2 s
instead of 2.8 s, the objective 2e-11 relative below Clarabel's (which stops inside).
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import MatrixRankWarning, splu, spsolve

from solver.lp import substitution

if TYPE_CHECKING:  # backends imports this module
    from solver.lp.backends import Stage

MAX_ROUNDS = 12
# A rule counts as broken beyond this (absolute, in the rows' units: mm or rad, relative to
# 1 + |h|): what the interior-point path accepts as met.
FEAS_TOL = 1e-12
# Multipliers and the stationarity residual, relative to the gradient's scale ||R^T r||_inf.
DUAL_TOL = 1e-10
STAT_TOL = 1e-8
# The normal equations' solve must be this accurate (relative): else the system is singular.
SOLVE_TOL = 1e-9
# Columns of the normal equations with more entries than this (and 10x the mean) are solved by
# their Schur complement, up to DENSE_MAX of them.
DENSE_MIN = 64
DENSE_MAX = 16


def solve_lsq(stage: Stage) -> np.ndarray | None:
    """The minimizer x (v,) of the least-squares stage, certified by its KKT conditions, or
    None when this method does not apply or does not converge (see the module docstring)."""
    R, r = stage.R, stage.r
    if R is None or r is None or stage.weights is not None:
        return None
    Aeq = stage.Aeq.tocsr()
    G = stage.G.tocsr()
    if not (substitution.difference_rows(Aeq).all() and substitution.difference_rows(G).all()):
        return None
    pinned = stage.lb == stage.ub
    R = R.tocsr()
    scale = float(np.max(np.abs(R.T @ r), initial=0.0))
    if scale == 0.0:
        return None
    work = np.zeros(G.shape[0], dtype=bool)
    seen: set[bytes] = set()
    for _ in range(MAX_ROUNDS):
        key = np.packbits(work).tobytes()
        if key in seen:
            return None  # cycling
        seen.add(key)
        x = _minimizer(stage, Aeq, G, work)
        if x is None:
            return None
        with np.errstate(invalid="ignore"):
            if np.any(x < stage.lb - FEAS_TOL * (1.0 + np.abs(stage.lb))) or np.any(
                x > stage.ub + FEAS_TOL * (1.0 + np.abs(stage.ub))
            ):
                return None  # a bound binds: the general path
        broken = (G @ x - stage.h) > FEAS_TOL * (1.0 + np.abs(stage.h))
        lam = _multipliers(R, r, Aeq, G, work, pinned, x, scale)
        if lam is None:
            return None
        wrong = np.zeros_like(work)
        wrong[np.flatnonzero(work)] = lam < -DUAL_TOL * scale
        if not broken.any() and not wrong.any():
            return x
        work = (work | broken) & ~wrong
    return None


def _minimizer(stage: Stage, Aeq: sp.csr_matrix, G: sp.csr_matrix,
               work: np.ndarray) -> np.ndarray | None:
    """Minimizer of ||R x - r||^2 with Aeq's rows and the rules in `work` as equalities and
    pinned variables held, no other rule or bound; None when singular or not a forest."""
    tied = sp.vstack([Aeq, G[work]], format="csr")
    rhs = np.concatenate([stage.beq, stage.h[work]])
    empty = sp.csr_matrix((0, stage.K * stage.n))
    with_work = replace(stage, Aeq=tied, beq=rhs, G=empty, h=np.zeros(0))
    sub = substitution.substitute(with_work, np.ones(tied.shape[0], dtype=bool))
    if sub is None or sub.stage is None:
        return None  # a cycle of tied rules, or an inconsistent one: the general path decides
    red = sub.stage
    assert red.R is not None and red.r is not None
    fixed = red.lb == red.ub
    y = np.where(fixed, red.lb, 0.0)
    Rr = red.R.tocsc()
    free = np.flatnonzero(~fixed)
    Rf = Rr[:, free]
    b = red.r - Rr @ y
    M = (Rf.T @ Rf).tocsc()
    g = Rf.T @ b
    yf = _spd_solve(M, g)
    if yf is None:
        return None
    if np.max(np.abs(M @ yf - g), initial=0.0) > SOLVE_TOL * max(
        float(np.max(np.abs(g), initial=0.0)), 1e-300
    ):
        return None  # singular (or too ill-conditioned to certify)
    y[free] = yf
    x: np.ndarray = sub.expand(y)
    return x


def _spd_solve(M: sp.csc_matrix, g: np.ndarray) -> np.ndarray | None:
    """M^-1 g for the normal equations M (symmetric); None when not finite. A few dense
    columns (the shared variables of a cycle: its rotary corrections, in every hole's rows)
    are taken out by their Schur complement: SuperLU then factors the sparse rest with little
    fill (100,000 holes: 0.13 s against 0.20 s for the whole matrix)."""
    counts = np.diff(M.indptr)
    dense = counts > max(DENSE_MIN, 10 * counts.mean()) if counts.size else counts > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MatrixRankWarning)
        try:
            if not dense.any() or dense.sum() > DENSE_MAX:
                y = np.asarray(spsolve(M, g), dtype=float)
            else:
                s_i, d_i = np.flatnonzero(~dense), np.flatnonzero(dense)
                Ms = M[:, s_i].tocsr()
                A = Ms[s_i].tocsc()
                B = M[:, d_i].tocsr()[s_i].toarray()
                C = M[:, d_i].tocsr()[d_i].toarray()
                X = splu(A).solve(np.column_stack([B, g[s_i]]))
                yd = np.linalg.solve(C - B.T @ X[:, :-1], g[d_i] - B.T @ X[:, -1])
                y = np.empty(M.shape[0])
                y[s_i] = X[:, -1] - X[:, :-1] @ yd
                y[d_i] = yd
        except (RuntimeError, np.linalg.LinAlgError):  # singular: SuperLU, numpy
            return None
    return y if np.all(np.isfinite(y)) else None


def _multipliers(R: sp.csr_matrix, r: np.ndarray, Aeq: sp.csr_matrix, G: sp.csr_matrix,
                 work: np.ndarray, pinned: np.ndarray, x: np.ndarray,
                 scale: float) -> np.ndarray | None:
    """Multipliers (|W|,) of the working rules at x, from R^T (R x - r) + Aeq^T mu + G_W^T
    lambda = 0 on the variables that are not pinned; None when that system has no solution
    within STAT_TOL (x is then not the minimizer of its working set)."""
    grad = R.T @ (R @ x - r)
    C = sp.vstack([Aeq, G[work]], format="csc")
    q = Aeq.shape[0]
    if C.shape[0] == 0:
        ok = np.max(np.abs(grad[~pinned]), initial=0.0) <= STAT_TOL * scale
        return np.zeros(0) if ok else None
    E = C[:, np.flatnonzero(~pinned)].T.tocsc()  # (free variables, rows)
    gf = grad[~pinned]
    live = np.diff(E.indptr) > 0  # a row between two pinned variables has no say here
    mult = np.zeros(C.shape[0])
    if live.any():
        El = E[:, np.flatnonzero(live)]
        N = (El.T @ El).tocsc()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MatrixRankWarning)
            m = np.asarray(spsolve(N, -(El.T @ gf)), dtype=float)
        if not np.all(np.isfinite(m)):
            return None
        mult[live] = m
    if np.max(np.abs(E @ mult + gf), initial=0.0) > STAT_TOL * scale:
        return None
    return mult[q:]
