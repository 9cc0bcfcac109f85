"""Solver backends behind one interface.

A *stage* is one convex problem in the correction variables d = vec(delta) (row-major, so
d[k * n + i] = delta[k, i] of the k-th point of a window), either

    L1:   min  sum_j w_j |d_j|           or      LSQ:  min  ||R d - r||_2^2
    s.t.  Aeq d = beq,   G d <= h,   lb <= d <= ub.

`solve_stage(stage, backend)` returns the minimizer, or None if the stage is infeasible.
Backends:

* "clarabel": the Clarabel interior-point solver called directly on the generic sparse
  form (see `to_sparse_qp`), tolerances 1e-12. When Clarabel does not reach them (AlmostSolved
  with violations > 1e-9, NumericalError, AlmostPrimalInfeasible, ...), which happens on
  degenerate windows, an LP stage is re-solved by HiGHS and an LSQ stage by OSQP.
* "osqp": OSQP through qpsolvers, polishing on, eps 1e-10. ADMM stalls on plain LPs, so L1
  stages are solved by proximal-point iterations of strongly convex QPs (`_osqp_lp`), which
  reach ~1e-10 relative; slow (0.3-15 s per window), meant as a cross-check, not for
  production paths. If OSQP ends without a solution a SolverError is raised.
* "highs" (default): HiGHS' dual simplex for L1 stages (vertex-exact; 2.3x faster than
  Clarabel end to end on the 10^4-line bench program, same result to 1e-6 relative), called
  through the bindings scipy ships for linprog(method="highs") with linprog's options, the
  epigraph LP written straight into row-wise form (`_epigraph_rows`); the same model and
  HiGHS build as linprog, so the same vertex (bit for bit), 41 -> 28 ms per 700-point window.
  Stages of SPLIT_FORM_MIN+ variables go in split variables instead (`_split_columns`: no
  epigraph rows; the same optimal value, possibly another vertex of a degenerate optimal face),
  first without presolve (3.3x faster on the face passes' stages; see NO_PRESOLVE_FIRST_MAX).
  Where those bindings are missing, through linprog itself.
  HiGHS' QP solver is not used for the LSQ stage (phase 1 of the relaxed problem): that stage
  goes to `bandqp` (a banded interior-point method for stages whose rows link two variables,
  2x faster than Clarabel on the face passes' windows) and, where that does not apply or does
  not certify its answer, to Clarabel; documented here and in the README of the layer.
* "cvxpy": the readable reference formulation written natively in cvxpy
  (cp.Variable((K, n)), cp.sum(cp.multiply(w, cp.abs(d))) or cp.sum_squares), solved with
  Clarabel through cvxpy; independent of `to_sparse_qp`, so the tests compare two encodings.

Generic sparse form (`SparseQP`):  min c^T z + 1/2 z^T P z  s.t.  Aeq z = beq, G z <= h,
lb <= z <= ub. L1 uses epigraph variables t >= |d| (z = [d, t], rows d - t <= 0, -d - t <= 0,
objective w^T t). LSQ goes to Clarabel in normal-equation form (P = 2 R^T R, c = -2 R^T r: no
extra variables, 35 % faster on face-pass windows); its fallback, and OSQP, use residual
variables e = R d - r (z = [d, e], P = 2 I on e), which keeps P diagonal and well conditioned
even when R^T R is singular.
"""

from __future__ import annotations

import threading
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

# Imported eagerly: HiGHS is also Clarabel's fallback, and importing scipy.optimize (~1 s) in
# the middle of a solve would be charged to whichever window first needs it.
from scipy.optimize import linprog

from solver.errors import OptionsError, SolverError
from solver.lp import active_set, bandqp, substitution
from solver.lp.sparse_rows import csr, vstack

try:
    # The HiGHS bindings scipy's linprog itself calls (scipy >= 1.15). Calling them directly
    # skips linprog's input checks, its Python loop over the columns for the bound multipliers
    # and a second sparse stack (8-11 ms of 38-44 ms per 700-point face-pass window), with the
    # same HiGHS build and so the same vertex. The separate highspy package is not used: it ships
    # another HiGHS version (1.16 vs scipy's 1.12), which picks other optimal vertices of the
    # degenerate window LPs (corrections moved by up to 9e-3 at equal objective) and prints a
    # banner on stdout when its Highs class is first built.
    from scipy.optimize._highspy import _core as _hcore

    _hcore._Highs, _hcore.MatrixFormat.kColwise, _hcore.MatrixFormat.kRowwise  # noqa: B018
    _hcore.ObjSense.kMinimize  # noqa: B018
    _OPTIMAL = _hcore.HighsModelStatus.kOptimal
    _INFEASIBLE = _hcore.HighsModelStatus.kInfeasible
except (ImportError, AttributeError):  # other scipy layouts: through linprog
    _hcore = None

