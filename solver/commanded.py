"""Where a program first gives each axis a position.

Before its first axis word an axis is wherever the machine stands: vecomp's interpreter counts it
as 0 (as rs274 does) but must not compensate on that guess, nor insert a word for it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from solver.gcode.tokens import tokenize_line
from solver.transforms import Array

# words on these lines set offsets, not positions
_OFFSET_CODES = {10.0, 52.0, 92.0, 92.1, 92.2, 92.3}


def first_commanded_lines(text: str, axes: Sequence[str]) -> dict[str, int]:
    """1-based line of the first word giving each axis a position (absent: not commanded)."""
    remaining = {a.upper() for a in axes}
    found: dict[str, int] = {}
    letters = remaining | {a.lower() for a in remaining}
    for number, content in enumerate(_lines(text), start=1):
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


def _lines(text: str) -> Iterator[str]:
    """The line contents of `split_lines(text)`, one at a time: the axes are usually all
    commanded within the first lines, and splitting a 10^6-line text took 0.3 s."""
    start = 0
    while True:
        end = text.find("\n", start)
        if end < 0:
            if start < len(text):
                yield text[start:]
            return
        yield text[start : end - 1] if end > start and text[end - 1] == "\r" else text[start:end]
        start = end + 1


def known_positions(text: str, axes: Sequence[str], point_lines: Array) -> Array:
    """(N, n) bool: at point k the program has commanded axis i (at or before its line)."""
    first = first_commanded_lines(text, axes)
    limit = np.array([first.get(a, np.iinfo(np.int64).max) for a in axes], dtype=np.int64)
    out: Array = np.asarray(point_lines, dtype=np.int64)[:, None] >= limit[None, :]
    return out
