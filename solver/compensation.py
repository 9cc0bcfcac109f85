"""Strategies on arrays of points: the optimized (relevance-filtered, min weighted 1-norm,
constrained) and the regular (least squares on all six components) compensation.

Everything here works on all N points of a toolpath at once; commands are in mm / degrees at the
boundary and mm / rad inside. The nonlinear model is honoured by iterating linearized steps:
each step solves for the TOTAL correction with the equations A (delta) = b linearized at the
current commands, so the 1-norm being minimized is that of the whole correction, not of a step.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from solver import lp
from solver.errors import OptionsError
from solver.kinematics import Kinematics
from solver.lp import remote
from solver.machine import Machine
from solver.memory import release_free_memory
from solver.relevance import Process, feature_frames, to_feature_frame
from solver.threads import thread_map
from solver.transforms import Array

CHUNK = 65536  # points per kinematics batch: bounds the (N, 4, 4) temporaries
MAX_ITERATIONS = 8
# per-point (fast path) chord steps before the constrained ones: one contracts the nonlinear
# remainder by ~1e-4, which leaves the first constrained solve within the tolerances almost
# everywhere (5 of 9,981 points on the 10^4-line bench need the second one)
PRE_ITERATIONS = 1
RANK_RCOND = 1e-10
# Later steps solved on the sub-path they change (`lp.solve_local`), where it applies; the
# whole path otherwise (the tests compare the two)
LOCAL_STEPS = True

CAUSE_NONE, CAUSE_SINGULAR, CAUSE_CONSTRAINED, CAUSE_UNKNOWN = 0, 1, 2, 3
CAUSE_NAMES = {
    CAUSE_SINGULAR: "singular",
    CAUSE_CONSTRAINED: "constrained",
    CAUSE_UNKNOWN: "unknown_position",
}


@dataclass(frozen=True)
class Settings:
    """Numerical settings of a compensation (internal units unless stated).

    weights (n,): objective weights per mm / per rad; max_correction (n,): bounds of |delta|;
    tolerances: relevant residual below which a component counts as cancelled.
    """

    weights: Array
    max_correction: Array
    characteristic_length: float = 100.0
    tol_linear: float = 1e-6
    tol_angular: float = 1e-9
    ratio_threshold: float = 20.0
    direction_constraints: bool = True
    idle_axes: str = "monotone"
    backend: str = "highs"


def make_settings(
    machine: Machine,
    *,
    weights: Mapping[str, float] | None = None,
    max_correction: Mapping[str, float] | None = None,
    characteristic_length: float = 100.0,
    tol_linear: float = 1e-6,
    tol_angular: float = 1e-9,
    ratio_threshold: float = 20.0,
    direction_constraints: bool = True,
    idle_axes: str = "monotone",
    backend: str = "highs",
) -> Settings:
    """Resolve per-axis options (keyed by axis letter; max_correction in mm / degrees)."""
    axes = machine.axis_list()
    names = machine.axis_names

    def positive(label: str, v: float) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v <= 0:
            raise OptionsError(f"{label} must be a positive finite number, got {v!r}")
        return float(v)

    def per_axis(label: str, given: Mapping[str, float] | None) -> dict[str, float]:
        out: dict[str, float] = {}
        for key, v in (given or {}).items():
            letter = str(key).upper()
            if letter not in names:
                raise OptionsError(f"{label}: axis {key!r} is not an axis of this machine {names}")
            out[letter] = positive(f"{label}.{letter}", v)
        return out

    L = positive("characteristic_length", characteristic_length)
    w_given = per_axis("weights", weights)
    m_given = per_axis("max_correction", max_correction)
    w = np.array([w_given.get(a.letter, L if a.rotary else 1.0) for a in axes])
    mc = np.array(
        [
            m_given[a.letter] * a.to_internal
            if a.letter in m_given
            else (0.005 if a.rotary else 1.0)
            for a in axes
        ]
    )
    if idle_axes not in lp.problem.IDLE_POLICIES:
        raise OptionsError(
            f"idle_axes must be one of {lp.problem.IDLE_POLICIES}, got {idle_axes!r}"
        )
    if backend not in lp.BACKENDS:
        raise OptionsError(f"backend must be one of {lp.BACKENDS}, got {backend!r}")
    return Settings(
        w, mc, L, positive("tol_linear", tol_linear), positive("tol_angular", tol_angular),
        positive("ratio_threshold", ratio_threshold), bool(direction_constraints), idle_axes,
        backend,
    )  # fmt: skip


@dataclass
class Outcome:
    """Arrays of a compensation of N points (n axes).

    commands, correction: (N, n) mm / deg. error, residual: (N, 6) DCL twists (mm, rad) before and
    after. error_f, residual_f: (N, 6) the same in each point's feature frame. relevant: (N, 6)
    bool, the components the strategy cancels. cause: (N,) CAUSE_*; flags: name -> (N,) bool.
    """

    strategy: str
    commands: Array
    correction: Array
    error: Array
    residual: Array
    error_f: Array
    residual_f: Array
    relevant: Array
    ratio_linear: Array
    ratio_angular: Array
    cause: Array
    flags: dict[str, Array]
    iterations: int


def _chunked_twist(k: Kinematics, q_desired: Array, q_command: Array,
                   *plus: Array) -> tuple[Array, Array]:
    """Residual twists (N, 6) and outside-calibration marks (N,) of the commands q_command
    (N, n) + each array of `plus` ((N, n) or (1, n)), summed per batch (no (N, n) sum)."""
    if len(q_desired) == 0:
        return np.zeros((0, 6)), np.zeros(0, dtype=bool)
    n_pts = len(q_desired)
    twist = np.empty((n_pts, 6))
    outside = np.empty(n_pts, dtype=bool)

    def one(s: int) -> None:  # each batch writes its own rows: no list of parts to join
        q = q_command[s : s + CHUNK]
        for p in plus:
            q = q + (p if len(p) == 1 else p[s : s + CHUNK])
        twist[s : s + CHUNK], outside[s : s + CHUNK] = k.residual_twist(
            q_desired[s : s + CHUNK], q
        )

    thread_map(one, range(0, n_pts, CHUNK))
    return twist, outside


def _rhs(A: Array, delta: Array, residual_f: Array, relevant: Array) -> Array:
    """(A delta - residual_f) on the relevant rows, (N, 6), formed in place (no temporaries
    of that size: 48 MB each at 10^6 points)."""
    b: Array = np.empty(residual_f.shape)

    def one(s: int) -> None:
        sl = slice(s, s + CHUNK)
        np.einsum("nij,nj->ni", A[sl], delta[sl], out=b[sl])
        b[sl] -= residual_f[sl]
        b[sl] *= relevant[sl]

    thread_map(one, range(0, len(b), CHUNK))
    return b


def _chunked_jacobian(k: Kinematics, q: Array) -> Array:
    J = np.empty((len(q), 6, len(k.axes)))

    def one(s: int) -> None:  # each batch writes its own rows: no parts and joined copy
        k.jacobian(q[s : s + CHUNK], out=J[s : s + CHUNK])

    thread_map(one, range(0, len(q), CHUNK))
    return J


@dataclass(frozen=True)
class FeatureFrames:
    """Feature-frame rotations of the points: R (M, 3, 3) at the points idx (M,) whose process
    has its own frame (a cone axis, the feed direction); the identity (the tool frame)
    everywhere else, which is not stored."""

    idx: Array
    R: Array

    def apply(self, x: Array, in_place: bool = False) -> Array:
        """H x for twists (N, 6) or Jacobians (N, 6, n): both halves rotated (a new array, or
        x itself with in_place)."""
        if in_place:
            out = x
        else:
            # copied in batches on the pool: one thread's copy of a 10^6-point Jacobian or
            # twist held the other core idle
            out = np.empty(x.shape)

            def copy(s: int) -> None:
                out[s : s + CHUNK] = x[s : s + CHUNK]

            thread_map(copy, range(0, len(x), CHUNK))

        def one(s: int) -> None:
            # each batch gathers and writes back its own rows (disjoint between batches);
            # batches keep the (M, 6, n) gather cache-sized: 3x faster than one pass
            at = self.idx[s : s + CHUNK]
            out[at] = to_feature_frame(self.R[s : s + CHUNK], x[at])

        thread_map(one, range(0, self.idx.size, CHUNK))
        return out


def _frames(
    k: Kinematics, q: Array, processes: Sequence[Process], index: Array
) -> FeatureFrames:
    """Feature frames of each point's process (nominal poses only where a frame needs them)."""
    special = [i for i, p in enumerate(processes) if p.cone_axis is not None or p.feed_frame]
    idx = np.flatnonzero(np.isin(index, special)) if special else np.zeros(0, dtype=np.intp)
    R = np.zeros((idx.size, 3, 3))
    if not idx.size:
        return FeatureFrames(idx, R)
    rotations = np.empty((idx.size, 3, 3))
    tips = np.empty((idx.size, 3))
    which = index[idx]

    def poses(s: int) -> None:  # each batch writes its own rows
        p = k.nominal_poses(q[idx[s : s + CHUNK]])
        rotations[s : s + CHUNK], tips[s : s + CHUNK] = p.rotation_matrices(), p.translations()

    thread_map(poses, range(0, idx.size, CHUNK))
    for i in special:
        sel = np.flatnonzero(which == i)
        if not sel.size:
            continue
        if processes[i].feed_frame:
            # the feed direction is a difference along the process's points: one pass
            R[sel] = feature_frames(processes[i], rotations[sel], tips[sel])
            continue

        def frames(s: int, i: int = i, sel: Array = sel) -> None:  # point by point: batches
            at = sel[s : s + CHUNK]
            R[at] = feature_frames(processes[i], rotations[at], tips[at])

        thread_map(frames, range(0, sel.size, CHUNK))
    return FeatureFrames(idx, R)


