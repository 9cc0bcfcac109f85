"""All four backends agree on window problems with binding bounds and direction constraints."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

from solver.errors import OptionsError, SolverError
from solver.lp import BACKENDS, backends, solve
from solver.lp.backends import SparseQP, Stage, solve_stage
from tests.solver.lp.oracles import block_l1_highs, direction_matrix
from tests.solver.lp.paths import objective, reversing_path


def _random_window(seed: int, K: int | None = None) -> tuple[Stage, np.ndarray, np.ndarray]:
    """A feasible window stage whose optimum has binding bounds and direction rows.

    Built around a random feasible point d0: equalities through d0, a third of the direction
    rows and of the bounds tight at d0, the rest with slack. Returns the stage and the
    (K, m, n) / (K, m) equalities for the independent oracle.
    """
    rng = np.random.default_rng(seed)
    K = int(rng.integers(5, 16)) if K is None else K
    n = int(rng.integers(3, 6))
    m = int(rng.integers(1, n))
    A = rng.normal(size=(K, m, n))
    d0 = rng.normal(size=(K, n)) * 0.05
    b = np.einsum("kij,kj->ki", A, d0)
    nominal = np.cumsum(rng.normal(size=(K, n)) * 0.03, axis=0)
    G, h0 = direction_matrix(nominal, "monotone")
    slack = np.where(rng.random(G.shape[0]) < 0.33, 0.0, rng.uniform(0, 0.05, G.shape[0]))
    gd0 = G @ d0.reshape(-1)
    h = np.maximum(h0, gd0) + slack  # d0 feasible; tight rows where slack == 0
    tight = rng.random((K, n)) < 0.33
    lb = np.where(tight, d0, d0 - rng.uniform(0.0, 0.1, (K, n)))
    ub = np.where(rng.random((K, n)) < 0.33, d0, d0 + rng.uniform(0.0, 0.1, (K, n)))
    Aeq = sp.block_diag(list(A), format="csr")
    stage = Stage(
        K, n, np.tile(rng.uniform(0.5, 2.0, n), K), None, None, Aeq, b.reshape(-1),
        sp.csr_matrix(G), h, lb.reshape(-1), ub.reshape(-1),
    )  # fmt: skip
    return stage, A, b


def _l1(stage: Stage, d: np.ndarray) -> float:
    assert stage.weights is not None
    return float(stage.weights @ np.abs(d))


@pytest.mark.parametrize("seed", range(8))
def test_backends_agree_on_window_lp(seed: int) -> None:
    stage, A, b = _random_window(seed)
    K, n = stage.K, stage.n
    assert stage.weights is not None
    ref = block_l1_highs(
        A,
        b,
        stage.weights[:n],
        stage.lb.reshape(K, n),
        stage.ub.reshape(K, n),
        stage.G,
        stage.h,
    )
    assert ref is not None
    f_ref = _l1(stage, ref.reshape(-1))
    for backend in BACKENDS:
        d = solve_stage(stage, backend)
        assert d is not None, backend
        assert np.max(np.abs(stage.Aeq @ d - stage.beq)) < 1e-9, backend
        assert np.max(stage.G @ d - stage.h) < 1e-9, backend
        assert np.all(d >= stage.lb - 1e-12) and np.all(d <= stage.ub + 1e-12), backend
        assert abs(_l1(stage, d) - f_ref) <= 1e-9 * f_ref, (backend, _l1(stage, d), f_ref)


@pytest.mark.parametrize("seed", range(3))
def test_backends_agree_on_phase_one_least_squares(seed: int) -> None:
    stage, _, _ = _random_window(100 + seed)
    # Phase 1 of the relaxed problem: residual of an inconsistent right-hand side.
    rng = np.random.default_rng(seed)
    r = stage.beq + rng.normal(size=stage.beq.size) * 0.02
    lsq = Stage(
        stage.K, stage.n, None, sp.csr_matrix(stage.Aeq), r, sp.csr_matrix((0, stage.K * stage.n)),
        np.zeros(0), stage.G, stage.h, stage.lb, stage.ub,
    )  # fmt: skip
    values = {}
    for backend in BACKENDS:
        d = solve_stage(lsq, backend)
        assert d is not None
        values[backend] = float(np.sum((lsq.R @ d - r) ** 2))
    f = values["clarabel"]
    for backend, v in values.items():
        # OSQP's ADMM reaches ~2e-8 relative on these QPs (eps 1e-10), the others 1e-9.
        rtol = 5e-8 if backend == "osqp" else 1e-9
        assert abs(v - f) <= rtol * f + 1e-14, (backend, values)


def test_every_backend_reports_infeasibility() -> None:
    stage, _, _ = _random_window(3)
    v = stage.K * stage.n
    row = sp.csr_matrix(([1.0], ([0], [0])), shape=(1, v))
    # d_0 == ub_0 + 1 contradicts the bounds.
    bad = Stage(
        stage.K, stage.n, stage.weights, None, None, sp.vstack([stage.Aeq, row], format="csr"),
        np.concatenate([stage.beq, [stage.ub[0] + 1.0]]), stage.G, stage.h, stage.lb, stage.ub,
    )  # fmt: skip
    for backend in BACKENDS:
        assert solve_stage(bad, backend) is None, backend


def test_full_solve_agrees_across_backends() -> None:
    p = reversing_path(np.random.default_rng(42), 40, bound=0.06)
    results = {be: solve(p, be) for be in BACKENDS}
    f = objective(p, results["highs"].delta)
    for be, sol in results.items():
        assert abs(objective(p, sol.delta) - f) <= 1e-9 * f, be
        assert np.array_equal(sol.status, results["highs"].status), be


def test_unknown_backend_is_an_options_error() -> None:
    p = reversing_path(np.random.default_rng(0), 5)
    with pytest.raises(OptionsError):
        solve(p, "gurobi")


# --- HiGHS called directly against scipy's linprog ------------------------------------------


def _random_lp(seed: int, infeasible: bool = False) -> SparseQP:
    """A random sparse LP  min c^T z, Aeq z = beq, G z <= h, lb <= z <= ub  with an optimum.

    Built around a feasible z0 (some inequality rows and bounds tight there); c >= 0 on columns
    bounded below and c <= 0 on columns bounded above only, so the LP is bounded. With
    `infeasible` one equality row asks for more than the bounds allow.
    """
    rng = np.random.default_rng(seed)
    nz = int(rng.integers(5, 60))
    q = int(rng.integers(0, nz // 2 + 1))
    s = int(rng.integers(0, 2 * nz))
    z0 = rng.normal(size=nz)
    Aeq = sp.random(q, nz, density=0.2, random_state=rng, format="csc")
    G = sp.random(s, nz, density=0.2, random_state=rng, format="csc")
    h = G @ z0 + np.where(rng.random(s) < 0.3, 0.0, rng.uniform(0, 1, s))
    lb = np.where(rng.random(nz) < 0.2, -np.inf, z0 - np.where(rng.random(nz) < 0.3, 0, 1))
    ub = np.where(rng.random(nz) < 0.3, np.inf, z0 + rng.uniform(0, 1, nz))
    ub[~np.isfinite(lb) & ~np.isfinite(ub)] = z0[~np.isfinite(lb) & ~np.isfinite(ub)] + 1.0
    c = np.where(np.isfinite(lb), rng.uniform(0, 1, nz), -rng.uniform(0, 1, nz))
    beq = Aeq @ z0
    if infeasible:
        ub[0] = z0[0] + 0.5
        row = sp.csc_matrix(([1.0], ([0], [0])), shape=(1, nz))
        Aeq = sp.vstack([Aeq, row], format="csc")
        beq = np.concatenate([beq, [ub[0] + 1.0]])
    return SparseQP(c, sp.csc_matrix((nz, nz)), Aeq, beq, G, h, lb, ub, nz)


@pytest.mark.skipif(backends._hcore is None, reason="scipy's HiGHS bindings not found")
@pytest.mark.parametrize("seed", range(40))
def test_direct_highs_matches_linprog(seed: int) -> None:
    qp = _random_lp(seed)
    ref = backends._highs_linprog(qp)
    z = backends._highs(qp)
    assert ref is not None and z is not None
    f_ref, f = float(qp.c @ ref), float(qp.c @ z)
    assert abs(f - f_ref) <= 1e-12 * max(1.0, abs(f_ref)), (f, f_ref)
    # the same HiGHS build on the same model: the same vertex
    np.testing.assert_allclose(z, ref, rtol=0, atol=1e-12)
    assert backends._violation(qp, z) <= 1e-9
    bad = _random_lp(seed, infeasible=True)
    assert backends._highs_linprog(bad) is None
    assert backends._highs(bad) is None


@pytest.mark.skipif(backends._hcore is None, reason="scipy's HiGHS bindings not found")
@pytest.mark.parametrize("seed", range(8))
def test_highs_backend_is_the_linprog_epigraph_solution(seed: int) -> None:
    stage, _, _ = _random_window(seed)
    qp = backends.to_sparse_qp(stage)
    # the row-wise epigraph builder gives to_sparse_qp's model entry for entry, in either
    # orientation
    c, A, row_lo, row_up, lb, ub = backends._epigraph_rows(stage)
    assert A.format == "csr" and A.has_sorted_indices
    for M, fmt in ((A, "csr"), (A.tocsc(), "csc")):
        A_ref = sp.vstack([qp.G, qp.Aeq], format=fmt)
        A_ref.sort_indices()
        for got, want in [(M.indptr, A_ref.indptr), (M.indices, A_ref.indices),
                          (M.data, A_ref.data)]:  # fmt: skip
            np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(c, qp.c)
    np.testing.assert_array_equal(np.concatenate([qp.h, qp.beq]), row_up)
    np.testing.assert_array_equal(np.concatenate([np.full(qp.h.size, -np.inf), qp.beq]), row_lo)
    np.testing.assert_array_equal(np.stack([lb, ub]), np.stack([qp.lb, qp.ub]))
    # linprog with the options the bindings get (small stages: presolve off): the same vertex
    ref = backends._highs_linprog(qp, presolve=qp.nd >= backends.PRESOLVE_MIN)
    assert ref is not None
    d = solve_stage(stage, "highs")
    assert d is not None
    np.testing.assert_array_equal(d, np.clip(ref[: qp.nd], stage.lb, stage.ub))


def test_highs_without_scipy_bindings_goes_through_linprog(monkeypatch: pytest.MonkeyPatch) -> None:
    stage, _, _ = _random_window(5)
    direct = solve_stage(stage, "highs")
    monkeypatch.setattr(backends, "_hcore", None)
    assert direct is not None
    via_linprog = solve_stage(stage, "highs")
    assert via_linprog is not None
    np.testing.assert_allclose(via_linprog, direct, rtol=0, atol=1e-12)
    bad = _random_lp(1, infeasible=True)
    assert backends._highs(bad) is None


def _unbounded(qp: SparseQP) -> SparseQP:
    """qp's variables without rows, an upper bound or a cost that stops them: unbounded."""
    return SparseQP(
        np.full(qp.c.size, -1.0), qp.P, qp.Aeq[:0], qp.beq[:0], qp.G[:0], qp.h[:0],
        np.zeros(qp.c.size), np.full(qp.c.size, np.inf), qp.nd,
    )  # fmt: skip


