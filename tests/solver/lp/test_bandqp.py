"""The banded interior-point method of the least-squares stages (`solver.lp.bandqp`): the same
optimum as Clarabel on the generic sparse form and as cvxpy's own encoding, its inputs left as
they were, and None (Clarabel decides) for whatever it does not cover."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import scipy.sparse as sp

import solver.lp.backends as backends
from solver.lp import _bandqp, bandqp
from solver.lp.backends import Stage, solve_stage


def _chain_stage(seed: int, K: int = 120, n: int = 3, long_link: bool = True,
                 hold_run: int = 25) -> Stage:  # fmt: skip
    """A phase-1 stage shaped like a window's after the chain reduction: K points of n axes
    (variable k * n + i), least-squares rows per point over two of its axes, per axis a chain
    of rules between consecutive points (one-sided, two-sided, none), a run of holds on axis 1
    (x_k+1 = x_k: merged into one variable that reaches every point of the run), optionally a
    rule between the first and the last point of axis 0 (a long link), and bounds; all built
    around a point x* that meets them, with a target the rules keep it from reaching."""
    rng = np.random.default_rng(seed)
    v = K * n
    x = rng.normal(scale=0.3, size=(K, n))
    h0 = K // 3
    x[h0 : h0 + hold_run + 1, 1] = x[h0, 1]
    x = x.reshape(-1)
    rrows, rcols, rvals, target = [], [], [], []
    row = 0
    for k in range(K):
        if k % 7 == 3:
            continue  # a point without cost
        for _ in range(int(rng.integers(1, 4))):
            for i in (0, 1) if k % 2 else (1, 2):
                rrows.append(row)
                rcols.append(k * n + i)
                rvals.append(float(rng.normal(scale=50.0)))
            target.append(float(rng.normal(scale=2.0)))
            row += 1
    R = sp.csr_matrix((rvals, (rrows, rcols)), shape=(row, v))
    grows, gcols, gvals, h = [], [], [], []
    hrows, hcols, hvals = [], [], []
    g = 0
    e = 0
    for i in range(n):
        for k in range(K - 1):
            a, b = k * n + i, (k + 1) * n + i
            diff = x[b] - x[a]
            if i == 1 and h0 <= k < h0 + hold_run:
                s = float(rng.choice([1.0, -1.0]))
                hrows += [e, e]
                hcols += [a, b]
                hvals += [s, -s]
                e += 1
                continue
            kind = k % 3
            if kind == 0:  # one-sided: the step keeps the side x* is on
                s = 1.0 if diff >= 0 else -1.0
                grows += [g, g]
                gcols += [a, b]
                gvals += [s, -s]
                h.append(-s * diff + float(rng.uniform(0.0, 0.05)))
                g += 1
            elif kind == 1:  # two-sided
                for s in (1.0, -1.0):
                    grows += [g, g]
                    gcols += [a, b]
                    gvals += [s, -s]
                    h.append(-s * diff + float(rng.uniform(0.01, 0.2)))
                    g += 1
    if long_link:
        a, b = 0, (K - 1) * n
        grows += [g, g]
        gcols += [a, b]
        gvals += [-1.0, 1.0]
        h.append(x[b] - x[a] + 0.1)
        g += 1
    G = sp.csr_matrix((gvals, (grows, gcols)), shape=(g, v))
    H = sp.csr_matrix((hvals, (hrows, hcols)), shape=(e, v))
    lb = np.full(v, -np.inf)
    ub = np.full(v, np.inf)
    some = rng.random(v) < 0.3
    lb[some] = x[some] - rng.uniform(0.01, 0.5, some.sum())
    other = rng.random(v) < 0.3
    ub[other] = x[other] + rng.uniform(0.01, 0.5, other.sum())
    return Stage(K, n, None, R, np.array(target), H, np.zeros(e), G, np.array(h), lb, ub)


def _objective(stage: Stage, x: np.ndarray) -> float:
    assert stage.R is not None and stage.r is not None
    res = stage.R @ x - stage.r
    return float(res @ res)


def _violation(stage: Stage, x: np.ndarray) -> float:
    return max(float(np.max(stage.G @ x - stage.h, initial=0.0)),
               float(np.max(np.abs(stage.Aeq @ x - stage.beq), initial=0.0)),
               float(np.max(stage.lb - x)), float(np.max(x - stage.ub)))  # fmt: skip


def _banded(stage: Stage) -> np.ndarray | None:
    assert stage.R is not None and stage.r is not None
    return bandqp.solve_lsq(stage.R, stage.r, stage.Aeq, stage.beq, stage.G, stage.h,
                            stage.lb, stage.ub)  # fmt: skip


def test_answers_most_chain_stages() -> None:
    """Where the method does not converge the caller goes to Clarabel, which is slower but
    right; on these random stages it converges on 36 of 40 (the bench's face windows: all)."""
    answered = sum(_banded(_chain_stage(seed)) is not None for seed in range(40))
    assert answered >= 34


@pytest.mark.parametrize("seed", range(12))
def test_same_optimum_as_clarabel_and_cvxpy(seed: int) -> None:
    stage = _chain_stage(seed)
    x = _banded(stage)
    if x is None:
        return  # not answered: counted by test_answers_most_chain_stages
    ref = backends._solve_general(stage, "clarabel")
    assert ref is not None
    f, f_ref = _objective(stage, x), _objective(stage, ref)
    assert f_ref > 1.0  # the rules bind: not the unconstrained optimum
    assert abs(f - f_ref) <= 1e-9 * f_ref
    assert _violation(stage, x) <= 1e-9
    # the residual vector R x - r is unique (strictly convex in R x)
    assert stage.R is not None
    np.testing.assert_allclose(stage.R @ x, stage.R @ ref, atol=1e-6 * np.abs(stage.r).max())
    cv = solve_stage(stage, "cvxpy")
    assert cv is not None
    assert abs(f - _objective(stage, cv)) <= 1e-6 * f


def test_hubs_and_band() -> None:
    """The merged hold run and the long link become hubs; everything else lies in the band."""
    stage = _chain_stage(3)
    assert stage.R is not None and stage.r is not None
    b = bandqp.prepare(stage.R, stage.r, stage.Aeq, stage.beq, stage.G, stage.h, stage.lb,
                       stage.ub)  # fmt: skip
    assert b is not None
    assert 1 <= b.c.size - b.nb <= 4
    assert b.bw <= bandqp.BAND
    # without them: a plain band
    plain = _chain_stage(3, long_link=False, hold_run=0)
    assert plain.R is not None and plain.r is not None
    bp = bandqp.prepare(plain.R, plain.r, plain.Aeq, plain.beq, plain.G, plain.h, plain.lb,
                        plain.ub)  # fmt: skip
    assert bp is not None and bp.nb == bp.c.size


def test_inputs_left_as_they_were() -> None:
    """A hold run merges variables of one residual row: the merged rows' duplicates are
    summed in a copy, not in the caller's matrix (once they were, in place). Checked on
    several stages, answered or not (the data is prepared either way), most of them answered."""
    answered = 0
    for seed in range(6):
        stage = _chain_stage(seed)
        before = copy.deepcopy(stage)
        answered += _banded(stage) is not None
        for name in ("R", "Aeq", "G"):
            a, b = getattr(stage, name), getattr(before, name)
            assert (a != b).nnz == 0 and np.array_equal(a.indptr, b.indptr)
            assert np.array_equal(a.indices, b.indices) and np.array_equal(a.data, b.data)
        for name in ("r", "beq", "h", "lb", "ub"):
            assert np.array_equal(getattr(stage, name), getattr(before, name))
    assert answered >= 4


def test_solve_stage_uses_it_on_highs(monkeypatch: pytest.MonkeyPatch) -> None:
    stage = _chain_stage(1)
    calls: list[bool] = []
    real = bandqp.solve_lsq

    def counted(*args: object) -> np.ndarray | None:
        out = real(*args)  # type: ignore[arg-type]
        calls.append(out is not None)
        return out

    monkeypatch.setattr(bandqp, "solve_lsq", counted)
    x = solve_stage(stage, "highs")
    assert calls == [True]
    ref = solve_stage(stage, "clarabel")  # the reference backend stays Clarabel alone
    assert calls == [True]
    assert x is not None and ref is not None
    assert abs(_objective(stage, x) - _objective(stage, ref)) <= 1e-9 * _objective(stage, ref)


def test_not_covered_goes_to_clarabel() -> None:
    stage = _chain_stage(2)
    assert stage.R is not None and stage.r is not None
    # a pinned variable
    lb, ub = stage.lb.copy(), stage.ub.copy()
    lb[5] = ub[5] = 0.1
    assert bandqp.prepare(stage.R, stage.r, stage.Aeq, stage.beq, stage.G, stage.h, lb,
                          ub) is None  # fmt: skip
    # a hold with an offset, a row of three variables
    g = stage.beq.copy()
    g[0] = 0.5
    assert bandqp.prepare(stage.R, stage.r, stage.Aeq, g, stage.G, stage.h, stage.lb,
                          stage.ub) is None  # fmt: skip
    G3 = sp.vstack([stage.G, sp.csr_matrix(([1.0, 1.0, 1.0], ([0, 0, 0], [0, 4, 8])),
                                           shape=(1, stage.G.shape[1]))], format="csr")  # fmt: skip
    h3 = np.append(stage.h, 10.0)
    assert bandqp.prepare(stage.R, stage.r, stage.Aeq, stage.beq, G3, h3, stage.lb,
                          stage.ub) is None  # fmt: skip


def test_too_many_hubs(monkeypatch: pytest.MonkeyPatch) -> None:
    stage = _chain_stage(4)
    monkeypatch.setattr(bandqp, "MAX_HUBS", 0)
    assert _banded(stage) is None
    assert solve_stage(stage, "highs") is not None  # Clarabel answers


def test_infeasible_stage_is_not_answered() -> None:
    """Rules that contradict the bounds: no answer from the method; Clarabel says infeasible."""
    stage = _chain_stage(6, long_link=False)
    lb = stage.lb.copy()
    ub = stage.ub.copy()
    # axis 0 at point 0 above 5, at point 1 below -5, and a rule x_1 - x_0 >= -1 there
    lb[0], ub[0] = 5.0, np.inf
    lb[3], ub[3] = -np.inf, -5.0
    G = sp.vstack([stage.G, sp.csr_matrix(([1.0, -1.0], ([0, 0], [0, 3])),
                                          shape=(1, stage.G.shape[1]))], format="csr")  # fmt: skip
    bad = Stage(stage.K, stage.n, None, stage.R, stage.r, stage.Aeq, stage.beq, G,
                np.append(stage.h, 1.0), lb, ub)  # fmt: skip
    assert _banded(bad) is None
    assert solve_stage(bad, "highs") is None


def test_kernel_rejects_entries_outside_the_band() -> None:
    """The compiled kernel checks indices itself: a P entry beyond the band is an error, not
    a write outside its arrays."""
    n = 10
    y = np.zeros(n)
    pr = np.array([9], dtype=np.int64)
    pc = np.array([0], dtype=np.int64)
    pv = np.array([1.0])
    ci = np.array([[0, 1]], dtype=np.int64)
    cv = np.array([[1.0, -1.0]])
    with pytest.raises(ValueError, match="band"):
        _bandqp.solve(pr, pc, pv, ci, cv, np.ones(1), np.ones(n), n, 2, 1e-12, 1e-12, 0.0, 10, y,
                      1e-13, 1e-10)  # fmt: skip
    with pytest.raises(ValueError, match="band or range"):
        _bandqp.solve(pr[:0], pc[:0], pv[:0], np.array([[0, 12]], dtype=np.int64), cv,
                      np.ones(1), np.ones(n), n, 2, 1e-12, 1e-12, 0.0, 10, y, 1e-13,
                      1e-10)  # fmt: skip


def test_normal_entries_against_scipy() -> None:
    """2 R^T R and -2 R^T r over merged groups, against scipy's product of the merged R; the
    groups put two entries of one row together (those pairs count twice on the diagonal)."""
    rng = np.random.default_rng(11)
    v, ng = 40, 25
    R = sp.random(60, v, density=0.08, random_state=3, format="csr")
    r = rng.normal(size=60)
    group = rng.integers(0, ng, size=v).astype(np.int64)
    rows, cols, vals, c = bandqp._normal_entries(R, r, group, ng)
    assert np.all(rows >= cols)
    P = sp.coo_matrix((vals, (rows, cols)), shape=(ng, ng)).toarray()
    P = P + np.tril(P, -1).T
    T = sp.csr_matrix((np.ones(v), (np.arange(v), group)), shape=(v, ng))
    Ry = R @ T
    np.testing.assert_allclose(P, (2.0 * (Ry.T @ Ry)).toarray(), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(c, -2.0 * (Ry.T @ r), rtol=1e-13, atol=1e-13)
    # a row with two entries in one group exists here
    same = [len(set(group[R.indices[R.indptr[q]:R.indptr[q + 1]]]))
            < R.indptr[q + 1] - R.indptr[q] for q in range(R.shape[0])]  # fmt: skip
    assert any(same)


def test_join_against_connected_components() -> None:
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(5)
    v = 200
    pairs = rng.integers(0, v, size=(120, 2)).astype(np.int64)
    label = np.arange(v, dtype=np.int64)
    _bandqp.join(pairs, label)
    link = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(v, v))
    _, ref = connected_components(link, directed=False)
    for k in range(v):  # the same sets, each labelled by its smallest member
        members = np.flatnonzero(ref == ref[k])
        assert label[k] == members.min()
    with pytest.raises(ValueError, match="out of range"):
        _bandqp.join(np.array([[0, v]], dtype=np.int64), np.arange(v, dtype=np.int64))


def _layout_numpy(P_row: np.ndarray, P_col: np.ndarray, P_val: np.ndarray, ci: np.ndarray,
                  ny: int, band: int, max_hubs: int):  # type: ignore[no-untyped-def]  # fmt: skip
    """The hub choice, band and numbering as `prepare` made them in numpy (the reference)."""
    two = ci[:, 1] >= 0
    pi = np.concatenate([P_row, ci[two, 0]])
    pj = np.concatenate([P_col, ci[two, 1]])
    hub = np.zeros(ny, dtype=bool)
    span = np.abs(pi - pj)
    long = np.flatnonzero(span > band)
    fi, fj = pi[long], pj[long]
    while True:
        far = ~hub[fi] & ~hub[fj]
        if not far.any():
            break
        if hub.sum() >= max_hubs:
            return None
        count = np.bincount(np.concatenate([fi[far], fj[far]]), minlength=ny)
        hub[np.argmax(count)] = True
    near = ~hub[pi] & ~hub[pj]
    bw = int(np.max(span[near], initial=0))
    perm = np.empty(ny, dtype=np.int64)
    nb = int(ny - hub.sum())
    perm[~hub] = np.arange(nb)
    perm[hub] = nb + np.arange(ny - nb)
    pr, pc = perm[P_row], perm[P_col]
    swap = pr < pc
    pr, pc = np.where(swap, pc, pr), np.where(swap, pr, pc)
    ci_out = np.where(ci >= 0, perm[np.maximum(ci, 0)], -1)
    on_diag = P_row == P_col
    scale = float(np.max(np.bincount(P_row[on_diag], weights=P_val[on_diag], minlength=1)))
    return nb, bw, scale, pr, pc, ci_out, perm


@pytest.mark.parametrize("seed", range(25))
def test_layout_is_the_numpy_choice(seed: int) -> None:
    """`_bandqp.layout` against the numpy form it replaced: the same hubs (ties to the first
    variable), band, numbering, renumbered entries and scale; too many hubs refused."""
    rng = np.random.default_rng(seed)
    ny = int(rng.integers(2, 300))
    p = int(rng.integers(1, 4 * ny))
    a = rng.integers(0, ny, p)
    b = np.clip(a - rng.integers(0, 6, p), 0, None)  # mostly near the diagonal
    far = rng.random(p) < 0.02  # a few long couplings
    b[far] = rng.integers(0, ny, int(far.sum()))
    P_row, P_col = np.maximum(a, b), np.minimum(a, b)
    P_val = rng.normal(size=p)
    m = int(rng.integers(1, 2 * ny))
    ci = np.stack([rng.integers(0, ny, m), rng.integers(-1, ny, m)], axis=1)
    ci[ci[:, 0] == ci[:, 1], 1] = -1
    for max_hubs in (24, 1):
        ref = _layout_numpy(P_row, P_col, P_val, ci, ny, bandqp.BAND, max_hubs)
        pr, pc = np.empty(p, dtype=np.int64), np.empty(p, dtype=np.int64)
        ci_out, perm = np.empty_like(ci), np.empty(ny, dtype=np.int64)
        status, nb, bw, scale = _bandqp.layout(P_row, P_col, P_val, ci, ny, bandqp.BAND,
                                               max_hubs, pr, pc, ci_out, perm)  # fmt: skip
        if ref is None:
            assert status == 1
            continue
        assert status == 0
        assert (nb, bw) == ref[:2] and (scale == ref[2] or (np.isnan(scale) and np.isnan(ref[2])))
        for got, want in zip((pr, pc, ci_out, perm), ref[3:], strict=True):
            assert np.array_equal(got, want)


def test_layout_refuses_bad_indices() -> None:
    out = (np.empty(1, dtype=np.int64), np.empty(1, dtype=np.int64),
           np.empty((1, 2), dtype=np.int64), np.empty(3, dtype=np.int64))  # fmt: skip
    ci = np.array([[0, 1]])
    with pytest.raises(ValueError):  # row < col
        _bandqp.layout(np.array([0]), np.array([1]), np.ones(1), ci, 3, 8, 24, *out)
    with pytest.raises(ValueError):  # beyond ny
        _bandqp.layout(np.array([3]), np.array([0]), np.ones(1), ci, 3, 8, 24, *out)
    with pytest.raises(ValueError):
        _bandqp.layout(np.array([1]), np.array([0]), np.ones(1), np.array([[0, 5]]), 3, 8, 24,
                       *out)  # fmt: skip