def _row_weights(settings: Settings) -> tuple[Array, Array]:
    L = settings.characteristic_length
    scale = np.array([1.0, 1.0, 1.0, L, L, L])
    tol = np.array([settings.tol_linear] * 3 + [settings.tol_angular] * 3)
    return scale, tol


def _bounds(machine: Machine, q0: Array, settings: Settings) -> tuple[Array, Array, Array, Array]:
    """Bounds (N, n) on delta, and (N, n) masks of where the travel (not max_correction) is the
    lower / upper bound."""
    lo_c, hi_c = machine.limits()
    factor = machine.to_internal()
    mc = settings.max_correction
    lower, upper = np.empty(q0.shape), np.empty(q0.shape)
    travel_lo, travel_hi = np.empty(q0.shape, dtype=bool), np.empty(q0.shape, dtype=bool)

    def one(s: int) -> None:
        sl = slice(s, s + CHUNK)
        lo_t, hi_t = lo_c * factor - q0[sl], hi_c * factor - q0[sl]
        # a nominal point beyond the travel is the program's fault: never move it further out
        lower[sl] = np.minimum(np.maximum(-mc, lo_t), 0.0)
        upper[sl] = np.maximum(np.minimum(mc, hi_t), 0.0)
        travel_lo[sl], travel_hi[sl] = lo_t > -mc, hi_t < mc

    thread_map(one, range(0, len(q0), CHUNK))
    return lower, upper, travel_lo, travel_hi


