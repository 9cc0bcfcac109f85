"""Speed figure: tokenize + interpret + write a generated 1,000,000-line five-axis program.

    .venv/bin/python -m tests.solver.gcode.speed [lines]

Prints CPU seconds (process time: the figure that does not depend on other load on the machine)
and wall seconds for read_program and for write with zero and with non-zero corrections.
"""

from __future__ import annotations

import sys
import time
from itertools import pairwise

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
    clocks = [(time.process_time(), time.perf_counter())]
    prog = read_program(text, AXES)
    clocks.append((time.process_time(), time.perf_counter()))
    same = prog.write(np.zeros_like(prog.positions), None)
    clocks.append((time.process_time(), time.perf_counter()))
    corr = np.random.default_rng(1).uniform(-0.02, 0.02, size=prog.positions.shape)
    changed = prog.write(corr, None)
    clocks.append((time.process_time(), time.perf_counter()))
    assert same.text == text
    cpu = [b[0] - a[0] for a, b in pairwise(clocks)]
    wall = [b[1] - a[1] for a, b in pairwise(clocks)]
    print(f"{len(text.splitlines())} lines, {len(prog.positions)} points (CPU s / wall s)")
    print(f"read (tokenize + interpret): {cpu[0]:.2f} / {wall[0]:.2f}")
    print(f"write, zero corrections:     {cpu[1]:.2f} / {wall[1]:.2f}")
    print(f"write, all points corrected: {cpu[2]:.2f} / {wall[2]:.2f} "
          f"({changed.changed_lines} lines changed)")
    print(f"read + corrected write:      {cpu[0] + cpu[2]:.2f} / {wall[0] + wall[2]:.2f}")

if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000)
