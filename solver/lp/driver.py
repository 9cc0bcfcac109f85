"""`solve`: fast path for every point, general solver where bounds or direction rules bind.

1. `fastpath.fast_path` gives every point its exact unconstrained (lexicographic) optimum.
2. Points whose optimum leaves their bounds are re-solved as one block of independent points
   (`window.solve_points` without direction rules); their reached reduced residual becomes
   their target for the windows.
3. Direction rules are checked over the whole path (vectorized). Every violated step gets a
   window of +-W points; overlapping or touching windows are merged and each is solved as one
   coupled sparse problem against its frozen outside neighbours. Steps still violated (at window
   edges) and windows that are infeasible against their frozen neighbours (checked exactly by
   interval propagation, `direction.window_feasible`) are retried with W doubled, up to the
   whole path: that one is always feasible when 0 lies within the bounds, since delta = 0
   satisfies every direction rule. A window that is feasible but can only be solved relaxed
   (the direction rules force a residual) is accepted: its relaxed optimum is lexicographic
   within the window (against the frozen neighbours), not over the whole path; widening would
   rarely lower that residual and would make the repair a whole-path QP.
"""

from __future__ import annotations

import numpy as np

from solver.errors import OptionsError, SolverError
from solver.lp import direction
from solver.lp.backends import BACKENDS
from solver.lp.fastpath import fast_path
from solver.lp.problem import (
    STATUS_COMPENSATED,
    STATUS_CONSTRAINED,
    STATUS_SINGULAR,
    CompensationLP,
    LPSolution,
    validate,
)
from solver.lp.window import PathData, solve_points

AT_BOUND_REL = 1e-12
# Solutions of the general (interior-point) solver are within ~1e-10 of a binding bound; they are
# clipped onto the feasible side, and at_bound uses this looser tolerance for them.
AT_BOUND_GENERAL = 1e-9


def _merge(centres: np.ndarray, half: int, N: int) -> list[tuple[int, int]]:
    """Windows [k - half, k + 2 + half) around violated steps k, merged when they touch."""
    out: list[tuple[int, int]] = []
    for k in np.unique(centres):
        a, b = max(0, int(k) - half), min(N, int(k) + 2 + half)
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def solve(
    problem: CompensationLP,
    backend: str = "clarabel",
    *,
    rank_tol: float = 1e-9,
    window: int = 10,
) -> LPSolution:
    """Solve the compensation LP of a whole toolpath; see the package docstring.

    backend: one of BACKENDS, used for the general solver only. rank_tol: relative singular
    value threshold of the rank. window: initial half-width W of a repair window (points).
    Raises OptionsError on bad input, SolverError if a backend fails.
    """
    if backend not in BACKENDS:
        raise OptionsError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not (rank_tol > 0 and np.isfinite(rank_tol)):
        raise OptionsError("rank_tol must be a positive number")
    if int(window) < 1:
        raise OptionsError("window must be >= 1")
    p = validate(problem)
    N, m, _ = p.A.shape
    fast = fast_path(p.A, p.b, p.row_scale, p.weights, rank_tol)
    delta = fast.delta.copy()
    res_free = np.einsum("kij,kj->ki", p.A, delta) - p.b  # the unconstrained minimal residual
    general = np.zeros(N, dtype=bool)
    held = np.zeros(N, dtype=bool)
    scaled_tol = p.row_scale * p.row_tol
    tau = max(1e-3 * float(scaled_tol.min()), 1e-12)
    data = PathData(
        A=p.A, b=p.b, S=p.row_scale, w=p.weights, lower=p.lower, upper=p.upper,
        E=fast.E, target=fast.f.copy(), rank=fast.rank,
        rules=direction.step_rules(p.nominal, p.idle_policy, p.direction_constraints), tau=tau,
    )  # fmt: skip

    # Bounds: a tiny overshoot of a basic solution is rounding, anything more binds.
    slack_lo = AT_BOUND_REL * np.maximum(1.0, np.abs(p.lower))
    slack_up = AT_BOUND_REL * np.maximum(1.0, np.abs(p.upper))
    out = np.any((delta < p.lower - slack_lo) | (delta > p.upper + slack_up), axis=1)
    delta = np.clip(delta, p.lower, p.upper)
    idx = np.flatnonzero(out)
    if idx.size:
        r = solve_points(data, idx, delta, backend, None)
        if r.d is None:
            raise SolverError("bound-limited points: the relaxed problem is infeasible")
        delta[idx] = r.d
        general[idx] = True
        # What these points can reach within their own bounds is their target from now on.
        data.target[idx] = np.einsum("kij,kj->ki", fast.E[idx], r.d)

    if p.direction_constraints and N > 1:
        repaired = np.zeros(N, dtype=bool)
        _repair(data, delta, backend, int(window), general, repaired)
        # reversal_held: in a repaired window and next to a binding direction rule.
        act = direction.active(data.rules, delta).any(axis=1)
        touch = np.zeros(N, dtype=bool)
        touch[:-1] |= act
        touch[1:] |= act
        held = repaired & touch

    residual = np.einsum("kij,kj->ki", p.A, delta) - p.b
    ok = np.all(np.abs(residual) <= p.row_tol, axis=1)
    singular = (fast.rank < m) & np.all(
        np.abs(residual - res_free) <= np.maximum(p.row_tol, 1e-12), axis=1
    )
    status = np.where(
        ok, STATUS_COMPENSATED, np.where(singular, STATUS_SINGULAR, STATUS_CONSTRAINED)
    )
    rel = np.where(general[:, None], AT_BOUND_GENERAL, AT_BOUND_REL)
    width = p.upper - p.lower
    at_lo = np.abs(delta - p.lower) <= rel * np.maximum(1.0, np.abs(p.lower))
    at_up = np.abs(delta - p.upper) <= rel * np.maximum(1.0, np.abs(p.upper))
    at_bound = (at_lo | at_up) & (width > 0)
    return LPSolution(
        delta=delta,
        residual=residual,
        status=status.astype(np.int8),
        at_bound=at_bound,
        reversal_held=held,
        general=general,
    )


def _repair(
    data: PathData,
    delta: np.ndarray,
    backend: str,
    half: int,
    general: np.ndarray,
    repaired: np.ndarray,
) -> None:
    """Window repair of direction violations, in place on delta / general / repaired (N,)."""
    N = delta.shape[0]
    pending = np.flatnonzero(direction.violations(data.rules, delta).any(axis=1))
    while pending.size:
        whole = 2 * half + 2 >= N
        retry: list[int] = []
        for a, b in _merge(pending, half, N):
            if whole:
                a, b = 0, N
            if not (a == 0 and b == N) and not direction.window_feasible(
                data.rules, data.lower, data.upper, delta, a, b
            ):
                # The frozen neighbours leave no room: only a wider window can help.
                retry.extend(int(k) for k in pending[(pending >= a) & (pending < b)])
                continue
            r = solve_points(data, np.arange(a, b), delta, backend, (a, b))
            if r.d is None:
                if not (a == 0 and b == N):
                    retry.extend(int(k) for k in pending[(pending >= a) & (pending < b)])
                    continue
                raise OptionsError(
                    "bounds and direction constraints admit no correction on this path "
                    "(0 is outside the bounds somewhere)"
                )
            delta[a:b] = r.d
            general[a:b] = True
            repaired[a:b] = True
            if whole:
                break
        now = np.flatnonzero(direction.violations(data.rules, delta).any(axis=1))
        pending = np.union1d(now, np.array(retry, dtype=np.intp))
        if whole:
            if pending.size:
                raise SolverError("direction repair over the whole path left violations")
            break
        half *= 2
