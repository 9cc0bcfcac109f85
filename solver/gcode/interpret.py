"""Modal interpretation of a tokenized program into absolute points (LinuxCNC RS274/NGC rules).

Positions are machine coordinates as far as the program determines them: program coordinates
plus the G92 / G52 offsets the program sets (LinuxCNC keeps both in one offset vector); the
G54-G59.3 work offsets and tool length offsets (G43 H) live in the controller and are taken as
zero, as rs274 does without a parameter file (the machine description carries the tool).
Linear axes in mm (inch programs converted), rotary axes in degrees.

Treatment of constructs (all refusals are UnsupportedGcodeError naming line and column, or are
passed through and listed when `ReadOptions.passthrough_unsupported`):
* refused: parameters / expressions (`X[#1+2]`, `Z#<depth>`, assignments to #5000 and up),
  O-word flow and calls, M98/M99, TCP / tilted-plane modes (G43.4, G43.5, G68.2, M128, TRAORI,
  M428), G10, G28/G30, G38.x probing, G33/G76 threading, G5.x splines, cutter compensation
  G41/G42, G43.1/G43.2, G7, G92.3, polar words (`@`, `^`), unknown G codes and letters.
* canned cycles G73, G81-G86, G88, G89 (G17/G18/G19, G90/G91, G98/G99, sticky R and bottom,
  L repeats, continuation lines, the initial level kept as rs274 keeps it); refused: G87 (back
  boring), G84 outside G17 (rs274 2.9 feeds another axis there), rotary words in cycles.
* an explicit G0/G1 without axis words is a zero-length move (a point), an explicit G2/G3
  without plane words a full circle, as rs274 2.9 does.
* G53 words are machine positions; the active tool length offset is not known here (rs274
  subtracts it from what it prints), G43/G49 and T/M6 change no position.
* block delete `/`: the line is executed (rs274's block-delete switch is off).
* M2 / M30 and a closing `%` end the program: later lines are copied unchanged (a `%` after
  code that no `%` opened also ends it; rs274 rejects such a file, vecomp accepts it).
* numbers are ASCII only; values beyond 1e9 and lines that would become more than MAX_PIECES
  chords or pieces are GcodeErrors.
* passing through a refused line that can move axes (or a TCP region) makes every later
  position unknown, so every later line is passed through too (each is listed); an O-word
  subroutine definition (`o.. sub` .. `o.. endsub`) is passed through without that effect
  because it does not run where it is written.
"""

from __future__ import annotations

import math
import re
from bisect import bisect_left, insort
from collections.abc import Sequence

import numpy as np

from solver.errors import GcodeError, UnsupportedGcodeError
from solver.gcode import arcs
from solver.gcode.blocks import (
    EVENT_G92,
    EVENT_G92_RESET,
    EVENT_MOTION,
    ArcInfo,
    Block,
    CycleInfo,
)
from solver.gcode.comments import parse_directive
from solver.gcode.program import (
    FEED_INVERSE_TIME,
    FEED_PER_MINUTE,
    FEED_PER_REV,
    KIND_ARC,
    KIND_ARC_CHORD,
    KIND_FEED,
    KIND_HOLE,
    KIND_PIECE,
    KIND_RAPID,
    Directive,
    PassedLine,
    ProgramData,
    ReadOptions,
)
from solver.gcode.runs import MIN_RUN, parse_run, run_positions
from solver.gcode.scan import TextScan
from solver.gcode.tokens import (
    ASSIGN_RE,
    PLAIN_LINE_RE,
    WORD_RE,
    Word,
    tokenize_line,
)

MM_PER_INCH = 25.4
MAX_PIECES = 100_000  #: chords or pieces one source line may become
MAX_ABS_VALUE = 1e9  #: mm / deg (or program units): larger word values are refused as absurd
ALL_AXES = "XYZABC"
ROTARY = frozenset("ABC")

# G codes as round(10 * number): G43.4 -> 434.
MOTION_G = frozenset({0, 10, 20, 30, 730, 800, 810, 820, 830, 840, 850, 860, 870, 880, 890})
CYCLE_G = frozenset({730, 810, 820, 830, 840, 850, 860, 870, 880, 890})
KNOWN_G = MOTION_G | frozenset({
    40, 80, 170, 180, 190, 200, 210, 400, 430, 490, 520, 530, 540, 550, 560, 570, 580, 590,
    591, 592, 593, 610, 611, 640, 900, 910, 901, 911, 920, 921, 922, 930, 940, 950, 960, 970,
    980, 990, 690,
})
TCP_ON_G = {434: "G43.4 (TCP)", 435: "G43.5 (TCP)", 682: "G68.2 (tilted work plane)"}
TCP_OFF_G = frozenset({490, 690})
TCP_ON_M = {128: "M128 (TCP)", 428: "M428 (TCP, LinuxCNC remap)"}
TCP_OFF_M = frozenset({129, 429})
REFUSED_G = {
    100: "G10 (changes offset or tool tables)",
    280: "G28 (move to a stored position)", 281: "G28.1", 300: "G30 (stored position)",
    301: "G30.1", 382: "G38.2 probing", 383: "G38.3 probing", 384: "G38.4 probing",
    385: "G38.5 probing", 330: "G33 spindle-synchronized motion", 331: "G33.1 rigid tapping",
    760: "G76 threading cycle", 50: "G5 spline", 51: "G5.1 spline", 52: "G5.2 NURBS",
    53: "G5.3 NURBS", 410: "G41 cutter compensation", 420: "G42 cutter compensation",
    411: "G41.1 cutter compensation", 421: "G42.1 cutter compensation",
    431: "G43.1 dynamic tool length offset", 432: "G43.2 additional tool length offset",
    70: "G7 lathe diameter mode", 923: "G92.3 (restores unknown offsets)",
    150: "G15 polar mode", 160: "G16 polar mode",
    700: "G70 lathe cycle", 710: "G71 lathe cycle", 720: "G72 lathe cycle",
    740: "G74 tapping cycle", 120: "G12", 130: "G13",
}
REFUSED_M = {98: "M98 subprogram call", 99: "M99 subprogram return"}
END_M = frozenset({2, 30})
OTHER_LETTERS = frozenset("NFSTHDPQRLIJK")

