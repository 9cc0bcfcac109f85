"""Random problem generators for the LP layer tests."""

from __future__ import annotations

import numpy as np

from solver.lp import CompensationLP


def random_points(
    rng: np.random.Generator, N: int, m: int, n: int, bound: float = np.inf
) -> CompensationLP:
    """N independent random full-rank points (direction constraints off)."""
    A = rng.normal(size=(N, m, n)) * rng.uniform(0.2, 5.0, size=(1, 1, n))
    b = rng.normal(size=(N, m)) * 0.05
    return CompensationLP(
        A=A,
        b=b,
        row_scale=rng.uniform(0.5, 2.0, size=m),
        row_tol=np.full(m, 1e-9),
        weights=rng.uniform(0.5, 3.0, size=n),
        lower=np.full((N, n), -bound),
        upper=np.full((N, n), bound),
        nominal=np.zeros((N, n)),
        direction_constraints=False,
    )


def reversing_path(
    rng: np.random.Generator,
    N: int,
    m: int = 3,
    n: int = 5,
    bound: float = 1.0,
    policy: str = "monotone",
    idle_axis: int | None = None,
    idle_span: tuple[float, float] | None = None,
) -> CompensationLP:
    """A path whose axes reverse several times, with smooth equations and errors that push
    the per-point optimum across the reversals (vertex switches give jumps of ~0.05).
    idle_axis: that axis stands still, over the whole path or only for t in idle_span (it moves
    before and after, so monotone, hold and free differ there).
    """
    t = np.linspace(0.0, 1.0, N)
    freq = rng.integers(1, 4, size=n)
    phase = rng.uniform(0, 2 * np.pi, size=n)
    nominal = np.sin(2 * np.pi * freq[None, :] * t[:, None] + phase[None, :]) * rng.uniform(
        0.5, 2.0, size=n
    )
    if idle_axis is not None:
        if idle_span is None:
            nominal[:, idle_axis] = 0.3
        else:
            t0, t1 = idle_span
            ramp = np.where(t < t0, t - t0, np.where(t > t1, -(t - t1), 0.0))
            nominal[:, idle_axis] = 0.3 + 2.0 * ramp
    A0 = rng.normal(size=(m, n))
    A1 = rng.normal(size=(m, n))
    A2 = rng.normal(size=(m, n))
    wave = 2 * np.pi * rng.uniform(1, 3) * t
    A = A0[None] + A1[None] * np.sin(wave)[:, None, None] + A2[None] * np.cos(wave)[:, None, None]
    bw = rng.normal(size=(3, m))
    b = 0.05 * (
        bw[0][None]
        + bw[1][None] * np.sin(3 * wave)[:, None]
        + bw[2][None] * np.cos(5 * wave)[:, None]
    )
    return CompensationLP(
        A=A,
        b=b,
        row_scale=np.ones(m),
        row_tol=np.full(m, 1e-9),
        weights=rng.uniform(0.5, 2.0, size=n),
        lower=np.full((N, n), -bound),
        upper=np.full((N, n), bound),
        nominal=nominal,
        direction_constraints=True,
        idle_policy=policy,
    )


def objective(problem: CompensationLP, delta: np.ndarray) -> float:
    """sum_k sum_i w_i |delta_ki|."""
    return float(np.sum(np.abs(delta) * problem.weights[None, :]))