def compensate_points(
    machine: Machine,
    commands: Array,
    processes: Sequence[Process],
    index: Array,
    strategy: str = "optimized",
    settings: Settings | None = None,
    known: Array | None = None,
    progress: Callable[[float], None] | None = None,
    fixed: Array | None = None,
    hold_steps: Array | None = None,
    free_steps: Array | None = None,
    on_correction: Callable[[Array], None] | None = None,
) -> Outcome:
    """Compensate N points: commands (N, n) mm / deg; point k uses processes[index[k]].

    `known` (N, n) bool: where the program has given the axis a position; a point with an axis
    not yet commanded is not compensated (its position is a guess) and flagged uncompensable.
    `fixed` (N, n) mm / deg, NaN where free: corrections imposed on the solution (e.g. the
    rotary axes at canned-cycle holes, whose lines cannot carry rotary words).
    `hold_steps` (N-1, n) bool: optimized only, steps over which the correction must not change
    (the LP's hold rules; e.g. the rotary axes over a canned cycle's holes).
    `free_steps` (N-1, n) bool: optimized only, steps without a direction rule whatever the idle
    policy (a canned cycle's drill axis between two holes: it retracts and plunges in between).
    `progress(fraction)` is called after each step (a service uses it to stop at a deadline).
    `on_correction(correction)` is called with the final corrections (N, n) mm / deg (the
    outcome's, not to be changed) as soon as they are known, before the outcome's other
    fields are computed (the API writes the program meanwhile).
    """
    if strategy not in ("optimized", "regular"):
        raise OptionsError(f"strategy must be 'optimized' or 'regular', got {strategy!r}")
    settings = settings or make_settings(machine)
    k = Kinematics(machine)
    commands = np.asarray(commands, dtype=float)
    q0 = k.to_internal(commands)
    n_pts = q0.shape[0]
    if strategy == "optimized":
        remote.start_for(n_pts)
    index = np.asarray(index, dtype=np.int64)
    R = _frames(k, q0, processes, index)
    scale, tol = _row_weights(settings)
    if strategy == "optimized":
        # compared before the gather: (N, 6) of bool, not of float and then bool
        relevant = (np.stack([processes[i].mask() for i in range(len(processes))]) > 0)[index]
    else:
        relevant = np.ones((n_pts, 6), dtype=bool)
        R = FeatureFrames(np.zeros(0, dtype=np.intp), np.zeros((0, 3, 3)))
    error, outside_cal = _chunked_twist(k, q0, q0)
    # Held for the outcome (48 MB at 10^6 points): computing it again there took 0.4 s of CPU
    # beside the program's write, on the run's last stretch. Filtered into a copy.
    error_f = R.apply(error)
    lower, upper, travel_lo, travel_hi = _bounds(machine, q0, settings)

    # points already within tolerance keep exactly zero correction: no rounding noise is written
    quiet = _cancelled(error_f, tol, relevant)
    unknown = np.zeros(n_pts, dtype=bool) if known is None else ~np.all(known, axis=1)
    quiet |= unknown
    lower[unknown] = 0.0
    upper[unknown] = 0.0
    # Imposed corrections V are taken out of the unknowns: delta = delta_free + V, the LP sees
    # zero columns and zero-width bounds there, and nominal + V so its direction rules act on
    # the commands that will be written.
    if fixed is None:
        is_fixed = np.zeros(q0.shape, dtype=bool)
        imposed = np.zeros((1, q0.shape[1]))  # broadcast: no (N, n) array of zeros
    else:
        imposed = np.asarray(fixed, dtype=float)
        is_fixed = np.isfinite(imposed)
        imposed = np.where(is_fixed, imposed, 0.0) * machine.to_internal()
        imposed[unknown] = 0.0
    lower[is_fixed] = 0.0
    upper[is_fixed] = 0.0
    # the free part; the correction is delta + imposed. np.zeros, not zeros_like: its pages are
    # mapped as they are first written, not all filled with zeros here (0.11 s at 10^6 points)
    delta = np.zeros(q0.shape)
    residual, residual_f = error, error_f
    del error_f  # the outcome forms it again from error (memory)
    if np.any(imposed):
        residual, _ = _chunked_twist(k, q0, q0 + imposed)
        residual_f = R.apply(residual)
    status = np.zeros(n_pts, dtype=np.int8)
    reversal_held = np.zeros(n_pts, dtype=bool)
    done = general = np.zeros(n_pts, dtype=bool)
    iterations = 0
    # The Jacobian stays that of the nominal commands: it makes the iteration a chord (quasi-
    # Newton) method, contracting by about |delta| ~ 1e-4 per step, and it keeps a pole a pole:
    # at B = 0 a Jacobian re-evaluated at B + dB would trade a tiny EAV for a huge C motion.
    A = R.apply(_chunked_jacobian(k, q0), in_place=True)
    # a zero column keeps an imposed axis out of every basis of the fast path
    _keep_entries(A, relevant, ~is_fixed if is_fixed.any() else None)
    A[unknown] = 0.0
    if strategy == "optimized" and settings.direction_constraints and settings.idle_axes != "free":
        # An axis the program never moves (a clamped rotary axis in 3+2 work) gets no motion
        # at all: any correction would be new motion, and holding one constant offset would
        # couple the whole program into one problem.
        still = np.all(q0 == q0[:1], axis=0) if n_pts else np.zeros(q0.shape[1], dtype=bool)
        A[:, :, still] = 0.0
        lower[:, still] = 0.0
        upper[:, still] = 0.0
        if still.any() and n_pts > 1:
            # with every correction 0 their direction rules hold by the bounds; as rules (a hold
            # over the whole program: no motion to continue) they would keep every repair
            # window from ending before the program does
            free_steps = np.zeros((n_pts - 1, q0.shape[1]), dtype=bool) if free_steps is None \
                else np.array(free_steps, dtype=bool)
            free_steps[:, still] = True
            if hold_steps is not None:  # a canned cycle's hold is implied as well
                hold_steps = np.array(hold_steps, dtype=bool)
                hold_steps[:, still] = False
    # rows that no point's process keeps are zero everywhere: the LP leaves them out
    rows = np.flatnonzero(np.any(relevant, axis=0)) if n_pts else np.arange(6)
    every = rows.size == 6  # no copies of the (N, 6, n) arrays then
    factor = None
    A_lp = A
    if strategy == "optimized" and n_pts:
        # A stays the nominal Jacobian over the iterations: the fast path's rank decisions and
        # reduced rows are computed once and reused by every step
        A_lp = A if every else A[:, rows]  # one copy of the LP rows for every step
        factor = lp.fastpath.factorize(
            A_lp, scale[rows], settings.weights,
            sigma_floor=1.0 / settings.ratio_threshold,
        )  # fmt: skip
        # Settle the linearization point first with the cheap per-point optimum (no bound
        # blocks, no direction repair): the first constrained solve then accounts for the
        # nonlinear remainder at every point the constraints leave alone, and the next one
        # only has to solve again the few windows around points still unsettled.
        for _ in range(PRE_ITERATIONS):
            b = _rhs(A, delta, residual_f, relevant)
            b[quiet] = 0.0
            # only delta is read: the reduced right-hand sides are not computed (lazy)
            free = lp.fastpath.solve_factored(
                factor, b if every else b[:, rows], lazy_rhs=True
            ).delta
            delta = np.minimum(np.maximum(free, lower, out=free), upper, out=free)
            del free
            residual, _ = _chunked_twist(k, q0, q0, *_added(delta, imposed, is_fixed))
            residual_f = R.apply(residual, in_place=True)  # the unfiltered one is not read
    b = np.zeros((0, 6))
    problem: lp.CompensationLP | None = None
    nominal = q0 + imposed if is_fixed.any() else q0  # what the direction rules act on
    rules = None
    if strategy == "optimized" and n_pts:
        # the direction rules of the path: the same for every step
        rules = lp.direction.step_rules(nominal, settings.idle_axes,
                                        settings.direction_constraints, hold_steps,
                                        free_steps)  # fmt: skip
    # a program without motion has nothing to solve (and the LP layer wants a toolpath)
    for iterations in range(1, MAX_ITERATIONS + 1 if n_pts else 1):
        b = _rhs(A, delta, residual_f, relevant)
        b[quiet] = 0.0
        local: lp.LocalSolution | None = None  # a step solved on a sub-path
        if strategy == "optimized":
            problem = lp.CompensationLP(
                A_lp, b if every else b[:, rows], scale[rows], tol[rows],
                settings.weights, lower, upper, nominal,
                settings.direction_constraints, settings.idle_axes, hold_steps, free_steps,
            )  # fmt: skip
            b = np.zeros((0, 6))  # the problem holds what it needs of it (memory)
            # After the first step only what is not settled is solved again: the points the
            # previous step settled keep their correction, except in the general solver's
            # windows that hold an unsettled point (solved again whole, as before).
            keep = None
            clipped = None  # with a sub-path's step: the points the clip below moves
            if iterations > 1:
                kept_rows = _kept(done, general)
                if LOCAL_STEPS:
                    clipped = np.any((delta < lower) | (delta > upper), axis=1)
                # in delta's buffer: the step's old correction is not needed again (memory)
                keep = np.clip(delta, lower, upper, out=delta)
                keep[~kept_rows] = np.nan
                if clipped is not None:
                    assert factor is not None and rules is not None  # set with the first step
                    # the filtered residual is formed again from the patched one (memory)
                    del residual_f
                    local = lp.solve_local(
                        problem, settings.backend, keep=keep, keep_status=status,
                        factor=factor, rules=rules, sigma_floor=1.0 / settings.ratio_threshold,
                    )  # fmt: skip
            if local is None:
                # Recomputed after the step (memory: not held while it solves). Keeping them
                # through a whole-path step, to compute again only the points it moves, saved
                # one twist pass (~0.15 s at 10^6 points) but raised the peak by 60 MB (the
                # HTTP server's to 1.52 GB). A sub-path's step holds the residual alone (its
                # own arrays are far smaller than a whole-path solve's).
                del residual
                if clipped is None:
                    del residual_f
                # compensability: a direction that needs over ratio_threshold times its
                # (scaled) size in weighted correction is flagged singular and left, never forced
                release_free_memory(n_pts)  # the step before's temporaries, ahead of the solve
                sol = lp.solve(
                    problem, backend=settings.backend, sigma_floor=1.0 / settings.ratio_threshold,
                    keep=keep, factor=factor, rules=rules,
                    keep_status=None if keep is None else status,
                )  # fmt: skip
                new_delta = (sol.delta if hold_steps is None
                             else _snap_holds(sol.delta, hold_steps, in_place=True))  # fmt: skip
                same = (None if keep is None else
                        np.all(np.isfinite(keep), axis=1) & np.all(new_delta == keep, axis=1))
                left = _beyond(sol.residual, tol[rows])  # the components the LP leaves
                step_flags = (sol.status, sol.reversal_held, sol.general)
                del sol
            else:
                # keep's buffer holds the solution: what differs from the step before is
                # found from the rows the sub-path's solve had and the held ones the snap sets
                new_delta, same = _settled_in_place(local, hold_steps, kept_rows)
                left = local.beyond
                step_flags = (local.status, local.reversal_held, local.general)
            if same is not None:
                # a kept point the repair left alone keeps its status and flags
                for new, old in zip(step_flags, (status, reversal_held, general), strict=True):
                    new[same] = old[same]
            status, reversal_held, general = step_flags
            problem = None  # not needed for the nonlinear check that follows (memory)
        else:
            # the seed's regular compensation: Gauss-Newton, Jacobian at the current commands
            if iterations > 1:
                commanded = sum(_added(delta, imposed, is_fixed), q0)
                A = R.apply(_chunked_jacobian(k, commanded), in_place=True)
                A *= ~is_fixed[:, None, :]
                b = np.einsum("nij,nj->ni", A, delta) - residual_f
                b[quiet] = 0.0
            new_delta = _least_squares(A, b, scale, settings.weights)
            new_delta[unknown] = 0.0
            rank_full = _full_rank(A, scale, settings.weights)
            status = np.where(rank_full, 0, 1).astype(np.int8)
        step = (float(np.max(np.abs(new_delta - delta) * settings.weights))
                if n_pts and strategy == "regular" else 0.0)  # fmt: skip
        if strategy == "optimized" and local is not None:
            # the points the clip or the sub-path's step moved (and the ones it solved): the
            # others' twists are those of the step before
            assert clipped is not None and same is not None
            delta = new_delta
            _twist_again(k, q0, delta, imposed, is_fixed, residual,
                         np.flatnonzero(clipped | ~same))  # fmt: skip
            local = None
        else:
            delta = new_delta
            residual, _ = _chunked_twist(k, q0, q0, *_added(delta, imposed, is_fixed))
        if progress:
            progress(iterations / (iterations + 1))
        residual_f = R.apply(residual)
        cancelled = _cancelled(residual_f, tol, relevant)
        if strategy == "optimized":
            # done when every point is cancelled on the nonlinear model or known uncompensable.
            # A singular point still has its reachable components to cancel on the nonlinear
            # model: it is done when every component the LP cancels (linear residual within
            # tolerance) is cancelled on the nonlinear model too; the components it leaves are
            # what they are. A constrained point's relaxed optimum need not be unique (a face
            # of the LP), so a step criterion would chase an interior-point solver's choice of
            # vertex.
            reached = (_reached(residual_f, relevant, tol, left) if every
                       else _reached(residual_f[:, rows], relevant[:, rows], tol[rows], left))
            settled = (status == lp.problem.STATUS_CONSTRAINED) | (
                (status == lp.problem.STATUS_SINGULAR) & reached
            )
            done = cancelled | unknown | settled
            if bool(np.all(done)):
                break
        elif step < 1e-10:
            break

    del A, A_lp, factor, b, problem  # the steps' arrays: not held for the outcome
    delta = delta + imposed
    correction = k.to_commands(delta)
    if on_correction is not None:
        on_correction(correction)  # final: a caller may write the program meanwhile
    error_f = R.apply(error)
    cancelled = _cancelled(residual_f, tol, relevant)
    cause = np.where(
        cancelled, CAUSE_NONE, np.where(status == lp.problem.STATUS_SINGULAR, CAUSE_SINGULAR,
                                        CAUSE_CONSTRAINED)
    ).astype(np.int8)  # fmt: skip
    cause[unknown] = CAUSE_UNKNOWN
    ratio_lin, ratio_ang = ratios(
        machine, delta, error_f, relevant, settings.tol_linear, settings.tol_angular
    )
    resolution = np.array([a.resolution for a in machine.axis_list()])
    relevant_error = np.any((np.abs(error_f) > tol) & relevant, axis=1)
    lo_c, hi_c = machine.limits()
    cmd_after = commands + correction
    eps = 1e-9 * np.maximum(1.0, np.maximum(np.abs(lo_c), np.abs(hi_c)))
    beyond = (cmd_after < lo_c - eps) | (cmd_after > hi_c + eps)
    pinned = ((delta <= lower + 1e-12) & travel_lo & (lower < 0)) | (
        (delta >= upper - 1e-12) & travel_hi & (upper > 0)
    )
    axis_limit = np.any(beyond | pinned, axis=1)
    flags = {
        "uncompensable": cause != CAUSE_NONE,
        "ratio_high": (np.nan_to_num(ratio_lin) > settings.ratio_threshold)
        | (np.nan_to_num(ratio_ang) > settings.ratio_threshold),
        "below_resolution": relevant_error & np.all(np.abs(correction) < resolution, axis=1),
        "axis_limit": axis_limit,
        "reversal_held": np.asarray(reversal_held, dtype=bool),
        "outside_calibration": outside_cal,
    }
    return Outcome(
        strategy, commands, correction, error, residual, error_f, residual_f, relevant,
        ratio_lin, ratio_ang, cause, flags, iterations,
    )  # fmt: skip