def test_highs_reports_other_ends_as_solver_errors() -> None:
    unbounded = _unbounded(_random_lp(2))
    with pytest.raises(SolverError):
        backends._highs(unbounded)
    with pytest.raises(SolverError):
        backends._highs_linprog(unbounded)


def test_highs_is_silent_and_solves_windows_side_by_side(capfd: pytest.CaptureFixture[str]) -> None:
    from concurrent.futures import ThreadPoolExecutor

    stages = [_random_window(seed)[0] for seed in range(12)]
    one = [solve_stage(st, "highs") for st in stages]
    with ThreadPoolExecutor(4) as pool:
        many = list(pool.map(lambda st: solve_stage(st, "highs"), stages * 3))
    for d, ref in zip(many, one * 3, strict=True):
        assert d is not None and ref is not None
        np.testing.assert_array_equal(d, ref)
    out, err = capfd.readouterr()  # file-descriptor level: HiGHS logs from C++
    assert out == "" and err == ""


def test_clarabel_without_refinement_meets_the_refined_optimum() -> None:
    """The unrefined first run is accepted only as Solved at the same tolerances: its phase-1
    value equals the refined run's and that of cvxpy's own encoding of the stage to 1e-9."""
    for seed in range(3):
        stage, _, _ = _random_window(200 + seed)
        rng = np.random.default_rng(seed)
        r = stage.beq + rng.normal(size=stage.beq.size) * 0.02
        lsq = Stage(
            stage.K, stage.n, None, sp.csr_matrix(stage.Aeq), r,
            sp.csr_matrix((0, stage.K * stage.n)), np.zeros(0), stage.G, stage.h,
            stage.lb, stage.ub,
        )  # fmt: skip
        qp = backends.to_sparse_qp(lsq, normal=True)
        plain = backends._clarabel_run(qp, refine=False)
        refined = backends._clarabel_run(qp, refine=True)
        ref = solve_stage(lsq, "cvxpy")
        assert plain is not None and refined is not None and ref is not None
        f = [float(np.sum((lsq.R @ z[: qp.nd] - r) ** 2)) for z in (plain, refined, ref)]
        assert abs(f[0] - f[1]) <= 1e-9 * f[1] + 1e-14
        assert abs(f[0] - f[2]) <= 1e-9 * f[2] + 1e-14


