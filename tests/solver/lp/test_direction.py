"""Direction constraints: rules, no reversal after solve, hold / free / monotone policies."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import OptionsError
from solver.lp import solve
from solver.lp.direction import DIR_TOL, StepRules, step_rules, violations, window_feasible
from solver.lp.fastpath import fast_path
from tests.solver.lp.oracles import reversals
from tests.solver.lp.paths import reversing_path

TOL = 1e-9


def test_monotone_rule_inherits_previous_then_following_direction() -> None:
    nominal = np.array([[0.0, 5.0, 1.0], [0.0, 4.0, 1.0], [0.0, 4.0, 1.0], [0.0, 4.0, 2.0]])
    # axis 0 never moves (hold); axis 1: down, idle, idle (idle steps continue down);
    # axis 2: idle, idle, up (leading idle steps take the following direction: up).
    r = step_rules(nominal, "monotone")
    np.testing.assert_array_equal(r.hold[:, 0], [True, True, True])
    np.testing.assert_array_equal(r.sign[:, 1], [-1, -1, -1])
    np.testing.assert_array_equal(r.const[:, 1], [-1, 0, 0])
    np.testing.assert_array_equal(r.sign[:, 2], [1, 1, 1])
    assert not r.hold[:, 1:].any()
    free = step_rules(nominal, "free")
    np.testing.assert_array_equal(free.sign[:, 2], [0, 0, 1])
    assert not free.hold.any()
    hold = step_rules(nominal, "hold")
    np.testing.assert_array_equal(hold.hold[:, 2], [True, True, False])


def test_violation_check_follows_the_sign_rule() -> None:
    nominal = np.array([[0.0], [1.0], [1.0], [0.5]])
    r = step_rules(nominal, "monotone")
    ok = np.array([[0.0], [-1.0], [-0.5], [-0.5]])  # steps 0, +0.5 (idle creeps on), -0.5
    assert not violations(r, ok).any()
    bad = np.array([[0.0], [-1.0], [-1.1], [-1.1]])  # the idle step moves backwards
    np.testing.assert_array_equal(violations(r, bad)[:, 0], [False, True, False])


@pytest.mark.parametrize("policy", ["monotone", "hold", "free"])
@pytest.mark.parametrize("seed", range(4))
def test_no_reversal_remains_after_solve(policy: str, seed: int) -> None:
    p = reversing_path(np.random.default_rng(seed), 200, policy=policy, idle_axis=seed % 5)
    fast = fast_path(p.A, p.b, p.row_scale, p.weights)
    before = reversals(p.nominal, fast.delta, policy, TOL)
    sol = solve(p)
    assert reversals(p.nominal, sol.delta, policy, TOL) == 0
    if before:
        assert sol.general.any()
        assert sol.reversal_held.any()
    assert np.all(sol.delta >= p.lower) and np.all(sol.delta <= p.upper)
    # Full-rank points: compensated exactly when every row is within tolerance, else the
    # direction rules forced a residual (status 2), never "singular".
    met = np.all(np.abs(sol.residual) <= p.row_tol, axis=1)
    np.testing.assert_array_equal(sol.status == 0, met)
    assert not np.any(sol.status == 1)
    assert np.all(sol.general[sol.status == 2])


def test_hold_keeps_idle_axes_constant_and_free_lets_them_move() -> None:
    idle = 2
    p = reversing_path(np.random.default_rng(3), 150, policy="hold", idle_axis=idle)
    held = solve(p)
    assert np.ptp(held.delta[:, idle]) <= 2 * TOL
    free = solve(type(p)(**{**p.__dict__, "idle_policy": "free"}))
    assert np.ptp(free.delta[:, idle]) > 1e-3  # the per-point optimum uses the idle axis
    # "free" imposes less, so its optimum can only be cheaper.
    w = p.weights
    assert np.sum(np.abs(free.delta) * w) <= np.sum(np.abs(held.delta) * w) * (1 + 1e-9)


def test_direction_constraints_off_gives_the_per_point_optimum() -> None:
    p = reversing_path(np.random.default_rng(9), 120)
    q = type(p)(**{**p.__dict__, "direction_constraints": False})
    sol = solve(q)
    fast = fast_path(q.A, q.b, q.row_scale, q.weights)
    np.testing.assert_array_equal(sol.delta, fast.delta)
    assert not sol.general.any() and not sol.reversal_held.any()


@pytest.mark.parametrize("backend", ["highs", "clarabel"])
def test_hold_steps_are_kept_even_without_direction_rules(backend: str) -> None:
    # a canned cycle's rotary axes: held over a run of points, also with the rules off; the
    # result is the optimum of the LP with the holds as equalities (HiGHS on split variables)
    from dataclasses import replace

    import scipy.sparse as sp

    from tests.solver.lp.oracles import block_l1_highs
    from tests.solver.lp.paths import random_points

    rng = np.random.default_rng(11)
    N, m, n = 12, 2, 4
    p = random_points(rng, N, m, n, bound=1.0)
    hold = np.zeros((N - 1, n), dtype=bool)
    hold[3:8, 0] = True  # axis 0 constant over points 3..8
    hold[5:7, 2] = True
    p = replace(p, hold_steps=hold)
    sol = solve(p, backend=backend)
    assert np.all(sol.status == 0)
    np.testing.assert_allclose(sol.delta[3:9, 0], sol.delta[3, 0], atol=1e-9)
    np.testing.assert_allclose(sol.delta[5:8, 2], sol.delta[5, 2], atol=1e-9)
    rows = []
    for k, i in zip(*np.nonzero(hold), strict=True):
        r = np.zeros(N * n)
        r[(k + 1) * n + i], r[k * n + i] = 1.0, -1.0
        rows += [r, -r]
    G = sp.csr_matrix(np.array(rows))
    ref = block_l1_highs(p.A, p.b, p.weights, p.lower, p.upper, G, np.zeros(len(rows)))
    assert ref is not None
    ours = float(np.sum(np.abs(sol.delta) * p.weights))
    theirs = float(np.sum(np.abs(ref) * p.weights))
    assert ours == pytest.approx(theirs, rel=1e-7)
    free = solve(replace(p, hold_steps=None), backend=backend)
    assert float(np.sum(np.abs(free.delta) * p.weights)) < theirs - 1e-6  # the holds bind


def test_kept_points_stay_unless_the_repair_needs_them() -> None:
    from dataclasses import replace

    rng = np.random.default_rng(5)
    p = reversing_path(rng, 300, bound=0.2, idle_axis=2, idle_span=(0.3, 0.6))
    first = solve(p)
    assert first.general.any()  # the repair had work to do
    # everything kept: nothing moves and no rule is broken
    again = solve(p, keep=first.delta)
    np.testing.assert_array_equal(again.delta, first.delta)
    # the second half kept, the first solved again: the same optimum (the kept half is it)
    keep = np.where((np.arange(300) >= 150)[:, None], first.delta, np.nan)
    half = solve(p, keep=keep)
    np.testing.assert_allclose(half.delta, first.delta, atol=1e-9)
    # a kept value that breaks a rule with its free neighbour is moved by the repair
    k = int(np.flatnonzero(np.abs(np.diff(p.nominal[:, 0])) > 1e-3)[10])
    bad = np.full_like(first.delta, np.nan)
    bad[k + 1] = first.delta[k + 1]
    bad[k + 1, 0] = np.clip(first.delta[k, 0] - 2 * (p.nominal[k + 1, 0] - p.nominal[k, 0]),
                            p.lower[k + 1, 0], p.upper[k + 1, 0])  # fmt: skip
    moved = solve(p, keep=bad)
    assert not violations(step_rules(p.nominal, "monotone"), moved.delta).any()
    with pytest.raises(OptionsError):
        solve(p, keep=np.full_like(first.delta, 5.0))  # outside the bounds
    with pytest.raises(OptionsError):
        solve(replace(p), keep=np.zeros((3, 5)))


def test_windows_side_by_side_give_the_same_result() -> None:
    rng = np.random.default_rng(9)
    p = reversing_path(rng, 400, bound=0.2, idle_axis=1, idle_span=(0.2, 0.5))
    one = solve(p, threads=1)
    two = solve(p, threads=2)
    assert one.general.sum() > 20  # several windows to share out
    np.testing.assert_array_equal(one.delta, two.delta)
    np.testing.assert_array_equal(one.status, two.status)
    np.testing.assert_array_equal(one.reversal_held, two.reversal_held)
    with pytest.raises(OptionsError):
        solve(p, threads=0)


def test_a_bad_thread_setting_is_an_error_of_the_solve(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    p = reversing_path(rng, 50)
    monkeypatch.setenv("VECOMP_LP_THREADS", "many")
    with pytest.raises(OptionsError, match="VECOMP_LP_THREADS"):
        solve(p)
    monkeypatch.setenv("VECOMP_LP_THREADS", "2")
    np.testing.assert_array_equal(solve(p).delta, solve(p, threads=1).delta)


# --- window_feasible: the vectorized scan against the point loop and an LP ------------------


def _feasible_loop(
    rules: StepRules, lower: np.ndarray, upper: np.ndarray, delta: np.ndarray, a: int, b: int
) -> bool:
    """The former point-by-point implementation of window_feasible, kept as a reference."""
    N, n = delta.shape

    def step(k: int, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sign, const, hold = rules.sign[k], rules.const[k], rules.hold[k]
        dmin = np.where(hold, 0.0, np.where(sign > 0, -const, -np.inf))
        dmax = np.where(hold, 0.0, np.where(sign < 0, -const, np.inf))
        return lo + dmin, hi + dmax

    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    if a > 0:
        lo, hi = step(a - 1, delta[a - 1], delta[a - 1])
    for k in range(a, b):
        lo = np.maximum(lo, lower[k])
        hi = np.minimum(hi, upper[k])
        if np.any(lo > hi + DIR_TOL):
            return False
        if k + 1 < N:
            lo, hi = step(k, lo, hi)
    if b < N:
        return bool(np.all((delta[b] >= lo - DIR_TOL) & (delta[b] <= hi + DIR_TOL)))
    return True


def _feasible_lp(
    rules: StepRules, lower: np.ndarray, upper: np.ndarray, delta: np.ndarray, a: int, b: int
) -> bool:
    """Feasibility LP of the window written out row by row: delta[a:b] free within the bounds,
    the frozen neighbours a - 1 and b fixed, each step's rule a row (scipy's HiGHS)."""
    from scipy.optimize import linprog

    N, n = delta.shape
    p0, p1 = max(a - 1, 0), min(b + 1, N)  # points a - 1 .. b that exist
    nv = (p1 - p0) * n
    lb = np.empty((p1 - p0, n))
    ub = np.empty((p1 - p0, n))
    for p in range(p0, p1):
        frozen = p < a or p >= b
        lb[p - p0] = delta[p] if frozen else lower[p]
        ub[p - p0] = delta[p] if frozen else upper[p]
    rows, rhs, eq_rows = [], [], []
    for k in range(p0, p1 - 1):
        for i in range(n):
            r = np.zeros(nv)
            r[(k + 1 - p0) * n + i], r[(k - p0) * n + i] = 1.0, -1.0  # r @ x = d
            if rules.hold[k, i]:
                eq_rows.append(r)
            elif rules.sign[k, i] > 0:  # const + d >= 0
                rows.append(-r)
                rhs.append(rules.const[k, i])
            elif rules.sign[k, i] < 0:  # const + d <= 0
                rows.append(r)
                rhs.append(-rules.const[k, i])
    res = linprog(
        np.zeros(nv),
        A_ub=np.array(rows) if rows else None,
        b_ub=np.array(rhs) if rows else None,
        A_eq=np.array(eq_rows) if eq_rows else None,
        b_eq=np.zeros(len(eq_rows)) if eq_rows else None,
        bounds=np.column_stack([lb.reshape(-1), ub.reshape(-1)]),
        method="highs",
    )
    assert res.status in (0, 2), res.message
    return bool(res.status == 0)


def _dyadic(rng: np.random.Generator, shape: tuple[int, ...], scale: int) -> np.ndarray:
    """Multiples of 1/64 up to scale/64: every sum of a few hundred of them is exact, so the
    scan and the loop must agree bit for bit, exact ties (lo == hi, a neighbour exactly on the
    edge of its interval) included, and every infeasibility is by >= 1/64 >> DIR_TOL."""
    return rng.integers(-scale, scale + 1, size=shape) / 64.0


def _random_window_case(
    rng: np.random.Generator,
) -> tuple[StepRules, np.ndarray, np.ndarray, np.ndarray, int, int]:
    N = int(rng.integers(1, 40))
    n = int(rng.integers(1, 4))
    steps = _dyadic(rng, (max(N - 1, 0), n), 6)
    steps[rng.random(steps.shape) < 0.3] = 0.0  # idle steps: monotone / hold / free policies
    nominal = np.concatenate([np.zeros((1, n)), np.cumsum(steps, axis=0)])
    policy = str(rng.choice(["monotone", "hold", "free"]))
    hold_steps = rng.random(steps.shape) < 0.1 if rng.random() < 0.3 else None
    rules = step_rules(nominal, policy, enabled=rng.random() < 0.9, hold_steps=hold_steps)
    lower = -np.abs(_dyadic(rng, (N, n), 12))
    upper = np.abs(_dyadic(rng, (N, n), 12))
    pinned = rng.random((N, n)) < 0.1  # lower == upper: a fixed correction
    upper[pinned] = lower[pinned]
    lower[rng.random((N, n)) < 0.1] = -np.inf
    upper[rng.random((N, n)) < 0.1] = np.inf
    delta = _dyadic(rng, (N, n), 12)
    # windows at the start, at the end, the whole path, single points (K >= 1, as the driver's)
    a = int(rng.choice([0, int(rng.integers(0, N))]))
    b = int(rng.choice([N, a + 1, int(rng.integers(a + 1, N + 1))]))
    return rules, lower, upper, delta, a, b


@pytest.mark.parametrize("seed", range(4))
def test_window_feasible_matches_the_point_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    outcomes = set()
    for _ in range(1500):
        case = _random_window_case(rng)
        got = window_feasible(*case)
        assert got == _feasible_loop(*case), case
        outcomes.add((got, case[4] == 0, case[5] == case[1].shape[0], case[5] - case[4] == 1))
    assert len(outcomes) >= 12  # both answers, at the path's ends and inside, K = 1 and not


@pytest.mark.parametrize("seed", range(2))
def test_window_feasible_matches_a_feasibility_lp(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    answers = []
    for _ in range(250):
        case = _random_window_case(rng)
        got = window_feasible(*case)
        assert got == _feasible_lp(*case), case
        answers.append(got)
    assert 0.2 < np.mean(answers) < 0.8


def test_window_feasible_on_long_windows() -> None:
    # 700-point windows (log2 K = 10 scan passes) with the frozen neighbours both present
    rng = np.random.default_rng(7)
    N, n = 900, 5
    steps = rng.normal(size=(N - 1, n)) * 0.01
    steps[:, 2] = 0.0  # an axis that never moves: held
    steps[300:420, 1] = 0.0  # an idle stretch: monotone creep
    nominal = np.cumsum(np.concatenate([np.zeros((1, n)), steps]), axis=0)
    rules = step_rules(nominal, "monotone")
    lower, upper = np.full((N, n), -0.05), np.full((N, n), 0.05)
    delta = rng.uniform(-0.05, 0.05, (N, n))
    delta[:, 2] = 0.01
    answers = set()
    for a, b in [(100, 800), (0, 700), (200, 900), (0, 900), (450, 451)]:
        for shift in (0.0, 0.2, -0.2):
            low = lower + shift
            got = window_feasible(rules, low, upper, delta, a, b)
            assert got == _feasible_loop(rules, low, upper, delta, a, b), (a, b, shift)
            answers.add(got)
    assert answers == {True, False}


def test_window_feasible_tolerance() -> None:
    # one axis, one moving step up (d >= -1): an empty interval or a reversal at the frozen
    # neighbour within DIR_TOL passes, one beyond it does not
    rules = step_rules(np.array([[0.0], [1.0], [2.0]]), "monotone")
    lower, upper = np.full((3, 1), -1.0), np.full((3, 1), 1.0)
    for eps, ok in [(0.5 * DIR_TOL, True), (2 * DIR_TOL, False)]:
        # from delta[0] = 2 + eps point 1 needs >= 1 + eps, above its upper bound 1
        delta = np.array([[2.0 + eps], [0.0], [0.0]])
        assert window_feasible(rules, lower, upper, delta, 1, 2) == ok
        # point 1 >= -1 reaches >= -2 at point 2, frozen eps below that
        delta = np.array([[-1.0], [0.0], [-2.0 - eps]])
        assert window_feasible(rules, lower, upper, delta, 1, 2) == ok


@pytest.mark.parametrize("policy", ["monotone", "hold", "free"])
def test_free_steps_drop_their_rule_and_leave_the_others(policy: str) -> None:
    # a canned cycle's drill axis between holes: no rule there whatever the policy; every other
    # step keeps the rule it has without free steps, and a step both held and free stays held
    rng = np.random.default_rng(5)
    nominal = np.cumsum(rng.choice([-1.0, 0.0, 0.0, 1.0], size=(40, 3)), axis=0)
    free = rng.random((39, 3)) < 0.3
    hold = np.zeros((39, 3), dtype=bool)
    hold[10:14, 1] = True
    base = step_rules(nominal, policy, True, hold)
    r = step_rules(nominal, policy, True, hold, free)
    only = free & ~hold
    assert np.all(r.sign[only] == 0) and np.all(r.const[only] == 0) and not r.hold[only].any()
    for f in ("sign", "const", "hold"):
        np.testing.assert_array_equal(getattr(r, f)[~only], getattr(base, f)[~only])
    assert r.hold[hold].all()
    # a free step is never a violation, whatever its change of correction
    delta = np.zeros((40, 3))
    delta[1::2] = 10.0
    assert not violations(r, delta)[only].any()


def test_free_steps_of_the_wrong_shape_are_an_options_error() -> None:
    from dataclasses import replace

    p = reversing_path(np.random.default_rng(1), 20)
    with pytest.raises(OptionsError, match="free_steps"):
        solve(replace(p, free_steps=np.zeros((20, 5), dtype=bool)))
    with pytest.raises(OptionsError, match="free_steps"):
        solve(replace(p, free_steps=np.zeros((19, 5))))


def test_given_statuses_of_kept_points_skip_their_per_point_optimum(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With keep_status, a kept point that the repair leaves alone gets its given status and
    no per-point optimum; everything else (corrections, the statuses of the other points, of a
    kept point the repair moves) is what the solve without it gives."""
    from dataclasses import replace

    from solver.lp import driver
    from solver.lp.fastpath import factorize
    from solver.lp.problem import STATUS_CONSTRAINED, STATUS_SINGULAR

    rng = np.random.default_rng(7)
    p = reversing_path(rng, 300, bound=0.2, idle_axis=2, idle_span=(0.3, 0.6))
    A = p.A.copy()
    A[::3, 1] = 2.0 * A[::3, 0]  # rank-deficient points: not certified, some singular
    p = replace(p, A=A)
    fac = factorize(p.A, p.row_scale, p.weights)
    first = solve(p, factor=fac)
    assert fac.special.size > 50 and (first.status == STATUS_SINGULAR).any()
    kept = np.arange(300) >= 150
    keep = np.where(kept[:, None], first.delta, np.nan)
    # a kept rank-deficient point whose value breaks a rule with its neighbour: moved
    moving = np.flatnonzero(np.abs(np.diff(p.nominal[:, 0])) > 1e-3) + 1
    k = int(moving[(moving > 160) & (moving % 3 == 0)][0])
    keep[k, 0] = np.clip(first.delta[k - 1, 0] - 2 * (p.nominal[k, 0] - p.nominal[k - 1, 0]),
                         p.lower[k, 0], p.upper[k, 0])  # fmt: skip
    marker = np.full(300, STATUS_CONSTRAINED, dtype=np.int8)  # not what they are: visible
    plain = solve(p, keep=keep, factor=fac)
    wanted: list[np.ndarray] = []
    real = driver.solve_factored

    def spy(factor: object, b: np.ndarray, points: np.ndarray | None = None,
            lazy_rhs: bool = False) -> object:
        wanted.append(np.ones(len(b), dtype=bool) if points is None else points.copy())
        return real(factor, b, points, lazy_rhs=lazy_rhs)

    monkeypatch.setattr(driver, "solve_factored", spy)
    given = solve(p, keep=keep, factor=fac, keep_status=marker)
    np.testing.assert_array_equal(given.delta, plain.delta)
    unmoved = kept & np.all(plain.delta == keep, axis=1)
    assert 100 < unmoved.sum() < kept.sum() and not unmoved[k]
    assert (given.status[unmoved] == STATUS_CONSTRAINED).all()
    assert (plain.status[unmoved] != STATUS_CONSTRAINED).any()
    np.testing.assert_array_equal(given.status[~unmoved], plain.status[~unmoved])
    assert not (wanted[0] & kept).any()  # no per-point optimum for a kept point first
    assert any(w[k] for w in wanted[1:])  # the moved one's, after the repair
    with pytest.raises(OptionsError):
        solve(p, keep_status=marker)  # without keep
    with pytest.raises(OptionsError):
        solve(p, keep=keep, keep_status=np.full(300, 7, dtype=np.int8))
