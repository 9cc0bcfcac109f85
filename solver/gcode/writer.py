"""Write corrected axis values back into the program text, changing nothing else.

Rules (see also the package docstring):
* A line whose points need no change (every correction equals what is already applied) is
  copied byte for byte; with all corrections zero the output equals the input.
* A corrected word keeps its letter, case, position, sign style and leading-dot style; only its
  number changes, with max(original decimals, resolution decimals) decimals (4 for mm and deg,
  5 for inch), no exponent, never `-0`. Inch programs are corrected in inches (correction/25.4).
* The writer tracks, per axis, `applied` = actual commanded minus nominal position (mm / deg),
  computed from the numbers *as written* (after rounding), so rounding never accumulates:
  absolute word `w = v + (c - drift)/s`, G91 word `w = v + (c - applied)/s`, G53 word
  `w = v + c/s`. `drift` is what a G92 absorbed: G92 executed at a corrected position sets an
  offset that differs from the nominal one by the correction applied there.
* An axis that must change but has no word on the line gets one, inserted after the block's last
  axis word (counted in `inserted_words`).
* Linearized arcs and subdivided moves: the line keeps everything but its motion words, carries
  the first piece, and further `G1` lines follow with the line's ending (feed modal; in G93 every
  piece carries F multiplied by the piece count so the move takes the same time).
* Canned cycles: hole axes like any axis word; drill axis: the hole's correction moves R and the
  bottom together (G90: R and Z words both + c; G91: R word + (c - applied), Z word unchanged),
  sticky R / Z words are inserted on continuation lines where the written sticky value differs.
  L repeats that need different corrections (or, in G91, a hole correction at all) are unrolled:
  the line without its L word plus one continuation line per further hole.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np

from solver.errors import GcodeError, UnsupportedGcodeError
from solver.gcode import arcs
from solver.gcode.blocks import EVENT_G92, EVENT_G92_RESET, Block, CycleInfo
from solver.gcode.numbers import (
    DECIMALS_DEG,
    DECIMALS_INCH,
    DECIMALS_MM,
    decimals_of,
    format_number,
    round_to,
)
from solver.gcode.program import ArcDeviation, ProgramData, WriteResult
from solver.gcode.runs import _axis_words, axis_columns, write_run
from solver.gcode.scan import _text
from solver.gcode.tokens import WORD_RE, Word, tokenize_line

ROTARY = frozenset("ABC")
ARC_WORDS = frozenset("IJKR")
#: one-hole G90 cycle lines that are simple (solver.gcode.scan) go through `_cycle_simple`
#: (the arithmetic of `_cycle_text` without tokenizing or edit objects); tests turn it off
FAST_CYCLES = True
#: runs of them (`Interpreter._hole_lines`) go through the compiled `_text.holes` where it is
#: built (`_hole_run_compiled`), else `_cycle_simple` line by line; tests compare the two
COMPILED_HOLES = True


class _LineEdit:
    """Pending replacements of spans of one line, applied right to left."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.edits: list[tuple[int, int, str]] = []

    def replace(self, start: int, end: int, new: str) -> None:
        self.edits.append((start, end, new))

    def result(self) -> str:
        out = self.text
        # Right to left; of two inserts at one column the later one is applied first, so the
        # text reads in the order the edits were made.
        order = sorted(range(len(self.edits)), key=lambda k: (self.edits[k][:2], k), reverse=True)
        for k in order:
            start, end, new = self.edits[k]
            out = out[:start] + new + out[end:]
        return out


