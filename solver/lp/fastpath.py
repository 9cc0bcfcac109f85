"""Exact per-point LP optimum by vectorized enumeration of basic solutions (no Python loop).

Per point k we solve   min sum_i w_i |delta_i|   s.t.   S A delta = S b   (S = diag(row_scale)),
ignoring bounds and direction constraints (the caller checks them afterwards).

With y = w * delta and M = S A / w the problem is  min ||y||_1  s.t.  M y = S b.  An LP's optimum,
when it exists, is attained at a vertex, and the vertices of {y : M y = c} intersected with the
orthants are the basic solutions: choose r = rank(M) columns B, solve M_B y_B = c, y_rest = 0.
So the optimum is the basic solution of least 1-norm, found by enumerating all C(n, r) <= 20
bases, batched over the points.

Rank-deficient points (kinematic singularity, an all-zero row, ...) are first replaced by their
r-row full-rank projection  Sigma_r V_r^T y = U_r^T S b  (SVD M = U Sigma V^T). Its solution set is
exactly the least-squares set of  S A delta ~ S b, so the same enumeration then gives the relaxed
lexicographic optimum (smallest scaled residual, then smallest weighted 1-norm).

Rank: number of singular values > max(rank_tol * sigma_max, sigma_floor): relative to the point's
largest one (numerical rank), and absolute in the scaled metric (compensability: a direction
with sigma < sigma_floor needs a weighted correction over 1 / sigma_floor times the scaled error
it cancels, so it is treated as singular and left, not forced).
The SVD is the slow part (about 5 us per point), so full row rank is first certified cheaply:
sigma_min^2 / sigma_max^2 >= det(M M^T) / ||M||_F^(2m) and sigma_min^2 >= det(M M^T) /
||M||_F^(2(m-1)); points whose bounds exceed CERTIFY_RATIO^2 and sigma_floor^2 skip the SVD.
Only the rest are decomposed.

All of that depends on A only: `factorize` does it once, `solve_factored` then solves for any
right-hand side (the compensation's steps keep the nominal Jacobian, so one factorization
serves the chord step and both constrained solves). It also keeps each point's optimal basis:
with M unchanged, a basis whose solution had no zero keeps its dual certificate as long as the
new solution has the same signs, so the next solve checks that first (one r x r solve) and
enumerates only where the signs changed.
"""

from __future__ import annotations

import contextlib
import itertools
from dataclasses import dataclass, field

import numpy as np

from solver.threads import thread_map

try:  # the compiled per-point enumeration and SVD (solver/lp/_basic.c, _svd.c); numpy else
    from solver.lp import _basic, _svd  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only in an unbuilt source tree
    _basic = _svd = None

# sigma_min / sigma_max lower bound above which full row rank is certified without an SVD.
# Well above rank_tol (1e-9) so that rounding in det(M M^T) cannot certify a singular point.
CERTIFY_RATIO = 1e-5
# Bases with |det| below this fraction of the point's best |det| are treated as singular:
# Cauchy-Binet guarantees max |det| >= sqrt(det(M M^T) / C(n, r)), so a singular-looking basis
# next to a good one would only give huge (never optimal) corrections or NaNs.
BASIS_DET_RATIO = 1e-12
# Points per batch: keeps the (points, bases, r, r) stacks inside cache-friendly sizes.
CHUNK = 16384