def _cancelled(residual_f: Array, tol: Array, relevant: Array) -> Array:
    """(N,) every relevant component of residual_f (N, 6) within tol (6,)."""
    out = np.empty(len(residual_f), dtype=bool)

    def one(s: int) -> None:
        sl = slice(s, s + CHUNK)
        out[sl] = np.all((np.abs(residual_f[sl]) <= tol) | ~relevant[sl], axis=1)

    thread_map(one, range(0, len(out), CHUNK))
    return out


def _keep_entries(A: Array, rows: Array, cols: Array | None) -> None:
    """A (N, 6, n) *= rows (N, 6) [:, :, None] and cols (N, n) [:, None, :] (None: all kept),
    in place, in batches on the thread pool (one pass over the 240 MB of a 10^6-point Jacobian
    instead of two single-threaded ones)."""

    def one(s: int) -> None:
        block = A[s : s + CHUNK]
        block *= rows[s : s + CHUNK, :, None]
        if cols is not None:
            block *= cols[s : s + CHUNK, None, :]

    thread_map(one, range(0, A.shape[0], CHUNK))


def _added(delta: Array, imposed: Array, is_fixed: Array) -> tuple[Array, ...]:
    """What the commands add to q0: delta, and imposed where an axis is imposed."""
    return (delta, imposed) if is_fixed.any() else (delta,)


