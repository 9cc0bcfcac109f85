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

Every rule is encoded per (step, axis) as  sign * (const + d) >= 0  (sign in {-1, 0, +1}, sign 0 =
no inequality; const = s for moving steps and 0 for monotone idle steps) or as a hold d == 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IDLE_EPS = 1e-12
# A step counts as reversed only beyond this (mm or rad): the general solver is an interior
# point method whose constraint satisfaction is ~1e-10, and 1e-9 mm / rad is far below any
# machine resolution.
DIR_TOL = 1e-9


@dataclass(frozen=True)
class StepRules:
    """Per-step rules. sign, const: (N-1, n) float; hold: (N-1, n) bool."""

    sign: np.ndarray
    const: np.ndarray
    hold: np.ndarray


def step_rules(nominal: np.ndarray, policy: str, enabled: bool = True) -> StepRules:
    """Build the rules of every step from the nominal positions (N, n)."""
    steps = np.diff(nominal, axis=0)
    K, n = steps.shape
    if not enabled or K == 0:
        z = np.zeros((K, n))
        return StepRules(sign=z, const=z.copy(), hold=np.zeros((K, n), dtype=bool))
    moving = np.abs(steps) > IDLE_EPS
    sign = np.where(moving, np.sign(steps), 0.0)
    const = np.where(moving, steps, 0.0)
    hold = np.zeros((K, n), dtype=bool)
    idle = ~moving
    if policy == "hold":
        hold = idle
    elif policy == "monotone":
        idx = np.arange(K)[:, None]
        prev = np.maximum.accumulate(np.where(moving, idx, -1), axis=0)  # last moving step <= k
        nxt = np.where(moving, idx, K)[::-1]
        nxt = np.minimum.accumulate(nxt, axis=0)[::-1]  # first moving step >= k
        cols = np.broadcast_to(np.arange(n), (K, n))
        dir_prev = np.where(prev >= 0, np.sign(steps[np.clip(prev, 0, K - 1), cols]), 0.0)
        dir_next = np.where(nxt < K, np.sign(steps[np.clip(nxt, 0, K - 1), cols]), 0.0)
        inherit = np.where(dir_prev != 0, dir_prev, dir_next)
        sign = np.where(idle, inherit, sign)
        hold = idle & (inherit == 0)
    return StepRules(sign=sign, const=const, hold=hold)


def violations(rules: StepRules, delta: np.ndarray, tol: float = DIR_TOL) -> np.ndarray:
    """(N-1, n) bool: the step of that axis breaks its rule by more than tol."""
    d = np.diff(delta, axis=0)
    bad = rules.sign * (rules.const + d) < -tol
    return bad | (rules.hold & (np.abs(d) > tol))


def active(rules: StepRules, delta: np.ndarray, tol: float = DIR_TOL) -> np.ndarray:
    """(N-1, n) bool: the rule of that step is binding (inequality at zero, or a hold)."""
    d = np.diff(delta, axis=0)
    ineq = (rules.sign != 0) & (np.abs(rules.const + d) <= tol)
    return ineq | rules.hold
