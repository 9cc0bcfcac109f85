"""Speed of the core on N random points of the demo wCBXbZYt machine (issue 2's figures).

Run: .venv/bin/python -m bench.core_speed -n 100000
"""
from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable

import numpy as np

from solver.api import bundled_machines, load_machine
from solver.compensation import compensate_points, make_settings
from solver.kinematics import Kinematics
from solver.relevance import make_process


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-n", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    m = load_machine(bundled_machines()["demo-wCBXbZYt"])
    k = Kinematics(m)
    rng = np.random.default_rng(0)
    cmd = rng.uniform([-300, -200, -400, 5, -180], [300, 200, 50, 90, 180], (args.n, 5))
    q = k.to_internal(cmd)

    def best(fn: Callable[[], object]) -> float:
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return min(times)

    t_tw = best(lambda: k.error_twist(q))
    t_j = best(lambda: k.jacobian(q))
    print(f"points: {args.n} (random, B in [5, 90] deg)")
    print(f"error twist          {args.n / t_tw:12,.0f} points/s")
    print(f"body Jacobian        {args.n / t_j:12,.0f} points/s")
    print(f"twist + Jacobian     {args.n / (t_tw + t_j):12,.0f} points/s")
    idx = np.zeros(args.n, dtype=np.int64)
    processes = [
        make_process("face_milling"),
        make_process("flank_milling", cone_axis=[0, -0.5, 0.866]),
        make_process("drilling"),
    ]
    for proc in processes:
        name = proc.name
        s = make_settings(m, direction_constraints=False)
        run = functools.partial(compensate_points, m, cmd, [proc], idx, "optimized", s)
        t = best(run)
        out = run()
        res = np.abs(out.residual_f) * out.relevant
        ok = out.cause == 0
        print(f"optimized {name:14s}{args.n / t:12,.0f} points/s, {out.iterations} iterations,"
              f" uncompensable {int((~ok).sum())}, max relevant residual of the others"
              f" {res[ok, :3].max():.1e} mm / {res[ok, 3:].max():.1e} rad")


if __name__ == "__main__":
    main()