BACKENDS = ("clarabel", "osqp", "highs", "cvxpy")
# L1 stages of this many variables or more go to HiGHS in split variables (`_split_columns`),
# smaller ones in epigraph form (`_epigraph_rows`): measured on a 10^5-line run's stages,
# 400-3,500 variables: 193 -> 119 ms in all; 100-400 variables: 224 -> 274 ms.
SPLIT_FORM_MIN = 400
# Epigraph-form L1 stages of fewer variables go to HiGHS without presolve: the 10^5-line
# program's small windows (stages of 50-150 variables) 2.46 -> 2.12 ms each, the same
# corrections to 6e-17. The face passes' epigraph stages (300-400 variables) keep it: without
# it HiGHS ends at other vertices of their degenerate optima (corrections moved by up to 9e-3
# at equal objective) and is no faster.
PRESOLVE_MIN = 200
# Split-form L1 stages of up to this many variables are tried without presolve first, and
# only an optimum found so is taken (anything else goes to HiGHS with presolve, which
# decides). On the face passes' stages (700-1,100 variables) presolve took most of HiGHS's
# time: 3.3 -> 1.0 ms each on a 10^5-line run's 17, the same vertex to 1e-14 on 16 of them;
# the 17th ended "Unknown" without presolve (a row 2.5e-8 off) and goes to presolve.
NO_PRESOLVE_FIRST_MAX = 20_000
# Least-squares stages with this many difference equalities (holds) or more have them
# substituted out before Clarabel (`substitution`); a face pass's ~100 are not worth it (its
# captured stages: 14.7 ms per stage substituted, 14.2-16.9 ms whole).
SUBSTITUTE_MIN = 1000
# Least-squares stages of this many variables or more are first solved by the active-set
# method of `active_set` (rules as differences: a long cycle's), else without their bounds
# (`_without_loose_bounds`); the bench's windows (up to ~2,200 variables) are not.
LOOSE_BOUNDS_MIN = 20_000
TOL = 1e-10
# Clarabel needs 1e-12 to reach 1e-9 relative objective agreement on degenerate windows
# (measured 2e-8 at 1e-10, 2e-10 at 1e-12).
CLARABEL_TOL = 1e-12
OSQP_MAX_ITER = 20_000
PROX_OUTER = 200


@dataclass(frozen=True)
class Stage:
    """One stage of a window problem; see the module docstring.

    K points, n axes; v = K * n variables. weights: (v,) for L1, or None for LSQ.
    R: (p, v) sparse and r: (p,) for LSQ. Aeq: (q, v) sparse, beq: (q,). G: (s, v) sparse,
    h: (s,). lb, ub: (v,), may be infinite.
    """

    K: int
    n: int
    weights: np.ndarray | None
    R: sp.csr_matrix | None
    r: np.ndarray | None
    Aeq: sp.csr_matrix
    beq: np.ndarray
    G: sp.csr_matrix
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


@dataclass(frozen=True)
class SparseQP:
    """min c^T z + 1/2 z^T P z  s.t.  Aeq z = beq, G z <= h, lb <= z <= ub (all sparse CSC)."""

    c: np.ndarray
    P: sp.csc_matrix
    Aeq: sp.csc_matrix
    beq: np.ndarray
    G: sp.csc_matrix
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    nd: int  # the first nd entries of z are d

    @property
    def is_lp(self) -> bool:
        return self.P.nnz == 0


def to_sparse_qp(stage: Stage, normal: bool = False) -> SparseQP:
    """Encode a stage in the generic sparse form (epigraph for L1; for LSQ residual variables,
    or with `normal` the normal-equation form P = 2 R^T R)."""
    v = stage.K * stage.n
    q = stage.Aeq.shape[0]
    if stage.weights is not None:
        eye = sp.identity(v, format="csr")
        G = sp.vstack(
            [
                sp.hstack([stage.G, sp.csr_matrix((stage.G.shape[0], v))]),
                sp.hstack([eye, -eye]),
                sp.hstack([-eye, -eye]),
            ],
            format="csc",
        )
        h = np.concatenate([stage.h, np.zeros(2 * v)])
        Aeq = sp.hstack([stage.Aeq, sp.csr_matrix((q, v))], format="csc")
        c = np.concatenate([np.zeros(v), stage.weights])
        P = sp.csc_matrix((2 * v, 2 * v))
        lb = np.concatenate([stage.lb, np.zeros(v)])
        ub = np.concatenate([stage.ub, np.full(v, np.inf)])
        return SparseQP(c, P, Aeq, stage.beq, G, h, lb, ub, v)
    assert stage.R is not None and stage.r is not None
    if normal:
        # ||R d - r||^2 = d^T (R^T R) d - 2 (R^T r)^T d + const: no residual variables; R^T R
        # is block diagonal per point (n x n), so P stays as sparse as R
        R = stage.R.tocsc()
        P = (2.0 * (R.T @ R)).tocsc()
        c = -2.0 * (R.T @ stage.r)
        return SparseQP(
            c, P, stage.Aeq.tocsc(), stage.beq, stage.G.tocsc(), stage.h, stage.lb, stage.ub, v
        )
    p = stage.R.shape[0]
    Aeq = sp.vstack(
        [
            sp.hstack([stage.Aeq, sp.csr_matrix((q, p))]),
            sp.hstack([stage.R, -sp.identity(p, format="csr")]),
        ],
        format="csc",
    )
    beq = np.concatenate([stage.beq, stage.r])
    G = sp.hstack([stage.G, sp.csr_matrix((stage.G.shape[0], p))], format="csc")
    P = sp.block_diag([sp.csc_matrix((v, v)), 2.0 * sp.identity(p)], format="csc")
    c = np.zeros(v + p)
    lb = np.concatenate([stage.lb, np.full(p, -np.inf)])
    ub = np.concatenate([stage.ub, np.full(p, np.inf)])
    return SparseQP(c, P, Aeq, beq, G, stage.h, lb, ub, v)


