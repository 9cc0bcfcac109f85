"""Speed figure: tokenize + interpret + write a generated 1,000,000-line five-axis program.

    .venv/bin/python -m tests.solver.gcode.speed [lines]

Prints seconds for read_program and for write with zero and with non-zero corrections.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from solver.gcode import read_program

AXES = ("X", "Y", "Z", "B", "C")


def generate(lines: int) -> str:
    """A CAM-like XYZBC program: mostly modal G1 lines with five axis words and a feed."""
    rng = np.random.default_rng(0)
    v = rng.uniform(-100, 100, size=(lines, 5)).round(3)
    head = "%\n(generated)\nG21 G90 G94 G17\nG0 X0 Y0 Z50 B0 C0\nG1 F1500\n"
    body = "\n".join(f"X{a:.3f} Y{b:.3f} Z{c:.3f} B{d:.3f} C{e:.3f}" for a, b, c, d, e in v)
    return head + body + "\nM30\n%\n"


def main(lines: int = 1_000_000) -> None:
    text = generate(lines)
    t0 = time.perf_counter()
    prog = read_program(text, AXES)
    t1 = time.perf_counter()
    same = prog.write(np.zeros_like(prog.positions), None)
    t2 = time.perf_counter()
    corr = np.random.default_rng(1).uniform(-0.02, 0.02, size=prog.positions.shape)
    changed = prog.write(corr, None)
    t3 = time.perf_counter()
    assert same.text == text
    print(f"{len(text.splitlines())} lines, {len(prog.positions)} points")
    print(f"read (tokenize + interpret): {t1 - t0:.2f} s")
    print(f"write, zero corrections:     {t2 - t1:.2f} s")
    print(f"write, all points corrected: {t3 - t2:.2f} s ({changed.changed_lines} lines)")
    print(f"total read + corrected write: {t1 - t0 + t3 - t2:.2f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000)