def _settled_in_place(local: lp.LocalSolution, hold_steps: Array | None,
                      kept_rows: Array) -> tuple[Array, Array]:
    """A sub-path step's corrections (N, n), with held runs snapped (in keep's buffer, which
    they are), and which points are kept ones left as they were (N,): as `keep ==` the
    snapped whole-path solution would tell. Only the sub-path's rows can have been solved
    differently; outside it, the snap alone can change a held row."""
    delta = local.delta
    outside_held = np.zeros(0, dtype=np.intp)
    if hold_steps is not None:
        held = np.flatnonzero(np.any(hold_steps, axis=1)) + 1
        inside = np.zeros(len(delta), dtype=bool)
        inside[local.idx] = True
        outside_held = held[~inside[held]]
        before_out = delta[outside_held]
        _snap_holds(delta, hold_steps, in_place=True)
    differs = np.zeros(len(delta), dtype=bool)
    # NaN rows of before (the points solved) compare unequal
    differs[local.idx] = np.any(delta[local.idx] != local.before, axis=1)
    if outside_held.size:
        differs[outside_held] = np.any(delta[outside_held] != before_out, axis=1)
    return delta, kept_rows & ~differs


def _twist_again(k: Kinematics, q0: Array, delta: Array, imposed: Array, is_fixed: Array,
                 residual: Array, at: Array) -> None:
    """residual (N, 6) at the points at computed again for the correction delta (N, n), in
    place: the values a whole pass gives there."""
    if not at.size:
        return
    plus = [p if len(p) == 1 else p[at] for p in _added(delta, imposed, is_fixed)]
    residual[at], _ = _chunked_twist(k, q0[at], q0[at], *plus)