def solve_stage(stage: Stage, backend: str = "clarabel") -> np.ndarray | None:
    """Minimizer d (K * n,) of the stage, or None when it is infeasible."""
    if backend not in BACKENDS:
        raise OptionsError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "cvxpy":
        d = _cvxpy(stage)
        return None if d is None else _clip(d, stage)
    if backend == "highs" and stage.weights is not None and _hcore is not None:
        v = stage.K * stage.n
        if v >= SPLIT_FORM_MIN:
            lp_form = _split_columns(stage)
            # without presolve first (see NO_PRESOLVE_FIRST_MAX); only its optimum is taken
            z = (_run_highs(*lp_form, presolve=False, optimal_only=True)
                 if v <= NO_PRESOLVE_FIRST_MAX else None)  # fmt: skip
            if z is None:
                z = _run_highs(*lp_form)
            return None if z is None else _clip(z[:v] - z[v:], stage)
        # the epigraph LP straight into HiGHS' row-wise form (no SparseQP in between);
        # small ones without presolve (see PRESOLVE_MIN)
        z = _run_highs(*_epigraph_rows(stage), presolve=v >= PRESOLVE_MIN)
        return None if z is None else _clip(z[:v], stage)
    lsq_on_clarabel = stage.weights is None and backend in ("clarabel", "highs")
    if lsq_on_clarabel:
        pairs = substitution.difference_rows(stage.Aeq.tocsr())
        if np.count_nonzero(pairs) >= SUBSTITUTE_MIN:
            sub = substitution.substitute(stage, pairs)
            if sub is not None:
                if sub.stage is None:
                    return None
                y = solve_stage(sub.stage, backend)
                return None if y is None else _clip(sub.expand(y), stage)
        if stage.K * stage.n >= LOOSE_BOUNDS_MIN:
            y = active_set.solve_lsq(stage)
            if y is None:
                y = _without_loose_bounds(stage)
            if y is not None:
                return _clip(y, stage)
    if backend == "highs" and stage.weights is None:
        assert stage.R is not None and stage.r is not None
        # the banded interior-point method first (2x faster than Clarabel on the face passes'
        # windows); anything it does not certify goes to Clarabel as before
        y = bandqp.solve_lsq(stage.R, stage.r, stage.Aeq, stage.beq, stage.G, stage.h,
                             stage.lb, stage.ub)  # fmt: skip
        if y is not None:
            return _clip(y, stage)
    return _solve_general(stage, backend)


def _without_loose_bounds(stage: Stage) -> np.ndarray | None:
    """The least-squares stage solved without its bounds (pinned variables keep theirs): the
    minimizer found, if it lies within every bound, is one of the bounded stage too (a
    relaxation's optimum that is feasible for the original is optimal for it). None when it
    does not (a bound that binds, or one that a singular objective leaves to the solver), or
    when Clarabel does not finish: the caller then solves the stage with its bounds.

    Large stages only: each finite bound is a row of Clarabel's KKT system, and on a long
    canned cycle's stage (90,015 variables, 121,000 bound rows beside 60,000 rules) dropping
    them took 1.45 s to 0.82 s, the objective 1.3e-10 relative lower (no barrier left)."""
    assert stage.R is not None
    if stage.R.shape[0] < stage.K * stage.n:
        # fewer residual rows than variables: the objective is singular, its minimizers
        # unbounded without the bounds (a face pass at the pole: 100,000 points, 1.2 -> 3.1 s)
        return None
    loose = (stage.lb < stage.ub) & (np.isfinite(stage.lb) | np.isfinite(stage.ub))
    if not loose.any():
        return None
    relaxed = replace(stage, lb=np.where(loose, -np.inf, stage.lb),
                      ub=np.where(loose, np.inf, stage.ub))  # fmt: skip
    qp = to_sparse_qp(relaxed, normal=True)
    try:
        z = _clarabel(qp)  # no fallbacks here: the bounded stage has them
    except _InaccurateError:
        return None
    if z is None:
        return None
    y = z[: qp.nd]
    inside = np.all(y[loose] >= stage.lb[loose]) and np.all(y[loose] <= stage.ub[loose])
    return y if inside else None