def test_clarabel_verdicts_of_the_unrefined_run_are_confirmed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Inaccurate or infeasible without refinement: the refined run decides."""
    calls: list[bool] = []
    answer = np.arange(3.0)

    def fake(qp: SparseQP, refine: bool) -> np.ndarray | None:
        calls.append(refine)
        if not refine:
            if mode == "inaccurate":
                raise backends._InaccurateError("unrefined run inaccurate")
            return None if mode == "infeasible" else answer + 1
        return answer

    monkeypatch.setattr(backends, "_clarabel_run", fake)
    qp = None  # not looked at by the fake
    for mode, expected in (("inaccurate", answer), ("infeasible", answer), ("ok", answer + 1)):
        calls.clear()
        z = backends._clarabel(qp)  # type: ignore[arg-type]
        assert z is not None and z.tolist() == expected.tolist(), mode
        assert calls == ([False, True] if mode != "ok" else [False]), mode


@pytest.mark.parametrize("seed", range(8))
def test_clarabel_data_is_the_stacked_matrices_entry_for_entry(seed: int) -> None:
    """Clarabel's inputs written straight into arrays are scipy's vstack / triu, array for
    array (the solver then sees the same problem bit for bit), also with infinite bounds and
    without equalities; non-canonical inputs go through scipy itself."""
    rng = np.random.default_rng(seed)
    v = int(rng.integers(5, 60))
    R = sp.random(int(rng.integers(3, 40)), v, density=0.2, random_state=rng, format="csr")
    G = sp.random(int(rng.integers(0, 30)), v, density=0.1, random_state=rng, format="csr")
    q = int(rng.integers(0, 3)) * int(rng.integers(1, 6))
    Aeq = sp.random(q, v, density=0.3, random_state=rng, format="csr")
    lb = np.where(rng.random(v) < 0.4, -np.inf, -rng.random(v))
    ub = np.where(rng.random(v) < 0.4, np.inf, rng.random(v))
    stage = Stage(v, 1, None, R, rng.normal(size=R.shape[0]), Aeq, rng.normal(size=q), G,
                  rng.normal(size=G.shape[0]), lb, ub)  # fmt: skip
    qp = backends.to_sparse_qp(stage, normal=True)
    # unsorted indices (not canonical): the scipy path, with the same result
    unsorted = sp.csr_matrix((np.array([2.0, -1.0]), np.array([v - 1, 0]), np.array([0, 2])),
                             shape=(1, v))  # fmt: skip
    assert not unsorted.has_canonical_format
    variants = [qp, SparseQP(qp.c, qp.P, qp.Aeq, qp.beq, unsorted, np.ones(1), qp.lb, qp.ub,
                             qp.nd)]  # fmt: skip
    for this in variants:
        brows, bh = backends._bound_rows(this)
        want_A = sp.vstack([this.Aeq, this.G, brows], format="csc")
        want_P = sp.triu(this.P, format="csc")
        A, b, P = backends._clarabel_data(this)
        for got, want in ((A, want_A), (P, want_P)):
            assert got.shape == want.shape
            assert np.array_equal(got.indptr, want.indptr)
            assert np.array_equal(got.indices, want.indices)
            assert np.array_equal(got.data, want.data)
        assert np.array_equal(b, np.concatenate([this.beq, this.h, bh]))


@pytest.mark.skipif(backends._hcore is None, reason="scipy's HiGHS bindings not found")
@pytest.mark.parametrize("seed", range(10))
def test_large_l1_stages_in_split_variables_meet_the_epigraph_optimum(seed: int) -> None:
    """Stages of SPLIT_FORM_MIN+ variables go to HiGHS as d = p - m: the optimal value of the
    epigraph LP (linprog), every constraint, and boxes that leave 0 out (lb > 0, ub < 0)."""
    stage, _, _ = _random_window(seed, K=int(np.random.default_rng(seed).integers(110, 160)))
    v = stage.K * stage.n
    assert v >= backends.SPLIT_FORM_MIN
    lb, ub = stage.lb.copy(), stage.ub.copy()
    pos = np.flatnonzero(lb > 0)[:3]
    neg = np.flatnonzero(ub < 0)[:3]
    assert pos.size or neg.size  # the box cases are exercised
    stage = Stage(stage.K, stage.n, stage.weights, None, None, stage.Aeq, stage.beq, stage.G,
                  stage.h, lb, ub)  # fmt: skip
    ref = backends._highs_linprog(backends.to_sparse_qp(stage))
    assert ref is not None
    d = solve_stage(stage, "highs")
    assert d is not None
    f_ref = _l1(stage, ref[:v])
    assert _l1(stage, d) == pytest.approx(f_ref, rel=1e-9, abs=1e-12)
    assert np.all(stage.G @ d <= stage.h + 1e-9)
    np.testing.assert_allclose(stage.Aeq @ d, stage.beq, atol=1e-9)
    assert np.all(d >= stage.lb) and np.all(d <= stage.ub)
    # an infeasible one stays infeasible
    bad_beq = stage.beq.copy()
    bad_beq[0] += 1e3 * (1.0 + abs(bad_beq[0]))
    bad = Stage(stage.K, stage.n, stage.weights, None, None, stage.Aeq, bad_beq, stage.G,
                stage.h, lb, ub)  # fmt: skip
    assert solve_stage(bad, "highs") is None


def test_highs_object_reused_gives_what_a_fresh_one_gives() -> None:
    """One Highs object per thread, its model cleared between LPs: the same vertices as a new
    object per LP, whatever was solved on it before (here: other windows, infeasible ones and
    both presolve settings, in a shuffled order)."""
    stages = [_random_window(seed)[0] for seed in range(12)]
    stages += [_random_window(seed, K=60)[0] for seed in range(3)]
    pinned = stages[0]  # every variable pinned away from the equalities' solutions
    stages.append(replace(pinned, lb=pinned.lb + 1.0, ub=pinned.lb + 1.0))

    def fresh(stage: Stage) -> np.ndarray | None:
        backends._HIGHS_OBJECTS.__dict__.clear()
        return solve_stage(stage, "highs")

    ref = [fresh(s) for s in stages]
    assert ref[-1] is None and all(r is not None for r in ref[:-1])
    backends._HIGHS_OBJECTS.__dict__.clear()
    order = list(range(len(stages))) * 2
    np.random.default_rng(0).shuffle(order)
    for i in order:
        got = solve_stage(stages[i], "highs")
        assert (got is None) == (ref[i] is None)
        if got is not None:
            assert np.array_equal(got, ref[i])
    assert backends._HIGHS_OBJECTS.__dict__  # the objects were kept


@pytest.mark.skipif(backends._hcore is None, reason="scipy's HiGHS bindings not found")
def test_split_stages_try_without_presolve_and_leave_other_ends_to_presolve(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A split-form stage is first solved without presolve, and only that run's optimum is
    taken: any other end (here forced, as HiGHS's "Unknown" on a face pass) goes to HiGHS with
    presolve, whose answer is the stage's; above NO_PRESOLVE_FIRST_MAX presolve goes first."""
    stage, _, _ = _random_window(3, K=140)
    v = stage.K * stage.n
    assert backends.SPLIT_FORM_MIN <= v <= backends.NO_PRESOLVE_FIRST_MAX
    calls: list[tuple[bool, bool]] = []
    real = backends._run_highs

    def record(*args: object, presolve: bool = True, optimal_only: bool = False) -> object:
        calls.append((presolve, optimal_only))
        return real(*args, presolve=presolve, optimal_only=optimal_only)  # type: ignore[arg-type]

    monkeypatch.setattr(backends, "_run_highs", record)
    first = solve_stage(stage, "highs")
    assert calls == [(False, True)] and first is not None
    z_on = real(*backends._split_columns(stage))
    assert z_on is not None
    with_presolve = backends._clip(z_on[:v] - z_on[v:], stage)
    assert _l1(stage, first) == pytest.approx(_l1(stage, with_presolve), rel=1e-9, abs=1e-12)

    calls.clear()

    def fail_first(*args: object, presolve: bool = True, optimal_only: bool = False) -> object:
        calls.append((presolve, optimal_only))
        if optimal_only:
            return None  # as a run that ended other than optimal
        return real(*args, presolve=presolve)  # type: ignore[arg-type]

    monkeypatch.setattr(backends, "_run_highs", fail_first)
    got = solve_stage(stage, "highs")
    assert calls == [(False, True), (True, False)]
    assert got is not None and np.array_equal(got, with_presolve)

    calls.clear()
    monkeypatch.setattr(backends, "_run_highs", record)
    monkeypatch.setattr(backends, "NO_PRESOLVE_FIRST_MAX", v - 1)
    big = solve_stage(stage, "highs")
    assert calls == [(True, False)] and big is not None and np.array_equal(big, with_presolve)


