"""Independent reference computations for the LP layer tests.

Written from the mathematical statement, not from solver.lp's matrices: split variables
d = p - q, scipy's HiGHS, explicit loops over steps for the direction rule.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

EPS = 1e-12


def block_l1_highs(
    A: np.ndarray,
    b: np.ndarray,
    w: np.ndarray,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    G: sp.spmatrix | None = None,
    h: np.ndarray | None = None,
) -> np.ndarray | None:
    """min sum_k sum_i w_i |d_ki| s.t. A_k d_k = b_k, bounds, G vec(d) <= h, by HiGHS.

    A: (K, m, n), b: (K, m). Split form d = p - q, p, q >= 0. Returns d (K, n) or None if
    infeasible.
    """
    K, _, n = A.shape
    v = K * n
    Ablk = sp.block_diag(list(A), format="csr")
    Aeq = sp.hstack([Ablk, -Ablk], format="csr")
    c = np.concatenate([np.tile(w, K), np.tile(w, K)])
    rows = []
    rhs = []
    eye = sp.identity(v, format="csr")
    if lower is not None:
        fin = np.isfinite(lower.reshape(-1))
        rows.append(sp.hstack([-eye, eye], format="csr")[fin])
        rhs.append(-lower.reshape(-1)[fin])
    if upper is not None:
        fin = np.isfinite(upper.reshape(-1))
        rows.append(sp.hstack([eye, -eye], format="csr")[fin])
        rhs.append(upper.reshape(-1)[fin])
    if G is not None and h is not None and G.shape[0]:
        G = sp.csr_matrix(G)
        rows.append(sp.hstack([G, -G], format="csr"))
        rhs.append(h)
    res = linprog(
        c,
        A_ub=sp.vstack(rows, format="csr") if rows else None,
        b_ub=np.concatenate(rhs) if rhs else None,
        A_eq=Aeq,
        b_eq=b.reshape(-1),
        bounds=(0, None),
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    if res.status == 2:
        return None
    assert res.status == 0, res.message
    x = res.x
    return (x[:v] - x[v:]).reshape(K, n)


def direction_matrix(
    nominal: np.ndarray, policy: str, free: np.ndarray | None = None
) -> tuple[sp.csr_matrix, np.ndarray]:
    """The direction rule as G vec(d) <= h (holds as two inequalities), by explicit loops.

    free: (N-1, n) bool, steps that get no rule (a canned cycle's drill axis between holes)."""
    N, n = nominal.shape
    rows: list[tuple[int, int, float]] = []
    rhs: list[float] = []

    def add(k: int, i: int, sgn: float, const: float) -> None:
        # sgn * (const + d[k+1, i] - d[k, i]) >= 0  <=>  -sgn d[k+1] + sgn d[k] <= sgn const
        r = len(rhs)
        rows.append((r, (k + 1) * n + i, -sgn))
        rows.append((r, k * n + i, sgn))
        rhs.append(sgn * const)

    for i in range(n):
        s = np.diff(nominal[:, i])
        moving = [j for j in range(N - 1) if abs(s[j]) > EPS]
        for k in range(N - 1):
            if free is not None and free[k, i]:
                continue
            if abs(s[k]) > EPS:
                add(k, i, float(np.sign(s[k])), float(s[k]))
                continue
            if policy == "free":
                continue
            before = [j for j in moving if j < k]
            after = [j for j in moving if j > k]
            if policy == "monotone" and (before or after):
                j = before[-1] if before else after[0]
                add(k, i, float(np.sign(s[j])), 0.0)
            else:  # hold, or monotone on an axis that never moves
                add(k, i, 1.0, 0.0)
                add(k, i, -1.0, 0.0)
    r, c, v = zip(*rows, strict=True) if rows else ((), (), ())
    G = sp.csr_matrix((v, (r, c)), shape=(len(rhs), N * n))
    return G, np.array(rhs)


def reversals(nominal: np.ndarray, delta: np.ndarray, policy: str, tol: float) -> int:
    """Count steps of nominal + delta that break the sign rule (loops over the definition)."""
    N, n = nominal.shape
    comp = nominal + delta
    bad = 0
    for i in range(n):
        s = np.diff(nominal[:, i])
        t = np.diff(comp[:, i])
        dirs = [np.sign(x) if abs(x) > EPS else 0.0 for x in s]
        for k in range(N - 1):
            if dirs[k] != 0:
                bad += dirs[k] * t[k] < -tol
                continue
            if policy == "free":
                continue
            prev = [x for x in dirs[:k] if x != 0]
            nxt = [x for x in dirs[k + 1 :] if x != 0]
            d = prev[-1] if prev else (nxt[0] if nxt else 0.0)
            step = delta[k + 1, i] - delta[k, i]
            if policy == "monotone" and d != 0:
                bad += d * step < -tol
            else:
                bad += abs(step) > tol
    return int(bad)
