"""`solve`: fast path for every point, general solver where bounds or direction rules bind.

1. `fastpath.fast_path` gives every point its exact unconstrained (lexicographic) optimum.
2. Points whose optimum leaves their bounds are re-solved in blocks of independent points
   (`window.solve_points` without direction rules, BLOCK points per sparse problem); what they
   reach (reduced rows E_k d_k) becomes their target for the windows.
3. Direction rules are checked over the whole path (vectorized). Every violated step gets a
   window of +-W points; a window edge never cuts an idle run of a held or monotone axis (it is
   moved to the run's end), overlapping or touching windows are merged, and each window is
   solved as one coupled sparse problem against its frozen outside neighbours.
4. A window result is accepted only if no direction rule to a frozen neighbour is active
   (slack <= EDGE_TOL). Then the window's KKT conditions and those of the outside points (at their
   own optimum, or in other accepted windows with slack edges) together are those of the whole
   path, so the result is the global coupled (lexicographic) optimum. Windows with an active
   edge, windows infeasible against their neighbours (checked exactly by interval propagation,
   `direction.window_feasible`) and steps still violated are retried with W doubled, up to the
   whole path: that one is always feasible when 0 lies within the bounds, since delta = 0
   satisfies every direction rule.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from solver.errors import OptionsError, SolverError
from solver.lp import direction, remote
from solver.lp.backends import BACKENDS
from solver.lp.fastpath import Factorization, factorize, free_residual, solve_factored
from solver.lp.problem import (
    STATUS_COMPENSATED,
    STATUS_CONSTRAINED,
    STATUS_SINGULAR,
    CompensationLP,
    LPSolution,
    validate,
)
from solver.lp.window import PathData, PointsResult, solve_points
from solver.memory import release_free_memory
from solver.threads import default_threads, thread_map

AT_BOUND_REL = 1e-12
# Solutions of the general (interior-point) solver are within ~1e-10 of a binding bound; they are
# clipped onto the feasible side, and at_bound uses this looser tolerance for them.
AT_BOUND_GENERAL = 1e-9
# A direction rule to a frozen neighbour with less slack than this (relative to 1 + |step|,
# internal units) counts as active: interior-point solutions leave ~1e-10 on binding rows.
EDGE_TOL = 1e-8
# Bound-limited points per block of the general solver (independent points, so any split works).
BLOCK = 1000
# Initial half-width of a repair window (points). Any width gives the path's optimum (a window
# whose edge binds is retried wider); smaller windows are cheaper where they need no retry. On
# the bench's programs 4 needs none (3 neither; 2 and 1 retry a face pass), and against 10 it
# leaves out the margins of the five-axis points beside the face passes: the 10^5-line
# program's first repair round 0.85-0.96 -> 0.78-0.90 s, its second 1,568 -> 779 points
# (alternating runs); the first solve's objective the same to 7e-12 relative.
WINDOW = 4


def _windows(
    centres: np.ndarray, half: int, N: int, run_start: np.ndarray, run_end: np.ndarray
) -> list[tuple[int, int]]:
    """Windows [k - half, k + 2 + half) around violated steps k, edges moved out of idle runs,
    merged when they overlap or touch (a shared step would couple them).

    run_start / run_end: (N-1,) first / last step of the idle run containing each step (the step
    itself where it is not idle).
    """
    c = np.unique(centres)
    a = np.maximum(0, c - half)
    b = np.minimum(N, c + 2 + half)
    # Left edge step a-1 inside an idle run: start at the run's first step (its left point).
    lft = a > 0
    a[lft] = np.minimum(a[lft], run_start[a[lft] - 1])
    rgt = b < N
    b[rgt] = np.maximum(b[rgt], np.minimum(N, run_end[b[rgt] - 1] + 2))
    order = np.argsort(a, kind="stable")
    out: list[tuple[int, int]] = []
    for lo, hi in zip(a[order].tolist(), b[order].tolist(), strict=True):
        if out and lo <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def _idle_runs(rules: direction.StepRules) -> tuple[np.ndarray, np.ndarray]:
    """First and last step of the idle run through each step (see `_windows`)."""
    K = rules.sign.shape[0]
    sticky = np.empty(K, dtype=bool)

    def one(s: int) -> None:
        sl = slice(s, s + ROWS)
        sticky[sl] = direction.idle_steps(rules, sl)

    thread_map(one, range(0, K, ROWS))
    idx = np.arange(K)
    start = np.maximum.accumulate(np.where(sticky, -1, idx))  # last non-idle step <= k
    start = np.where(sticky, start + 1, idx)
    end = np.minimum.accumulate(np.where(sticky, K, idx)[::-1])[::-1]  # first non-idle >= k
    end = np.where(sticky, end - 1, idx)
    return start, end


def _edges_bind(
    rules: direction.StepRules,
    delta: np.ndarray,
    a: int,
    b: int,
    results: tuple[np.ndarray | None, ...],
) -> bool:
    """Whether a direction rule between window [a, b) and a frozen neighbour is active.

    results: the window's corrections (K, n), and for a relaxed result also its phase-1
    minimizer: a lexicographic result is the global one only if neither phase is shaped by the
    neighbours. A hold across the edge always counts as active.
    """
    N = delta.shape[0]
    for d in results:
        if d is None:
            continue
        edges = []
        if a > 0:
            edges.append((a - 1, delta[a - 1], d[0]))
        if b < N:
            edges.append((b - 1, d[-1], delta[b]))
        for k, before, after in edges:
            if rules.hold[k].any():
                return True
            sg, c = rules.sign[k], rules.const[k]
            slack = sg * (c + after - before)
            if np.any((sg != 0) & (slack <= EDGE_TOL * (1.0 + np.abs(c)))):
                return True
    return False


def solve(
    problem: CompensationLP,
    backend: str = "highs",
    *,
    rank_tol: float = 1e-9,
    sigma_floor: float = 0.0,
    window: int = WINDOW,
    keep: np.ndarray | None = None,
    threads: int | None = None,
    factor: Factorization | None = None,
    rules: direction.StepRules | None = None,
    keep_status: np.ndarray | None = None,
) -> LPSolution:
    """Solve the compensation LP of a whole toolpath; see the package docstring.

    backend: one of BACKENDS, used for the general solver only. rank_tol: relative singular
    value threshold of the rank; sigma_floor: absolute one (scaled metric), below which a
    direction is singular (uncompensable) however well it is computed. window: initial
    half-width W of a repair window (points). keep: (N, n) start values, NaN rows to solve:
    finite rows are taken as they are (no per-point solve, no bound block) and only moved if
    the direction repair has to; they must lie within the bounds (the outer iteration passes
    the points its previous step already settled). keep_status: (N,) statuses, with keep: the
    status returned for a kept point the repair leaves as it is (the one its settling step
    found); the per-point optimum, which only that status needs, is then not computed for them
    (without it, every kept point of less than certified full rank is solved again). threads:
    windows solved side by side (default `default_threads()`); the result does not depend on it.
    factor: the fast path's `factorize` of this problem's A, row_scale and weights with these
    rank_tol and sigma_floor, to reuse over solves that change only b (checked for shape and
    settings, not recomputed).
    rules: the problem's `direction.step_rules` (of its nominal, idle_policy,
    direction_constraints, hold_steps and free_steps), to reuse over solves of the same path.
    Raises OptionsError on bad input, SolverError if a backend fails.
    """
    if backend not in BACKENDS:
        raise OptionsError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not (rank_tol > 0 and np.isfinite(rank_tol)):
        raise OptionsError("rank_tol must be a positive number")
    if not (sigma_floor >= 0 and np.isfinite(sigma_floor)):
        raise OptionsError("sigma_floor must be a finite number >= 0")
    if int(window) < 1:
        raise OptionsError("window must be >= 1")
    threads = default_threads() if threads is None else int(threads)
    if threads < 1:
        raise OptionsError("threads must be >= 1")
    p = validate(problem)
    N, _, n = p.A.shape
    if factor is None:
        factor = factorize(p.A, p.row_scale, p.weights, rank_tol, sigma_floor)
    elif not (
        factor.A.shape == p.A.shape
        and np.array_equal(factor.S, p.row_scale)
        and np.array_equal(factor.w, p.weights)
        and factor.rank_tol == rank_tol
        and factor.sigma_floor == sigma_floor
    ):
        raise OptionsError("factor was computed for another A, row_scale, weights or tolerance")
    if rules is None:
        rules = direction.step_rules(p.nominal, p.idle_policy, p.direction_constraints,
                                     p.hold_steps, p.free_steps)  # fmt: skip
    elif rules.sign.shape != (max(N - 1, 0), n):
        raise OptionsError(f"rules must be of {N} points and {n} axes")
    kept = np.zeros(N, dtype=bool)
    if keep_status is not None:
        if keep is None:
            raise OptionsError("keep_status needs keep")
        keep_status = np.asarray(keep_status)
        if keep_status.shape != (N,) or not np.isin(
            keep_status, (STATUS_COMPENSATED, STATUS_SINGULAR, STATUS_CONSTRAINED)
        ).all():
            raise OptionsError(f"keep_status must be ({N},) statuses")
    if keep is not None:
        keep = np.asarray(keep, dtype=float)
        if keep.shape != (N, n):
            raise OptionsError(f"keep must have shape {(N, n)}, got {keep.shape}")
        kept = np.all(np.isfinite(keep), axis=1)
        # NaN rows compare False: no gathered copies of the kept rows
        with np.errstate(invalid="ignore"):
            outside = np.any((keep < p.lower) | (keep > p.upper), axis=1)
        if np.any(outside & kept):
            raise OptionsError("keep values must lie within the bounds")
    # A kept point needs no per-point optimum (its reduced right-hand side is still computed),
    # except for the residual it would leave, which tells singular from constrained: certified
    # points meet their rows exactly, the others are solved.
    certified = np.ones(N, dtype=bool)
    certified[factor.special] = False
    # kept points whose status is given need no per-point optimum unless the repair moves them
    given = kept if keep_status is not None else np.zeros(N, dtype=bool)
    fast = solve_factored(factor, p.b, ~(kept & (certified | given)), lazy_rhs=True)
    delta = fast.delta
    # the unconstrained minimal residual of the uncertified points (certified ones have a
    # closed form, `free_residual`), for telling singular from constrained at the end
    sp = factor.special
    res_free_sp = np.full((sp.size, p.b.shape[1]), np.nan)
    sp_solved = ~given[sp]
    res_free_sp[sp_solved] = _residual_at(p.A, p.b, delta, sp[sp_solved])
    if keep is not None:
        delta[kept] = keep[kept]
    release_free_memory(N)  # the fast path's temporaries
    general = np.zeros(N, dtype=bool)
    held = np.zeros(N, dtype=bool)
    scaled_tol = p.row_scale * p.row_tol
    tau = max(1e-3 * float(scaled_tol.min()), 1e-12)
    data = PathData(
        A=p.A, b=p.b, S=p.row_scale, w=p.weights, lower=p.lower, upper=p.upper,
        E=fast.E, target=fast.f, rank=fast.rank,
        rules=rules, tau=tau,
    )  # fmt: skip

    # Bounds: a tiny overshoot of a basic solution is rounding, anything more binds.
    out = _beyond_bounds(delta, p.lower, p.upper) & ~kept
    np.clip(delta, p.lower, p.upper, out=delta)
    # Independent points: solved in blocks (one sparse problem each) to keep them small.
    for chunk in np.array_split(np.flatnonzero(out), -(-int(out.sum()) // BLOCK) or 1):
        if not chunk.size:
            continue
        r = solve_points(data, chunk, delta, backend, None)
        if r.d is None:
            raise OptionsError("bounds exclude every correction at some point")
        delta[chunk] = r.d
        general[chunk] = True
        # What these points can reach within their own bounds is their target from now on.
        data.target[chunk] = np.einsum("kij,kj->ki", fast.E[chunk], r.d)

    coupled = p.direction_constraints or (p.hold_steps is not None and bool(p.hold_steps.any()))
    if coupled and N > 1:
        repaired = np.zeros(N, dtype=bool)
        _repair(data, delta, backend, int(window), general, repaired, threads)
        release_free_memory(N)  # what the windows' problems and solvers left in the heap
        # reversal_held: in a repaired window and next to a binding direction rule.
        act = direction.active(data.rules, delta).any(axis=1)
        touch = np.zeros(N, dtype=bool)
        touch[:-1] |= act
        touch[1:] |= act
        held = repaired & touch

    unmoved = np.zeros(N, dtype=bool)
    if keep_status is not None:
        assert keep is not None
        unmoved = kept & np.all(delta == keep, axis=1)
        redo = sp[given[sp] & ~unmoved[sp]]  # moved by the repair: their optimum after all
        if redo.size:
            want = np.zeros(N, dtype=bool)
            want[redo] = True
            again = solve_factored(factor, p.b, want, lazy_rhs=True).delta
            res_free_sp[np.searchsorted(sp, redo)] = _residual_at(p.A, p.b, again, redo)
            del again

    residual = np.empty(p.b.shape)
    ok = np.empty(N, dtype=bool)

    def form(s: int) -> None:
        sl = slice(s, s + ROWS)
        np.einsum("kij,kj->ki", p.A[sl], delta[sl], out=residual[sl])
        residual[sl] -= p.b[sl]
        ok[sl] = np.all(np.abs(residual[sl]) <= p.row_tol, axis=1)

    thread_map(form, range(0, N, ROWS))
    singular = _singular(factor, p.b, residual, res_free_sp, np.maximum(p.row_tol, 1e-12))
    del res_free_sp
    status = np.where(
        ok, STATUS_COMPENSATED, np.where(singular, STATUS_SINGULAR, STATUS_CONSTRAINED)
    )
    if keep_status is not None:
        status[unmoved] = keep_status[unmoved]
    at_bound = _at_bound(delta, p.lower, p.upper, general)
    return LPSolution(
        delta=delta,
        residual=residual,
        status=status.astype(np.int8),
        at_bound=at_bound,
        reversal_held=held,
        general=general,
    )


# Rows per batch of the bound checks: their temporaries stay small on long paths.
ROWS = 65536


def _residual_at(A: np.ndarray, b: np.ndarray, delta: np.ndarray, at: np.ndarray) -> np.ndarray:
    """(len(at), m) A_k delta_k - b_k at the points at; in batches (no gathered copy of A)."""
    out = np.empty((at.size, b.shape[1]))

    def one(s: int) -> None:
        k = at[s : s + ROWS]
        np.einsum("kij,kj->ki", A[k], delta[k], out=out[s : s + ROWS])
        out[s : s + ROWS] -= b[k]

    thread_map(one, range(0, at.size, ROWS))
    return out


def _beyond_bounds(delta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(N,) points with a correction outside its bounds by more than rounding
    (AT_BOUND_REL relative to max(1, |bound|)); delta, lower, upper (N, n)."""
    out = np.zeros(delta.shape[0], dtype=bool)

    def one(s: int) -> None:
        d, lo, up = delta[s : s + ROWS], lower[s : s + ROWS], upper[s : s + ROWS]
        slack_lo = AT_BOUND_REL * np.maximum(1.0, np.abs(lo))
        slack_up = AT_BOUND_REL * np.maximum(1.0, np.abs(up))
        out[s : s + ROWS] = np.any((d < lo - slack_lo) | (d > up + slack_up), axis=1)

    thread_map(one, range(0, delta.shape[0], ROWS))
    return out