def _positions_in(sorted_idx: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which entries of idx are in sorted_idx (sorted, unique), and where: hit (len(idx),)
    bool and pos (len(idx),) int, the position in sorted_idx wherever hit."""
    if not sorted_idx.size:
        return np.zeros(len(idx), dtype=bool), np.zeros(len(idx), dtype=np.intp)
    pos = np.minimum(np.searchsorted(sorted_idx, idx), sorted_idx.size - 1)
    hit: np.ndarray = sorted_idx[pos] == idx
    return hit, pos


class ReducedRows:
    """E (N, m, n) of a FastResult without storing it for any point.

    Each point's system is solved on its nonzero rows only (`pattern`, a bit mask per point: a
    process' unused rows are zero), and E_k lists the reduced rows first. A point whose system
    has certified full row rank has E_k = (S A_k)[its rows]; the others (SVD-reduced or
    row-selected) have E_k = T_k (S A_k) with their map T_k (m, m) from S b to the reduced
    right-hand side (U_r^T for an SVD-reduced point: Sigma_r V_r^T W = U_r^T S A; a selection
    for a row-selected one). Both are built from A when asked for. Indexing with an int array
    gives (K, m, n).
    """

    def __init__(
        self,
        A: np.ndarray,
        S: np.ndarray,
        pattern: np.ndarray,
        special: np.ndarray,
        maps: np.ndarray,
    ):  # maps: (len(special), r, m), r <= m
        self._A, self._S, self._pattern = A, S, pattern
        self._special = special  # sorted point indices
        self._maps = maps
        self.shape = A.shape

    @property
    def special(self) -> np.ndarray:
        """(Ns,) sorted indices of the points with a map."""
        return self._special

    def special_rows(self, pos: np.ndarray) -> np.ndarray:
        """(len(pos), m, n) the rows of the special points special[pos]."""
        SA = self._S[None, :, None] * self._A[self._special[pos]]
        out = np.zeros(SA.shape)
        # batched matmul: 5x faster than the equivalent einsum on these (r x m)(m x n) stacks
        out[:, : self._maps.shape[1]] = np.matmul(self._maps[pos], SA)
        return out

    def __getitem__(self, idx: np.ndarray) -> np.ndarray:
        idx = np.asarray(idx)
        m = self.shape[1]
        out = np.zeros((idx.size, m, self.shape[2]))
        pat = self._pattern[idx]
        for code in np.unique(pat).tolist():
            sel = np.flatnonzero(pat == code)
            rows = _pattern_rows(code, m)
            out[sel, : rows.size] = self._S[rows][None, :, None] * self._A[idx[sel]][:, rows]
        hit, pos = _positions_in(self._special, idx)
        if hit.any():
            out[hit] = self.special_rows(pos[hit])
        return out


def _pattern_rows(code: int, m: int) -> np.ndarray:
    return np.flatnonzero((code >> np.arange(m)) & 1)


@dataclass
class FastResult:
    """Per-point unconstrained optimum and the reduced systems for the general solver.

    delta: (N, n) basic optimum (internal units).
    rank: (N,) int, numerical rank of S A / w.
    E: (N, m, n) full-row-rank reduced rows (scaled units, rows beyond rank are zero):
        E[k, :rank] delta = f[k, :rank] describes the least-squares set of point k
        (a ReducedRows: index it with point indices).
    f: (N, m) reduced right-hand side (an array, or a ReducedRHS computing it when indexed).
    """

    delta: np.ndarray
    rank: np.ndarray
    E: ReducedRows
    f: np.ndarray | ReducedRHS


def _det_solve(Bm: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """det and solution of stacked small systems Bm x = rhs.

    Bm: (..., r, r), rhs: (..., r). Returns det (...,) and x (..., r); x is inf where det == 0.
    r <= 3 uses closed forms (Cramer), which are ~10x faster than LAPACK on tiny stacks; the
    caller refines the chosen basis once, which recovers full accuracy.
    """
    r = Bm.shape[-1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if r == 1:
            det = Bm[..., 0, 0]
            num = rhs
        elif r == 2:
            a, b_ = Bm[..., 0, 0], Bm[..., 0, 1]
            c, d = Bm[..., 1, 0], Bm[..., 1, 1]
            det = a * d - b_ * c
            num = np.stack(
                (d * rhs[..., 0] - b_ * rhs[..., 1], a * rhs[..., 1] - c * rhs[..., 0]), -1
            )
        elif r == 3:
            c0, c1, c2 = Bm[..., :, 0], Bm[..., :, 1], Bm[..., :, 2]
            x12, x20, x01 = _cross(c1, c2), _cross(c2, c0), _cross(c0, c1)
            det = np.sum(c0 * x12, axis=-1)
            num = np.stack(
                (np.sum(rhs * x12, -1), np.sum(rhs * x20, -1), np.sum(rhs * x01, -1)), -1
            )
        else:
            det = np.linalg.det(Bm)
            bad = ~(np.abs(det) > 0)
            safe = np.where(bad[..., None, None], np.eye(r), Bm)
            x = np.linalg.solve(safe, rhs[..., None])[..., 0]
            x[bad] = np.inf
            return det, x
        x = num / det[..., None]
        x[det == 0] = np.inf
    return det, x


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross product of (..., 3) stacks (np.cross is several times slower on small stacks)."""
    return np.stack(
        (
            u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
            u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
            u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0],
        ),
        -1,
    )