@pytest.mark.skipif(backends._hcore is None, reason="scipy's HiGHS bindings not found")
def test_highs_optimal_only_returns_none_for_every_other_end() -> None:
    def run(qp: SparseQP) -> np.ndarray | None:  # as `_highs` passes it, optimum only
        s = qp.G.shape[0]
        return backends._run_highs(
            qp.c, sp.vstack([qp.G, qp.Aeq], format="csc"),
            np.concatenate([np.full(s, -np.inf), qp.beq]), np.concatenate([qp.h, qp.beq]),
            qp.lb, qp.ub, optimal_only=True,
        )  # fmt: skip

    assert run(_unbounded(_random_lp(2))) is None
    assert run(_random_lp(1, infeasible=True)) is None
    good = _random_lp(2)
    z = run(good)
    ref = backends._highs(good)
    assert z is not None and ref is not None and np.array_equal(z, ref)


@pytest.mark.skipif(backends._hcore is None, reason="scipy's HiGHS bindings not found")
@pytest.mark.parametrize("seed", range(6))
def test_split_form_is_g_and_aeq_with_their_negations(seed: int) -> None:
    """The split LP's rows are [G -G; Aeq -Aeq] (sorted, row-wise), and HiGHS solves a
    model passed row-wise to the vertex it finds for the same model passed column-wise."""
    stage, _, _ = _random_window(seed, K=int(np.random.default_rng(seed).integers(110, 160)))
    v = stage.K * stage.n
    c, A, row_lo, row_up, lb, ub = backends._split_columns(stage)
    GA = sp.vstack([stage.G, stage.Aeq], format="csr")
    want = sp.hstack([GA, -GA], format="csr")
    want.sort_indices()
    assert A.format == "csr" and A.shape == (GA.shape[0], 2 * v)
    for got, ref in [(A.indptr, want.indptr), (A.indices, want.indices), (A.data, want.data)]:
        np.testing.assert_array_equal(got, ref)
    for presolve in (True, False):
        rowwise = backends._run_highs(c, A, row_lo, row_up, lb, ub, presolve=presolve)
        colwise = backends._run_highs(c, A.tocsc(), row_lo, row_up, lb, ub, presolve=presolve)
        assert rowwise is not None and colwise is not None
        assert np.array_equal(rowwise, colwise)
    with pytest.raises(ValueError):
        backends._run_highs(c, A.tocoo(), row_lo, row_up, lb, ub)