def _beyond(residual: Array, tol: Array) -> Array:
    """(N, m) |residual| > tol (m,), in batches."""
    out = np.empty(residual.shape, dtype=bool)

    def one(s: int) -> None:
        np.greater(np.abs(residual[s : s + CHUNK]), tol, out=out[s : s + CHUNK])

    thread_map(one, range(0, len(out), CHUNK))
    return out


def _reached(residual_f: Array, relevant: Array, tol: Array, left: Array) -> Array:
    """(N,) every component either left by the LP (left (N, m)) or within tol (m,) on the
    nonlinear model (residual_f, relevant (N, m))."""
    out = np.empty(len(residual_f), dtype=bool)

    def one(s: int) -> None:
        sl = slice(s, s + CHUNK)
        near = np.abs(residual_f[sl]) * relevant[sl] <= tol
        out[sl] = np.all(left[sl] | near, axis=1)

    thread_map(one, range(0, len(out), CHUNK))
    return out


def _kept(done: Array, general: Array) -> Array:
    """(N,) points the next step keeps: settled, and not in a run of general-solver points
    (a repair window or merged windows) that holds an unsettled point."""
    starts = general & ~np.concatenate([[False], general[:-1]])
    run = np.cumsum(starts) * general  # 0 outside runs, else the run's number
    open_runs = np.unique(run[general & ~done])
    return done & ~np.isin(run, open_runs[open_runs > 0])


