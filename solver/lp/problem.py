"""Input and output records of the compensation LP layer, and input validation.

Shapes: N points of a toolpath, n axes (1 <= n <= 6), m relevant rows (1 <= m <= 6).
Units are the internal ones of the project: linear quantities in mm, angular ones in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.errors import OptionsError
from solver.threads import thread_map

# elements per batch of the finiteness check (a few MB: no array-sized temporary)
_FINITE_BATCH = 1 << 20

IDLE_POLICIES = ("monotone", "hold", "free")


@dataclass(frozen=True)
class CompensationLP:
    """The linearized, filtered compensation problem of a whole toolpath.

    A: (N, m, n) filtered linearized equations F H J (rows mm or rad, columns per mm or per rad).
    b: (N, m) right-hand side; we want A[k] @ delta[k] == b[k].
    row_scale: (m,) > 0; residuals are compared as row_scale * (A delta - b) (angular rows scaled
        by a characteristic length so that rows are comparable).
    row_tol: (m,) >= 0 absolute, unscaled tolerance per row below which a residual counts as zero.
    weights: (n,) > 0 objective weights of sum_k sum_i weights[i] * |delta[k, i]|.
    lower, upper: (N, n) bounds on delta (travel limits and maximum correction combined).
    nominal: (N, n) nominal axis positions in program order, for the direction constraints.
    direction_constraints: couple consecutive points so that no axis reverses (see
        `solver.lp.direction`).
    idle_policy: "monotone" | "hold" | "free", what an idle axis may do (see `solver.lp.direction`).
    hold_steps: (N-1, n) bool or None, steps whose correction must stay the same (d == 0), also
        with direction_constraints off.
    free_steps: (N-1, n) bool or None, steps without a direction rule whatever idle_policy (a
        canned cycle's drill axis between two holes); a hold step stays held.
    """

    A: np.ndarray
    b: np.ndarray
    row_scale: np.ndarray
    row_tol: np.ndarray
    weights: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    nominal: np.ndarray
    direction_constraints: bool = True
    idle_policy: str = "monotone"
    hold_steps: np.ndarray | None = None
    free_steps: np.ndarray | None = None


@dataclass
class LPSolution:
    """Result of `solver.lp.solve`.

    delta: (N, n) corrections (internal units).
    residual: (N, m) A delta - b, unscaled.
    status: (N,) int8; 0 compensated (|residual| <= row_tol in every row), 1 uncompensable
        because A is rank-deficient at the point (kinematic singularity), 2 uncompensable because
        bounds or direction constraints prevent it.
    at_bound: (N, n) delta at its lower or upper bound, where the bound interval is not 0-width.
    reversal_held: (N,) point lies in a repaired window (one whose per-point optima had violated
        a direction rule) and a direction rule of a step next to it (k-1 -> k or k -> k+1) is
        active in the result (an inequality at zero, or a hold): the point's correction is held
        back by the no-reversal rule.
    general: (N,) point was solved by the general (sparse, backend) solver, not the fast path.
    """

    delta: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    at_bound: np.ndarray
    reversal_held: np.ndarray
    general: np.ndarray


STATUS_COMPENSATED = 0
STATUS_SINGULAR = 1
STATUS_CONSTRAINED = 2


def _as_float(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise OptionsError(f"{name} must be a numeric array") from exc
    if arr.shape != shape:
        raise OptionsError(f"{name} must have shape {shape}, got {arr.shape}")
    if not _all_finite(arr):
        raise OptionsError(f"{name} must be finite")
    return arr


def _all_finite(arr: np.ndarray) -> bool:
    """np.all(np.isfinite(arr)), in batches side by side on the thread pool (the (N, m, n)
    Jacobian of a 10^6-point path is 30 million entries, checked at every solve)."""
    flat = arr.reshape(-1)
    if flat.size <= _FINITE_BATCH:
        return bool(np.all(np.isfinite(flat)))
    starts = range(0, flat.size, _FINITE_BATCH)
    return all(thread_map(lambda s: bool(np.isfinite(flat[s:s + _FINITE_BATCH]).all()), starts))


def validate(problem: CompensationLP) -> CompensationLP:
    """Check shapes, signs and finiteness; return a copy holding float64 arrays.

    Raises OptionsError on any bad input. Bounds must satisfy lower <= upper; they may be
    infinite (a missing limit) but not NaN.
    """
    A = np.asarray(problem.A, dtype=float)
    if A.ndim != 3:
        raise OptionsError(f"A must have shape (N, m, n), got {A.shape}")
    N, m, n = A.shape
    if N < 1:
        raise OptionsError("the toolpath must have at least one point")
    if not 1 <= m <= 6 or not 1 <= n <= 6:
        raise OptionsError(f"need 1 <= m <= 6 rows and 1 <= n <= 6 axes, got m={m}, n={n}")
    A = _as_float("A", A, (N, m, n))
    b = _as_float("b", problem.b, (N, m))
    row_scale = _as_float("row_scale", problem.row_scale, (m,))
    row_tol = _as_float("row_tol", problem.row_tol, (m,))
    weights = _as_float("weights", problem.weights, (n,))
    nominal = _as_float("nominal", problem.nominal, (N, n))
    if np.any(row_scale <= 0):
        raise OptionsError("row_scale must be > 0")
    if np.any(row_tol < 0):
        raise OptionsError("row_tol must be >= 0")
    if np.any(weights <= 0):
        raise OptionsError("weights must be > 0")
    bounds = []
    for name, value in (("lower", problem.lower), ("upper", problem.upper)):
        arr = np.asarray(value, dtype=float)
        if arr.shape != (N, n):
            raise OptionsError(f"{name} must have shape {(N, n)}, got {arr.shape}")
        if np.any(np.isnan(arr)):
            raise OptionsError(f"{name} must not be NaN")
        bounds.append(arr)
    lower, upper = bounds
    if np.any(lower > upper):
        raise OptionsError("lower must be <= upper")
    if np.any(lower == np.inf) or np.any(upper == -np.inf):
        raise OptionsError("bounds exclude every correction")
    if problem.idle_policy not in IDLE_POLICIES:
        raise OptionsError(
            f"idle_policy must be one of {IDLE_POLICIES}, got {problem.idle_policy!r}"
        )
    steps: dict[str, np.ndarray | None] = {}
    for name in ("hold_steps", "free_steps"):
        given = getattr(problem, name)
        if given is None:
            steps[name] = None
            continue
        arr = np.asarray(given)
        if arr.shape != (N - 1, n) or arr.dtype != bool:
            raise OptionsError(f"{name} must be a bool array of shape {(N - 1, n)}")
        steps[name] = arr
    return CompensationLP(
        A=A,
        b=b,
        row_scale=row_scale,
        row_tol=row_tol,
        weights=weights,
        lower=lower,
        upper=upper,
        nominal=nominal,
        direction_constraints=bool(problem.direction_constraints),
        idle_policy=problem.idle_policy,
        hold_steps=steps["hold_steps"],
        free_steps=steps["free_steps"],
    )
