"""Vectorized reading and writing of runs of simple straight-move lines (the bulk of CAM output).

A *simple line* holds only an optional N word, an optional G0/G1, axis words and an optional F,
with numbers without inner blanks: `X12.5 Y-3 Z.25 B10 C-90.5 F800`. Consecutive simple lines
in G0/G1 mode are interpreted with numpy (forward-filled absolute words or cumulated G91 steps)
and, when their numbers have at most the resolution's decimals, written with numpy too. The
result is identical to the line-by-line path (which handles everything else and is the fallback
whenever a run has anything unusual); tests compare both.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from solver.gcode.numbers import format_number

if TYPE_CHECKING:
    from solver.gcode.blocks import Block
    from solver.gcode.writer import Writer

_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)"
SIMPLE_LINE_RE = re.compile(
    r"[ \t]*(?:[Nn]\d+[ \t]*)?(?:[Gg]0*[01][ \t]*)?(?:[XYZABCxyzabc][ \t]*" + _NUM
    + r"[ \t]*)+(?:[Ff][ \t]*" + _NUM + r"[ \t]*)?",
    re.A,
)
_SIMPLE_ML_RE = re.compile(r"^" + SIMPLE_LINE_RE.pattern + r"\r?$", re.M | re.A)
_KEEP_LETTERS = str.maketrans("", "", "0123456789+-. \t\r")
_BLANK_LETTERS = str.maketrans({c: " " for c in
                                "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz\n"})
_WORD_RE = re.compile(r"([A-Za-z])[ \t]*(" + _NUM + r")", re.A)
MIN_RUN = 16  #: shorter runs go line by line (the numpy set-up would cost more)


def simple_lines(text: str, contents: list[str], endings: list[str]) -> np.ndarray:
    """(lines,) bool: which lines are simple, found by one regex pass over the whole text."""
    lengths = np.fromiter((len(c) + len(e) for c, e in zip(contents, endings, strict=True)),
                          dtype=np.int64, count=len(contents))
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]) if len(lengths) else lengths
    hits = np.fromiter((m.start() for m in _SIMPLE_ML_RE.finditer(text)), dtype=np.int64)
    out = np.zeros(len(contents), dtype=bool)
    if hits.size:
        where = np.searchsorted(starts, hits)
        ok = (where < len(starts)) & (starts[np.minimum(where, len(starts) - 1)] == hits)
        out[where[ok]] = True
    return out


@dataclass(slots=True)
class RunInfo:
    """Words of a run of k simple lines over n machine axes: `present` (k, n) bool, `values`
    (k, n) word values in program units (0 where absent), `decimals` (k, n) of each word."""

    present: np.ndarray
    values: np.ndarray
    decimals: np.ndarray
    counts: np.ndarray  #: (k,) words on each line (all letters, not only axes)


@dataclass(slots=True)
class RunRead:
    """What interpreting a run gives: points (k, n) mm / deg, motion code per line (0 / 10),
    feed per line (program units), and the words."""

    positions: np.ndarray
    motion: np.ndarray
    feed: np.ndarray
    has_feed: np.ndarray
    words: RunInfo


def parse_run(lines: list[str], axes: tuple[str, ...], start_motion: int,
              start_feed: float) -> tuple[RunInfo, np.ndarray, np.ndarray, np.ndarray] | None:
    """Words of simple `lines`; None if a line repeats a letter (the line path reports it)."""
    k, n = len(lines), len(axes)
    text = "\n".join(lines) + "\n"
    # Simple lines hold only words, so deleting the number characters leaves the letters (and
    # line ends) and blanking the letters leaves the numbers: both at C speed.
    codes = np.frombuffer(text.translate(_KEEP_LETTERS).upper().encode("ascii"),
                          dtype=np.uint8)
    is_nl = codes == ord("\n")
    line_id = np.cumsum(is_nl) - is_nl
    keep = ~is_nl
    letters = codes[keep]
    line_id = line_id[keep]
    joined = " ".join(text.translate(_BLANK_LETTERS).split())
    values = np.fromstring(joined, sep=" ")
    if len(values) != len(letters) or not (np.abs(values) < 1e9).all():
        return None  # the line path reports what is wrong
    decimals = _decimals(joined, len(values))
    present = np.zeros((k, n), dtype=bool)
    vals = np.zeros((k, n))
    decs = np.zeros((k, n), dtype=np.int16)
    for col, a in enumerate(axes):
        m = letters == ord(a)
        rows = line_id[m]
        if rows.size and np.bincount(rows, minlength=k).max() > 1:
            return None
        present[rows, col] = True
        vals[rows, col] = values[m]
        decs[rows, col] = decimals[m]
    axis_codes = [ord(a) for a in "XYZABC"]
    if (np.isin(letters, axis_codes) & ~np.isin(letters, [ord(a) for a in axes])).any():
        return None  # an axis the machine lacks: the line path names the line
    motion = np.full(k, -1, dtype=np.int64)
    feed = np.full(k, np.nan)
    for letter in ("G", "F", "N"):
        m = letters == ord(letter)
        if m.any() and np.bincount(line_id[m], minlength=k).max() > 1:
            return None
    mg = letters == ord("G")
    motion[line_id[mg]] = np.where(values[mg] == 0, 0, 10)
    mf = letters == ord("F")
    feed[line_id[mf]] = values[mf]
    has_feed = ~np.isnan(feed)
    motion = _forward_fill(motion, motion >= 0, start_motion)
    feed = _forward_fill(feed, has_feed, start_feed)
    counts = np.bincount(line_id, minlength=k)
    return RunInfo(present, vals, decs, counts), motion, feed, has_feed


def _plain_style(text: str, k: int, counts: np.ndarray) -> np.ndarray:
    """(k,) lines that `str.split(" ")` cuts exactly into their words and whose numbers need
    no style care (no `+`, no leading point): the writer's quickest path."""
    raw = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    nl = raw == ord("\n")
    line = np.cumsum(nl) - nl
    blank = raw == ord(" ")
    spaces = np.bincount(line[blank], minlength=k)
    prev = np.concatenate([[ord("\n")], raw[:-1]])
    nxt = np.concatenate([raw[1:], [ord("\n")]])
    odd = (raw == ord("\t")) | (raw == ord("\r")) | (raw == ord("+"))
    odd |= (raw == ord(".")) & ((prev == ord("-")) | (prev >= ord("A")))
    odd |= blank & ((prev == ord("\n")) | (nxt == ord("\n")))
    bad = np.bincount(line[odd], minlength=k)
    return (spaces == counts - 1) & (bad == 0)