def _solve_general(stage: Stage, backend: str) -> np.ndarray | None:
    """`solve_stage` through the generic sparse form (Clarabel, OSQP or HiGHS' QP path)."""
    lsq_on_clarabel = stage.weights is None and backend in ("clarabel", "highs")
    # Clarabel gets the LSQ stage in normal-equation form (35 % faster on face-pass windows,
    # same optimum to ~1e-11 relative); the residual-variable form is its fallback
    qp = to_sparse_qp(stage, normal=lsq_on_clarabel)
    if backend == "clarabel" or lsq_on_clarabel:
        try:
            z = _clarabel(qp)
        except _InaccurateError:
            # Degenerate windows (a direction chain pinned exactly by its frozen neighbours)
            # have a discontinuous optimal value that an interior-point method only reaches
            # to ~1e-5; the simplex method is exact there. The LSQ stage has no simplex: the
            # better conditioned residual form, then OSQP's polished active-set solution.
            if stage.weights is not None:
                z = _highs(qp)
            else:
                qp = to_sparse_qp(stage)
                try:
                    z = _clarabel(qp)
                except _InaccurateError:
                    z = _osqp(qp)
    elif backend == "osqp":
        z = _osqp(qp)
    else:
        z = _highs(qp)
    if z is None:
        return None
    return _clip(z[: qp.nd], stage)


def _clip(d: np.ndarray, stage: Stage) -> np.ndarray:
    # Interior-point and ADMM solutions sit up to ~1e-10 outside a binding bound; bounds are
    # hard limits (travel, maximum correction), so the result is put back inside them.
    return np.minimum(np.maximum(d, stage.lb), stage.ub)


class _InaccurateError(SolverError):
    """Clarabel stopped without reaching its tolerances (AlmostSolved beyond 1e-9, ...)."""


def _bound_rows(qp: SparseQP) -> tuple[sp.csc_matrix, np.ndarray]:
    """Finite variable bounds as rows of G z <= h (Clarabel and OSQP-free encodings)."""
    nz = qp.c.shape[0]
    up = np.flatnonzero(np.isfinite(qp.ub))
    lo = np.flatnonzero(np.isfinite(qp.lb))
    eye = sp.identity(nz, format="csr")
    rows = sp.vstack([eye[up], -eye[lo]], format="csc")
    return rows, np.concatenate([qp.ub[up], -qp.lb[lo]])


def _clarabel(qp: SparseQP) -> np.ndarray | None:
    """Clarabel without iterative refinement of its KKT solves first (35 % faster on the
    face-pass windows, the same tolerances met: residual vectors within 1e-9), then, for
    anything but Solved, with it: a verdict of infeasibility or inaccuracy is never taken from
    the cheaper run alone."""
    try:
        z = _clarabel_run(qp, refine=False)
    except _InaccurateError:
        return _clarabel_run(qp, refine=True)
    return _clarabel_run(qp, refine=True) if z is None else z