def _singular(
    factor: Factorization,
    b: np.ndarray,
    residual: np.ndarray,
    res_free_sp: np.ndarray,
    tol: np.ndarray,
) -> np.ndarray:
    """(N,) rank-deficient points whose residual (N, m) is the one they leave on their own
    (within tol (m,)): what is left is their singular directions, not a constraint.
    res_free_sp: (Ns, m) that residual of the uncertified points factor.special."""
    N, m = residual.shape
    out = np.zeros(N, dtype=bool)
    certified = np.ones(N, dtype=bool)
    certified[factor.special] = False
    cand = np.flatnonzero(certified & (factor.rank < m))

    def one(s: int) -> None:
        c = cand[s : s + ROWS]
        gap = np.abs(residual[c] - free_residual(factor, b, c))
        out[c] = np.all(gap <= tol, axis=1)

    sp = factor.special

    def special(s: int) -> None:  # the uncertified points, in batches (no gathered copies)
        k = sp[s : s + ROWS]
        gap = np.abs(residual[k] - res_free_sp[s : s + ROWS])
        out[k] = (factor.rank[k] < m) & np.all(gap <= tol, axis=1)

    thread_map(one, range(0, cand.size, ROWS))
    thread_map(special, range(0, sp.size, ROWS))
    return out


