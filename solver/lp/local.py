"""A later solve of a path that keeps most points, done on the part of the path it changes.

The compensation's second step keeps every point its first step settled and solves again only
the unsettled ones and the repair windows that hold them: a few hundred of 10^6 points. As a
whole-path `solve` it still pays passes over every point (the fast path's bookkeeping, the
violation scans, the statuses: ~0.45 s at 10^6 points). `solve_local` solves a sub-path
instead: the points to solve (NaN rows of keep) and the kept points next to a broken rule, each
with a margin on both sides, widened over the idle runs that a repair window does not cut,
stretch after stretch, joined by steps without rules.

On those points the sub-path's solve is the whole path's: the same per-point optima (the
factorization's entries are per point, `Factorization.subset`), the same repair windows and
growth, the same statuses. That holds as long as no repair window reaches a stretch's end, where
the whole path's window would go on and check a frozen neighbour outside; kept points outside
the stretches are then left as they are, as the whole-path solve leaves them. `solve_local`
checks that (no end point solved by the general solver, none moved) and returns None when it
fails or when the stretches would cover too much of the path; the caller then solves the
whole path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.errors import OptionsError
from solver.lp import direction
from solver.lp.driver import ROWS, solve
from solver.lp.fastpath import Factorization
from solver.lp.problem import CompensationLP, _all_finite
from solver.threads import thread_map

# Points kept on each side of a point to solve (or of a broken rule) before the idle runs are
# added: a repair window starts 4 points wide and doubles, so 64 leaves it four growths.
MARGIN = 64
# Beyond this share of the path, the sub-path saves too little: the whole path is solved.
MAX_SHARE = 0.25
# Steps scanned at a time for the end of an idle run.
SCAN = 4096


@dataclass
class LocalSolution:
    """What `solve` returns for the same call, in the parts a later step reads.

    delta: (N, n) the corrections, in keep's own buffer (its rows overwritten where the
    sub-path's solve gives other values). status, reversal_held, general: (N,) as `solve`'s.
    beyond: (N, m) bool, |A delta - b| > row_tol: `solve`'s residual compared with the row
    tolerances (the residual itself is not kept: memory). idx: (K,) the sub-path's points;
    before: (K, n) keep's rows there before the solve (NaN rows: the points solved).
    """

    delta: np.ndarray
    status: np.ndarray
    reversal_held: np.ndarray
    general: np.ndarray
    beyond: np.ndarray
    idx: np.ndarray
    before: np.ndarray


def solve_local(
    problem: CompensationLP,
    backend: str,
    *,
    keep: np.ndarray,
    keep_status: np.ndarray,
    factor: Factorization,
    rules: direction.StepRules,
    rank_tol: float = 1e-9,
    sigma_floor: float = 0.0,
    threads: int | None = None,
) -> LocalSolution | None:
    """`solve(problem, backend, keep=keep, keep_status=keep_status, factor=factor,
    rules=rules, ...)` on a sub-path: the same solution (`LocalSolution`), or None (see the
    module docstring).

    The problem must be one that a whole-path `solve` with this factor and these rules has
    validated before, with another b: only b is checked here (the sub-problem is validated by
    its own solve). keep (N, n) float64: the kept points' values, NaN rows to solve; it is
    overwritten with the solution when one is returned (else left as it was). keep_status
    (N,). factor takes back the optimal bases the sub-path's solve finds.
    """
    A, b = problem.A, np.asarray(problem.b, dtype=float)
    N, m, n = A.shape
    if b.shape != (N, m) or not _all_finite(b):
        raise OptionsError("b must be finite and of shape (N, m)")
    if not (isinstance(keep, np.ndarray) and keep.dtype == np.float64 and keep.shape == (N, n)
            and np.asarray(keep_status).shape == (N,)):  # fmt: skip
        raise OptionsError("keep (float64) and keep_status must be of the problem's N points")
    kept = np.all(np.isfinite(keep), axis=1)
    if N < 3 or kept.all():
        return None
    # Kept points whose rule to a kept neighbour is broken (rounding of the step before) are
    # repaired by the whole-path solve too: their stretch is solved here. (A step next to a
    # NaN row compares False: not broken.)
    with np.errstate(invalid="ignore"):
        broken = np.flatnonzero(direction.violations(rules, keep).any(axis=1))
    centres = np.union1d(np.flatnonzero(~kept), np.concatenate([broken, broken + 1]))
    spans = _stretches(centres, rules, N)
    if spans is None:
        return None
    idx = np.concatenate([np.arange(lo, hi + 1) for lo, hi in spans])
    ends = _end_positions(spans, N)
    hold = problem.hold_steps
    free = problem.free_steps
    joined = (np.diff(idx) == 1)[:, None]
    steps = idx[:-1]
    sub_rules = direction.restricted(rules, idx)
    part = factor.subset(idx)
    sub = CompensationLP(
        A[idx], b[idx], problem.row_scale, problem.row_tol, problem.weights,
        problem.lower[idx], problem.upper[idx], problem.nominal[idx],
        problem.direction_constraints, problem.idle_policy,
        None if hold is None else joined & hold[steps],
        ~joined | (np.zeros((steps.size, n), dtype=bool) if free is None else free[steps]),
    )  # fmt: skip
    keep_sub = keep[idx]
    sol = solve(sub, backend, rank_tol=rank_tol, sigma_floor=sigma_floor, keep=keep_sub,
                threads=threads, factor=part, rules=sub_rules,
                keep_status=np.asarray(keep_status)[idx])  # fmt: skip
    if sol.general[ends].any() or not np.array_equal(sol.delta[ends], keep_sub[ends]):
        return None  # a repair window reached a stretch's end: the whole path decides
    factor.absorb(part, idx)
    keep[idx] = sol.delta  # the solution in keep's buffer (memory: no second (N, n) array)
    beyond = np.empty((N, m), dtype=bool)
    row_tol = np.asarray(problem.row_tol, dtype=float)

    def form(s: int) -> None:  # the whole-path solve's residual, batch by batch, compared
        sl = slice(s, s + ROWS)
        r = np.empty((len(keep[sl]), m))
        np.einsum("kij,kj->ki", A[sl], keep[sl], out=r)
        r -= b[sl]
        np.greater(np.abs(r), row_tol, out=beyond[sl])

    thread_map(form, range(0, N, ROWS))
    status = np.array(keep_status, dtype=np.int8)
    status[idx] = sol.status
    general = np.zeros(N, dtype=bool)
    general[idx] = sol.general
    held = np.zeros(N, dtype=bool)
    held[idx] = sol.reversal_held
    return LocalSolution(delta=keep, status=status, reversal_held=held, general=general,
                         beyond=beyond, idx=idx, before=keep_sub)  # fmt: skip


def _stretches(centres: np.ndarray, rules: direction.StepRules, N: int
               ) -> list[tuple[int, int]] | None:  # fmt: skip
    """Merged point ranges [lo, hi] (inclusive) around the centres: MARGIN points on each
    side, widened over any idle run at an end and one point beyond it (the frozen neighbour a
    window there would check); None when they cover more than MAX_SHARE of the path."""
    if not centres.size:
        return None
    spans = sorted(
        (_widen_left(max(0, int(c[0]) - MARGIN), rules),
         _widen_right(min(N - 1, int(c[-1]) + MARGIN), rules, N))
        for c in _groups(centres)
    )  # fmt: skip
    out: list[tuple[int, int]] = []
    for lo, hi in spans:
        if out and lo <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    if sum(hi - lo + 1 for lo, hi in out) > MAX_SHARE * N:
        return None
    return out


def _groups(centres: np.ndarray) -> list[np.ndarray]:
    """The sorted centres split where they are more than 2 MARGIN apart."""
    cuts = np.flatnonzero(np.diff(centres) > 2 * MARGIN) + 1
    return np.split(centres, cuts)


def _widen_left(lo: int, rules: direction.StepRules) -> int:
    """lo moved left while the step before it is idle, then one point more."""
    while lo > 0:
        s0 = max(0, lo - SCAN)
        st = direction.idle_steps(rules, slice(s0, lo))  # steps s0 .. lo-1
        if st[-1]:
            calm = np.flatnonzero(~st)
            if not calm.size:
                lo = s0
                continue
            lo = s0 + int(calm[-1]) + 1  # the run's first step (its left point)
        return max(0, lo - 1)
    return 0


def _widen_right(hi: int, rules: direction.StepRules, N: int) -> int:
    """hi moved right while the step after it is idle, then one point more."""
    while hi < N - 1:
        s1 = min(N - 1, hi + SCAN)
        st = direction.idle_steps(rules, slice(hi, s1))  # steps hi .. s1-1
        if st[0]:
            calm = np.flatnonzero(~st)
            if not calm.size:
                hi = s1
                continue
            hi = hi + int(calm[0])  # the run's last step ends at this point
        return min(N - 1, hi + 1)
    return N - 1


def _end_positions(spans: list[tuple[int, int]], N: int) -> np.ndarray:
    """Positions in the sub-path of the stretches' end points that are not the path's ends."""
    pos, off = [], 0
    for lo, hi in spans:
        if lo > 0:
            pos.append(off)
        if hi < N - 1:
            pos.append(off + hi - lo)
        off += hi - lo + 1
    return np.array(pos, dtype=np.intp)