class Writer:
    """One write pass over a program's blocks with one correction matrix."""

    def __init__(self, data: ProgramData, corrections: np.ndarray) -> None:
        self.d = data
        self.c = corrections
        n = len(data.axes)
        self.n = n
        self.rotary = [a in ROTARY for a in data.axes]
        self.applied = [0.0] * n
        self.drift = [0.0] * n
        self.r_delta = 0.0  # written minus nominal sticky R of canned cycles (program units)
        self.z_delta = 0.0  # same for the sticky bottom word
        self.il_applied = 0.0  # `applied` of the drill axis at the cycle's initial level
        self.result = WriteResult(text="")
        self.new_lines: dict[int, str] = {}
        #: lines i0..i1 (end excluded) replaced by a text that includes their endings (runs)
        self.regions: list[tuple[int, int, str]] = []
        self.eol = next((e for e in data.endings if e), "\n")

    # ------------------------------------------------------------------ helpers
    def _s(self, i: int, b: Block) -> float:
        return 1.0 if self.rotary[i] else b.scale

    def _res(self, i: int, b: Block) -> int:
        if self.rotary[i]:
            return DECIMALS_DEG
        return DECIMALS_INCH if b.scale != 1.0 else DECIMALS_MM

    def _prev(self, b: Block) -> np.ndarray:
        """Nominal position before block `b` (mm / deg)."""
        if b.start is not None:
            return np.asarray(b.start, dtype=np.float64)
        return self.d.positions[b.first - 1] if b.first > 0 else self.d.start

    def _tokens(self, b: Block) -> tuple[str, list[Word]]:
        text = self.d.contents[b.index]
        return text, tokenize_line(text, b.index + 1).words

    @staticmethod
    def _style(text: str, words: list[Word], at: int | None = None) -> tuple[bool, str]:
        """(lower-case letters?, separator) for words inserted after column `at`: no blank
        only where the line glues its words together (`g1x3y4`)."""
        lower = any(text[w.start].islower() for w in words if text[w.start].isalpha())
        anchor = next((w for w in words if w.end == at), None)
        if anchor is None or anchor.start == 0:
            return lower, " "
        return lower, " " if text[anchor.start - 1].isspace() else ""

    def _word_value(self, i: int, b: Block, v: float, c: float, prev_applied: float) -> float:
        """Unrounded new word value for nominal word value `v` (program units)."""
        s = self._s(i, b)
        if b.g53:
            return v + c / s
        if b.incremental:
            return v + (c - prev_applied) / s
        return v + (c - self.drift[i]) / s

    def _applied_after(self, i: int, b: Block, v: float, w: float, prev_applied: float) -> float:
        s = self._s(i, b)
        if b.g53:
            return (w - v) * s
        if b.incremental:
            return prev_applied + (w - v) * s
        return (w - v) * s + self.drift[i]

    # -------------------------------------------------------------------- run
    def run(self) -> WriteResult:
        c = self.c
        for b in self.d.blocks:
            if b.event == EVENT_G92:
                for i in b.axes_set:
                    self.drift[i] = self.applied[i]
                continue
            if b.event == EVENT_G92_RESET:
                self.drift = [0.0] * self.n
                continue
            if b.count == 0:
                continue
            rows = c[b.first:b.first + b.count]
            if b.cycle is None and self._unchanged(b, rows):
                continue  # nothing to change: the line is copied byte for byte
            if b.cycle is not None:
                self._cycle(b, rows)
            elif b.run is not None:
                if not write_run(self, b, rows):
                    self._run_by_lines(b, rows)
            elif b.replace:
                self._replace(b, rows)
            else:
                self._in_place(b, rows[0])
        self.result.text = self._text()
        return self.result

    def _text(self) -> str:
        """The program with the new lines and regions, the rest copied from the input."""
        scan = self.d.scan
        endings = self.d.endings
        if scan is None:
            contents = self.d.contents
            parts = []
            for k, content in enumerate(contents):
                parts.append(self.new_lines.get(k, content))
                parts.append(endings[k])
            return "".join(parts)
        text = scan.text
        if not self.new_lines and not self.regions:
            return text
        starts = scan.start_offsets
        events = [(k, k + 1, line + endings[k]) for k, line in sorted(self.new_lines.items())]
        if self.regions:
            events = sorted(events + self.regions)
        out = []
        at = 0
        for i0, i1, new in events:
            out.append(text[starts[at]:starts[i0]])
            out.append(new)
            at = i1
        out.append(text[starts[at]:])
        return "".join(out)

    def _run_by_lines(self, b: Block, rows: np.ndarray) -> None:
        """A run the vectorized writer declined: each of its lines as its own block."""
        for r in range(b.count):
            one = Block(b.index + r, b.first + r, 1, b.event, b.incremental, b.scale, False,
                        b.offset, start=b.start if r == 0 else None)
            if not self._unchanged(one, rows[r:r + 1]):
                self._in_place(one, rows[r])

    def _unchanged(self, b: Block, rows: np.ndarray) -> bool:
        """True when no word of the block can change: every correction equals what is already
        applied (axes without words) and what absolute words already express (the G92 drift,
        or zero for G53 machine coordinates)."""
        if (rows - np.asarray(self.applied)).any():
            return False
        if b.incremental and not b.g53:
            return True
        base = np.zeros(self.n) if b.g53 else np.asarray(self.drift)
        return not (rows - base).any()

    # ------------------------------------------------------------ plain motions
    def _axis_edits(self, b: Block, text: str, words: list[Word], target_c: np.ndarray,
                    edit: _LineEdit, skip: frozenset[int] = frozenset()) -> list[float]:
        """Correct or insert the axis words of one point; returns the new `applied`."""
        axes = self.d.axes
        row = self.d.positions[b.first + b.count - 1] if b.count else self._prev(b)
        by_letter = {w.letter: w for w in words}
        new_applied = list(self.applied)
        axis_ends = [w.end for w in words if w.letter in "XYZABC"]
        insert_at = max(axis_ends) if axis_ends else (words[-1].end if words else len(text))
        lower, sep = self._style(text, words, insert_at)
        inserts: list[str] = []
        for i, a in enumerate(axes):
            if i in skip:
                continue
            ci = float(target_c[i])
            s = self._s(i, b)
            res = self._res(i, b)
            w = by_letter.get(a)
            if w is not None:
                v = w.value
                dec = max(decimals_of(w.number), res)
                new = round_to(self._word_value(i, b, v, ci, self.applied[i]), dec)
                if abs(new - v) < 0.5 * 10.0 ** -dec:
                    new = v  # rounds to the written number: keep the text
                else:
                    edit.replace(w.num_start, w.end, format_number(new, dec, w.number))
                new_applied[i] = self._applied_after(i, b, v, new, self.applied[i])
            else:
                if ci == self.applied[i]:
                    continue
                # `actual`: the value this axis already has, as a word of this block would say.
                if b.incremental and not b.g53:
                    v = actual = 0.0
                elif b.g53:
                    v = row[i] / s
                    actual = v + self.applied[i] / s
                else:
                    v = (row[i] - b.offset[i]) / s
                    actual = v + (self.applied[i] - self.drift[i]) / s
                new = round_to(self._word_value(i, b, v, ci, self.applied[i]), res)
                if abs(new - actual) < 0.5 * 10.0 ** -res:
                    continue
                letter = a.lower() if lower else a
                inserts.append(f"{sep}{letter}{format_number(new, res)}")
                self.result.inserted_words += 1
                new_applied[i] = self._applied_after(i, b, v, new, self.applied[i])
        if inserts:
            edit.replace(insert_at, insert_at, "".join(inserts))
        return new_applied

    def _in_place(self, b: Block, c: np.ndarray) -> None:
        text, words = self._tokens(b)
        edit = _LineEdit(text)
        prev_applied = list(self.applied)
        new_applied = self._axis_edits(b, text, words, c, edit)
        if b.arc is not None:
            self._keep_arc(b, text, words, edit, prev_applied, new_applied)
        self.applied = new_applied
        self._commit(b, edit.result())

    def _commit(self, b: Block, new: str) -> None:
        if new != self.d.contents[b.index]:
            self.result.changed_lines += 1
            self.new_lines[b.index] = new

    # ---------------------------------------------------------------- kept arcs
    def _keep_arc(self, b: Block, text: str, words: list[Word], edit: _LineEdit,
                  prev_applied: list[float], new_applied: list[float]) -> None:
        arc = b.arc
        assert arc is not None
        i, j = arc.plane
        p0 = self._prev(b)
        p1 = self.d.positions[b.first]
        a0 = np.asarray(prev_applied)
        a1 = np.asarray(new_applied)
        start = (p0[i] + a0[i], p0[j] + a0[j])
        end = (p1[i] + a1[i], p1[j] + a1[j])
        guess = (arc.center[0] + (a0[i] + a1[i]) / 2, arc.center[1] + (a0[j] + a1[j]) / 2)
        center = arcs.kept_center(start, end, guess)
        s = b.scale
        by_letter = {w.letter: w for w in words}
        names = {(0, 1): ("I", "J")}
        axes = self.d.axes
        letter_of = {"X": "I", "Y": "J", "Z": "K"}
        li, lj = letter_of[axes[i]], letter_of[axes[j]]
        res = DECIMALS_INCH if s != 1.0 else DECIMALS_MM
        del names
        if arc.r_form:
            r = arc.r_sign * math.hypot(start[0] - center[0], start[1] - center[1]) / s
            rw = by_letter["R"]
            dec = max(decimals_of(rw.number), res)
            if abs(round_to(r, dec) - rw.value) >= 0.5 * 10.0 ** -dec:
                edit.replace(rw.num_start, rw.end, format_number(r, dec, rw.number))
        else:
            lower, sep = self._style(text, words, max(x.end for x in words))
            for k, letter in ((0, li), (1, lj)):
                if arc.absolute_center:
                    ax = (i, j)[k]
                    val = (center[k] - b.offset[ax] - self.drift[ax]) / s
                else:
                    val = (center[k] - start[k]) / s
                w = by_letter.get(letter)
                if w is not None:
                    dec = max(decimals_of(w.number), res)
                    if abs(round_to(val, dec) - w.value) >= 0.5 * 10.0 ** -dec:
                        edit.replace(w.num_start, w.end, format_number(val, dec, w.number))
                elif abs(round_to(val, res)) > 0:
                    pos = max(x.end for x in words)
                    edit.replace(pos, pos, f"{sep}{letter.lower() if lower else letter}"
                                 f"{format_number(val, res)}")
        # Deviation of the kept arc from the nominal arc moved by the interpolated correction.
        nominal_angle = arcs.sweep((p0[i], p0[j]), (p1[i], p1[j]), arc.center, arc.cw, arc.turns)
        angle = arcs.sweep(start, end, center, arc.cw, arc.turns)
        f = np.linspace(0.0, 1.0, 33)
        nom = arcs.arc_points(np.asarray(p0, dtype=float), np.asarray(p1, dtype=float),
                              (i, j), arc.center, nominal_angle, f)
        kept = arcs.arc_points(np.asarray(p0) + a0, np.asarray(p1) + a1, (i, j), center, angle, f)
        want = nom + a0[None, :] + f[:, None] * (a1 - a0)[None, :]
        lin = [k for k in range(self.n) if not self.rotary[k]]
        dev = float(np.max(np.linalg.norm((kept - want)[:, lin], axis=1)))
        self.result.arc_deviations.append(ArcDeviation(b.index + 1, dev))

    # ------------------------------------------------------- generated pieces
    def _replace(self, b: Block, rows_c: np.ndarray) -> None:
        text, words = self._tokens(b)
        lower, _ = self._style(text, words)
        sep = " " if any(ch.isspace() for ch in text) else ""
        axes = self.d.axes
        pos = self.d.positions
        prev = self._prev(b)
        orig_dec = [decimals_of(w.number) for w in words if w.letter in "XYZABC"]
        # Axes that move nominally in this block, or whose correction changes.
        rows_p = pos[b.first:b.first + b.count]
        moving = [i for i in range(self.n)
                  if (rows_p[:, i] != prev[i]).any() or (rows_c[:, i] != self.applied[i]).any()]
        if b.arc is not None:
            for k in b.arc.plane:
                if k not in moving:
                    moving.append(k)
            moving.sort()
        lines: list[str] = []
        prev_nom = np.array(prev, dtype=float)
        for r in range(b.count):
            parts = []
            for i in moving:
                s = self._s(i, b)
                dec = max([self._res(i, b), *orig_dec])
                nom = rows_p[r, i]
                ci = float(rows_c[r, i])
                if b.g53:
                    v = nom / s
                elif b.incremental:
                    v = (nom - prev_nom[i]) / s
                else:
                    v = (nom - b.offset[i]) / s
                new = round_to(self._word_value(i, b, v, ci, self.applied[i]), dec)
                self.applied[i] = self._applied_after(i, b, v, new, self.applied[i])
                letter = axes[i].lower() if lower else axes[i]
                parts.append(f"{letter}{format_number(new, dec)}")
            prev_nom = rows_p[r].copy()
            lines.append(sep.join(parts))
        feed_text = ""
        f_word = next((w for w in words if w.letter == "F"), None)
        if b.inverse_time:
            fdec = decimals_of(f_word.number) if f_word is not None else 4
            feed_text = format_number(b.feed * b.count, max(fdec, 4))
        # First line: the original with motion words replaced by the first piece.
        edit = _LineEdit(text)
        first_at: int | None = None
        g = "g" if lower else "G"
        f = "f" if lower else "F"
        motion_word = None
        for w in words:
            if w.letter in "XYZABC" or (b.arc is not None and w.letter in ARC_WORDS | {"P"}):
                start = w.start
                # Also drop the blank before a removed word so spacing stays as it was.
                while start > 0 and text[start - 1] in " \t" and first_at is not None:
                    start -= 1
                if first_at is None:
                    first_at = w.start
                edit.replace(start, w.end, "")
            elif w.letter == "G" and b.arc is not None and round(w.value * 10) in (20, 30):
                motion_word = w
            elif w.letter == "F" and b.inverse_time:
                edit.replace(w.num_start, w.end, feed_text)
        if first_at is None:
            first_at = len(text)
        head = lines[0]
        if b.arc is not None:
            if motion_word is not None:
                edit.replace(motion_word.start, motion_word.end, f"{g}1")
            else:
                head = f"{g}1{sep}{head}"
        edit.replace(first_at, first_at, head)
        out = [edit.result()]
        g1 = f"{g}1{sep}" if b.arc is not None else ""
        for piece in lines[1:]:
            extra = f"{sep}{f}{feed_text}" if b.inverse_time else ""
            out.append(f"{g1}{piece}{extra}")
        self.result.changed_lines += 1
        self.result.added_lines += len(out) - 1
        self.new_lines[b.index] = self.eol.join(out) if self.d.endings[b.index] == "" else (
            self.d.endings[b.index].join(out))

    # ------------------------------------------------------------ canned cycles
    def _cycle(self, b: Block, rows: np.ndarray) -> None:
        cy = b.cycle
        assert cy is not None
        line = b.index + 1
        rot = [i for i in range(self.n) if self.rotary[i]]
        if rot:
            moved = np.abs(rows[:, rot] - np.asarray(self.applied)[rot]) >= 0.5e-4
            if moved.any():
                # a run of hole lines names the first hole that would need it
                at = int(np.argmax(moved.any(axis=1))) if b.run is not None else 0
                raise UnsupportedGcodeError(
                    "a canned cycle cannot take a rotary-axis correction (rotary words are not "
                    "allowed in canned cycles)", line=line + at)
        if b.run is not None:
            self._hole_run(b, rows)
            return
        if b.count > 1 and self._repeats_differ(b, rows):
            self._cycle_unrolled(b, rows)
            return
        scan = self.d.scan
        if (FAST_CYCLES and b.count == 1 and not cy.starts_il and not b.incremental
                and not b.g53 and scan is not None and scan.simple[b.index]):
            text = self.d.contents[b.index]
            new = self._cycle_simple(b, rows[0].tolist(), text)
            if new != text:
                self.result.changed_lines += 1
                self.new_lines[b.index] = new
            return
        text, words = self._tokens(b)
        self._commit(b, self._cycle_text(b, rows[0], text, words))

    def _hole_run(self, b: Block, rows: np.ndarray) -> None:
        """A run of simple G90 hole lines (one block, `Interpreter._hole_lines`): each line
        as `_cycle_simple` writes a one-hole line, in order (the sticky R and bottom words and
        `applied` carry from hole to hole)."""
        if FAST_CYCLES and COMPILED_HOLES and self._hole_run_compiled(b, rows):
            return
        contents = self.d.contents
        for r in range(b.count):
            one = Block(b.index + r, b.first + r, 1, b.event, False, b.scale, False, b.offset,
                        cycle=b.cycle, feed=b.feed)
            text = contents[b.index + r]
            if FAST_CYCLES:
                new = self._cycle_simple(one, rows[r].tolist(), text)
                if new != text:
                    self.result.changed_lines += 1
                    self.new_lines[b.index + r] = new
            else:
                _, words = self._tokens(one)
                self._commit(one, self._cycle_text(one, rows[r], text, words))

    def _hole_run_compiled(self, b: Block, rows: np.ndarray) -> bool:
        """`_hole_run` in one call of the compiled `_text.holes` (the same arithmetic, in the
        same order); False where it cannot (no extension, no scan, a number too long for it):
        the caller loops then."""
        scan = self.d.scan
        cy = b.cycle
        info = b.run
        if _text is None or scan is None or cy is None or info is None:
            return False
        i0, k, n = b.index, b.count, self.n
        wd = _axis_words(scan, info.t0, info.t1, 0, axis_columns(self.d.axes))
        a = int(scan.starts[i0])
        starts = np.ascontiguousarray(scan.starts[i0:i0 + k + 1], dtype=np.int64) - a
        s = b.scale
        res = DECIMALS_INCH if s != 1.0 else DECIMALS_MM
        applied = np.array(self.applied, dtype=np.float64)
        hole = np.array([not r for r in self.rotary], dtype=np.uint8)
        letters = np.frombuffer("".join(self.d.axes).encode("ascii"), dtype=np.uint8)
        params = (n, cy.drill, res, s, cy.r_word, cy.z_word, int(cy.retract_to_r), cy.initial,
                  cy.r_level, self.il_applied, self.r_delta, self.z_delta)
        try:
            text, changed, inserted, r_delta, z_delta = _text.holes(
                memoryview(scan.raw)[a:int(scan.starts[i0 + k])], starts,
                np.ascontiguousarray(wd.ns - a, dtype=np.int64),
                np.ascontiguousarray(wd.ne - a, dtype=np.int64),
                np.ascontiguousarray(wd.lp - a, dtype=np.int64),
                np.ascontiguousarray(wd.row, dtype=np.int64),
                np.ascontiguousarray(wd.col, dtype=np.int64),
                wd.lower.astype(np.uint8), np.ascontiguousarray(rows, dtype=np.float64),
                np.ascontiguousarray(self.d.positions[b.first:b.first + k], dtype=np.float64),
                hole, letters, np.array(self.drift, dtype=np.float64),
                np.array(b.offset, dtype=np.float64), applied, params,
            )  # fmt: skip
        except ValueError:
            return False  # a number too long for the compiled path (nothing was changed)
        if text is not None:
            self.regions.append((i0, i0 + k, text.decode("ascii")))
        self.result.changed_lines += changed
        self.result.inserted_words += inserted
        self.applied = applied.tolist()
        self.r_delta, self.z_delta = r_delta, z_delta
        return True

    def _cycle_simple(self, b: Block, c: list[float], text: str) -> str:
        """`_cycle_text` of a G90 one-hole cycle line that is simple (N, axis and F words
        only: no R, no L) which does not set the initial level: the same arithmetic in the
        same order, with the words found by one regex pass."""
        cy = b.cycle
        assert cy is not None
        d = cy.drill
        axes = self.d.axes
        rotary = self.rotary
        drift = self.drift
        applied = self.applied
        s = b.scale
        res = DECIMALS_INCH if s != 1.0 else DECIMALS_MM
        half = 0.5 * 10.0 ** -res
        found: dict[str, re.Match[str]] = {}
        last: re.Match[str] | None = None
        lower = False
        for m in WORD_RE.finditer(text):
            letter = m.group(1)
            if letter.islower():
                lower = True
                letter = letter.upper()
            found[letter] = m
            if letter in "XYZABC":
                last = m
        assert last is not None  # a simple line has an axis word
        anchor = last.end()
        start = last.start()
        sep = " " if start == 0 or text[start - 1].isspace() else ""
        new_applied = list(applied)
        edits: list[tuple[int, int, str]] = []
        inserts: list[str] = []
        row = None
        for i, a in enumerate(axes):
            if i == d or rotary[i]:
                continue
            ci = c[i]
            mw = found.get(a)
            if mw is not None:
                num = mw.group(2)
                v = float(num)
                dec = max(decimals_of(num), res)
                new = round_to(v + (ci - drift[i]) / s, dec)
                if abs(new - v) < 0.5 * 10.0 ** -dec:
                    new = v
                else:
                    edits.append((mw.start(2), mw.end(), format_number(new, dec, num)))
                new_applied[i] = (new - v) * s + drift[i]
            else:
                if ci == applied[i]:
                    continue
                if row is None:
                    row = self.d.positions[b.first].tolist()
                v = (row[i] - b.offset[i]) / s
                actual = v + (applied[i] - drift[i]) / s
                new = round_to(v + (ci - drift[i]) / s, res)
                if abs(new - actual) < half:
                    continue
                inserts.append(f"{sep}{a.lower() if lower else a}{format_number(new, res)}")
                self.result.inserted_words += 1
                new_applied[i] = (new - v) * s + drift[i]
        cd = c[d]
        r_want = cy.r_word + (cd - drift[d]) / s
        z_want = cy.z_word + (cd - drift[d]) / s
        dletter = axes[d]
        # R: never on a simple line (sticky)
        new_r = round_to(r_want, res)
        if _sticky_holds(r_want, new_r, cy.r_word + self.r_delta, half):
            new_r = cy.r_word + self.r_delta
        else:
            inserts.append(f"{sep}{'r' if lower else 'R'}{format_number(new_r, res)}")
            self.result.inserted_words += 1
        mz = found.get(dletter)
        if mz is not None:
            num = mz.group(2)
            v = float(num)
            dec = max(decimals_of(num), res)
            new_z = round_to(z_want, dec)
            if abs(new_z - v) < 0.5 * 10.0 ** -dec:
                new_z = v
            else:
                edits.append((mz.start(2), mz.end(), format_number(new_z, dec, num)))
        else:
            new_z = round_to(z_want, res)
            if _sticky_holds(z_want, new_z, cy.z_word + self.z_delta, half):
                new_z = cy.z_word + self.z_delta
            else:
                inserts.append(f"{sep}{dletter.lower() if lower else dletter}"
                               f"{format_number(new_z, res)}")
                self.result.inserted_words += 1
        self.r_delta = new_r - cy.r_word
        self.z_delta = new_z - cy.z_word
        new_applied[d] = self._retract_applied(cy, self.r_delta * s + drift[d])
        self.applied = new_applied
        if not edits and not inserts:
            return text
        edits.sort()
        out = []
        at = 0
        for p, q, new_text in edits:  # number spans of axis words: all end by `anchor`
            out.append(text[at:p])
            out.append(new_text)
            at = q
        out.append(text[at:anchor])
        out.extend(inserts)
        out.append(text[anchor:])
        return "".join(out)

    def _repeats_differ(self, b: Block, rows: np.ndarray) -> bool:
        """L repeats share their words: they can keep them only if every hole takes the same
        correction and, in G91, the hole axes need no change (each repeat adds the step)."""
        if np.ptp(rows, axis=0).any():
            return True
        if not b.incremental:
            return False
        assert b.cycle is not None
        d = b.cycle.drill
        # Equal up to what the written numbers can express (0.5e-4 mm, 0.5e-5 inch).
        tol = 0.5 * 10.0 ** -(DECIMALS_INCH if b.scale != 1.0 else DECIMALS_MM) * b.scale
        hole_c = np.delete(rows[0], d)
        hole_a = np.delete(np.asarray(self.applied), d)
        return bool((np.abs(hole_c - hole_a) > tol).any())

    def _cycle_unrolled(self, b: Block, rows: np.ndarray) -> None:
        """Write L repeats as the line without L plus one continuation line per further hole
        (its hole-axis words, or its bottom word when it has none), each with its correction;
        continuation lines mean the same in rs274: sticky R / bottom, same initial level."""
        cy = b.cycle
        assert cy is not None
        text, words = self._tokens(b)
        lw = next(w for w in words if w.letter == "L")
        cut = lw.start
        while cut > 0 and text[cut - 1] in " \t":
            cut -= 1
        first_text = text[:cut] + text[lw.end:]
        dletter = self.d.axes[cy.drill]
        hole = [w for w in words if w.letter in "XYZABC" and w.letter != dletter]
        if not hole:
            hole = [w for w in words if w.letter == dletter]
        cont = " ".join(text[w.start:w.end] for w in hole)
        outs = []
        for r in range(b.count):
            one = replace(cy, repeats=1, starts_il=cy.starts_il and r == 0)
            sub = Block(b.index, b.first + r, 1, b.event, b.incremental, b.scale, False,
                        b.offset, cycle=one)
            t = first_text if r == 0 else cont
            outs.append(self._cycle_text(sub, rows[r], t, tokenize_line(t, b.index + 1).words))
        eol = self.d.endings[b.index] or self.eol
        self.new_lines[b.index] = eol.join(outs)
        self.result.changed_lines += 1
        self.result.added_lines += b.count - 1

    def _cycle_text(self, b: Block, c: np.ndarray, text: str, words: list[Word]) -> str:
        """One cycle line (one hole) corrected by `c`; updates `applied` and the sticky R / Z."""
        cy = b.cycle
        assert cy is not None
        d = cy.drill
        rot = [i for i in range(self.n) if self.rotary[i]]
        edit = _LineEdit(text)
        prev_applied = list(self.applied)
        new_applied = self._axis_edits(b, text, words, c, edit, skip=frozenset({d, *rot}))
        s = b.scale
        res = DECIMALS_INCH if s != 1.0 else DECIMALS_MM
        cd = float(c[d])
        if cy.starts_il:
            self.il_applied = prev_applied[d]
        if b.incremental:
            r_want = cy.r_word + (cd - self.il_applied) / s
            z_want = cy.z_word
        else:
            r_want = cy.r_word + (cd - self.drift[d]) / s
            z_want = cy.z_word + (cd - self.drift[d]) / s
        by_letter = {w.letter: w for w in words}
        anchor = max((x.end for x in words if x.letter in "XYZABCR"), default=words[-1].end)
        lower, sep = self._style(text, words, anchor)
        dletter = self.d.axes[d]
        written: dict[str, float] = {}
        for letter, want, nominal, delta in (("R", r_want, cy.r_word, self.r_delta),
                                             (dletter, z_want, cy.z_word, self.z_delta)):
            w = by_letter.get(letter)
            if w is not None:
                dec = max(decimals_of(w.number), res)
                new = round_to(want, dec)
                if abs(new - w.value) < 0.5 * 10.0 ** -dec:
                    new = w.value
                else:
                    edit.replace(w.num_start, w.end, format_number(new, dec, w.number))
            else:
                new = round_to(want, res)
                if _sticky_holds(want, new, nominal + delta, 0.5 * 10.0 ** -res):
                    new = nominal + delta
                else:
                    shown = letter.lower() if lower else letter
                    edit.replace(anchor, anchor, f"{sep}{shown}{format_number(new, res)}")
                    self.result.inserted_words += 1
            written[letter] = new
        self.r_delta = written["R"] - cy.r_word
        self.z_delta = written[dletter] - cy.z_word
        r_applied = (self.il_applied + self.r_delta * s if b.incremental
                     else self.r_delta * s + self.drift[d])  # fmt: skip
        new_applied[d] = self._retract_applied(cy, r_applied)
        self.applied = new_applied
        return edit.result()

    def _retract_applied(self, cy: CycleInfo, r_applied: float) -> float:
        """`applied` of the drill axis after a hole, from the R level's (`r_applied`): G99
        retracts to R; G98 to the higher of the initial level and R as the corrected program
        has them, which is not always the nominal program's choice: with the two levels closer
        than their corrections differ (an initial level at R: `Z2` then `G98 G81 ... R2`) the
        other one can be the higher."""
        if cy.retract_to_r:
            return r_applied
        actual = max(cy.initial + self.il_applied, cy.r_level + r_applied)
        return actual - max(cy.initial, cy.r_level)


def _sticky_holds(want: float, rounded: float, current: float, half: float) -> bool:
    """A canned cycle's sticky R or bottom value `current` (what the last written word set,
    in program units; it may carry more decimals than the resolution) stays as it is when the
    value wanted differs from it by less than half a unit, or rounds to within half a unit of
    it. Rounding alone would insert a word on the line after `Z-20.507085` even with no
    correction (-20.50709 is half a unit away)."""
    return abs(want - current) < half or abs(rounded - current) < half


def write_program(data: ProgramData, corrections: np.ndarray) -> WriteResult:
    """Apply `corrections` ((N, n) mm and degrees, one row per point) to the program text."""
    c = np.asarray(corrections, dtype=np.float64)
    if c.shape != data.positions.shape:
        raise GcodeError(
            f"corrections have shape {c.shape}, expected {data.positions.shape} (points, axes)")
    if not np.isfinite(c).all():
        raise GcodeError("corrections contain NaN or infinity")
    return Writer(data, c).run()
