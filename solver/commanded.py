"""Where a program first gives each axis a position.

Before its first axis word an axis is wherever the machine stands: vecomp's interpreter counts it
as 0 (as rs274 does) but must not compensate on that guess, nor insert a word for it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from solver.gcode.tokens import split_lines, tokenize_line
from solver.transforms import Array

# words on these lines set offsets, not positions
_OFFSET_CODES = {10.0, 52.0, 92.0, 92.1, 92.2, 92.3}


def first_commanded_lines(text: str, axes: Sequence[str]) -> dict[str, int]:
    """1-based line of the first word giving each axis a position (absent: not commanded)."""
    remaining = {a.upper() for a in axes}
    found: dict[str, int] = {}
    letters = remaining | {a.lower() for a in remaining}
    lines, _ = split_lines(text)
    for number, content in enumerate(lines, start=1):
        if not any(ch in content for ch in letters):
            continue
        words = tokenize_line(content, number).words
        if any(w.letter == "G" and w.value in _OFFSET_CODES for w in words):
            continue
        for w in words:
            if w.letter in remaining:
                found[w.letter] = number
                remaining.discard(w.letter)
        if not remaining:
            break
    return found


def known_positions(text: str, axes: Sequence[str], point_lines: Array) -> Array:
    """(N, n) bool: at point k the program has commanded axis i (at or before its line)."""
    first = first_commanded_lines(text, axes)
    limit = np.array([first.get(a, np.iinfo(np.int64).max) for a in axes], dtype=np.int64)
    out: Array = np.asarray(point_lines, dtype=np.int64)[:, None] >= limit[None, :]
    return out