def _at_bound(
    delta: np.ndarray, lower: np.ndarray, upper: np.ndarray, general: np.ndarray
) -> np.ndarray:
    """(N, n) corrections at a bound of nonzero width: within AT_BOUND_REL (basic solutions)
    or AT_BOUND_GENERAL (general-solver points, general (N,)) relative to max(1, |bound|)."""
    at = np.zeros(delta.shape, dtype=bool)

    def one(s: int) -> None:
        d, lo, up = delta[s : s + ROWS], lower[s : s + ROWS], upper[s : s + ROWS]
        rel = np.where(general[s : s + ROWS, None], AT_BOUND_GENERAL, AT_BOUND_REL)
        at_lo = np.abs(d - lo) <= rel * np.maximum(1.0, np.abs(lo))
        at_up = np.abs(d - up) <= rel * np.maximum(1.0, np.abs(up))
        at[s : s + ROWS] = (at_lo | at_up) & (up - lo > 0)

    thread_map(one, range(0, delta.shape[0], ROWS))
    return at


def _solve_window(
    data: PathData, delta: np.ndarray, backend: str, a: int, b: int
) -> PointsResult | None:
    """The window [a, b) against its frozen neighbours; None when they leave no room (checked
    exactly, so that backends are never asked to certify infeasibility of a whole window)."""
    N = delta.shape[0]
    if not (a == 0 and b == N) and not direction.window_feasible(
        data.rules, data.lower, data.upper, delta, a, b
    ):
        return None
    return solve_points(data, np.arange(a, b), delta, backend, (a, b))