def _snap_holds(delta: Array, hold_steps: Array, in_place: bool = False) -> Array:
    """delta (N, n) with every held run equal to its first point exactly (the LP keeps holds
    to its direction tolerance, 1e-9; what is written is the first point's correction).
    in_place: in delta's buffer (a copy of 10^6 points costs more than the snap itself)."""
    n_pts = delta.shape[0]
    if n_pts < 2:
        return delta
    hold = np.asarray(hold_steps, dtype=bool)
    out: Array = delta if in_place else delta.copy()
    for c in np.flatnonzero(hold.any(axis=0)).tolist():  # only axes with holds (rotaries)
        held = np.flatnonzero(hold[:, c]) + 1  # the points held to the one before
        first = np.ones(held.size, dtype=bool)
        first[1:] = np.diff(held) != 1
        # each run's first point minus one is not held: in place it is read unchanged
        start = (held[first] - 1)[np.cumsum(first) - 1]
        out[held, c] = delta[start, c]
    return out


def ratios(
    machine: Machine,
    delta: Array,
    error_f: Array,
    relevant: Array,
    tol_linear: float = 1e-6,
    tol_angular: float = 1e-9,
) -> tuple[Array, Array]:
    """Seed eq. 19, 20: R_linear (mm/mm) and R_angular (rad/rad) per point (NaN where the
    denominator, the relevant error it is computed from, is zero)."""
    rotary = np.array([a.rotary for a in machine.axis_list()])
    num_lin = np.sum(np.abs(delta[:, ~rotary]), axis=1)
    num_ang = np.sum(np.abs(delta[:, rotary]), axis=1)
    den_lin = np.sum(np.abs(error_f[:, :3]) * relevant[:, :3], axis=1)
    den_ang = np.sum(np.abs(error_f[:, 3:]) * relevant[:, 3:], axis=1)
    # below the tolerances the error counts as zero and the ratio is undefined
    ok_lin, ok_ang = den_lin > tol_linear, den_ang > tol_angular
    r_lin = np.where(ok_lin, num_lin / np.where(ok_lin, den_lin, 1.0), np.nan)
    r_ang = np.where(ok_ang, num_ang / np.where(ok_ang, den_ang, 1.0), np.nan)
    return r_lin, r_ang


def _scaled(A: Array, scale: Array, weights: Array) -> Array:
    return A * scale[None, :, None] / weights[None, None, :]


def _least_squares(A: Array, b: Array, scale: Array, weights: Array) -> Array:
    """Seed's regular compensation: minimum-norm least squares in the scaled metric, batched."""
    As = _scaled(A, scale, weights)
    y = np.einsum("nij,nj->ni", np.linalg.pinv(As, rcond=RANK_RCOND), b * scale)
    out: Array = y / weights
    return out


def _full_rank(A: Array, scale: Array, weights: Array) -> Array:
    """(N,) whether the scaled system has full row rank (every component controllable)."""
    s = np.linalg.svd(_scaled(A, scale, weights), compute_uv=False)
    rows = A.shape[1]
    nonzero_rows = np.count_nonzero(np.any(A != 0, axis=2), axis=1)
    rank = np.sum(s > RANK_RCOND * np.maximum(s[:, :1], 1e-300), axis=1)
    out: Array = rank >= np.minimum(nonzero_rows, rows)
    return out
