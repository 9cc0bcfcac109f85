"""Direction constraints: a compensated step never reverses the programmed motion of an axis.

For axis i and step k -> k+1 let s = nominal[k+1, i] - nominal[k, i] (the nominal step) and
d = delta[k+1, i] - delta[k, i] (the change of correction). Then:

* s > eps:  s + d >= 0;   s < -eps:  s + d <= 0   (the compensated step keeps the sign of the
  nominal step or is zero). eps = 1e-12 (internal units, mm or rad).
* |s| <= eps, the axis is idle on that step; by idle_policy:
  - "free": no constraint;
  - "hold": d == 0;
  - "monotone" (default): d * dir >= 0, where dir is the sign of the nearest preceding
    non-idle step of that axis, else of the nearest following one. An idle stretch may thus
    creep on in the direction the axis was already moving (or is about to move), which creates
    no new reversal: the backlash side of the drive stays loaded the same way. An axis that
    never moves has no direction to continue and gets "hold".

Two kinds of steps override the policy (the caller marks them, `step_rules`): hold steps
(d == 0 whatever the policy and also with the rules off: a canned cycle's rotary axes) and free
steps (no rule at all: a canned cycle's drill axis between two holes, which is not idle there
although both points sit at the same depth: it retracts after one hole and plunges into the
next, so a change of correction between them reverses nothing).

Every rule is encoded per (step, axis) as  sign * (const + d) >= 0  (sign in {-1, 0, +1}, sign 0 =
no inequality; const = s for moving steps and 0 for monotone idle steps) or as a hold d == 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.threads import thread_map

IDLE_EPS = 1e-12
# A step counts as reversed only beyond this (mm or rad): the general solver is an interior
# point method whose constraint satisfaction is ~1e-10, and 1e-9 mm / rad is far below any
# machine resolution.
DIR_TOL = 1e-9


@dataclass(frozen=True)
class StepRules:
    """Per-step rules. sign: (N-1, n) int8 in {-1, 0, 1}; const: (N-1, n) float (mm or rad);
    hold: (N-1, n) bool."""

    sign: np.ndarray
    const: np.ndarray
    hold: np.ndarray


def step_rules(
    nominal: np.ndarray,
    policy: str,
    enabled: bool = True,
    hold_steps: np.ndarray | None = None,
    free_steps: np.ndarray | None = None,
) -> StepRules:
    """Build the rules of every step from the nominal positions (N, n).

    hold_steps: (N-1, n) bool, steps whose correction must not change whatever the policy and
    even with the direction rules off (a canned cycle's holes keep the rotary correction of the
    point before the cycle: its lines cannot carry rotary words).
    free_steps: (N-1, n) bool, steps without a rule whatever the policy (a canned cycle's drill
    axis from one hole to the next: it retracts and plunges in between). A hold step stays held.
    """
    rules = _policy_rules(nominal, policy, enabled)
    if free_steps is not None and np.any(free_steps):
        free = np.asarray(free_steps, dtype=bool)
        rules = StepRules(
            sign=np.where(free, 0, rules.sign).astype(np.int8),
            const=np.where(free, 0.0, rules.const),
            hold=rules.hold & ~free,
        )
    if hold_steps is None or not np.any(hold_steps):
        return rules
    extra = np.asarray(hold_steps, dtype=bool)
    return StepRules(
        sign=np.where(extra, 0, rules.sign).astype(np.int8),
        const=np.where(extra, 0.0, rules.const),
        hold=rules.hold | extra,
    )


def _policy_rules(nominal: np.ndarray, policy: str, enabled: bool) -> StepRules:
    steps = np.diff(nominal, axis=0)
    K, n = steps.shape
    if not enabled or K == 0:
        z = np.zeros((K, n))
        return StepRules(sign=np.zeros((K, n), dtype=np.int8), const=z,
                         hold=np.zeros((K, n), dtype=bool))  # fmt: skip
    # built without (K, n) float temporaries: 38 MB each at 10^6 points
    up, down = steps > IDLE_EPS, steps < -IDLE_EPS
    moving = up | down
    sign = up.astype(np.int8) - down.astype(np.int8)
    del up, down
    const = steps
    const[~moving] = 0.0
    hold = np.zeros((K, n), dtype=bool)
    idle = ~moving
    if policy == "hold":
        hold = idle
    elif policy == "monotone":
        # per axis on contiguous columns: accumulations down a (K, n) array's columns run at
        # a fraction of the speed once the arrays outgrow the caches (10^6 points: 1.1 s)
        idx = np.arange(K)
        inherit = np.empty((K, n), dtype=np.int8)

        def axis_inherit(i: int) -> None:  # axes side by side on the pool
            mv = np.ascontiguousarray(moving[:, i])
            sg = np.ascontiguousarray(sign[:, i])
            prev = np.maximum.accumulate(np.where(mv, idx, -1))  # last moving step <= k
            nxt = np.minimum.accumulate(np.where(mv, idx, K)[::-1])[::-1]  # first >= k
            dir_prev = np.where(prev >= 0, sg[np.maximum(prev, 0)], 0)
            dir_next = np.where(nxt < K, sg[np.minimum(nxt, K - 1)], 0)
            inherit[:, i] = np.where(dir_prev != 0, dir_prev, dir_next)

        thread_map(axis_inherit, range(n))
        sign = np.where(idle, inherit, sign).astype(np.int8)
        hold = idle & (inherit == 0)
    return StepRules(sign=sign, const=const, hold=hold)


def idle_steps(rules: StepRules, steps: slice) -> np.ndarray:
    """(steps,) bool: the steps an idle rule (a hold, or a monotone idle step: const 0) makes
    part of an idle run, which a repair window does not cut."""
    idle = rules.hold[steps] | ((rules.sign[steps] != 0) & (rules.const[steps] == 0))
    out: np.ndarray = np.any(idle, axis=1)
    return out


def restricted(rules: StepRules, idx: np.ndarray) -> StepRules:
    """The rules of the sub-path through the points idx (sorted, unique): the step from
    idx[j] to idx[j + 1] keeps its rules where the two are neighbours on the path, and has
    none (sign 0, no hold) where the sub-path jumps over points."""
    steps = idx[:-1]
    joined = (np.diff(idx) == 1)[:, None]
    return StepRules(
        sign=np.where(joined, rules.sign[steps], 0).astype(np.int8),
        const=np.where(joined, rules.const[steps], 0.0),
        hold=joined & rules.hold[steps],
    )


# Steps per batch of the path-wide checks: their (steps, n) temporaries stay small.
ROWS = 65536


def violations(rules: StepRules, delta: np.ndarray, tol: float = DIR_TOL) -> np.ndarray:
    """(N-1, n) bool: the step of that axis breaks its rule by more than tol."""
    K = delta.shape[0] - 1
    out = np.zeros((max(K, 0), delta.shape[1]), dtype=bool)

    def one(s: int) -> None:
        e = min(s + ROWS, K)
        d = delta[s + 1 : e + 1] - delta[s:e]
        bad = rules.sign[s:e] * (rules.const[s:e] + d) < -tol
        out[s:e] = bad | (rules.hold[s:e] & (np.abs(d) > tol))

    thread_map(one, range(0, K, ROWS))
    return out


def active(rules: StepRules, delta: np.ndarray, tol: float = DIR_TOL) -> np.ndarray:
    """(N-1, n) bool: the rule of that step is binding (inequality at zero, or a hold)."""
    K = delta.shape[0] - 1
    out = np.zeros((max(K, 0), delta.shape[1]), dtype=bool)

    def one(s: int) -> None:
        e = min(s + ROWS, K)
        d = delta[s + 1 : e + 1] - delta[s:e]
        ineq = (rules.sign[s:e] != 0) & (np.abs(rules.const[s:e] + d) <= tol)
        out[s:e] = ineq | rules.hold[s:e]

    thread_map(one, range(0, K, ROWS))
    return out


def window_feasible(
    rules: StepRules, lower: np.ndarray, upper: np.ndarray, delta: np.ndarray, a: int, b: int
) -> bool:
    """Whether bounds and direction rules of window [a, b) admit any correction at all.

    The rules only couple the same axis at consecutive points (difference constraints), so each
    axis is a chain: the interval of reachable delta[k, i] is propagated from the frozen
    neighbour a - 1 through the window,

        lo[k] = max(lower[k], lo[k-1] + dmin[k-1]),   hi[k] = min(upper[k], hi[k-1] + dmax[k-1]),

    and must be non-empty (to DIR_TOL) at every point of the window and contain the frozen
    neighbour b (to DIR_TOL). Exact; used so that backends are never asked to certify
    infeasibility of a whole window. lower, upper, delta: (N, n), mm or rad.

    The recurrences are affine in the (max, +) and (min, +) semirings, so they are evaluated as
    one prefix scan (`_maxplus_scan`) in log2(K) vectorized passes instead of a Python loop over
    the K points (measured 7.2 ms -> 0.18 ms on 700-point windows of a 10^5-line run).
    """
    N, n = delta.shape
    tol = DIR_TOL
    # points whose interval is needed: the window, plus the frozen neighbour b if there is one
    end = min(b + 1, N)
    if end <= a:
        return True
    first = max(a - 1, 0)
    dmin, dmax = step_bounds(rules, slice(first, end - 1))
    M = end - a
    # lo and hi chains side by side as (M, 2n), hi negated: one min-plus scan is a max-plus
    # scan of the negated values, and one scan over both halves the numpy call overhead
    bound = np.concatenate([lower[a:end], -upper[a:end]], axis=1)
    step = np.concatenate([dmin, -dmax], axis=1)
    if a == 0:
        # no step leads into point 0: its interval starts from the bounds alone
        step = np.concatenate([np.zeros((1, 2 * n)), step], axis=0)
        start = np.full(2 * n, -np.inf)
    else:
        start = np.concatenate([delta[a - 1], -delta[a - 1]])
    if b < N:
        bound[M - 1] = -np.inf  # the frozen neighbour b is tested, not clamped, below
    iv = _maxplus_scan(bound, step, start)
    lo, hi = iv[:, :n], -iv[:, n:]
    K = b - a
    if np.any(lo[:K] > hi[:K] + tol):
        return False
    if b < N:
        return bool(np.all((delta[b] >= lo[K] - tol) & (delta[b] <= hi[K] + tol)))
    return True


def step_bounds(rules: StepRules, ks: slice) -> tuple[np.ndarray, np.ndarray]:
    """(dmin, dmax), each (len(ks), n): bounds of d = delta[k + 1] - delta[k] on steps ks.

    sign * (const + d) >= 0 gives d >= -const (sign > 0) or d <= -const (sign < 0); a hold
    gives d == 0. dmin is finite or -inf, dmax finite or +inf (never the other infinity), so
    the sums of the scan cannot form inf - inf.
    """
    sign, const, hold = rules.sign[ks], rules.const[ks], rules.hold[ks]
    dmin = np.where(hold, 0.0, np.where(sign > 0, -const, -np.inf))
    dmax = np.where(hold, 0.0, np.where(sign < 0, -const, np.inf))
    return dmin, dmax


def _maxplus_scan(bound: np.ndarray, step: np.ndarray, start: np.ndarray) -> np.ndarray:
    """x[k] = max(bound[k], x[k-1] + step[k]) for k = 0..M-1 with x[-1] = start, column-wise.

    bound, step: (M, m); start: (m,); returns x (M, m). bound and start are finite or -inf,
    step finite or -inf, so no inf - inf arises.

    Each point is the map x -> max(a, x + c); composing "first (a1, c1), then (a2, c2)" gives
    (max(a2, a1 + c2), c1 + c2), an associative operation, so all prefixes follow from a
    Hillis-Steele doubling scan: after the pass with shift s, (A[k], C[k]) is the composition
    of the maps k - 2s + 1 .. k. Each pass reads the previous pass's arrays in full before
    writing (the right-hand sides are temporaries), as the scan requires.
    """
    A = bound.copy()
    C = step.copy()
    M = A.shape[0]
    s = 1
    while s < M:
        A[s:] = np.maximum(A[s:], A[:-s] + C[s:])
        C[s:] = C[:-s] + C[s:]
        s *= 2
    return np.maximum(A, start + C)