def _map_windows(
    fn: Callable[[tuple[int, int]], PointsResult | None],
    windows: list[tuple[int, int]],
    threads: int,
) -> list[PointsResult | None]:
    """fn over the windows, in order; on up to `threads` threads when there are several."""
    return thread_map(fn, windows, threads)


def _repair(
    data: PathData,
    delta: np.ndarray,
    backend: str,
    half: int,
    general: np.ndarray,
    repaired: np.ndarray,
    threads: int = 1,
) -> None:
    """Window repair of direction violations, in place on delta / general / repaired (N,)."""
    N = delta.shape[0]
    run_start, run_end = _idle_runs(data.rules)
    pending = np.flatnonzero(direction.violations(data.rules, delta).any(axis=1))
    while pending.size:
        whole = 2 * half + 2 >= N
        retry: list[int] = []
        windows = [(0, N)] if whole else _windows(pending, half, N, run_start, run_end)
        # The windows of a round neither overlap nor touch, so each reads only frozen values
        # that no other window of the round writes: they are solved side by side (on threads,
        # and in the worker processes of `remote` when they are running) and applied in
        # order, with the same result as one by one.
        results = remote.map_windows(windows, threads, data, delta, backend, _map_windows)
        for (a, b), r in zip(windows, results, strict=True):
            full = a == 0 and b == N
            in_window = pending[(pending >= a - 1) & (pending < b)]
            if r is None:
                # The frozen neighbours leave no room: only a wider window can help.
                retry.extend(in_window.tolist())
                continue
            if r.d is None:
                if not full:
                    retry.extend(in_window.tolist())
                    continue
                raise OptionsError(
                    "bounds and direction constraints admit no correction on this path "
                    "(0 is outside the bounds somewhere)"
                )
            if not full and _edges_bind(data.rules, delta, a, b, (r.d, r.phase1)):
                # A frozen neighbour shapes the result: not the global optimum yet.
                retry.extend(in_window.tolist())
                continue
            delta[a:b] = r.d
            general[a:b] = True
            repaired[a:b] = True
        now = np.flatnonzero(direction.violations(data.rules, delta).any(axis=1))
        pending = np.union1d(now, np.array(retry, dtype=np.intp))
        if whole:
            if pending.size:
                raise SolverError("direction repair over the whole path left violations")
            break
        half *= 2
