"""Scaling of long canned-cycle runs: `python -m bench.drilling` (`make bench-drilling`).

A plate-drilling program: the rotary axes positioned once (3+2, B = 30 / C = 90), then one
G98 G81 cycle of N holes at one depth on a grid (rows of 200 holes, X rising along a row, Y
stepping between rows: the hole lines carry X Y only, as posts write them). Every hole's
rotary correction must be the one in force when the cycle starts (a cycle line cannot carry
rotary words), which couples all the holes of the cycle into one problem; each size is
compensated end to end in process (optimized, every constraint on) in a fresh subprocess, and
the figures are printed with the cost of 10x the holes against 10x the time.

    python -m bench.drilling                         # 10,000 and 100,000 holes
    python -m bench.drilling --sizes 2000 20000      # any sizes; --timeout per run (s)
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import time
from collections.abc import Sequence

ROW = 200  # holes per row


def drilling_text(holes: int) -> str:
    """A program of `holes` G81 holes (one cycle, one depth) on the demo machine."""
    lines = ["%", "(plate drilling, 3+2, one G81 cycle)", "G21 G90 G94 G17", "G0 Z50.",
             "G0 X-100. Y-60. B30. C90.", "(VECOMP PROCESS=drilling)"]  # fmt: skip
    for k in range(holes):
        x = -100.0 + 200.0 * (k % ROW) / (ROW - 1)
        y = -60.0 + 120.0 * ((k // ROW) % 100) / 99.0
        if k == 0:
            lines.append(f"G98 G81 X{x:.4f} Y{y:.4f} Z-15. R2. F150.")
        else:
            lines.append(f"X{x:.4f} Y{y:.4f}")
    lines += ["G80", "G0 Z50.", "M30", "%"]
    return "\n".join(lines) + "\n"


def _one(holes: int) -> None:
    """Worker: compensate the program of `holes` holes, print its figures as JSON."""
    import resource

    from solver import api

    text = drilling_text(holes)
    machine = api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])
    t = time.perf_counter()
    out = api.compensate_program(text, machine, "optimized", (),
                                 api.CompensateOptions(include_points=False))  # fmt: skip
    seconds = time.perf_counter() - t
    assert out.program.count("\n") == text.count("\n") + 1  # the provenance line
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"holes": holes, "seconds": seconds, "peak_rss": peak}))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one is not None:
        _one(args.one)
        return 0
    print(f"{'holes':>9} {'seconds':>9} {'us/hole':>9} {'peak MB':>8}")
    done: list[tuple[int, float]] = []
    for holes in args.sizes:
        try:
            proc = subprocess.run([sys.executable, "-m", "bench.drilling", "--one", str(holes)],
                                  capture_output=True, text=True, timeout=args.timeout)
        except subprocess.TimeoutExpired:
            print(f"{holes:>9} {'timeout':>9}   (> {args.timeout:.0f} s)")
            break
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
            print(f"{holes:>9} failed: {tail[:200]}")
            return 1
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        done.append((holes, r["seconds"]))
        print(f"{holes:>9} {r['seconds']:>9.2f} {1e6 * r['seconds'] / holes:>9.1f} "
              f"{r['peak_rss'] / 2**20:>8.0f}")  # fmt: skip
    for (n0, t0), (n1, t1) in itertools.pairwise(done):
        print(f"{n1 / n0:.0f}x the holes ({n0} -> {n1}): {t1 / t0:.1f}x the time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
