"""The general solver: lexicographic relaxed problems over a set of points (window or block).

A window is a run of consecutive points [a, b) of the path; its variables are the corrections of
those points, the corrections of the neighbours a - 1 and b are frozen at their current values.
It contains, per point k, the target equalities E_k d_k = t_k (reduced full-row-rank rows of the
fast path, scaled units; t_k = f_k for points that can meet their equations, t_k = E_k d*_k for
points whose own bounds already force a residual), the bounds, and the direction rules of every
step inside the window and of the two steps to the frozen neighbours.

Lexicographic relaxed logic (`solve_points`):
1. L1 with the targets as equalities. Feasible -> its optimum is the lexicographic optimum
   (no point can do better than its own target).  -> "exact"
2. Otherwise phase 1: min sum_k ||S (A_k d_k - b_k)||^2 s.t. direction rules and bounds
   (infeasible -> "infeasible": the frozen neighbours leave no room), then phase 2:
   min weighted 1-norm s.t. the phase-1 residual is kept: points whose phase-1 reduced residual
   matches their target within tau keep the exact target equality, the others E_k d_k = E_k d*_k
   (tau absorbs the phase-1 solver tolerance; 1e-3 of the smallest scaled row tolerance). Should
   rounding make that marginally infeasible, the slab |E_k d_k - E_k d*_k| <= tau is used.
   -> "relaxed"
A block of independent points (no direction rules) uses the same logic; separability makes the
joint optimum the per-point optimum.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from solver.lp.backends import Stage, solve_stage
from solver.lp.chains import reduce_chains, solver_bounds
from solver.lp.direction import DIR_TOL, StepRules, step_bounds
from solver.lp.fastpath import ReducedRHS, ReducedRows
from solver.lp.separable import solve_l1_split
from solver.lp.sparse_rows import csr, select, vstack

# Windows of this many points or more (a whole face pass or drilling section under an idle
# rule) are nearly always relaxed: phase 1 runs first and decides, instead of an infeasible
# exact L1 first. Speed only: when phase 1 reaches every target, phase 2 is the exact stage.
PHASE1_FIRST = 100
# Point sets this large take their determined variables out of the L1 stages (`_l1_determined`);
# below, building that costs about what it saves.
FIX_MIN = 100


@dataclass
class PathData:
    """Whole-path data the windows are cut from.

    A: (N, m, n), b: (N, m), S: (m,) row scale, w: (n,), lower/upper: (N, n),
    E: (N, m, n), target: (N, m) reduced rows and targets, rank: (N,), rules: StepRules,
    tau: box tolerance of phase 2 (scaled units).
    """

    A: np.ndarray
    b: np.ndarray
    S: np.ndarray
    w: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    E: ReducedRows | np.ndarray
    target: np.ndarray | ReducedRHS
    rank: np.ndarray
    rules: StepRules
    tau: float


@dataclass
class PointsResult:
    """kind: "exact" | "relaxed" | "infeasible"; d: (K, n) or None when infeasible.

    phase1: (K, n) the phase-1 minimizer of a relaxed result (its edges matter too), else None.
    """

    kind: str
    d: np.ndarray | None
    phase1: np.ndarray | None = None


def _point_rows(
    data: PathData, idx: np.ndarray, rhs: np.ndarray, E_idx: np.ndarray | None = None
) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """Block-diagonal reduced rows E_k over the K points idx; rows j < rank_k only.

    rhs: (K, m); E_idx: data.E[idx] (K, m, n) where the caller has it. Returns the matrix
    (q, K n), its right-hand side (q,) and the point of each row.
    """
    K = idx.size
    m, n = data.E.shape[1], data.E.shape[2]
    keep = np.arange(m)[None, :] < data.rank[idx][:, None]  # (K, m)
    kk, jj = np.nonzero(keep)
    q = kk.size
    cols = (kk[:, None] * n + np.arange(n)[None, :]).reshape(-1)
    vals = (data.E[idx] if E_idx is None else E_idx)[kk, jj, :].reshape(-1)
    M = csr(vals, cols, np.arange(0, q * n + 1, n), (q, K * n))  # n entries per row
    return M, rhs[kk, jj], kk


def _residual_rows(data: PathData, idx: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """R d - r = S (A_k d_k - b_k) stacked over the points idx: (p, K n), (p,).

    Rows with A_k's row all zero (a component the point's process does not keep, or one no
    axis reaches) add a constant to the objective and are left out: p <= K m.
    """
    K = idx.size
    n = data.A.shape[2]
    SA = data.S[None, :, None] * data.A[idx]
    kk, jj = np.nonzero(np.any(SA != 0, axis=2))
    p = kk.size
    cols = (kk[:, None] * n + np.arange(n)[None, :]).reshape(-1)
    R = csr(SA[kk, jj, :].reshape(-1), cols, np.arange(0, p * n + 1, n), (p, K * n))
    return R, data.S[jj] * data.b[idx[kk], jj]


def _direction_rows(
    data: PathData, a: int, b: int, delta: np.ndarray
) -> tuple[sp.csr_matrix, np.ndarray, sp.csr_matrix, np.ndarray]:
    """Direction rules of window [a, b) against frozen neighbours delta[a-1], delta[b].

    Returns (G, h) for the inequalities -sign * (d_next - d_prev) <= sign * const (with frozen
    values moved to h) and (H, g) for the holds d_next - d_prev = 0.
    """
    N, n = delta.shape
    K = b - a
    r = data.rules
    s0, s1 = max(a - 1, 0), min(b, N - 1)  # steps s0..s1-1 touch the window
    steps = np.arange(s0, s1)
    sign = r.sign[s0:s1]
    const = r.const[s0:s1]
    hold = r.hold[s0:s1]
    ss, ii = np.nonzero((sign != 0) | hold)
    k_prev = steps[ss] - a  # local index of the earlier point (-1 = frozen)
    k_next = k_prev + 1  # local index of the later point (K = frozen)
    # Row t: sign * (const + x_next - x_prev) >= 0 with frozen parts folded into rhs.
    sg = np.where(hold[ss, ii], 1.0, sign[ss, ii])
    rhs = np.where(hold[ss, ii], 0.0, sign[ss, ii] * const[ss, ii])
    in_prev = k_prev >= 0
    in_next = k_next < K
    # the neighbours' rows, clamped to the path (plain ints: np.clip of a scalar costs ~20 us)
    frozen_prev = np.where(in_prev, 0.0, delta[min(max(a - 1, 0), N - 1), ii])
    frozen_next = np.where(in_next, 0.0, delta[min(max(b, 0), N - 1), ii])
    # -sg * (x_next - x_prev) <= sg*const  ->  move frozen terms: +sg*frozen_next - sg*frozen_prev
    rhs = rhs + sg * frozen_next - sg * frozen_prev
    is_hold = hold[ss, ii]
    # For a hold the row reads x_prev - x_next = frozen_next - frozen_prev  (rhs with const 0).

    def rows(sel: np.ndarray) -> sp.csr_matrix:
        """The rows sel (in order): +sg at x_prev (if in the window), then -sg at x_next (if
        in the window); built per kind rather than selected from one matrix (half the time)."""
        p_in, n_in = in_prev[sel], in_next[sel]
        kp, col, sgn = k_prev[sel], ii[sel], sg[sel]
        indptr = np.zeros(kp.size + 1, dtype=np.int64)
        np.cumsum(p_in.astype(np.int64) + n_in, out=indptr[1:])
        indices = np.empty(int(indptr[-1]), dtype=np.int64)
        vals = np.empty(indices.size)
        at_prev = indptr[:-1][p_in]
        at_next = (indptr[:-1] + p_in)[n_in]
        indices[at_prev] = kp[p_in] * n + col[p_in]
        vals[at_prev] = sgn[p_in]
        indices[at_next] = (kp[n_in] + 1) * n + col[n_in]
        vals[at_next] = -sgn[n_in]
        return csr(vals, indices, indptr, (kp.size, K * n))

    return rows(~is_hold), rhs[~is_hold], rows(is_hold), rhs[is_hold]


def solve_points(
    data: PathData,
    idx: np.ndarray,
    delta: np.ndarray,
    backend: str,
    window: tuple[int, int] | None,
) -> PointsResult:
    """Lexicographic relaxed solve of the points idx (a window [a, b) if `window` is given)."""
    K = idx.size
    n = delta.shape[1]
    v = K * n
    lb = data.lower[idx].reshape(-1)
    ub = data.upper[idx].reshape(-1)
    if window is not None:
        G, h, H, g = _direction_rows(data, window[0], window[1], delta)
    else:
        empty = csr(np.zeros(0), np.zeros(0, dtype=np.int32), np.zeros(1, dtype=np.int32),
                    (0, v))  # fmt: skip
        G, h, H, g = empty, np.zeros(0), empty, np.zeros(0)
    # the points' reduced rows gathered once for the window's stages (0.26 ms a face pass)
    E_idx = data.E[idx]
    Ept, tpt, row_point = _point_rows(data, idx, data.target[idx], E_idx)
    if K < PHASE1_FIRST:
        d = _solve_l1(data, idx, Ept, tpt, row_point, G, h, H, g, lb, ub, backend, E_idx)
        if d is not None:
            return PointsResult("exact", _clip(d, lb, ub).reshape(K, n))
    w = np.tile(data.w, K)  # the relaxed stages' weights
    R, rr = _residual_rows(data, idx)
    kept1: np.ndarray | None = None  # variables phase 1 solved for, when not all
    if window is None:
        d1 = solve_stage(Stage(K, n, None, R, rr, H, g, G, h, lb, ub), backend)
    else:
        d1, kept1 = _phase1_reduced(data, window, delta, R, rr, backend)
    if d1 is None:
        return PointsResult("infeasible", None)
    d1 = _clip(d1, lb, ub)
    reached = Ept @ d1
    # The phase-1 residual vector is unique (strictly convex in A d), so its minimizers are
    # {d : E_k d_k = E_k d1_k} within the other constraints. Points that reached their target
    # keep the exact target (removes the phase-1 solver error there).
    kept = np.abs(reached - tpt) <= data.tau
    point_ok = np.ones(K, dtype=bool)
    np.logical_and.at(point_ok, row_point, kept)
    rhs2 = np.where(point_ok[row_point], tpt, reached)
    d2 = _solve_l1(data, idx, Ept, rhs2, row_point, G, h, H, g, lb, ub, backend, E_idx)
    if d2 is not None and point_ok.all():
        # every target reached: phase 2 was the exact stage itself
        return PointsResult("exact", _clip(d2, lb, ub).reshape(K, n))
    if d2 is None:
        # Rounding in d1 can make the equalities marginally inconsistent with the direction
        # rules; a slab of half-width tau around the phase-1 values is always feasible.
        phase2 = Stage(
            K, n, w, None, None, H, g,
            vstack([G, Ept, -Ept]),
            np.concatenate([h, reached + data.tau, -reached + data.tau]), lb, ub,
        )  # fmt: skip
        d2 = solve_l1_split(phase2, backend)
    if d2 is None and kept1 is not None:
        # the reduced phase 1 left its eliminated variables at 0: complete them (any feasible
        # values do: the kept ones fix the residual)
        fix = sp.identity(v, format="csr")[np.flatnonzero(kept1)]
        fill = Stage(K, n, w, None, None, vstack([fix, H]),
                     np.concatenate([d1[kept1], g]), G, h, lb, ub)  # fmt: skip
        full = solve_l1_split(fill, backend)
        if full is None:
            return PointsResult("infeasible", None)
        d1 = _clip(full, lb, ub)
    p1 = d1.reshape(K, n)
    if d2 is None:
        return PointsResult("relaxed", p1, p1)
    return PointsResult("relaxed", _clip(d2, lb, ub).reshape(K, n), p1)


def _solve_l1(
    data: PathData,
    idx: np.ndarray,
    Ept: sp.csr_matrix,
    rhs: np.ndarray,
    row_point: np.ndarray,
    G: sp.csr_matrix,
    h: np.ndarray,
    H: sp.csr_matrix,
    g: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    backend: str,
    E_idx: np.ndarray | None = None,
) -> np.ndarray | None:
    """min weighted 1-norm s.t. Ept d = rhs (the points' reduced rows), G d <= h, H d = g and
    the bounds: d (K n,), None when infeasible. Large sets first fix their determined points
    (`_l1_determined`); whatever that cannot settle is left to the whole LP. E_idx:
    data.E[idx] where the caller has it."""
    K = idx.size
    n = data.w.size
    if K >= FIX_MIN:
        d = _l1_determined(data, idx, Ept, rhs, row_point, G, h, H, g, lb, ub, backend, E_idx)
        if d is not None:
            return d
    stage = Stage(K, n, np.tile(data.w, K), None, None, vstack([Ept, H]),
                  np.concatenate([rhs, g]), G, h, lb, ub)  # fmt: skip
    return solve_l1_split(stage, backend)


def _l1_determined(
    data: PathData,
    idx: np.ndarray,
    Ept: sp.csr_matrix,
    rhs: np.ndarray,
    row_point: np.ndarray,
    G: sp.csr_matrix,
    h: np.ndarray,
    H: sp.csr_matrix,
    g: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    backend: str,
    E_idx: np.ndarray | None = None,
) -> np.ndarray | None:
    """The L1 stage of `_solve_l1` with the determined variables taken out (E_idx:
    data.E[idx] where the caller has it).

    A point whose reduced rows E_k (rank r_k) reach exactly r_k axes (its nonzero columns: a
    face-milling point at B = 0 reaches EZ, EB through Z, B only) has those axes' corrections
    fixed by E_k d_k = rhs_k: solved per point (r_k x r_k), they leave the LP, which keeps the
    other variables (its other axes, the points that are not determined) with the direction
    rules, bounds and equalities that still involve them. The same optimum, a smaller LP; None
    when the fixed values break a rule or bound by more than DIR_TOL, or the LP fails (the
    caller then solves the whole LP, which decides).
    """
    K = idx.size
    m, n = data.E.shape[1], data.E.shape[2]
    r = data.rank[idx]
    cols = np.any(data.A[idx] != 0, axis=1)  # (K, n) the axes each point reaches
    det = (r == cols.sum(axis=1)) & (r > 0)
    if not det.any():
        return None
    first = np.searchsorted(row_point, row_point)  # rows of a point are consecutive
    rhs_pt = np.zeros((K, m))
    rhs_pt[row_point, np.arange(row_point.size) - first] = rhs
    x = np.zeros((K, n))
    for rank in np.unique(r[det]).tolist():
        sel = np.flatnonzero(det & (r == rank))
        order = np.argsort(~cols[sel], axis=1, kind="stable")[:, :rank]  # reached axes first
        E = (data.E[idx[sel]] if E_idx is None else E_idx[sel])[:, :rank, :]
        square = np.take_along_axis(E, order[:, None, :], axis=2)  # (D, rank, rank)
        x[sel[:, None], order] = np.linalg.solve(square, rhs_pt[sel, :rank, None])[..., 0]
    fixed = (cols & det[:, None]).reshape(-1)
    xv = x.reshape(-1)
    tol = DIR_TOL
    xf = xv[fixed]
    if np.any(xf < lb[fixed] - tol * (1.0 + np.abs(lb[fixed]))) or np.any(
        xf > ub[fixed] + tol * (1.0 + np.abs(ub[fixed]))
    ):
        return None
    free = ~fixed
    Gf, hf, h_left = _without(G, h, free, xv)
    Hf, gf, g_left = _without(H, g, free, xv)
    if np.any(h_left < -tol) or np.any(np.abs(g_left) > tol):
        return None  # the fixed values break a direction rule between them
    rows = ~det[row_point]
    Ef, ef, _ = _without(select(Ept, rows=rows), rhs[rows], free, xv)
    v = int(free.sum())
    if v == 0:
        return xv  # every variable fixed, and no rule or bound broken (checked above)
    stage = Stage(v, 1, np.tile(data.w, K)[free], None, None,
                  vstack([Ef, Hf]), np.concatenate([ef, gf]), Gf, hf,
                  lb[free], ub[free])  # fmt: skip
    z = solve_l1_split(stage, backend)
    if z is None and hf.size:
        # The fixed values come from the phase-1 solution, whose rules hold to the interior-point
        # solver's accuracy: a rule from a fixed variable to a free one pinned by its bounds can
        # miss by ~1e-10 (seen on a 100,000-hole cycle), within DIR_TOL, below which a step
        # counts as kept everywhere else. Only then are those rows given DIR_TOL; without it
        # the caller would fall back to the whole LP (500,000 variables: minutes of simplex).
        z = solve_l1_split(replace(stage, h=hf + tol), backend)
    if z is None:
        return None
    d = xv.copy()
    d[free] = z
    return d


def _without(
    M: sp.csr_matrix, rhs: np.ndarray, free: np.ndarray, x: np.ndarray
) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """Rows M d (relation) rhs with the fixed variables (~free, at their values in x) moved to
    the right-hand side: the rows that keep a free variable (over the free ones) with their rhs,
    and the rhs left on the rows that lost every variable (relation 0 (relation) rhs_left)."""
    indptr, indices, data = M.indptr, M.indices, M.data
    nrows = M.shape[0]
    row_of = np.repeat(np.arange(nrows), np.diff(indptr))
    keep = free[indices]
    # the fixed terms of each row, added in the row's order (M @ x with the free entries of x
    # at 0 adds the same terms in the same order, and zeros)
    out = ~keep
    r2 = rhs - np.bincount(row_of[out], weights=data[out] * x[indices[out]], minlength=nrows)
    counts = np.bincount(row_of[keep], minlength=nrows)
    has = counts > 0
    new_ptr = np.zeros(int(has.sum()) + 1, dtype=np.int64)
    np.cumsum(counts[has], out=new_ptr[1:])
    number = np.cumsum(free) - 1  # the free variables renumbered in order
    Mf = csr(data[keep], number[indices[keep]], new_ptr, (new_ptr.size - 1, int(free.sum())))
    return Mf, r2[has], r2[~has]


def _phase1_reduced(
    data: PathData,
    window: tuple[int, int],
    delta: np.ndarray,
    R: sp.csr_matrix,
    rr: np.ndarray,
    backend: str,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Phase 1 of window [a, b) on its costed variables only (`chains.reduce_chains`): the
    same residual, a smaller problem. Returns d (K n,) with the eliminated variables at 0 (None
    when infeasible) and the (K n,) mask of the variables solved for, None if all were (else a
    caller that needs d itself must complete it)."""
    a, b = window
    N, n = delta.shape
    K = b - a
    # bounds of d = delta[k + 1] - delta[k] on the steps that touch the window
    lo, hi = step_bounds(data.rules, slice(max(a - 1, 0), min(b, N - 1)))
    lb = data.lower[a:b].copy()
    ub = data.upper[a:b].copy()
    if a > 0:  # step a-1 from the frozen delta[a-1]
        lb[0] = np.maximum(lb[0], delta[a - 1] + lo[0])
        ub[0] = np.minimum(ub[0], delta[a - 1] + hi[0])
        lo, hi = lo[1:], hi[1:]
    if b < N:  # step b-1 to the frozen delta[b]
        lb[-1] = np.maximum(lb[-1], delta[b] - hi[-1])
        ub[-1] = np.minimum(ub[-1], delta[b] - lo[-1])
        lo, hi = lo[:-1], hi[:-1]
    costed = np.zeros(K * n, dtype=bool)
    costed[R.indices[R.data != 0]] = True
    red = reduce_chains(lo, hi, lb, ub, costed.reshape(K, n))
    keep = red.kept.reshape(-1)
    v = int(keep.sum())
    lb_r, ub_r = red.lb, red.ub
    cross = lb_r > ub_r
    if np.any(cross):
        # summed steps round: a crossing within the rules' tolerance is a pinned variable
        if np.any(lb_r[cross] - ub_r[cross] > DIR_TOL * (1.0 + np.abs(ub_r[cross]))):
            return None, None
        mid = 0.5 * (lb_r + ub_r)
        # pinned variables keep all their bounds
        open_lb, open_ub = np.where(cross, mid, lb_r), np.where(cross, mid, ub_r)
    else:
        open_lb, open_ub = solver_bounds(red)
    # the kept columns by `select` (scipy's fancy indexing: 0.22 ms a face pass; the same matrix)
    stage = Stage(v, 1, None, select(R, cols=keep), rr, red.H, red.g, red.G, red.h, open_lb,
                  open_ub)  # fmt: skip
    x = solve_stage(stage, backend)
    if x is None:
        return None, None
    d = np.zeros(K * n)
    d[keep] = x
    return d, None if keep.all() else keep


def _clip(d: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Interior-point solutions may sit ~1e-10 outside a bound; bounds are hard limits."""
    return np.minimum(np.maximum(d, lb), ub)