_TRAORI_RE = re.compile(r"\b(TRAORI|TRAFOOF|CYCLE800)\b", re.I)
_OWORD_KIND_RE = re.compile(
    r"[ \t]*/?[ \t]*(?:[Nn][ \t]*\d+(?:\.\d*)?[ \t]*)?[Oo][ \t]*(?:<[^>]*>|\d+|\[[^\]]*\])"
    r"[ \t]*([A-Za-z]*)", re.A
)
#: the drill axis of a canned cycle in each plane (G17 Z, G18 Y, G19 X)
_DRILL_AXIS = {170: "Z", 180: "Y", 190: "X"}
_AXIS_LETTER_RE = re.compile(r"[XYZABCUVWxyzabcuvw]")


class _RefusalError(Exception):
    """Internal: an UnsupportedGcodeError plus whether the refused line can move axes."""

    def __init__(self, err: UnsupportedGcodeError, moves: bool) -> None:
        super().__init__(str(err))
        self.err = err
        self.moves = moves


def _gcode(w: Word, line: int) -> int:
    v = w.value
    code = round(v * 10)
    if abs(code - v * 10) > 1e-6 or code < 0:
        raise GcodeError(f"G{w.number} is not a G code", line=line, column=w.start + 1)
    return code


class Interpreter:
    """Runs the modal state machine over the lines of one program (see module docstring)."""

    def __init__(self, axes: Sequence[str], options: ReadOptions) -> None:
        self.axes = tuple(axes)
        self.opt = options
        self.n = len(self.axes)
        self.index = {a: i for i, a in enumerate(self.axes)}
        self.rotary = [a in ROTARY for a in self.axes]
        self.pos = [0.0] * self.n
        self.offset = [0.0] * self.n
        self.offset_t = tuple(self.offset)
        self.scale = 1.0
        self.start_units = "mm"
        self.units_seen = False
        self.incremental = False
        self.arc_absolute = False
        self.plane = 170
        self.motion: int | None = None  # rs274 starts in G80 (no motion mode)
        self.feed_mode = FEED_PER_MINUTE
        self.feed = 0.0
        self.retract_to_r = False  # G98
        self.cycle_r: float | None = None
        self.cycle_z: float | None = None
        self.cycle_il: float | None = None  # initial level of the drill axis (see _cycle)
        self.cycle_motion: int | None = None
        self.chunks_pos: list[np.ndarray] = []
        self.chunks_line: list[np.ndarray] = []
        self.chunks_kind: list[np.ndarray] = []
        self.chunks_fm: list[np.ndarray] = []
        self.chunk_rows = 0
        self.flat: list[float] = []
        self.lines: list[int] = []
        self.kinds: list[int] = []
        self.feed_modes: list[int] = []
        self.blocks: list[Block] = []
        self.directives: list[Directive] = []
        self.passthrough: list[PassedLine] = []
        self.ended = False
        self.percent_open = False
        self.seen_code = False
        self.tcp_region: str | None = None  # set while passing a TCP region through
        self.sub_region: str | None = None  # set while passing a subroutine definition through
        self.tainted_by: int | None = None
        self.contents: Sequence[str] = []
        self.scan: TextScan | None = None
        self.cur = 0  # 0-based index of the line being interpreted
        self.after_cycle = False  # the current position is not the last point (see _add_motion)

    # ----------------------------------------------------------------- driver
    def run(self, text: str, scan: TextScan | None = None) -> ProgramData:
        """Interpret `text` (`scan`: its TextScan for these axes, if made already)."""
        plain = PLAIN_LINE_RE.fullmatch
        findall = WORD_RE.findall
        if scan is None:
            scan = TextScan(text, self.axes)
        contents = scan.contents()
        endings = scan.endings()
        self.contents = contents
        total = len(contents)
        self.scan = scan
        is_simple = scan.simple.tolist()
        breaks = np.append(np.flatnonzero(~scan.simple), total)
        extra: list[int] = []  # lines found unfit for the run path while reading runs
        idx = 0
        while idx < total:
            content = contents[idx]
            if self.ended:
                break
            self.cur = idx
            ln = idx + 1
            if self.tainted_by is not None:
                self.passthrough.append(
                    PassedLine(ln, f"after the pass-through of line {self.tainted_by}: "
                                   "axis positions unknown"))
                idx += 1
                continue
            if self.tcp_region is not None or self.sub_region is not None:
                self._in_region(content, ln)
                idx += 1
                continue
            straight = self.motion in (0, 10) and self.opt.max_segment is None
            if is_simple[idx] and (straight or self._holes_ready()):
                end = int(breaks[np.searchsorted(breaks, idx)])
                at = bisect_left(extra, idx)
                if at < len(extra):
                    end = min(end, extra[at])
                if end - idx >= MIN_RUN:
                    got = self._run_lines(idx, end) if straight else self._hole_lines(idx, end)
                    if got is True:
                        idx = end
                        continue
                    if got is not False:
                        for j in got:
                            is_simple[j] = False
                            insort(extra, j)
                        continue  # the same line again, with the run cut before those lines
                # Too short or unusual: the lines go one by one below.
            if plain(content) is not None and "/" not in content:
                words = findall(content)
                if words:
                    # Upper-case letters and plain numbers need no spans.
                    try:
                        self._block(idx, ln, [(a.upper(), b) for a, b in words], None)
                    except _RefusalError as r:
                        self._refused(r, ln)
                    except UnsupportedGcodeError as e:
                        self._refused(_RefusalError(e, moves=True), ln)
                idx += 1
                continue
            try:
                self._slow_line(idx, ln, content)
            except _RefusalError as r:
                self._refused(r, ln)
            except UnsupportedGcodeError as e:
                # Refused deep in a motion (arcs="reject", G87, ...): the block may have set
                # modes already, so everything after it is passed through as well.
                self._refused(_RefusalError(e, moves=True), ln)
            idx += 1
        self._flush()
        n = self.n
        data = ProgramData(
            axes=self.axes,
            positions=np.concatenate([np.zeros((0, n)), *self.chunks_pos]),
            line=np.concatenate([np.zeros(0, np.int64), *self.chunks_line]),
            kind=np.concatenate([np.zeros(0, np.int8), *self.chunks_kind]),
            feed_mode=np.concatenate([np.zeros(0, np.int8), *self.chunks_fm]),
            start=np.zeros(self.n),
            directives=self.directives,
            passthrough=self.passthrough,
            units=self.start_units,
            blocks=self.blocks,
            contents=contents,
            endings=endings,
            scan=scan,
        )
        return data

    # ------------------------------------------------------------- row store
    def _nrows(self) -> int:
        return self.chunk_rows + len(self.lines)

    def _flush(self) -> None:
        """Move the rows collected in lists into the array chunks."""
        if not self.lines:
            return
        self.chunks_pos.append(np.array(self.flat, dtype=np.float64).reshape(-1, self.n))
        self.chunks_line.append(np.array(self.lines, dtype=np.int64))
        self.chunks_kind.append(np.array(self.kinds, dtype=np.int8))
        self.chunks_fm.append(np.array(self.feed_modes, dtype=np.int8))
        self.chunk_rows += len(self.lines)
        self.flat, self.lines, self.kinds, self.feed_modes = [], [], [], []

    def _run_lines(self, i0: int, i1: int) -> bool | list[int]:
        """Interpret simple lines i0..i1 (0-based, end excluded) at once: True when done, or
        the lines that must go line by line (the line path then reports what is wrong with
        them; the lines before them can still be a run)."""
        assert self.motion is not None and self.scan is not None
        parsed = parse_run(self.scan, i0, i1, self.axes, self.motion, self.feed)
        if isinstance(parsed, np.ndarray):
            return [int(j) for j in parsed]
        words, motion, feed, has_feed = parsed
        feeds = motion == 10
        # G93 needs an F on every G1, the other feed modes a non-zero feed.
        need = ~has_feed if self.feed_mode == FEED_INVERSE_TIME else feed == 0.0
        unfed = feeds & need
        if unfed.any():
            # A G1 without feed: the line path raises there, in the same state.
            return [i0 + int(np.argmax(unfed))]
        scale = np.array([1.0 if r else self.scale for r in self.rotary])
        pos = run_positions(words, np.array(self.pos), scale, np.array(self.offset),
                            self.incremental)
        if not self.incremental and np.all(scale == 1.0) and all(o == 0.0 for o in self.offset):
            # The positions hold the words' values where they are present (v * 1 + 0): the
            # writer reads them there instead of keeping a second (k, n) copy.
            words.values = None
        first = self._add_rows(i0, i1, pos,
                               np.where(motion == 0, KIND_RAPID, KIND_FEED).astype(np.int8))
        k = i1 - i0
        self._add_motion(Block(i0, first, k, EVENT_MOTION, self.incremental, self.scale, False,
                                 self.offset_t, run=words))
        self.pos = pos[-1].tolist()
        self.motion = int(motion[-1])
        self.feed = float(feed[-1])
        self.seen_code = True
        return True

    def _add_rows(self, i0: int, i1: int, pos: np.ndarray, kinds: np.ndarray) -> int:
        """Append the points (i1 - i0, n) of lines i0..i1, one per line, as an array chunk;
        returns the index of the first."""
        self._flush()
        first = self.chunk_rows
        self.chunks_pos.append(pos)
        self.chunks_line.append(np.arange(i0 + 1, i1 + 1, dtype=np.int64))
        self.chunks_kind.append(kinds)
        self.chunks_fm.append(np.full(i1 - i0, self.feed_mode, dtype=np.int8))
        self.chunk_rows += i1 - i0
        return first

    def _holes_ready(self) -> bool:
        """Whether simple lines now are canned-cycle holes that `_hole_lines` can read at once:
        a G90 cycle already under way (its initial level, R and bottom set by an earlier block
        of the same cycle code) with a feed, in a cycle the line path does not refuse."""
        mo = self.motion
        return (
            mo in CYCLE_G and mo != 870 and not (mo == 840 and self.plane != 170)
            and not self.incremental and self.cycle_il is not None
            and self.cycle_motion == mo and self.cycle_r is not None
            and self.cycle_z is not None and self.feed_mode != FEED_INVERSE_TIME
            and self.feed != 0.0 and _DRILL_AXIS[self.plane] in self.index
        )  # fmt: skip

    def _hole_lines(self, i0: int, i1: int) -> bool | list[int]:
        """Simple lines i0..i1 (0-based, end excluded) in a canned cycle (`_holes_ready`), one
        hole each, read at once: the same points, blocks' data and state as `_cycle` line by
        line, in one block. True when done, or the lines that must go line by line (a G or F
        word, a word of the drill axis or of a rotary axis: the line path handles or reports
        them; the lines before them can still be a run)."""
        assert self.motion is not None and self.scan is not None
        parsed = parse_run(self.scan, i0, i1, self.axes, self.motion, self.feed)
        if isinstance(parsed, np.ndarray):
            return [int(j) for j in parsed]
        words, motion, _feed, has_feed = parsed
        d = self.index[_DRILL_AXIS[self.plane]]
        bad = has_feed | (motion != self.motion) | words.present[:, d]
        bad |= words.present[:, np.array(self.rotary, dtype=bool)].any(axis=1)
        assert self.cycle_r is not None and self.cycle_z is not None
        assert self.cycle_il is not None
        s = self.scale
        initial = self.cycle_il
        r_level = self.cycle_r * s + self.offset[d]
        bottom = self.cycle_z * s + self.offset[d]
        if bottom > r_level + 1e-12:
            return [i0]  # the line path raises
        if bad.any():
            return [i0 + int(np.argmax(bad))]
        retract = r_level if self.retract_to_r else max(initial, r_level)
        scale = np.array([1.0 if r else s for r in self.rotary])
        pos = run_positions(words, np.array(self.pos), scale, np.array(self.offset), False)
        pos[:, d] = bottom
        k = i1 - i0
        first = self._add_rows(i0, i1, pos, np.full(k, KIND_HOLE, dtype=np.int8))
        info = CycleInfo(d, self.cycle_r, self.cycle_z, self.retract_to_r, 1, False, initial,
                         r_level)
        self._add_motion(Block(i0, first, k, EVENT_MOTION, False, s, False, self.offset_t,
                               cycle=info, feed=self.feed, run=words))
        last = pos[-1].tolist()
        last[d] = retract
        self.pos = last
        self.seen_code = True
        return True

    def _refused(self, r: _RefusalError, ln: int) -> None:
        if not self.opt.passthrough_unsupported:
            raise r.err
        self.passthrough.append(PassedLine(ln, r.err.detail))
        if r.moves and self.tcp_region is None and self.sub_region is None:
            self.tainted_by = ln

    def _in_region(self, content: str, ln: int) -> None:
        """Pass a TCP region or subroutine definition through until its closing line."""
        reason = self.tcp_region or self.sub_region or ""
        self.passthrough.append(PassedLine(ln, f"inside {reason}"))
        code = re.sub(r"\([^)]*\)|;.*", "", content)
        if self.sub_region is not None:
            m = _OWORD_KIND_RE.match(code)
            if m and m.group(1).lower() == "endsub":
                self.sub_region = None
            return
        up = code.upper().replace(" ", "")
        if re.search(r"M0*(129|429)(?!\d)|G0*49(?![\d.])|G0*69(?![\d.])|TRAFOOF", up):
            self.tcp_region = None
            # Axis positions reached in TCP mode are tool-tip coordinates, not axis commands.
            self.tainted_by = ln

    # ------------------------------------------------------------ slow path
    def _slow_line(self, idx: int, ln: int, content: str) -> None:
        if _TRAORI_RE.search(content.split(";")[0]):
            m = _TRAORI_RE.search(content)
            assert m is not None
            self._tcp_refusal(f"{m.group(1).upper()} (Siemens transformation)", ln, m.start())
        try:
            tl = tokenize_line(content, ln)
        except UnsupportedGcodeError as e:
            raise _RefusalError(e, moves=True) from e
        for start, end in tl.comments:
            params = parse_directive(content[start:end], ln, start + 1)
            if params is not None:
                self.directives.append(Directive(ln, params))
        if tl.percent:
            if self.seen_code or self.percent_open:
                self.ended = True
            self.percent_open = True
            return
        if tl.oword:
            m = _OWORD_KIND_RE.match(content)
            kind = m.group(1).lower() if m else ""
            err = UnsupportedGcodeError(
                f"O-word statement ({kind or 'label'}): control flow and subprograms are not "
                "compensated as text", line=ln, column=1)
            if kind == "sub" and self.opt.passthrough_unsupported:
                self.passthrough.append(PassedLine(ln, err.detail))
                self.sub_region = "a subroutine definition"
                return
            raise _RefusalError(err, moves=kind not in ("sub", "endsub"))
        if tl.expression_col is not None:
            col = tl.expression_col
            am = ASSIGN_RE.match(content)
            if am is not None and not tl.words:
                num = am.group("num")
                if num is not None and int(num) >= 5000:
                    raise _RefusalError(UnsupportedGcodeError(
                        f"assignment to parameter #{num} (offsets / system state)",
                        line=ln, column=col + 1), moves=True)
                self.seen_code = True
                return  # a plain parameter assignment moves nothing; its use is refused
            code = re.sub(r"\([^)]*\)|;.*", "", content)
            raise _RefusalError(UnsupportedGcodeError(
                "axis or word value from a parameter or expression cannot be compensated as "
                "text", line=ln, column=col + 1), moves=bool(_AXIS_LETTER_RE.search(code)))
        if not tl.words:
            return
        self._block(idx, ln, [(w.letter, w.number) for w in tl.words], tl.words)

    def _tcp_refusal(self, what: str, ln: int, col: int) -> None:
        err = UnsupportedGcodeError(
            f"{what}: axis words are tool-tip coordinates, not axis commands", line=ln,
            column=col + 1)
        if self.opt.passthrough_unsupported:
            self.tcp_region = f"the {what} region opened on line {ln}"
            raise _RefusalError(err, moves=False) from None
        raise _RefusalError(err, moves=True)

    # ------------------------------------------------------------ one block
    def _col(self, spans: list[Word] | None, k: int) -> int | None:
        if spans is None:
            # Fast-path lines carry no spans: tokenize again, only to name the column.
            spans = tokenize_line(self.contents[self.cur], self.cur + 1).words
        return spans[k].start + 1 if k < len(spans) else None

    def _block(self, idx: int, ln: int, words: list[tuple[str, str]],
               spans: list[Word] | None) -> None:
        self.seen_code = True
        gs: list[int] = []
        ms: list[int] = []
        vals: dict[str, float] = {}
        axis_words: dict[int, float] = {}
        for k, (letter, num) in enumerate(words):
            if len(num) > 20 and not abs(float(num.replace(" ", "").replace("\t", ""))) < \
                    MAX_ABS_VALUE:
                raise GcodeError(f"{letter} value out of range", line=ln,
                                 column=self._col(spans, k))
            if letter == "G":
                v = float(num.replace(" ", "").replace("\t", ""))
                code = round(v * 10)
                if abs(code - v * 10) > 1e-6:
                    raise GcodeError(f"G{num} is not a G code", line=ln, column=self._col(spans, k))
                gs.append(code)
                continue
            if letter == "M":
                v = float(num.replace(" ", "").replace("\t", ""))
                if v != int(v):
                    raise GcodeError(f"M{num} is not an M code", line=ln,
                                     column=self._col(spans, k))
                ms.append(int(v))
                continue
            if letter in ALL_AXES:
                i = self.index.get(letter)
                if i is None:
                    raise GcodeError(
                        f"{letter} word, but the machine has no {letter} axis (axes "
                        f"{''.join(self.axes)})", line=ln, column=self._col(spans, k))
                if i in axis_words:
                    raise GcodeError(f"multiple {letter} words on one line", line=ln,
                                     column=self._col(spans, k))
                axis_words[i] = float(num.replace(" ", "").replace("\t", ""))
                continue
            if letter in OTHER_LETTERS:
                if letter in vals and letter != "N":
                    raise GcodeError(f"multiple {letter} words on one line", line=ln,
                                     column=self._col(spans, k))
                vals[letter] = float(num.replace(" ", "").replace("\t", ""))
                continue
            if letter in "UVW":
                raise GcodeError(f"{letter} word, but the machine has no {letter} axis (axes "
                                 f"{''.join(self.axes)})", line=ln, column=self._col(spans, k))
            raise _RefusalError(UnsupportedGcodeError(
                f"unsupported word letter {letter}", line=ln, column=self._col(spans, k)),
                moves=True)

        motion: int | None = None
        nonmodal: int | None = None
        g53 = False
        for code in gs:
            if code in TCP_ON_G:
                self._tcp_refusal(TCP_ON_G[code], ln, 0)
            if code in REFUSED_G:
                raise _RefusalError(UnsupportedGcodeError(
                    f"{REFUSED_G[code]} is not supported", line=ln), moves=True)
            if code not in KNOWN_G:
                raise _RefusalError(UnsupportedGcodeError(
                    f"unknown G code G{code / 10:g}", line=ln), moves=True)
            if code in MOTION_G or code == 800:
                if motion == 800 or (motion is not None and code == 800):
                    # rs274 accepts G80 with another motion code: the other one wins.
                    motion = motion if code == 800 else code
                    continue
                if motion is not None:
                    raise GcodeError("two motion G codes on one line", line=ln)
                motion = code
            elif code in (520, 920, 921, 922):
                if nonmodal is not None:
                    raise GcodeError("two non-modal G codes on one line", line=ln)
                nonmodal = code
            elif code == 530:
                g53 = True
        for m in ms:
            if m in TCP_ON_M:
                self._tcp_refusal(TCP_ON_M[m], ln, 0)
            if m in REFUSED_M:
                raise _RefusalError(UnsupportedGcodeError(
                    f"{REFUSED_M[m]} is not compensated as text", line=ln), moves=True)

        # RS274/NGC order of execution: feed mode, feed, ..., plane, units, distance, motion.
        for code in gs:
            if code == 930:
                self.feed_mode = FEED_INVERSE_TIME
            elif code == 940:
                self.feed_mode = FEED_PER_MINUTE
            elif code == 950:
                self.feed_mode = FEED_PER_REV
        if "F" in vals:
            self.feed = vals["F"]
        for code in gs:
            if code in (170, 180, 190):
                self.plane = code
            elif code == 200:
                self.scale = MM_PER_INCH
                if not self.units_seen and self._nrows() == 0:
                    self.start_units = "inch"
                self.units_seen = True
            elif code == 210:
                self.scale = 1.0
                self.units_seen = True
            elif code == 900:
                self.incremental = False
            elif code == 910:
                self.incremental = True
            elif code == 901:
                self.arc_absolute = True
            elif code == 911:
                self.arc_absolute = False
            elif code == 980:
                self.retract_to_r = False
            elif code == 990:
                self.retract_to_r = True
        if "R" in vals and motion is None and self.motion not in CYCLE_G and self.motion not in (
                20, 30):
            if 19 in ms and 640 in gs:
                raise GcodeError("R word is ambiguous on a line with both G64 and M19",
                                 line=ln)
            if 19 not in ms:
                raise GcodeError("R word with no G code that uses it", line=ln)

        if nonmodal is not None:
            self._offsets(idx, ln, nonmodal, axis_words)
            axis_words = {}
        if motion == 800:
            self.motion = None
            if axis_words:
                raise GcodeError("cannot use axis values with G80", line=ln)
        elif motion is not None:
            self.motion = motion
        if self.motion not in CYCLE_G:
            self.cycle_il = None
            self.cycle_motion = None
        if g53 and self.motion not in (0, 10) and axis_words:
            raise GcodeError("G53 is only allowed with G0 or G1", line=ln)
        # rs274 (2.9) executes an explicit G0/G1/G2/G3 even without axis words: G0 / G1 as a
        # zero-length move, an arc as a full circle. We do the same so points match its motions.
        explicit = motion in (0, 10, 20, 30)
        if axis_words or explicit:
            if self.motion is None:
                raise GcodeError("axis words without a motion mode (G0/G1/G2/G3/G8x)", line=ln)
            mo = self.motion
            if mo in (0, 10):
                self._straight(idx, ln, mo, axis_words, g53, "F" in vals)
            elif mo in (20, 30):
                self._arc(idx, ln, mo == 20, axis_words, vals)
            else:
                self._cycle(idx, ln, axis_words, vals, spans is not None)
        if any(m in END_M for m in ms):
            self.ended = True

    # --------------------------------------------------------------- offsets
    def _offsets(self, idx: int, ln: int, code: int, axis_words: dict[int, float]) -> None:
        if code in (921, 922):
            self.offset = [0.0] * self.n
            self._new_offset()
            self.blocks.append(Block(idx, self._nrows(), 0, EVENT_G92_RESET, False,
                                     self.scale, False, self.offset_t))
            return
        if not axis_words:
            raise GcodeError(f"G{code / 10:g} without axis words", line=ln)
        for i, v in axis_words.items():
            s = 1.0 if self.rotary[i] else self.scale
            if code == 920:
                self.offset[i] = self.pos[i] - v * s
            else:  # G52: a local offset set directly (LinuxCNC keeps it with G92's)
                self.offset[i] = v * s
        self._new_offset()
        if code == 920:
            self.blocks.append(Block(idx, self._nrows(), 0, EVENT_G92, False, self.scale,
                                     False, self.offset_t, axes_set=tuple(axis_words)))

    def _add_motion(self, block: Block) -> None:
        """Append a motion block; after a canned cycle the drill axis is at the retract level,
        not at the last point (the hole bottom), so the block records where it starts."""
        if self.after_cycle:
            block.start = tuple(self.pos)
        self.after_cycle = (block.cycle is not None and block.count > 0) or (
            self.after_cycle and block.count == 0)
        self.blocks.append(block)

    def _new_offset(self) -> None:
        self.offset_t = tuple(self.offset)

    # --------------------------------------------------------------- motions
    def _target(self, axis_words: dict[int, float], g53: bool) -> list[float]:
        t = list(self.pos)
        for i, v in axis_words.items():
            s = 1.0 if self.rotary[i] else self.scale
            if g53:
                t[i] = v * s
            elif self.incremental:
                t[i] = self.pos[i] + v * s
            else:
                t[i] = v * s + self.offset[i]
        return t

    def _need_feed(self, ln: int, has_f: bool, what: str) -> None:
        if self.feed_mode == FEED_INVERSE_TIME and not has_f:
            raise GcodeError(f"F word missing with inverse time (G93) {what}", line=ln)
        if self.feed_mode != FEED_INVERSE_TIME and self.feed == 0.0:
            raise GcodeError(f"cannot do {what} with zero feed rate", line=ln)

    def _emit(self, rows: list[float], count: int, kind: int, ln: int, last_kind: int) -> None:
        self.flat.extend(rows)
        self.lines.extend([ln] * count)
        self.kinds.extend([kind] * (count - 1))
        self.kinds.append(last_kind)
        self.feed_modes.extend([self.feed_mode] * count)

    def _straight(self, idx: int, ln: int, mo: int, axis_words: dict[int, float], g53: bool,
                  has_f: bool) -> None:
        if mo == 10:
            self._need_feed(ln, has_f, "G1")
        t = self._target(axis_words, g53)
        first = self._nrows()
        pieces = 1
        if mo == 10 and self.opt.max_segment is not None:
            pieces = self._pieces(self.pos, t)
        if pieces == 1:
            self._emit(t, 1, KIND_FEED if mo == 10 else KIND_RAPID, ln,
                       KIND_FEED if mo == 10 else KIND_RAPID)
        else:
            p0 = np.array(self.pos)
            p1 = np.array(t)
            f = np.arange(1, pieces + 1)[:, None] / pieces
            rows = p0[None, :] + f * (p1 - p0)[None, :]
            rows[-1] = p1
            self._emit(rows.ravel().tolist(), pieces, KIND_PIECE, ln, KIND_FEED)
        self._add_motion(Block(idx, first, pieces, EVENT_MOTION, self.incremental, self.scale,
                                 g53, self.offset_t, replace=pieces > 1,
                                 inverse_time=self.feed_mode == FEED_INVERSE_TIME,
                                 feed=self.feed))
        self.pos = t

    def _pieces(self, p0: Sequence[float], p1: Sequence[float]) -> int:
        ms = self.opt.max_segment
        assert ms is not None
        lin = math.sqrt(sum((p1[i] - p0[i]) ** 2 for i in range(self.n) if not self.rotary[i]))
        rot = max((abs(p1[i] - p0[i]) for i in range(self.n) if self.rotary[i]), default=0.0)
        return self._limit(max(lin, rot) / ms, "move")

    def _limit(self, pieces: float, what: str) -> int:
        """Pieces for one line (at least 1), refusing absurd counts (huge moves, tiny limits)."""
        if not pieces < MAX_PIECES:
            raise GcodeError(f"{what} would need more than {MAX_PIECES} pieces (tolerance or "
                             "max_segment too small for its size)", line=self.cur + 1)
        return max(1, math.ceil(pieces - 1e-9))

    def _plane_axes(self, ln: int) -> tuple[int, int, str, str]:
        names = {170: ("X", "Y", "I", "J"), 180: ("Z", "X", "K", "I"), 190: ("Y", "Z", "J", "K")}
        a, b, ia, ib = names[self.plane]
        if a not in self.index or b not in self.index:
            raise GcodeError(f"arc in the {a}{b} plane, but the machine lacks {a} or {b}", line=ln)
        return self.index[a], self.index[b], ia, ib

    def _arc(self, idx: int, ln: int, cw: bool, axis_words: dict[int, float],
             vals: dict[str, float]) -> None:
        if self.opt.arcs == "reject":
            raise UnsupportedGcodeError("arc (G2/G3) refused: arcs='reject'", line=ln)
        self._need_feed(ln, "F" in vals, "arc")
        i, j, li, lj = self._plane_axes(ln)
        t = self._target(axis_words, False)
        start = (self.pos[i], self.pos[j])
        end = (t[i], t[j])
        s = self.scale
        turns = int(vals.get("P", 1))
        if "P" in vals and (vals["P"] != turns or turns < 1):
            raise GcodeError("P word of an arc must be a positive integer", line=ln)
        has_ijk = li in vals or lj in vals
        abs_tol = 2 * 0.001 * math.sqrt(2) * MM_PER_INCH if s != 1.0 else 2 * 0.01 * math.sqrt(2)
        if "R" in vals:
            if has_ijk:
                raise GcodeError("mixed radius-ijk format for arc", line=ln)
            r = vals["R"] * s
            center = arcs.center_from_radius(start, end, r, cw, ln)
            r_form, r_sign = True, (1.0 if r > 0 else -1.0)
        else:
            if not has_ijk:
                raise GcodeError(f"{li} and {lj} words both missing for a center-format arc",
                                 line=ln)
            if self.arc_absolute:
                c = (vals.get(li, 0.0) * s + self.offset[i], vals.get(lj, 0.0) * s + self.offset[j])
            else:
                c = (start[0] + vals.get(li, 0.0) * s, start[1] + vals.get(lj, 0.0) * s)
            center = arcs.center_from_ijk(start, end, c, ln, abs_tol)
            r_form, r_sign = False, 1.0
        angle = arcs.sweep(start, end, center, cw, turns)
        p0 = np.array(self.pos)
        p1 = np.array(t)
        first = self._nrows()
        inv = self.feed_mode == FEED_INVERSE_TIME
        info = ArcInfo((i, j), center, cw, turns, r_form, r_sign, self.arc_absolute,
                       self.feed if inv else None)
        if self.opt.arcs == "keep":
            self._emit(t, 1, KIND_ARC, ln, KIND_ARC)
            count = 1
        else:
            radius = math.hypot(start[0] - center[0], start[1] - center[1])
            count = self._limit(float(arcs.chord_count_real(radius, angle,
                                                            self.opt.arc_tolerance)), "arc")
            if self.opt.max_segment is not None:
                length = math.hypot(abs(angle) * radius, *(
                    (p1[k] - p0[k]) for k in range(self.n) if k not in (i, j)
                    and not self.rotary[k]))
                count = max(count, self._limit(length / self.opt.max_segment, "arc"))
            f = np.arange(1, count + 1, dtype=np.float64) / count
            rows = arcs.arc_points(p0, p1, (i, j), center, angle, f)
            self._emit(rows.ravel().tolist(), count, KIND_ARC_CHORD, ln, KIND_ARC_CHORD)
        self._add_motion(Block(idx, first, count, EVENT_MOTION, self.incremental, s, False,
                                 self.offset_t, replace=self.opt.arcs == "linearize", arc=info,
                                 inverse_time=inv, feed=self.feed))
        self.pos = t

    def _cycle(self, idx: int, ln: int, axis_words: dict[int, float], vals: dict[str, float],
               _slow: bool) -> None:
        names = {170: ("X", "Y", "Z"), 180: ("Z", "X", "Y"), 190: ("Y", "Z", "X")}
        _ha, _hb, dr = names[self.plane]
        for k in axis_words:
            if self.rotary[k]:
                raise GcodeError(f"cannot put an {self.axes[k]} in canned cycle", line=ln)
        if dr not in self.index:
            raise GcodeError(f"canned cycle drills along {dr}, but the machine has no {dr}",
                             line=ln)
        d = self.index[dr]
        self._need_feed(ln, "F" in vals, "canned cycle")
        if self.motion == 840 and self.plane != 170:
            raise UnsupportedGcodeError(
                "G84 outside G17: LinuxCNC 2.9's interpreter feeds another axis than the "
                "plane's drill axis (tests/interp/g84), so its motion is not predictable",
                line=ln)
        if self.motion == 870:
            raise UnsupportedGcodeError("G87 back boring is not supported", line=ln)
        s = self.scale
        if "R" in vals:
            self.cycle_r = vals["R"]
        if d in axis_words:
            self.cycle_z = axis_words[d]
        if self.cycle_r is None:
            raise GcodeError("R word missing with canned cycle", line=ln)
        if self.cycle_z is None:
            raise GcodeError(f"{dr} word missing with canned cycle", line=ln)
        reps_f = vals.get("L", 1.0)
        reps = int(reps_f)
        if reps != reps_f or reps < 0:
            raise GcodeError("L word of a canned cycle must be a non-negative integer", line=ln)
        # rs274 keeps the initial level of the drill axis from the first cycle block after
        # a non-cycle motion (across G81 -> G82 switches): G98 retracts to it, and G91 R is
        # relative to it. A new cycle code needs its bottom word again.
        starts_il = self.cycle_il is None
        if starts_il:
            self.cycle_il = self.pos[d]
        if self.cycle_motion != self.motion and d not in axis_words:
            raise GcodeError(f"{dr} value unspecified in canned cycle", line=ln)
        self.cycle_motion = self.motion
        initial = self.cycle_il
        assert initial is not None
        if self.incremental:
            r_level = initial + self.cycle_r * s
            bottom = r_level + self.cycle_z * s
        else:
            r_level = self.cycle_r * s + self.offset[d]
            bottom = self.cycle_z * s + self.offset[d]
        if bottom > r_level + 1e-12:
            raise GcodeError("R value less than the bottom value in canned cycle", line=ln)
        retract = r_level if self.retract_to_r else max(initial, r_level)
        first = self._nrows()
        hole_words = {k: v for k, v in axis_words.items() if k != d}
        pos = list(self.pos)
        rows: list[float] = []
        for _ in range(reps):
            for k, v in hole_words.items():
                ks = 1.0 if self.rotary[k] else s
                pos[k] = pos[k] + v * ks if self.incremental else v * ks + self.offset[k]
            row = list(pos)
            row[d] = bottom
            rows.extend(row)
        pos[d] = retract if reps else pos[d]
        if reps:
            self._emit(rows, reps, KIND_HOLE, ln, KIND_HOLE)
        info = CycleInfo(d, self.cycle_r, self.cycle_z, self.retract_to_r, reps, starts_il,
                         initial, r_level)
        self._add_motion(Block(idx, first, reps, EVENT_MOTION, self.incremental, s, False,
                                 self.offset_t, cycle=info, feed=self.feed))
        self.pos = pos