def _decimals(joined: str, count: int) -> np.ndarray:
    """Digits after the point of each of the `count` blank-separated numbers in `joined`."""
    raw = np.frombuffer(joined.encode("ascii"), dtype=np.uint8)
    pos = np.arange(len(raw))
    starts = np.concatenate([[0], np.flatnonzero(raw == ord(" ")) + 1])
    ends = np.concatenate([starts[1:] - 1, [len(raw)]])
    dots = np.maximum.reduceat(np.where(raw == ord("."), pos, -1), starts)
    assert len(starts) == count
    return np.where(dots >= 0, ends - dots - 1, 0).astype(np.int16)


def _forward_fill(values: np.ndarray, mask: np.ndarray, initial: float) -> np.ndarray:
    idx = np.where(mask, np.arange(len(values)), -1)
    idx = np.maximum.accumulate(idx)
    return np.where(idx >= 0, values[np.maximum(idx, 0)], initial)


def run_positions(words: RunInfo, start: np.ndarray, scale: np.ndarray, offset: np.ndarray,
                  incremental: bool) -> np.ndarray:
    """(k, n) machine positions of a run from `start` (n,), per-axis `scale` (mm per unit)."""
    x = words.values * scale[None, :]
    if incremental:
        return start[None, :] + np.cumsum(np.where(words.present, x, 0.0), axis=0)
    k = len(x)
    idx = np.where(words.present, np.arange(k)[:, None], -1)
    idx = np.maximum.accumulate(idx, axis=0)
    cols = np.arange(x.shape[1])[None, :]
    filled = (x + offset[None, :])[np.maximum(idx, 0), cols]
    return np.where(idx >= 0, filled, start[None, :])