def _clarabel_run(qp: SparseQP, refine: bool) -> np.ndarray | None:
    import clarabel

    Acon, bcon, P = _clarabel_data(qp)
    cones = []
    if qp.Aeq.shape[0]:
        cones.append(clarabel.ZeroConeT(qp.Aeq.shape[0]))
    nin = Acon.shape[0] - qp.Aeq.shape[0]
    if nin:
        cones.append(clarabel.NonnegativeConeT(nin))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = CLARABEL_TOL
    settings.tol_gap_rel = CLARABEL_TOL
    settings.tol_feas = CLARABEL_TOL
    settings.tol_ktratio = 1e-8
    settings.max_iter = 400
    settings.iterative_refinement_enable = refine
    solver = clarabel.DefaultSolver(P, qp.c, Acon, bcon, cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    x = np.asarray(sol.x)
    if status == "Solved" or (status == "AlmostSolved" and _violation(qp, x) <= 1e-9):
        return x
    if status == "PrimalInfeasible":
        return None
    raise _InaccurateError(f"Clarabel ended with status {status}")


def _clarabel_data(qp: SparseQP) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix]:
    """Clarabel's constraint matrix [Aeq; G; bound rows] (CSC), its right-hand side and the
    upper triangle of P (CSC): written straight into the arrays, entry for entry what
    sp.vstack and sp.triu give on canonical inputs (0.3 ms instead of 0.9 ms on a face-pass
    window's phase 1); other inputs go through scipy."""
    Aeq, G, P = qp.Aeq.tocsr(), qp.G.tocsr(), qp.P.tocsc()
    up = np.flatnonzero(np.isfinite(qp.ub))
    lo = np.flatnonzero(np.isfinite(qp.lb))
    bcon = np.concatenate([qp.beq, qp.h, qp.ub[up], -qp.lb[lo]])
    if not (Aeq.has_canonical_format and G.has_canonical_format and P.has_canonical_format):
        brows, _ = _bound_rows(qp)
        return sp.vstack([qp.Aeq, qp.G, brows], format="csc"), bcon, sp.triu(qp.P, format="csc")
    nz, nb = qp.c.shape[0], up.size + lo.size
    indptr = np.concatenate([Aeq.indptr[:-1], G.indptr[:-1] + Aeq.nnz,
                             Aeq.nnz + G.nnz + np.arange(nb + 1)])  # fmt: skip
    indices = np.concatenate([Aeq.indices, G.indices, up, lo])
    data = np.concatenate([Aeq.data, G.data, np.ones(up.size), -np.ones(lo.size)])
    Acon = sp.csr_matrix((data, indices, indptr), shape=(Aeq.shape[0] + G.shape[0] + nb, nz))
    rows = P.indices
    cols = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
    keep = rows <= cols
    ptr = np.zeros(P.shape[1] + 1, dtype=np.int64)
    np.cumsum(np.bincount(cols[keep], minlength=P.shape[1]), out=ptr[1:])
    Pu = sp.csc_matrix((P.data[keep], rows[keep], ptr), shape=P.shape)
    return Acon.tocsc(), bcon, Pu


def _violation(qp: SparseQP, z: np.ndarray) -> float:
    """Largest violation of the constraints of qp by z (absolute, in the rows' units)."""
    v = [0.0]
    if qp.Aeq.shape[0]:
        v.append(float(np.max(np.abs(qp.Aeq @ z - qp.beq))))
    if qp.G.shape[0]:
        v.append(float(np.max(qp.G @ z - qp.h)))
    v.append(float(np.max(qp.lb - z)))
    v.append(float(np.max(z - qp.ub)))
    return max(v)


def _osqp(qp: SparseQP) -> np.ndarray | None:
    """OSQP through qpsolvers; LP stages by proximal-point iterations (see _osqp_lp)."""
    if qp.is_lp:
        return _osqp_lp(qp)
    z, status = _osqp_qp(qp, qp.P, qp.c)
    if status == "infeasible":
        return None
    if z is None or not _osqp_ok(qp, z, status):
        raise SolverError(f"OSQP ended with status {status!r}")
    return z


def _osqp_ok(qp: SparseQP, z: np.ndarray, status: str) -> bool:
    # "solved inaccurate" (iteration budget spent) is accepted only if feasible to 1e-9.
    return status == "solved" or (status == "solved inaccurate" and _violation(qp, z) <= 1e-9)