def _best_basic(Mr: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-1-norm basic solution of Mr y = c, for full-row-rank stacks: all C(n, r) bases.

    Mr: (G, r, n) with r <= n, c: (G, r). Returns y (G, n), the chosen basis's columns (G, r)
    (-1 where there is none) and y on them (G, r).
    """
    G, r, n = Mr.shape
    if r == 0:
        return np.zeros((G, n)), np.zeros((G, 0), dtype=np.intp), np.zeros((G, 0))
    combos = np.array(list(itertools.combinations(range(n), r)), dtype=np.intp)  # (nb, r)
    # Per-basis arrays in (nb, ..., G) layout: reductions and masks run over contiguous rows.
    if r == 3:
        det, x = _rank3_bases(Mr, c, combos)
    elif r == 4:
        det, x = _rank4_bases(Mr, c, combos)
    else:
        d_, x_ = _det_solve(np.moveaxis(Mr[:, :, combos], 1, 2), c[:, None, :])
        det, x = np.ascontiguousarray(d_.T), np.ascontiguousarray(np.transpose(x_, (1, 2, 0)))
    absdet = np.abs(det)
    good = absdet > BASIS_DET_RATIO * absdet.max(axis=0)
    with np.errstate(invalid="ignore"):
        obj = np.abs(x).sum(axis=1)
    obj[~(good & np.isfinite(obj))] = np.inf
    best = np.argmin(obj, axis=0)
    rows = np.arange(G)
    cols = combos[best]  # (G, r)
    xb = _refined(Mr, c, cols, x[best, :, rows])
    y = np.zeros((G, n))
    y[rows[:, None], cols] = xb
    no_basis = ~np.isfinite(obj[best, rows])
    y[no_basis] = 0.0
    cols[no_basis] = -1
    return y, cols, xb


def _refined(Mr: np.ndarray, c: np.ndarray, cols: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """xb (G, r) after one step of iterative refinement on the bases cols (G, r) of Mr: Cramer's
    rule is not backward stable, one refinement makes the residual ~ machine precision."""
    sel = np.take_along_axis(Mr, cols[:, None, :], axis=2)  # (G, r, r) chosen basis
    corr = c - np.einsum("gij,gj->gi", sel, xb)
    dx = None
    if sel.shape[-1] > 3 and sel.shape[0]:
        # LAPACK's solve alone (no det: the bases were chosen with det != 0); only a stack
        # with an exactly singular matrix (a point without basis) needs the guarded path
        with contextlib.suppress(np.linalg.LinAlgError):
            dx = np.linalg.solve(sel, corr[..., None])[..., 0]
    if dx is None:
        _, dx = _det_solve(sel, corr)
    out: np.ndarray = xb + np.where(np.isfinite(dx), dx, 0.0)
    return out


def best_basic_from(
    Mr: np.ndarray, c: np.ndarray, cols: np.ndarray, signs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The least-1-norm basic solution (`_best_basic`), trying each point's previous optimal
    basis first.

    cols (G, r) int (-1: none) and signs (G, r) int8 of y on them: an optimal basis whose
    solution had no zero keeps a dual certificate that depends on Mr and the signs only, so
    with Mr unchanged the basis is still optimal wherever the new solution has the same signs
    (one r x r solve instead of all C(n, r)). The other points are enumerated.
    Returns y (G, n) and the bases and signs to try next time.

    The compiled kernel when built (the same rules, each basis solved by one arithmetic
    whichever path asks), else `best_basic_from_numpy`.
    """
    G, r, n = Mr.shape
    if _basic is None or n > 8:
        return best_basic_from_numpy(Mr, c, cols, signs)
    y = np.empty((G, n))
    cols_out = np.empty((G, r), dtype=np.int64)
    signs_out = np.empty((G, r), dtype=np.int8)
    _basic.best_basic(np.ascontiguousarray(Mr, dtype=float), np.ascontiguousarray(c, dtype=float),
                      np.ascontiguousarray(cols, dtype=np.int64),
                      np.ascontiguousarray(signs, dtype=np.int8), y, cols_out, signs_out,
                      BASIS_DET_RATIO)  # fmt: skip
    return y, cols_out.astype(np.intp, copy=False), signs_out


def best_basic_from_numpy(
    Mr: np.ndarray, c: np.ndarray, cols: np.ndarray, signs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`best_basic_from` in numpy (the reference of the compiled kernel)."""
    G, r, n = Mr.shape
    y = np.zeros((G, n))
    cols_out = np.full((G, r), -1, dtype=np.intp)
    signs_out = np.zeros((G, r), dtype=np.int8)
    done = np.zeros(G, dtype=bool)
    if r:
        cand = np.flatnonzero(np.all(cols >= 0, axis=1) & np.all(signs != 0, axis=1))
        if cand.size:
            cc = cols[cand]
            sel = np.take_along_axis(Mr[cand], cc[:, None, :], axis=2)
            if r == 4:  # as the enumeration computes it (`_rank4_bases`), bit for bit
                xb = np.ascontiguousarray(_rank4_bases(sel, c[cand], np.arange(4)[None, :])[1][0].T)
            else:
                _, xb = _det_solve(sel, c[cand])
            with np.errstate(invalid="ignore"):
                xb = _refined(Mr[cand], c[cand], cc, np.where(np.isfinite(xb), xb, 0.0))
                ok = np.all(np.sign(xb) == signs[cand], axis=1) & np.all(np.isfinite(xb), axis=1)
            k = cand[ok]
            y[k[:, None], cc[ok]] = xb[ok]
            cols_out[k] = cc[ok]
            signs_out[k] = signs[cand[ok]]
            done[k] = True
    rest = np.flatnonzero(~done)
    if rest.size:
        yr, cr, xr = _best_basic(Mr[rest], c[rest])
        y[rest] = yr
        cols_out[rest] = cr
        signs_out[rest] = np.where(cr >= 0, np.sign(xr), 0).astype(np.int8)
    return y, cols_out, signs_out


def _rank3_bases(
    Mr: np.ndarray, c: np.ndarray, combos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """det and Cramer solutions of every 3-column basis, sharing work between bases.

    For basis (i, j, k): det = c_i . (c_j x c_k) and x = (b . (c_j x c_k), b . (c_k x c_i),
    b . (c_i x c_j)) / det, so the C(n, 2) column cross products and their dots with b serve
    all C(n, 3) bases (2.5x fewer flops than per-basis Cramer at n = 5). Components are laid
    out as contiguous (G,) rows. Mr: (G, 3, n), c: (G, 3). Returns det (G, nb), x (G, nb, 3).
    """
    Mt = np.ascontiguousarray(np.moveaxis(Mr, 0, -1))  # (3, n, G)
    ct = np.ascontiguousarray(c.T)  # (3, G)
    n = Mt.shape[1]
    cross: dict[tuple[int, int], np.ndarray] = {}
    bdot: dict[tuple[int, int], np.ndarray] = {}
    for j, k in itertools.combinations(range(n), 2):
        u, v = Mt[:, j], Mt[:, k]
        cr = np.stack(
            (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
        )
        cross[j, k] = cr
        bdot[j, k] = np.einsum("ig,ig->g", ct, cr)
    nb = combos.shape[0]
    G = Mr.shape[0]
    det = np.empty((nb, G))
    num = np.empty((nb, 3, G))
    for q, (i, j, k) in enumerate(combos.tolist()):
        det[q] = np.einsum("ig,ig->g", Mt[:, i], cross[j, k])
        num[q, 0] = bdot[j, k]
        np.negative(bdot[i, k], out=num[q, 1])
        num[q, 2] = bdot[i, j]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        num /= det[:, None, :]
    num[np.broadcast_to((det == 0)[:, None, :], num.shape)] = np.inf
    return det, num


def _rank4_bases(
    Mr: np.ndarray, c: np.ndarray, combos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """det and Cramer solutions of every 4-column basis, from shared 2 x 2 minors.

    Every quantity is a 4 x 4 minor of the augmented [Mr | c] (G, 4, n + 1): det of a basis
    (its columns), and x_k of it (the basis with column k replaced by c). A 4 x 4 minor is the
    Laplace expansion over rows (0, 1) | (2, 3) of the 2 x 2 minors of those row pairs,
    computed once for all column pairs (about 10x fewer flops than LAPACK per basis at n = 5;
    like r <= 3, the chosen basis is refined once by the caller). A basis's values do not
    depend on the other columns, so a basis solved alone (`best_basic_from`, Mr = its columns)
    gives the enumeration's values bit for bit. Mr: (G, 4, n), c: (G, 4), combos: (nb, 4)
    sorted columns. Returns det (nb, G), x (nb, 4, G).
    """
    aug = np.concatenate([Mr, c[:, :, None]], axis=2)  # column n is c
    G, _, n1 = aug.shape
    n = n1 - 1
    At = np.ascontiguousarray(np.moveaxis(aug, 0, -1))  # (4, n + 1, G)
    top: dict[tuple[int, int], np.ndarray] = {}
    bot: dict[tuple[int, int], np.ndarray] = {}
    for a, b in itertools.combinations(range(n + 1), 2):
        top[a, b] = At[0, a] * At[1, b] - At[0, b] * At[1, a]
        bot[a, b] = At[2, a] * At[3, b] - At[2, b] * At[3, a]

    def pair(d: dict[tuple[int, int], np.ndarray], a: int, b: int) -> tuple[np.ndarray, float]:
        return (d[a, b], 1.0) if a < b else (d[b, a], -1.0)

    def minor(cols: tuple[int, int, int, int]) -> np.ndarray:
        # Laplace over rows (0, 1): sum over column pairs S of sign(S) top(S) bot(S^c),
        # signs + - + + - + for S = 12, 13, 14, 23, 24, 34 (valid in any column order)
        c1, c2, c3, c4 = cols
        out = np.zeros(G)
        for (i, j, k, m), sg in (((c1, c2, c3, c4), 1.0), ((c1, c3, c2, c4), -1.0),
                                 ((c1, c4, c2, c3), 1.0), ((c2, c3, c1, c4), 1.0),
                                 ((c2, c4, c1, c3), -1.0), ((c3, c4, c1, c2), 1.0)):  # fmt: skip
            t, st = pair(top, i, j)
            u, su = pair(bot, k, m)
            out += (sg * st * su) * (t * u)
        return out

    nb = combos.shape[0]
    det = np.empty((nb, G))
    num = np.empty((nb, 4, G))
    for q, basis in enumerate(combos.tolist()):
        det[q] = minor(tuple(basis))
        for k in range(4):
            cols = list(basis)
            cols[k] = n
            num[q, k] = minor(tuple(cols))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        num /= det[:, None, :]
    num[np.broadcast_to((det == 0)[:, None, :], num.shape)] = np.inf
    return det, num


@dataclass
class Factorization:
    """What the fast path computes from A alone, reused over solves with other right-hand
    sides (the compensation's iterations keep the nominal Jacobian, so A does not change).

    A: (N, m, n) (a reference, not a copy), S: (m,), w: (n,), rank: (N,), E: ReducedRows.
    Points whose full row rank is not certified ("special", sorted indices (Ns,)) carry
    their reduced system: E rows (in E), the map f = rhs_map @ (S b) (Ns, r, m) to their
    reduced right-hand side (r: the largest rank among them; f's further rows are zero), and
    ysc (Ns, r) with which c = f / ysc is the right-hand side of
    their y = w * delta system (singular values for SVD-reduced points, 1 for row-selected);
    selected (Ns,) marks the row-selected ones.
    """

    A: np.ndarray
    S: np.ndarray
    w: np.ndarray
    rank_tol: float
    sigma_floor: float
    pattern: np.ndarray
    rank: np.ndarray
    E: ReducedRows
    rhs_map: np.ndarray
    ysc: np.ndarray
    selected: np.ndarray
    # each point's optimal basis from the last solve (columns, -1 = none) and the signs of its
    # solution there, (N, n) int8: the next solve tries them first (`best_basic_from`)
    basis: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=np.int8))
    signs: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=np.int8))
    # (code, sorted members) of every row pattern (`_pattern_groups`): every solve splits its
    # points by them, and a stable argsort of 10^6 patterns costs ~70 ms each time
    groups: list[tuple[int, np.ndarray]] = field(default_factory=list)

    def __post_init__(self) -> None:
        N, _, n = self.A.shape
        if self.basis.shape != (N, n):
            self.basis = np.full((N, n), -1, dtype=np.int8)
            self.signs = np.zeros((N, n), dtype=np.int8)

    @property
    def special(self) -> np.ndarray:
        return self.E.special

    def subset(self, idx: np.ndarray) -> Factorization:
        """The factorization of the points idx (sorted, unique) alone, as `factorize(A[idx],
        ...)` gives it, with their last optimal bases (copies: `absorb` writes back what a
        solve of the subset learns). Every entry is per point, so nothing is computed again."""
        idx = np.asarray(idx, dtype=np.intp)
        hit, pos = _positions_in(self.special, idx)
        at = pos[hit]
        A = self.A[idx]
        pattern = self.pattern[idx]
        E = ReducedRows(A, self.S, pattern, np.flatnonzero(hit), self.rhs_map[at])
        return Factorization(
            A, self.S, self.w, self.rank_tol, self.sigma_floor, pattern, self.rank[idx], E,
            self.rhs_map[at], self.ysc[at], self.selected[at],
            basis=self.basis[idx], signs=self.signs[idx], groups=_pattern_groups(pattern),
        )  # fmt: skip

    def absorb(self, part: Factorization, idx: np.ndarray) -> None:
        """Take back the optimal bases that solves of `part` (`subset(idx)`) found."""
        self.basis[idx] = part.basis
        self.signs[idx] = part.signs


def factorize(
    A: np.ndarray,
    row_scale: np.ndarray,
    weights: np.ndarray,
    rank_tol: float = 1e-9,
    sigma_floor: float = 0.0,
) -> Factorization:
    """Rank, reduced rows and right-hand-side maps of every point of A (N, m, n); see
    `fast_path` for the arguments."""
    N, m, _ = A.shape
    S = np.asarray(row_scale, dtype=float)
    w = np.asarray(weights, dtype=float)
    rank = np.zeros(N, dtype=np.intp)
    # rows a point's process does not keep are zero: each point solves its nonzero rows only
    # (face milling: 3 rows, so m <= n and the certified enumeration, not 6 and the SVD)
    pattern = np.empty(N, dtype=np.int64)
    bits = (1 << np.arange(m))[None, :]

    def row_pattern(s: int) -> None:  # batches: no (N, m, n) temporary
        pattern[s : s + CHUNK] = (np.any(A[s : s + CHUNK] != 0, axis=2) * bits).sum(axis=1)

    thread_map(row_pattern, range(0, N, CHUNK))
    groups = _pattern_groups(pattern)
    tasks = [
        (rows, members[start : start + CHUNK])
        for code, members in groups
        if (rows := _pattern_rows(code, m)).size  # no row: nothing reachable, rank 0
        for start in range(0, members.size, CHUNK)
    ]

    def one(task: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, ...]:
        rows, sel = task
        As = A[sel] if rows.size == m else A[sel][:, rows]
        return _factor_chunk(As, S[rows], w, rank_tol, sigma_floor)

    results = thread_map(one, tasks)
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for (rows, sel), (rk, cert, T, ysc, chosen) in zip(tasks, results, strict=True):
        rank[sel] = rk
        if not cert.all():
            parts.append((sel[~cert], rows, T, ysc, chosen))
    del results
    if parts:
        idx = np.concatenate([p[0] for p in parts])
        order = np.argsort(idx)
        where = np.empty(idx.size, dtype=np.intp)  # final (sorted) position of each
        where[order] = np.arange(idx.size)
        idx = idx[order]
        # rows beyond the largest rank are zero in every map: not stored (memory); each
        # chunk is written straight into place (no concatenated copy of all the maps)
        r_max = max(1, int(rank[idx].max()))
        rhs_map = np.zeros((idx.size, r_max, m))
        ysc_all = np.ones((idx.size, r_max))
        selected = np.zeros(idx.size, dtype=bool)
        off = 0
        parts.reverse()  # popped in order, each chunk freed once written
        while parts:
            pts, rows, T, ysc, chosen = parts.pop()
            pos = where[off : off + pts.size]
            off += pts.size
            r = min(rows.size, r_max)
            into = (pos[:, None, None], np.arange(r)[None, :, None], rows[None, None, :])
            rhs_map[into] = T[:, :r]
            ysc_all[pos, :r] = ysc[:, :r]
            selected[pos] = chosen
    else:
        idx = np.zeros(0, dtype=np.intp)
        rhs_map = np.zeros((0, 1, m))
        ysc_all = np.zeros((0, 1))
        selected = np.zeros(0, dtype=bool)
    E = ReducedRows(A, S, pattern, idx, rhs_map)
    return Factorization(A, S, w, float(rank_tol), float(sigma_floor), pattern, rank, E,
                         rhs_map, ysc_all, selected, groups=groups)  # fmt: skip


def _pattern_groups(pattern: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(code, sorted member indices) of every row pattern present."""
    order = np.argsort(pattern, kind="stable")
    codes, starts = np.unique(pattern[order], return_index=True)
    ends = np.append(starts[1:], order.size)
    return [(int(c), order[s:e]) for c, s, e in zip(codes, starts, ends, strict=True)]


class ReducedRHS:
    """The reduced right-hand sides f (N, m) of a FastResult, computed for the points asked
    for (the repair windows take a few of them) instead of stored for all: f_k = (S b_k)[rows]
    for a certified point, T_k S b_k for the others. Values set for some points (the targets
    of bound-limited points) take their place. Indexing with an int array gives (K, m)."""

    def __init__(self, fac: Factorization, b: np.ndarray):
        self._fac, self._b = fac, b
        self._set: dict[int, np.ndarray] = {}
        self.shape = b.shape

    def __getitem__(self, idx: np.ndarray) -> np.ndarray:
        idx = np.asarray(idx, dtype=np.intp)
        if idx.size <= CHUNK:
            return self._rows(idx)
        # in chunks: all points at once (a chord step) would gather the maps of every
        # uncertified point into one temporary (~100 MB at 10^6 points)
        out = np.empty((idx.size, self.shape[1]))
        for s in range(0, idx.size, CHUNK):
            out[s : s + CHUNK] = self._rows(idx[s : s + CHUNK])
        return out

    def _rows(self, idx: np.ndarray) -> np.ndarray:
        fac = self._fac
        m = self.shape[1]
        Sb = fac.S[None, :] * self._b[idx]
        out = np.zeros((idx.size, m))
        pat = fac.pattern[idx]
        for code in np.unique(pat).tolist():
            sel = np.flatnonzero(pat == code)
            rows = _pattern_rows(code, m)
            out[sel, : rows.size] = Sb[sel][:, rows]
        hit, pos = _positions_in(fac.special, idx)
        if hit.any():
            r = fac.rhs_map.shape[1]
            out[hit] = 0.0
            out[hit, :r] = np.einsum("kij,kj->ki", fac.rhs_map[pos[hit]], Sb[hit])
        if self._set:
            keys = np.fromiter(self._set, dtype=np.intp, count=len(self._set))
            for j in np.flatnonzero(np.isin(idx, keys)).tolist():
                out[j] = self._set[int(idx[j])]
        return out

    def __setitem__(self, idx: np.ndarray, values: np.ndarray) -> None:
        for k, v in zip(np.asarray(idx).tolist(), np.asarray(values), strict=True):
            self._set[int(k)] = np.array(v, dtype=float)


def solve_factored(
    fac: Factorization, b: np.ndarray, points: np.ndarray | None = None, lazy_rhs: bool = False
) -> FastResult:
    """Per-point optimum for right-hand sides b (N, m) with a factorization of A.

    points: (N,) bool, where delta is wanted (default: everywhere); elsewhere delta is 0, but
    the reduced right-hand side f is there for every point (a window may take any point): as an
    (N, m) array, or with lazy_rhs as a `ReducedRHS` that computes it when indexed.
    """
    A, S, w = fac.A, fac.S, fac.w
    N, m, n = A.shape
    want = np.ones(N, dtype=bool) if points is None else np.asarray(points, dtype=bool)
    y = np.zeros((N, n))
    is_special = np.zeros(N, dtype=bool)
    is_special[fac.special] = True
    # batches (points, rows or rank, kind), solved side by side
    jobs: list[tuple[np.ndarray, np.ndarray | int, bool]] = []
    for code, members in fac.groups or _pattern_groups(fac.pattern):
        rows = _pattern_rows(code, m)
        if rows.size == 0:
            continue
        members = members[want[members] & ~is_special[members]]
        jobs += [(members[s : s + CHUNK], rows, True) for s in range(0, members.size, CHUNK)]
    if fac.special.size:
        sp_want = want[fac.special]
        rk = fac.rank[fac.special]
        for r in np.unique(rk[sp_want]).tolist():
            if r == 0:
                continue  # nothing reachable: delta = 0 is the least-1-norm least-squares point
            grp = np.flatnonzero(sp_want & (rk == r))
            jobs += [(grp[s : s + CHUNK], r, False) for s in range(0, grp.size, CHUNK)]

    # the compiled kernel gathers a certified point's system itself (no (G, r, n) copies)
    gather = (
        _basic is not None and n <= 8 and A.dtype == np.float64 and A.flags.c_contiguous
        and fac.basis.flags.c_contiguous and fac.signs.flags.c_contiguous
    )  # fmt: skip
    b_c = np.ascontiguousarray(b, dtype=float) if gather else b

    def one(job: tuple[np.ndarray, np.ndarray | int, bool]) -> None:
        sel, rows, certified = job
        if certified and gather:
            assert isinstance(rows, np.ndarray) and _basic is not None
            _basic.best_basic_rows(A, b_c, sel.astype(np.int64, copy=False),
                                   rows.astype(np.int64, copy=False), S, w, fac.basis,
                                   fac.signs, y, BASIS_DET_RATIO)  # fmt: skip
            y[sel] /= w[None, :]  # delta = y / w, each job its own points
            return
        if certified:  # E_k = (S A_k)[rows]: the y-system is M = S A / w on those rows
            assert isinstance(rows, np.ndarray)
            M = (S[rows][None, :, None] * A[sel][:, rows]) / w[None, None, :]
            r, pts, c = rows.size, sel, S[rows][None, :] * b[sel][:, rows]
        else:  # uncertified: sel indexes fac.special; their stored rank-r systems
            r, pts = int(rows), fac.special[sel]
            M = fac.E.special_rows(sel)[:, :r] / (fac.ysc[sel, :r, None] * w[None, None, :])
            # the reduced right-hand side of these points only, on the job's thread
            fs = np.einsum("kij,kj->ki", fac.rhs_map[sel], S[None, :] * b[pts])  # (len, r_max)
            c = fs[:, :r] / fac.ysc[sel, :r]
        ys, cols, sg = best_basic_from(M, c, fac.basis[pts, :r].astype(np.intp),
                                       fac.signs[pts, :r])  # fmt: skip
        # jobs hold disjoint points: each writes its own rows (no list of all results)
        y[pts] = ys / w[None, :]
        fac.basis[pts, :r] = cols
        fac.signs[pts, :r] = sg

    thread_map(one, jobs)
    rhs: np.ndarray | ReducedRHS = ReducedRHS(fac, b)
    if not lazy_rhs:
        rhs = rhs[np.arange(N)]
    # delta = y / w was taken by each job on its points (rows no job wrote are 0)
    return FastResult(delta=y, rank=fac.rank, E=fac.E, f=rhs)


def free_residual(fac: Factorization, b: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """A_k delta_k - b_k (K, m) at the optimum of the certified points idx (K,), without
    solving them: each meets its nonzero rows exactly, so the residual is -b_k on its zero rows
    and 0 elsewhere. (An uncertified point's residual depends on its optimum: its directions
    below the compensability floor are left, but not exactly nothing is done along them.)
    Raises ValueError if idx holds an uncertified point."""
    idx = np.asarray(idx, dtype=np.intp)
    m = fac.A.shape[1]
    if _positions_in(fac.special, idx)[0].any():
        raise ValueError("free_residual of an uncertified point: solve it instead")
    bits = (fac.pattern[idx][:, None] >> np.arange(m)[None, :]) & 1
    out: np.ndarray = -b[idx] * (1 - bits)
    return out


def fast_path(
    A: np.ndarray,
    b: np.ndarray,
    row_scale: np.ndarray,
    weights: np.ndarray,
    rank_tol: float = 1e-9,
    sigma_floor: float = 0.0,
) -> FastResult:
    """Unconstrained per-point lexicographic optimum, vectorized.

    A: (N, m, n), b: (N, m), row_scale: (m,), weights: (n,); sigma_floor >= 0 absolute singular
    value (of S A / w) below which a direction counts as singular. Returns a FastResult.
    """
    return solve_factored(factorize(A, row_scale, weights, rank_tol, sigma_floor), b)


def _factor_chunk(
    A: np.ndarray,
    S: np.ndarray,
    w: np.ndarray,
    rank_tol: float,
    sigma_floor: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rank (G,), certified (G,) of a chunk, and for its uncertified points (U of them) the
    map T (U, m, m) from S b to f (their reduced rows are T S A), the scale ysc (U, m) of
    their y-system right-hand side c = f / ysc, and (U,) which of them are row-selected."""
    G, m, n = A.shape
    SA = S[None, :, None] * A
    M = SA / w[None, None, :]
    rank = np.zeros(G, dtype=np.intp)
    certified = np.zeros(G, dtype=bool)
    if m <= n:
        detG = _gram_det(M)
        fro2 = np.sum(M * M, axis=(1, 2))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            certified = (fro2 > 0) & (detG > CERTIFY_RATIO**2 * fro2**m)
            if sigma_floor > 0:
                certified &= detG > sigma_floor**2 * fro2 ** (m - 1)
        rank[certified] = m
    rest = np.flatnonzero(~certified)
    U_ = rest.size
    T = np.zeros((U_, m, m))
    ysc = np.ones((U_, m))
    chosen = np.zeros(U_, dtype=bool)
    if U_:
        U, s = small_svd(M[rest])  # (R, m, k), (R, k)
        assert U is not None
        smax = s[:, :1]
        rk = np.sum(s > np.maximum(rank_tol * smax, sigma_floor), axis=1) * (smax[:, 0] > 0)
        rank[rest] = rk
        floor = np.maximum(rank_tol * smax[:, 0], sigma_floor)
        # numerically of full rank in its nonzero rows (rows a process does not keep are
        # zero), singular only by the compensability floor
        nonzero_rows = np.count_nonzero(np.any(M[rest] != 0, axis=2), axis=1)
        by_floor = np.sum(s > rank_tol * smax, axis=1) == nonzero_rows
        for r in np.unique(rk).tolist():
            if r == 0:
                continue
            grp = rk == r
            if r < m and by_floor[grp].any():
                # Prefer leaving whole components: cancel the r rows that are best conditioned
                # together (a truncated SVD would leave its residual along a singular vector
                # that mixes in a little of the reachable components, e.g. EZV with EAV).
                cand = np.flatnonzero(grp & by_floor)  # into rest
                ok, sub = _row_subsets(M[rest[cand]], r, floor[cand])
                if ok.any():
                    u_ok = cand[ok]
                    rows_ok = sub[ok]
                    T[u_ok[:, None], np.arange(r)[None, :], rows_ok] = 1.0
                    chosen[u_ok] = True
                grp = grp.copy()
                grp[cand[ok]] = False
            u = np.flatnonzero(grp)
            if not u.size:
                continue
            # the reduced rows Sigma_r V_r^T W = U_r^T S A (delta coordinates) follow from T
            T[u, :r, :] = np.swapaxes(U[u, :, :r], 1, 2)
            ysc[u, :r] = s[u, :r]
    return rank, certified, T, ysc, chosen


def small_svd(M: np.ndarray, compute_uv: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
    """Thin SVD of stacks M (G, m, n): U (G, m, k) (None without compute_uv) and the singular
    values s (G, k) in descending order, k = min(m, n). The compiled one-sided Jacobi kernel
    for m, n <= 8 (several times faster than LAPACK per small matrix, small singular values to
    high relative accuracy), else numpy; singular vectors may differ in sign, and U's columns
    for zero singular values are zero in the kernel."""
    G, m, n = M.shape
    if _svd is None or not (1 <= m <= 8 and 1 <= n <= 8):
        if not compute_uv:
            return None, np.linalg.svd(M, compute_uv=False)
        U_np, s_np, _ = np.linalg.svd(M, full_matrices=False)
        return U_np, s_np
    k = min(m, n)
    s = np.empty((G, k))
    U = np.empty((G, m, k)) if compute_uv else None
    _svd.svd(np.ascontiguousarray(M, dtype=float), U, s)
    return U, s


def _gram_det(M: np.ndarray) -> np.ndarray:
    """det(M M^T) (G,) of stacks M (G, m, n), m <= n: compiled for m, n <= 8 (0.03 instead of
    0.35-0.7 us per point: numpy's einsum and batched det), else numpy."""
    G, m, n = M.shape
    if _svd is None or not (1 <= m <= n <= 8):
        return np.linalg.det(np.einsum("gin,gjn->gij", M, M))
    out = np.empty(G)
    _svd.gram_det(np.ascontiguousarray(M, dtype=float), out)
    return out


def _row_subsets(M: np.ndarray, r: int, floor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point, the r rows of M (G, m, n) whose sub-matrix has the largest smallest singular
    value; ok (G,) where that value clears floor (G,) (else the caller keeps the SVD rows).

    Only nonzero rows are candidates (a process' unused rows are zero), so a point with k of
    them tries C(k, r) subsets. Returns ok and the chosen row indices (G, r).
    """
    G = M.shape[0]
    nz = np.any(M != 0, axis=2)
    order = np.argsort(~nz, axis=1, kind="stable")  # nonzero rows first, in row order
    k_all = nz.sum(axis=1)
    ok = np.zeros(G, dtype=bool)
    chosen = np.zeros((G, r), dtype=np.intp)
    for k in np.unique(k_all):
        if k < r:
            continue
        g = np.flatnonzero(k_all == k)
        rows_k = order[g, :k]  # (Gk, k) original indices of the nonzero rows
        Mk = np.take_along_axis(M[g], rows_k[:, :, None], axis=1)
        subsets = np.array(list(itertools.combinations(range(k), r)), dtype=np.intp)
        smin = np.stack(
            [small_svd(Mk[:, sub, :], compute_uv=False)[1][:, -1] for sub in subsets], axis=1
        )  # (Gk, ns)
        best = np.argmax(smin, axis=1)
        ok[g] = smin[np.arange(len(g)), best] > floor[g]
        chosen[g] = np.take_along_axis(rows_k, subsets[best], axis=1)
    return ok, chosen