def write_run(w: Writer, b: Block, corr: np.ndarray) -> bool:
    """Write a run's corrections with numpy; False when the line path must do it (numbers with
    more decimals than the resolution, or a start that is off the resolution grid)."""
    info = b.run
    assert info is not None
    d = w.d
    k = b.count
    n = w.n
    res = np.array([w._res(i, b) for i in range(n)])
    if (info.present & (info.decimals > res[None, :])).any():
        return False
    scale = np.array([w._s(i, b) for i in range(n)])
    unit = 10.0 ** -res
    x = d.positions[b.first:b.first + k]
    prev = np.asarray(w._prev(b), dtype=np.float64)
    applied0 = np.asarray(w.applied)
    present = info.present
    v = info.values
    if b.incremental:
        t0 = (prev + applied0) / scale
        total = np.round(((x + corr) / scale - t0) / unit) * unit
        before = np.vstack([np.zeros((1, n)), total[:-1]])
        new = np.round((total - before) / unit) * unit
        changed = present & (np.abs(new - v) >= 0.5 * unit)
        inserted = ~present & (np.abs(new) >= 0.5 * unit)
        final_applied = (t0 + total[-1]) * scale - x[-1]
    else:
        off = np.asarray(b.offset) + np.asarray(w.drift)
        new = np.round(((x + corr - off) / scale) / unit) * unit
        w0 = (prev + applied0 - off) / scale
        w0r = np.round(w0 / unit) * unit
        if np.abs(w0 - w0r).max() > 1e-9:
            return False
        before = np.vstack([w0r[None, :], new[:-1]])
        changed = present & (np.abs(new - v) >= 0.5 * unit)
        inserted = ~present & (np.abs(new - before) >= 0.5 * unit)
        final_applied = new[-1] * scale + off - x[-1]
    new = np.where(np.abs(new) < 0.5 * unit, 0.0, new)  # never "-0.0000"
    touched = changed | inserted
    rows = np.flatnonzero(touched.any(axis=1))
    if rows.size:
        # str.format over lists is ~3x faster than np.char.mod.
        texts = [list(map(f"{{:.{int(res[i])}f}}".format, new[rows, i].tolist()))
                 for i in range(n)]
        bits = 1 << np.arange(n)
        changed_l = (changed[rows] * bits).sum(axis=1).tolist()  # bit `col` set: changed
        inserted_l = (inserted[rows] * bits).sum(axis=1).tolist()
        run_text = "\n".join(d.contents[b.index:b.index + k]) + "\n"
        plain_l = _plain_style(run_text, k, info.counts)[rows].tolist()
        col_of = {a: i for i, a in enumerate(d.axes)}
        col_of.update({a.lower(): i for i, a in enumerate(d.axes)})
        axes = d.axes
        contents = d.contents
        new_lines = w.new_lines
        res_l = res.tolist()
        finditer = _WORD_RE.finditer
        changed_count = 0
        inserted_count = 0
        for j, r in enumerate(rows.tolist()):
            idx = b.index + r
            text = contents[idx]
            ch = changed_l[j]
            ins = inserted_l[j]
            if plain_l[j]:
                # Blank-separated words (most CAM output): edit the words in place.
                parts = text.split(" ")
                last_axis = -1
                lower = False
                for pi, part in enumerate(parts):
                    col = col_of.get(part[0])
                    if col is None:
                        continue
                    last_axis = pi
                    lower = part[0].islower()
                    if ch >> col & 1:
                        parts[pi] = part[0] + texts[col][j]
                if ins:
                    extra = [(axes[c].lower() if lower else axes[c]) + texts[c][j]
                             for c in range(n) if ins >> c & 1]
                    inserted_count += len(extra)
                    parts[last_axis + 1:last_axis + 1] = extra
                new_text = " ".join(parts)
                if new_text != text:
                    new_lines[idx] = new_text
                    changed_count += 1
                continue
            out = []
            last = 0
            end_axis = 0
            lower = False
            anchor_start = 0
            for m in finditer(text):
                col = col_of.get(m.group(1))
                if col is None:
                    continue
                end_axis = m.end()
                anchor_start = m.start()
                if ch >> col & 1:
                    orig = m.group(2)
                    num = texts[col][j]
                    if orig[0] == "+" or orig.lstrip("+-")[:1] == ".":
                        num = format_number(float(num), res_l[col], orig)
                    out.append(text[last:m.start(2)])
                    out.append(num)
                    last = end_axis
                lower = m.group(1).islower()
            out.append(text[last:end_axis])
            if ins:
                sep = " " if anchor_start == 0 or text[anchor_start - 1].isspace() else ""
                for col in range(n):
                    if ins >> col & 1:
                        letter = axes[col].lower() if lower else axes[col]
                        out.append(f"{sep}{letter}{texts[col][j]}")
                        inserted_count += 1
            out.append(text[end_axis:])
            new_text = "".join(out)
            if new_text != text:
                new_lines[idx] = new_text
                changed_count += 1
        w.result.changed_lines += changed_count
        w.result.inserted_words += inserted_count
    w.applied = final_applied.tolist()
    return True
