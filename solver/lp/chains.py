"""Exact elimination of zero-cost variables from a window's direction chains.

In the least-squares phase of a window most corrections carry no cost: a face-milling point
keeps EZ, EA, EB, which X, Y and C do not reach, so only the direction rules (and the bounds)
tie those variables to the rest. The rules couple one axis at consecutive points only:
per axis, the window is a chain  l_s <= x_{s+1} - x_s <= u_s  with bounds  lb_j <= x_j <= ub_j.
Eliminating a run of chain variables between two kept ones p < q is exact (Fourier-Motzkin on a
path): the pairs (x_p, x_q) that some values in between complete are those with

    L <= x_q - x_p <= U                     L, U: sums of l_s, u_s over the steps p .. q-1
    max_j (lb_j + L_jq) <= x_q <= min_j (ub_j + U_jq)
    max_j (lb_j - U_pj) <= x_p <= min_j (ub_j - L_pj)     (j over the points strictly between)

(L_jq = sum of l_s for s = j .. q-1.) So the phase sees only the costed variables, with the
same optimum; the window's first and last point are always kept (their values are compared
with the frozen neighbours). l_s is finite or -inf and u_s finite or +inf, so sums never meet
inf - inf; they are differences of prefix sums of the finite parts taken in extended precision
(rounding ~1e-16 of a segment's own steps, far below the rules' tolerance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solver.lp.sparse_rows import csr

try:  # the compiled elimination (solver/lp/_chains.c); numpy else
    from solver.lp import _chains  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - only in an unbuilt source tree
    _chains = None
# the compiled kernel is used where built (tests switch it off to compare with numpy)
COMPILED = True


@dataclass(frozen=True)
class ReducedChains:
    """The chains over the kept variables.

    kept: (K, n) bool; variables are numbered k * n + i over the window and, reduced, in that
    order over the kept ones (v of them). G: (s, v), h: (s,) inequalities G x <= h; H: (t, v),
    g: (t,) equalities (runs whose steps are all holds); lb, ub: (v,) tightened bounds.
    """

    kept: np.ndarray
    G: sp.csr_matrix
    h: np.ndarray
    H: sp.csr_matrix
    g: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


def reduce_chains(
    step_lo: np.ndarray,
    step_hi: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    costed: np.ndarray,
) -> ReducedChains:
    """Eliminate the variables that are not costed (and not at the window's ends).

    The chain must be feasible (the window solver checks that exactly first): conditions among
    eliminated variables alone are not repeated in the result.

    step_lo, step_hi: (K-1, n) bounds of x_{k+1} - x_k (-inf / +inf where free); lb, ub: (K, n)
    bounds of each variable (the rules to frozen neighbours folded in); costed: (K, n) bool.
    """
    K, n = lb.shape
    kept = np.asarray(costed, dtype=bool).copy()
    kept[0] = True
    kept[-1] = True
    number = np.full((K, n), -1, dtype=np.int64)
    number.reshape(-1)[kept.reshape(-1)] = np.arange(int(kept.sum()))
    new_lb = lb[kept].astype(float)  # (v,) in k-major order, as number
    new_ub = ub[kept].astype(float)
    if _chains is not None and K > 1 and COMPILED:
        g_rows, e_rows = _compiled_rows(step_lo, step_hi, lb, ub, kept, number, new_lb, new_ub)
    else:
        g_rows, e_rows = _numpy_rows(step_lo, step_hi, lb, ub, kept, number, new_lb, new_ub)
    v = new_lb.size
    G, h = _difference_rows(g_rows, v)
    H, g = _difference_rows(e_rows, v)
    return ReducedChains(kept, G, h, H, g, new_lb, new_ub)


_Rows = list[tuple[np.ndarray, np.ndarray, np.ndarray]]


def _compiled_rows(step_lo: np.ndarray, step_hi: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                   kept: np.ndarray, number: np.ndarray, new_lb: np.ndarray,
                   new_ub: np.ndarray) -> tuple[_Rows, _Rows]:  # fmt: skip
    """`_numpy_rows` by the compiled kernel (`_chains.reduce`: the same numbers bit for bit,
    1.4 -> 0.27 ms on a face pass's window, profiled); new_lb / new_ub tightened in place."""
    K, n = lb.shape
    cap = n * (K - 1)
    e_minus, e_plus = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
    g_minus, g_plus = np.empty(2 * cap, dtype=np.int64), np.empty(2 * cap, dtype=np.int64)
    e_rhs, g_rhs = np.empty(cap), np.empty(2 * cap)
    f64 = [np.ascontiguousarray(a, dtype=float) for a in (step_lo, step_hi, lb, ub)]
    ne, ng = _chains.reduce(*f64, np.ascontiguousarray(kept, dtype=np.uint8), number, new_lb,
                            new_ub, e_minus, e_plus, e_rhs, g_minus, g_plus, g_rhs)  # fmt: skip
    return ([(g_minus[:ng], g_plus[:ng], g_rhs[:ng])],
            [(e_minus[:ne], e_plus[:ne], e_rhs[:ne])])  # fmt: skip


def _numpy_rows(step_lo: np.ndarray, step_hi: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                kept: np.ndarray, number: np.ndarray, new_lb: np.ndarray,
                new_ub: np.ndarray) -> tuple[_Rows, _Rows]:  # fmt: skip
    """The rows (minus, plus, rhs) of G x <= h and H x = g per axis, and new_lb / new_ub
    tightened in place: the reference form of the elimination (module docstring)."""
    K, n = lb.shape
    g_rows: _Rows = []  # (p index, q index, rhs) x<=
    e_rows: _Rows = []
    for i in range(n if K > 1 else 0):
        pos = np.flatnonzero(kept[:, i])
        lo, hi = step_lo[:, i], step_hi[:, i]
        lo_inf, hi_inf = np.isneginf(lo), np.isposinf(hi)
        # prefix sums of the finite parts in extended precision: a difference of two is then
        # as exact as the sum of its own steps (in float64 a window of 10^6 steps of a few mm
        # would leave ~1e-9 mm, the rules' tolerance)
        Pl = _prefix(np.where(lo_inf, 0.0, lo))  # (K,)
        Pu = _prefix(np.where(hi_inf, 0.0, hi))
        Cl = np.concatenate([[0], np.cumsum(lo_inf)])
        Cu = np.concatenate([[0], np.cumsum(hi_inf)])
        p, q = pos[:-1], pos[1:]  # consecutive kept points: one segment each
        L = np.where(Cl[q] == Cl[p], _f(Pl[q] - Pl[p]), -np.inf)
        U = np.where(Cu[q] == Cu[p], _f(Pu[q] - Pu[p]), np.inf)
        lb_q = np.full(p.size, -np.inf)
        ub_q = np.full(p.size, np.inf)
        lb_p = np.full(p.size, -np.inf)
        ub_p = np.full(p.size, np.inf)
        inner = np.flatnonzero(~kept[:, i])
        if inner.size:
            seg = np.searchsorted(q, inner)  # segment of each eliminated point
            qj, pj = q[seg], p[seg]
            lbj, ubj = lb[inner, i], ub[inner, i]
            with np.errstate(invalid="ignore"):
                t_a = np.where(Cl[qj] == Cl[inner], lbj + _f(Pl[qj] - Pl[inner]), -np.inf)
                t_b = np.where(Cu[qj] == Cu[inner], ubj + _f(Pu[qj] - Pu[inner]), np.inf)
                t_c = np.where(Cu[inner] == Cu[pj], lbj - _f(Pu[inner] - Pu[pj]), -np.inf)
                t_d = np.where(Cl[inner] == Cl[pj], ubj - _f(Pl[inner] - Pl[pj]), np.inf)
            np.maximum.at(lb_q, seg, t_a)
            np.minimum.at(ub_q, seg, t_b)
            np.maximum.at(lb_p, seg, t_c)
            np.minimum.at(ub_p, seg, t_d)
        iq, ip = number[q, i], number[p, i]
        np.maximum.at(new_lb, iq, lb_q)
        np.minimum.at(new_ub, iq, ub_q)
        np.maximum.at(new_lb, ip, lb_p)
        np.minimum.at(new_ub, ip, ub_p)
        eq = np.isfinite(L) & (L == U)
        e_rows.append((ip[eq], iq[eq], L[eq]))
        up = np.isfinite(U) & ~eq
        g_rows.append((ip[up], iq[up], U[up]))  # x_q - x_p <= U
        dn = np.isfinite(L) & ~eq
        g_rows.append((iq[dn], ip[dn], -L[dn]))  # x_p - x_q <= -L
    return g_rows, e_rows


def _prefix(x: np.ndarray) -> np.ndarray:
    """(K,) sums x[0] + ... + x[j-1] of x (K-1,) in numpy's extended precision (80-bit on
    x86; where longdouble is float64 this is a float64 cumsum)."""
    out: np.ndarray = np.concatenate([np.zeros(1, dtype=np.longdouble),
                                      np.cumsum(x, dtype=np.longdouble)])  # fmt: skip
    return out


def _f(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.asarray(x, dtype=float)
    return out


def _difference_rows(
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], v: int
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Rows x[plus] - x[minus] (relation) rhs, from (minus, plus, rhs) triples."""
    if not parts:
        return sp.csr_matrix((0, v)), np.zeros(0)
    minus = np.concatenate([p[0] for p in parts])
    plus = np.concatenate([p[1] for p in parts])
    rhs = np.concatenate([p[2] for p in parts])
    # two entries per row, in column order (what scipy's COO conversion gives), written
    # straight into CSR form: 0.2 ms less per face-pass window than the COO constructor
    lo, hi = np.minimum(plus, minus), np.maximum(plus, minus)
    indices = np.stack([lo, hi], axis=1).reshape(-1)
    data = np.where(np.stack([lo == plus, hi == plus], axis=1), 1.0, -1.0).reshape(-1)
    M = csr(data, indices, np.arange(0, 2 * rhs.size + 1, 2), (rhs.size, v))
    return M, rhs


def solver_bounds(red: ReducedChains) -> tuple[np.ndarray, np.ndarray]:
    """(lb, ub) of the reduced chains with the bounds that a kept row and another variable's
    bound already imply left out (-inf / +inf): the same feasible set with fewer rows for an
    interior-point solver (a face-pass window's phase 1: 1,669 -> 350 bound rows, Clarabel
    18.5 -> 13.5 ms).

    A row x_p - x_m <= c gives x_p <= ub_m + c and x_m >= lb_p - c (an equality row also the
    reverse). Rows join consecutive kept variables of one axis, so the implications of one
    kind of bound (upper or lower) form a path per axis. A bound is left out only when it is
    implied by the same kind of bound of a variable further along one direction of its axis's
    path, chosen per axis and kind (the one that leaves out more): no implication cycles, so
    every chain of implications ends at a bound that is kept. (Rows across axes: the one
    direction of higher indices for every axis.) Where the floating-point sum rounds, the
    solution may pass the left-out bound by an ulp; callers clip to the window's bounds.
    """
    lb, ub = red.lb.copy(), red.ub.copy()
    n = red.kept.shape[1]
    axis = np.flatnonzero(red.kept.reshape(-1)) % n  # (v,) axis of each reduced variable
    pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # x_hi <= x_lo + rhs
    for M, c, both in ((red.G, red.h, False), (red.H, red.g, True)):
        if not M.shape[0]:
            continue
        p = M.indices[M.data > 0]  # one +1 and one -1 per row, rows in order
        m = M.indices[M.data < 0]
        pairs += [(p, m, c)] + ([(m, p, -c)] if both else [])
    if not pairs:
        return lb, ub
    hi_var = np.concatenate([q[0] for q in pairs])
    lo_var = np.concatenate([q[1] for q in pairs])
    rhs = np.concatenate([q[2] for q in pairs])
    per_axis = bool(np.all(axis[hi_var] == axis[lo_var]))
    with np.errstate(invalid="ignore"):
        implied_up = red.ub[lo_var] + rhs <= red.ub[hi_var]  # ub[hi_var] follows from ub[lo_var]
        implied_lo = red.lb[hi_var] - rhs >= red.lb[lo_var]  # lb[lo_var] follows from lb[hi_var]
    for implied, dropped, source, out, open_end in (
        (implied_up, hi_var, lo_var, ub, np.inf),
        (implied_lo, lo_var, hi_var, lb, -np.inf),
    ):
        later = implied & (source > dropped)  # implied from a higher index
        if per_axis:
            earlier = implied & (source < dropped)
            gain = np.bincount(axis[dropped[earlier]], minlength=n) - np.bincount(
                axis[dropped[later]], minlength=n
            )
            use = np.where(gain[axis[dropped]] > 0, earlier, later)
        else:
            use = later
        out[dropped[use]] = open_end
    return lb, ub
