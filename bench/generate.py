"""Deterministic, realistic G-code programs for the demo wCBXbZYt machine (benchmarks).

A program repeats a cycle of three operations until it has exactly the requested number of
physical lines:

1. simultaneous five-axis finishing (G1 X Y Z B C on every line): a helical sweep whose B
   oscillates through 0 (between about -20 and +25 degrees) while C turns continuously; the
   operations alternate between flank milling of a cone (inline directive with CONE_AXIS, the
   tilted feature frame where the 1-norm choice matters) and slot milling (tool frame);
2. a face-milling raster (zig-zag in X, stepping in Y) at a fixed B / C, alternately at B = 0 (a
   three-axis pass: the pole, where EAV cannot be compensated) and tilted at B = 15;
3. a grid of G81 drilling cycles (G98, R and Z words on the first hole, X Y on the others),
   alternately at B = 30 / C = 90 (3+2) and at B = 0; or (drilling="g1") the same holes
   unrolled into G0 / G1 / G0 moves, as many posts write them.

Travel of the demo machine: X +-400, Y +-300, Z -500..100 mm, B -30..120, C +-100000 degrees;
every generated position stays well inside it. The same size always gives the same text.

    python -m bench.generate 100000 -o /tmp/p100k.nc
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator
from pathlib import Path

HEADER = ["%", "(benchmark program for the demo wCBXbZYt machine, mm)", "G21 G90 G94 G17",
          "G0 Z50."]
FOOTER = ["G80", "G0 Z50.", "M30", "%"]

FIVE_AXIS_POINTS = 2400  # G1 lines per five-axis operation
FACE_PASSES = 20  # zig-zag rows per face-milling operation
FACE_POINTS_PER_PASS = 30
DRILL_GRID = (8, 6)  # holes per drilling operation
DRILLING_STYLES = ("g81", "g1")


def _five_axis(op: int) -> Iterator[str]:
    flank = op % 2 == 0
    if flank:
        yield "(VECOMP PROCESS=flank_milling CONE_AXIS=0,-0.5,0.866)"
    else:
        yield "(VECOMP PROCESS=slot_milling)"
    cx = -60.0 + 15.0 * (op % 9)
    cy = -40.0 + 10.0 * (op % 7)
    radius = 80.0 + 5.0 * (op % 5)
    z0 = -10.0 - (op % 4)
    c0 = 30.0 * (op % 12)
    yield "G0 Z50."
    yield f"G0 X{cx + radius:.4f} Y{cy:.4f} B0. C{c0:.4f}"
    n = FIVE_AXIS_POINTS
    for k in range(n):
        t = k / n
        phi = 2.0 * math.pi * 3.0 * t  # three turns
        x = cx + radius * math.cos(phi)
        y = cy + radius * math.sin(phi)
        z = z0 - 8.0 * t
        b = 22.5 * math.sin(2.0 * math.pi * 5.0 * t) + 2.5 * math.sin(2.0 * math.pi * 0.5 * t)
        c = c0 + 3.0 * 360.0 * t
        feed = " F600." if k == 0 else ""
        yield f"G1 X{x:.4f} Y{y:.4f} Z{z:.4f} B{b:.4f} C{c:.4f}{feed}"


def _face(op: int) -> Iterator[str]:
    yield "(VECOMP PROCESS=face_milling)"
    tilted = op % 2 == 1
    b, c = (15.0, 45.0) if tilted else (0.0, 30.0)
    x0, x1 = -150.0, 150.0
    y0 = -100.0
    z = -5.0 - 0.5 * (op % 3)
    yield "G0 Z50."
    yield f"G0 X{x0:.4f} Y{y0:.4f} B{b:.4f} C{c:.4f}"
    yield f"G1 Z{z:.4f} F500."
    step_y = 200.0 / FACE_PASSES
    for row in range(FACE_PASSES):
        y = y0 + row * step_y
        forward = row % 2 == 0
        for k in range(1, FACE_POINTS_PER_PASS + 1):
            u = k / FACE_POINTS_PER_PASS
            x = x0 + (x1 - x0) * (u if forward else 1.0 - u)
            feed = " F800." if row == 0 and k == 1 else ""
            yield f"G1 X{x:.4f} Y{y:.4f}{feed}"
        yield f"G1 Y{y + step_y:.4f}"


def _drilling(op: int, style: str) -> Iterator[str]:
    yield "(VECOMP PROCESS=drilling)"
    tilted = op % 2 == 0
    b, c = (30.0, 90.0) if tilted else (0.0, 0.0)
    nx, ny = DRILL_GRID
    depth = 15.0 + op % 3
    yield "G0 Z50."
    yield f"G0 X-100.0000 Y-60.0000 B{b:.4f} C{c:.4f}"
    first = True
    for j in range(ny):
        for i in range(nx):
            x = -100.0 + 200.0 * i / (nx - 1)
            y = -60.0 + 120.0 * j / (ny - 1)
            if style == "g1":  # the same holes unrolled by the post: rapid, feed down, rapid up
                yield f"G0 X{x:.4f} Y{y:.4f} Z2."
                yield f"G1 Z-{depth:.1f} F150."
                yield "G0 Z2."
            elif first:
                yield f"G98 G81 X{x:.4f} Y{y:.4f} Z-{depth:.1f} R2. F150."
                first = False
            else:
                yield f"X{x:.4f} Y{y:.4f}"
    yield "G80" if style == "g81" else "G0 Z50."


def _body(drilling: str) -> Iterator[str]:
    op = 0
    while True:
        yield from _five_axis(op)
        yield from _face(op)
        yield from _drilling(op, drilling)
        op += 1


def program_lines(n_lines: int, drilling: str = "g81") -> list[str]:
    """Exactly n_lines physical lines (at least len(HEADER) + len(FOOTER) + 1).

    drilling: "g81" (canned cycles) or "g1" (the same holes unrolled into G0 / G1 moves)."""
    if drilling not in DRILLING_STYLES:
        raise ValueError(f"drilling must be one of {DRILLING_STYLES}, got {drilling!r}")
    if n_lines < len(HEADER) + len(FOOTER) + 1:
        raise ValueError(f"a program needs at least {len(HEADER) + len(FOOTER) + 1} lines")
    lines = list(HEADER)
    room = n_lines - len(HEADER) - len(FOOTER)
    body = _body(drilling)
    lines.extend(next(body) for _ in range(room))
    lines.extend(FOOTER)
    return lines


def probe_text(drilling: str = "g81") -> str:
    """A short program with both kinds of drilling operation (and a face pass before them):
    whether the pipeline accepts the drilling style at all, without a long run."""
    lines = [*HEADER, *_face(1), *_drilling(0, drilling), *_face(0), *_drilling(1, drilling),
             *FOOTER]  # fmt: skip
    return "\n".join(lines) + "\n"


def program_text(n_lines: int, drilling: str = "g81") -> str:
    """The benchmark program of n_lines lines, newline-terminated."""
    return "\n".join(program_lines(n_lines, drilling)) + "\n"


def write_program(n_lines: int, path: Path, drilling: str = "g81") -> Path:
    """Write the program (an existing identical file is left alone)."""
    text = program_text(n_lines, drilling)
    data = text.encode()
    if not (path.exists() and path.stat().st_size == len(data) and path.read_bytes() == data):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("lines", type=int, help="number of physical lines")
    parser.add_argument("-o", "--output", default="-", help="file, or - for stdout")
    parser.add_argument("--drilling", choices=DRILLING_STYLES, default="g81")
    args = parser.parse_args(argv)
    text = program_text(args.lines, args.drilling)
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