def _osqp_qp(
    qp: SparseQP, P: sp.csc_matrix, c: np.ndarray, x0: np.ndarray | None = None
) -> tuple[np.ndarray | None, str]:
    """One OSQP solve of qp with objective (P, c); returns (z or None, status string)."""
    import qpsolvers

    problem = qpsolvers.Problem(
        P,
        c,
        qp.G if qp.G.shape[0] else None,
        qp.h if qp.G.shape[0] else None,
        qp.Aeq if qp.Aeq.shape[0] else None,
        qp.beq if qp.Aeq.shape[0] else None,
        qp.lb,
        qp.ub,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers warns on every non-solved status
        sol = qpsolvers.solve_problem(
            problem,
            solver="osqp",
            initvals=x0,
            eps_abs=TOL,
            eps_rel=TOL,
            eps_prim_inf=1e-9,
            polishing=True,
            polish_refine_iter=20,
            max_iter=OSQP_MAX_ITER,
            verbose=False,
        )
    info = sol.extras.get("info")
    status = str(getattr(info, "status", ""))
    if "primal infeasible" in status:
        return None, "infeasible"
    return (None if sol.x is None else np.asarray(sol.x)), status


def _osqp_lp(qp: SparseQP) -> np.ndarray | None:
    """LP by the proximal-point method with OSQP as the inner solver.

    ADMM on a plain LP stalls (measured: iteration limit at eps 1e-6 on 30-point windows, 1e-3
    off). Each proximal step  min c^T z + rho/2 ||d - d_j||^2  is strongly convex in d, which
    OSQP solves to ~1e-10, warm-started from the previous step. The iterates reach an LP optimum
    (the method terminates finitely on LPs and tolerates inexact inner steps, so an inner
    iteration limit is not fatal); the final step must be a clean OSQP solve. Measured within
    ~2e-10 relative of the simplex optimum. rho ~ mean weight (per mm^2 of correction).
    """
    nd = qp.nd
    rho = float(np.mean(qp.c[qp.c > 0])) if np.any(qp.c > 0) else 1.0
    diag = np.zeros(qp.c.size)
    diag[:nd] = rho
    P = sp.diags(diag, format="csc")
    z = np.zeros(qp.c.size)
    status = ""
    for _ in range(PROX_OUTER):
        c = qp.c.copy()
        c[:nd] -= rho * z[:nd]
        znew, status = _osqp_qp(qp, P, c, z)
        if status == "infeasible":
            return None
        if znew is None:
            raise SolverError(f"OSQP ended with status {status!r}")
        step = float(np.max(np.abs(znew[:nd] - z[:nd]), initial=0.0))
        z = znew
        if _osqp_ok(qp, z, status) and step <= 1e-11 * (
            1.0 + float(np.max(np.abs(z[:nd]), initial=0.0))
        ):
            return z
    if not _osqp_ok(qp, z, status):
        raise SolverError(f"OSQP proximal iterations ended with status {status!r}")
    return z


def _highs(qp: SparseQP) -> np.ndarray | None:
    """LP qp (P == 0) by HiGHS' dual simplex: z, or None when infeasible."""
    if _hcore is None:  # as the bindings' path would solve it (small stages: no presolve)
        return _highs_linprog(qp, presolve=qp.nd >= PRESOLVE_MIN)
    s = qp.G.shape[0]
    # rows G then Aeq, as linprog orders them: the same model gives the same vertex
    A = sp.vstack([qp.G, qp.Aeq], format="csc")
    row_lo = np.concatenate([np.full(s, -np.inf), qp.beq])
    row_up = np.concatenate([qp.h, qp.beq])
    return _run_highs(qp.c, A, row_lo, row_up, qp.lb, qp.ub)


def _sorted_csr(M: sp.spmatrix) -> sp.csr_matrix:
    """M as CSR with sorted indices (a sorted copy where they are not: never sorted in place,
    the stage's matrices are the caller's)."""
    R = M.tocsr()
    return R if R.has_sorted_indices else R.sorted_indices()


def _epigraph_rows(
    stage: Stage,
) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The L1 stage's epigraph LP in HiGHS' form  min c^T z,  row_lo <= A z <= row_up,
    lb <= z <= ub,  z = [d, t] (2v,), built row by row (v = K * n).

    Rows: G d <= h (s), d - t <= 0 (v), -d - t <= 0 (v), Aeq d = beq (q): to_sparse_qp's
    G then Aeq, as `_highs` passes it, so both give the same model entry for entry. Row s + j
    holds +1 at d_j and -1 at t_j, row s + v + j -1 at d_j and -1 at t_j; G's and Aeq's rows
    are copied. Row-wise, so that no transposition of G and Aeq is needed (HiGHS takes either
    form: the same vertex, bit for bit, on a 10^5-line run's 130 window LPs and in the tests).
    Returns (c, A, row_lo, row_up, lb, ub); A: (s + 2v + q, 2v) CSR, sorted indices.
    """
    assert stage.weights is not None
    v = stage.K * stage.n
    Gr, Ar = _sorted_csr(stage.G), _sorted_csr(stage.Aeq)
    s, q = Gr.shape[0], Ar.shape[0]
    g_nnz, a_nnz = int(Gr.indptr[-1]), int(Ar.indptr[-1])
    indptr = np.empty(s + 2 * v + q + 1, dtype=np.int32)
    indptr[: s + 1] = Gr.indptr
    indptr[s + 1 : s + 2 * v + 1] = g_nnz + 2 * np.arange(1, 2 * v + 1)
    indptr[s + 2 * v + 1 :] = g_nnz + 4 * v + Ar.indptr[1:]
    cols = np.arange(v, dtype=np.int32)
    pair = np.empty((2 * v, 2), dtype=np.int32)  # each epigraph row: d_j, then t_j
    pair[:v, 0] = pair[v:, 0] = cols
    pair[:v, 1] = pair[v:, 1] = cols + v
    pair_vals = np.empty((2 * v, 2))
    pair_vals[:v, 0] = 1.0
    pair_vals[v:, 0] = -1.0
    pair_vals[:, 1] = -1.0
    indices = np.concatenate([Gr.indices[:g_nnz].astype(np.int32, copy=False), pair.reshape(-1),
                              Ar.indices[:a_nnz].astype(np.int32, copy=False)])  # fmt: skip
    data = np.concatenate([Gr.data[:g_nnz], pair_vals.reshape(-1), Ar.data[:a_nnz]])
    A = csr(data, indices, indptr, (s + 2 * v + q, 2 * v))
    c = np.concatenate([np.zeros(v), stage.weights])
    row_lo = np.concatenate([np.full(s + 2 * v, -np.inf), stage.beq])
    row_up = np.concatenate([stage.h, np.zeros(2 * v), stage.beq])
    lb = np.concatenate([stage.lb, np.zeros(v)])
    ub = np.concatenate([stage.ub, np.full(v, np.inf)])
    return c, A, row_lo, row_up, lb, ub


def _split_columns(
    stage: Stage,
) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The L1 stage as an LP in split variables d = p - m (p, m >= 0) in HiGHS' form
    min w^T (p + m),  [G -G] z <= h,  [Aeq -Aeq] z = beq,  z = [p, m] (2v,), with the bounds
    lb <= d <= ub on the parts: p in [max(lb, 0), max(ub, 0)], m in [max(-ub, 0),
    max(-lb, 0)] (lb > 0 leaves m = 0, ub < 0 leaves p = 0; else every d in [lb, ub] has
    such parts). No epigraph rows: s + q rows instead of s + 2v + q, 35-40 % less HiGHS time
    on the 400-3,500-variable stages of the face passes, the same optimum (for smaller stages
    the epigraph form is faster). Returns (c, A, row_lo, row_up, lb, ub); A CSR (row-wise, as
    `_epigraph_rows`: each row of G and Aeq, then its negation on m), sorted indices.
    """
    assert stage.weights is not None
    v = stage.K * stage.n
    GA = vstack([_sorted_csr(stage.G), _sorted_csr(stage.Aeq)])
    s = stage.G.shape[0]
    counts = np.diff(GA.indptr)
    indptr = np.zeros(GA.shape[0] + 1, dtype=np.int32)
    np.cumsum(2 * counts, out=indptr[1:])
    # row i: its entries at p (columns j), then at m (columns v + j), negated
    first = np.repeat(indptr[:-1] - GA.indptr[:-1], counts) + np.arange(GA.nnz)
    second = first + np.repeat(counts, counts)
    indices = np.empty(2 * GA.nnz, dtype=np.int32)
    data = np.empty(2 * GA.nnz)
    indices[first], data[first] = GA.indices, GA.data
    indices[second], data[second] = GA.indices + v, -GA.data
    A = csr(data, indices, indptr, (GA.shape[0], 2 * v))
    c = np.concatenate([stage.weights, stage.weights])
    row_lo = np.concatenate([np.full(s, -np.inf), stage.beq])
    row_up = np.concatenate([stage.h, stage.beq])
    lb = np.concatenate([np.maximum(stage.lb, 0.0), np.maximum(-stage.ub, 0.0)])
    ub = np.concatenate([np.maximum(stage.ub, 0.0), np.maximum(-stage.lb, 0.0)])
    return c, A, row_lo, row_up, lb, ub


_HIGHS_OBJECTS = threading.local()


def _highs_object(presolve: bool) -> Any:
    """This thread's Highs object for the presolve setting, without a model (`_run_highs`
    clears it after each LP: the model, basis and solution go, the options stay). Made once
    per thread and setting: a new one per LP cost ~8 % of HiGHS's time on the face passes'
    LPs; the same vertices (tested, and the 10^6-line program's output byte for byte)."""
    key = "on" if presolve else "off"
    h = getattr(_HIGHS_OBJECTS, key, None)
    if h is None:
        h = _hcore._Highs()
        # output off before anything else, so that no call logs to stdout
        for name, val in (
            ("output_flag", False),
            ("log_to_console", False),
            ("presolve", key),
            ("simplex_strategy", 1),  # dual simplex, as linprog's method="highs"
            ("primal_feasibility_tolerance", TOL),
            ("dual_feasibility_tolerance", TOL),
        ):
            if h.setOptionValue(name, val) == _hcore.HighsStatus.kError:
                raise SolverError(f"HiGHS rejected option {name}={val!r}")
        setattr(_HIGHS_OBJECTS, key, h)
    return h


def _run_highs(
    c: np.ndarray,
    A: sp.csc_matrix | sp.csr_matrix,
    row_lo: np.ndarray,
    row_up: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    presolve: bool = True,
    optimal_only: bool = False,
) -> np.ndarray | None:
    """min c^T z  s.t.  row_lo <= A z <= row_up, lb <= z <= ub by HiGHS (scipy's bindings).

    A: (rows, nz) CSC (passed column-wise) or CSR (row-wise); bounds may be infinite. Returns
    z (nz,), or None when HiGHS proves the LP infeasible; any other end is a SolverError. With
    `optimal_only`, None for every end but an optimum (a first try, whose caller then solves
    the LP again with presolve). The options are the ones linprog passes (method="highs":
    presolve on unless `presolve` is False, dual simplex, feasibility tolerances TOL, no
    output). One Highs object per thread (`_highs_object`): windows are solved from several
    threads at once, and HiGHS objects are not shared between threads (its run() releases the
    GIL).
    """
    assert _hcore is not None
    nz, rows = c.shape[0], A.shape[0]
    if A.format not in ("csc", "csr"):
        raise ValueError(f"A must be CSC or CSR, got {A.format}")
    form = _hcore.MatrixFormat.kRowwise if A.format == "csr" else _hcore.MatrixFormat.kColwise
    indptr = np.ascontiguousarray(A.indptr, dtype=np.int32)
    indices = np.ascontiguousarray(A.indices, dtype=np.int32)
    h = _highs_object(presolve)
    # the overload taking arrays: filling a HighsLp's fields converts every array element by
    # element (5 ms per 700-point window); integrality all continuous (0) rather than an
    # empty array, which HiGHS would read num_col entries from
    try:
        status = h.passModel(
            nz, rows, A.nnz, int(form), int(_hcore.ObjSense.kMinimize),
            0.0, c, lb, ub, row_lo, row_up, indptr, indices, A.data,
            np.zeros(nz, dtype=np.int32),
        )  # fmt: skip
        if status == _hcore.HighsStatus.kError:
            raise SolverError("HiGHS rejected the model")
        h.run()
        status = h.getModelStatus()
        if status == _OPTIMAL:
            return np.array(h.getSolution().col_value)
        if optimal_only:
            return None
        if status == _INFEASIBLE:
            return None
        raise SolverError(f"HiGHS ended with status {h.modelStatusToString(status)}")
    finally:
        h.clearModel()  # the kept object holds no model between LPs (memory)


def _highs_linprog(qp: SparseQP, presolve: bool = True) -> np.ndarray | None:
    """`_highs` through scipy.optimize.linprog, where scipy's HiGHS bindings are not found."""
    res = linprog(
        qp.c,
        A_ub=qp.G if qp.G.shape[0] else None,
        b_ub=qp.h if qp.G.shape[0] else None,
        A_eq=qp.Aeq if qp.Aeq.shape[0] else None,
        b_eq=qp.beq if qp.Aeq.shape[0] else None,
        bounds=np.column_stack([qp.lb, qp.ub]),
        method="highs",
        options={"primal_feasibility_tolerance": TOL, "dual_feasibility_tolerance": TOL,
                 "presolve": presolve},
    )
    if res.status == 0:
        return np.asarray(res.x)
    if res.status == 2:
        return None
    raise SolverError(f"HiGHS ended with status {res.status}: {res.message}")


def _cvxpy(stage: Stage) -> np.ndarray | None:
    import cvxpy as cp

    K, n = stage.K, stage.n
    d = cp.Variable((K, n))
    x = cp.vec(d, order="C")  # row-major, as the stage matrices index d[k * n + i]
    lb = stage.lb.reshape(K, n)
    ub = stage.ub.reshape(K, n)
    cons = []
    if stage.Aeq.shape[0]:
        cons.append(stage.Aeq @ x == stage.beq)
    if stage.G.shape[0]:
        cons.append(stage.G @ x <= stage.h)
    if np.isfinite(lb).any():
        cons.append(d[np.isfinite(lb)] >= lb[np.isfinite(lb)])
    if np.isfinite(ub).any():
        cons.append(d[np.isfinite(ub)] <= ub[np.isfinite(ub)])
    if stage.weights is not None:
        w = stage.weights.reshape(K, n)
        objective = cp.Minimize(cp.sum(cp.multiply(w, cp.abs(d))))
    else:
        assert stage.R is not None and stage.r is not None
        objective = cp.Minimize(cp.sum_squares(stage.R @ x - stage.r))
    prob = cp.Problem(objective, cons)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "may be inaccurate": checked below instead
            prob.solve(
                solver=cp.CLARABEL,
                canon_backend=cp.SCIPY_CANON_BACKEND,
                tol_gap_abs=CLARABEL_TOL,
                tol_gap_rel=CLARABEL_TOL,
                tol_feas=CLARABEL_TOL,
                max_iter=400,
            )
    except cp.error.SolverError as exc:
        raise SolverError(f"cvxpy/Clarabel failed: {exc}") from exc
    if prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or d.value is None:
        raise SolverError(f"cvxpy/Clarabel ended with status {prob.status}")
    x_val = np.asarray(d.value).reshape(-1)
    if prob.status == cp.OPTIMAL_INACCURATE and _stage_violation(stage, x_val) > 1e-9:
        raise SolverError("cvxpy/Clarabel: inaccurate solution violates the constraints")
    return x_val


def _stage_violation(stage: Stage, d: np.ndarray) -> float:
    """Largest constraint violation of d in a stage (absolute, in the rows' units)."""
    v = [0.0, float(np.max(stage.lb - d)), float(np.max(d - stage.ub))]
    if stage.Aeq.shape[0]:
        v.append(float(np.max(np.abs(stage.Aeq @ d - stage.beq))))
    if stage.G.shape[0]:
        v.append(float(np.max(stage.G @ d - stage.h)))
    return max(v)
