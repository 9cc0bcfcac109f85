"""Benchmark of the compensation LP layer: `.venv/bin/python -m solver.lp.bench_lp`.

Prints points/s of the fast path on 100,000 random points (m = 3 rows, n = 5 axes, a 5-axis
face-milling shape) and of the full `solve` with direction constraints on a realistic
oscillating path, and the fraction of points the general solver had to take.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from solver.lp import CompensationLP, solve
from solver.lp.fastpath import fast_path

WEIGHTS = np.array([1.0, 1.0, 1.0, 100.0, 100.0])  # mm and mm per rad (100 mm lever)
ROW_SCALE = np.array([1.0, 100.0, 100.0])  # EZ [mm], EA, EB [rad] scaled by 100 mm
ROW_TOL = np.array([1e-6, 1e-9, 1e-9])


def oscillating_path(N: int, seed: int = 0) -> CompensationLP:
    """X Y Z B C path, B oscillating through 0, with smoothly varying face-milling equations.

    Rows EZ, EA, EB of a feature frame tilted so that X, Y and Z all enter EZ: the least-1-norm
    vertex switches between X, Y and Z along the path, which is what causes reversals.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, N)
    tau = 2 * np.pi * t
    nominal = np.column_stack(
        [
            60 * np.sin(3 * tau),
            40 * np.cos(2 * tau),
            -5 + 3 * np.sin(6 * tau),
            0.6 * np.sin(4 * tau),
            2 * np.pi * t,
        ]
    )
    B = nominal[:, 3]
    A = np.zeros((N, 3, 5))
    A[:, 0, 0] = 0.9 * np.sin(5 * tau + 0.3)
    A[:, 0, 1] = 0.9 * np.cos(7 * tau)
    A[:, 0, 2] = np.cos(B)
    A[:, 0, 3] = 150 * np.sin(B + 0.2)
    A[:, 0, 4] = 80 * np.cos(3 * tau)
    A[:, 1, 3] = 1.0
    A[:, 1, 4] = np.sin(B)
    A[:, 2, 3] = 0.05 * np.sin(tau)
    A[:, 2, 4] = np.cos(B)
    phases = rng.uniform(0, 2 * np.pi, (3, 3))
    b = np.zeros((N, 3))
    for j, amp in enumerate((0.05, 1e-4, 1e-4)):
        b[:, j] = amp * sum(np.sin((q + 1) * 3 * tau + phases[j, q]) for q in range(3)) / 3
    lower = np.tile([-0.5, -0.5, -0.5, -5e-3, -5e-3], (N, 1))
    return CompensationLP(
        A=A, b=b, row_scale=ROW_SCALE, row_tol=ROW_TOL, weights=WEIGHTS,
        lower=lower, upper=-lower, nominal=nominal,
    )  # fmt: skip


def random_points(N: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 5) random equations with rotary columns ~100x the linear ones, and (N, 3) errors."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(N, 3, 5)) * np.array([1, 1, 1, 100, 100.0])
    b = rng.normal(size=(N, 3)) * 0.05
    return A, b


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--backend", default="clarabel")
    args = parser.parse_args()
    N = args.points
    A, b = random_points(N)
    fast_path(A[:1000], b[:1000], ROW_SCALE, WEIGHTS)  # warm-up (imports, allocator)
    solve(oscillating_path(2000), args.backend)
    t0, c0 = time.perf_counter(), time.process_time()
    fast_path(A, b, ROW_SCALE, WEIGHTS)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    print(
        f"fast path: {N} random points (m=3, n=5) in {dt:.3f} s wall ({dc:.3f} s CPU)"
        f" = {N / dt:,.0f} points/s"
    )
    problem = oscillating_path(N)
    t0, c0 = time.perf_counter(), time.process_time()
    sol = solve(problem, args.backend)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    print(
        f"full solve ({args.backend}, direction constraints, monotone): {N} points in {dt:.3f} s"
        f" wall ({dc:.3f} s CPU)"
        f" = {N / dt:,.0f} points/s; general solver: {sol.general.mean():.4%} of the points;"
        f" status counts {np.bincount(sol.status, minlength=3).tolist()}"
    )


if __name__ == "__main__":
    main()
