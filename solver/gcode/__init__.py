"""G-code reader and writer: lossless round trip, modal interpretation, arcs, cycles, G91.

    prog = read_program(text, ("X", "Y", "Z", "B", "C"))
    prog.positions            # (N, 5) absolute nominal commands, mm and degrees
    result = prog.write(corrections, make_provenance("0.1.0", "demo", "ab12", "optimized"))

Points (rows of `positions`): one per G0/G1 end point, one per arc (arcs="keep") or per chord
end of a linearized arc (several rows with the same `line`), one per canned-cycle hole (hole axes
at the hole, drill axis at the hole bottom), one per piece of a subdivided G1 (`max_segment`).
`kind` holds the KIND_* codes of solver.gcode.program; `feed_mode` the FEED_* codes.

Inline process directives (a CAM post-processor can emit one before each operation), any case:
    (VECOMP PROCESS=face_milling)
    (VECOMP PROCESS=flank_milling CONE_AXIS=0,-0.5,0.866)
    ; VECOMP PROCESS=custom RELEVANT=EZV,EAV,EBV
become `Directive(line, params)` with lower-cased keys; the core interprets them.

Provenance: `write(..., provenance=make_provenance(...))` inserts the comment as a new first line
(with the input's line ending); `read_program` refuses a program that carries one
(AlreadyCompensatedError) unless `ReadOptions(force=True)`.

Long moves (`ReadOptions.max_segment`, mm for the linear distance and degrees for the largest
rotary step): every G1 longer than that, and every linearized arc, is cut into equal pieces, each
a point (KIND_PIECE, the last one keeps KIND_FEED), so the core corrects the error along the move,
not only at its end; the core picks max_segment from how fast the error varies (error gradient
times max_segment below its tolerance). In G93 each piece gets F times the piece count, so the
move takes the same time. Rapids are never subdivided. Unchanged moves stay one line.

What is interpreted, refused or passed through: solver.gcode.interpret; how text is rewritten
(G91, inserted words, arcs, cycles, inch): solver.gcode.writer; the vectorized path for the
bulk of CAM output: solver.gcode.scan (which lines) and solver.gcode.runs (reading and writing
them); which corpus programs are accepted: CORPUS.md here.
Speed (`python -m tests.solver.gcode.speed`): 1,000,000 five-axis lines read in about 1.2 s and
written back with every point corrected in about 1.4 s of CPU time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from solver.errors import AlreadyCompensatedError, GcodeError
from solver.gcode.comments import find_provenance, make_provenance
from solver.gcode.interpret import Interpreter
from solver.gcode.program import (
    FEED_INVERSE_TIME,
    FEED_PER_MINUTE,
    FEED_PER_REV,
    KIND_ARC,
    KIND_ARC_CHORD,
    KIND_FEED,
    KIND_HOLE,
    KIND_NAMES,
    KIND_PIECE,
    KIND_RAPID,
    ArcDeviation,
    Directive,
    PassedLine,
    ProgramData,
    ReadOptions,
    WriteResult,
)
from solver.gcode.scan import TextScan
from solver.gcode.writer import write_program

__all__ = [
    "FEED_INVERSE_TIME",
    "FEED_PER_MINUTE",
    "FEED_PER_REV",
    "KIND_ARC",
    "KIND_ARC_CHORD",
    "KIND_FEED",
    "KIND_HOLE",
    "KIND_NAMES",
    "KIND_PIECE",
    "KIND_RAPID",
    "ArcDeviation",
    "Directive",
    "PassedLine",
    "Program",
    "ReadOptions",
    "WriteResult",
    "find_provenance",
    "make_provenance",
    "read_program",
]

CANONICAL_AXES = "XYZABC"


class Program:
    """A read program: nominal points plus what is needed to write corrections back."""

    def __init__(self, data: ProgramData) -> None:
        self._data = data
        self.axes: tuple[str, ...] = data.axes
        self.positions: np.ndarray = data.positions  #: (N, n) mm / deg, machine coordinates
        self.line: np.ndarray = data.line  #: (N,) int64 1-based physical line
        self.kind: np.ndarray = data.kind  #: (N,) int8 KIND_* codes
        self.feed_mode: np.ndarray = data.feed_mode  #: (N,) int8 FEED_* codes
        self.start: np.ndarray = data.start  #: (n,) position before the first point (zeros)
        self.directives: list[Directive] = data.directives
        self.passthrough: list[PassedLine] = data.passthrough
        self.units: str = data.units  #: "mm" or "inch", as the program starts
        self._released: str | None = None  #: the text of a released scan

    def drill_axes(self) -> np.ndarray:
        """(N,) int8: the drill axis (index into `axes`) of each canned-cycle hole, -1 at every
        other point."""
        out = np.full(self.kind.shape[0], -1, dtype=np.int8)
        if not np.any(self.kind == KIND_HOLE):
            return out  # no cycle: the blocks (up to one per line) are not walked
        for b in self._data.blocks:
            if b.cycle is not None and b.count > 0:
                out[b.first : b.first + b.count] = b.cycle.drill
        return out

    def release_scan(self) -> None:
        """Free the text scan (bytes, token offsets and classes: about 85 MB at 10^6 lines)
        while the points are compensated; `write` makes it again from the text (the same
        arrays: a scan depends on the text and the axes only) and frees it after."""
        if self._data.scan is not None:
            self._released = self._data.scan.text
            self._data.scan = None

    def write(self, corrections: np.ndarray, provenance: str | None) -> WriteResult:
        """Text with `corrections` ((N, n) mm and degrees, one row per point) applied.

        `provenance` (from make_provenance) becomes the new first line, or None for none."""
        if self._released is None:
            result = write_program(self._data, corrections)
        else:
            self._data.scan = TextScan(self._released, self.axes)
            try:
                result = write_program(self._data, corrections)
            finally:
                self._data.scan = None
        if provenance is not None:
            if "\n" in provenance or "\r" in provenance:
                raise GcodeError("the provenance comment must be a single line")
            eol = next((e for e in self._data.endings if e), "\n")
            result.text = provenance + eol + result.text
        result.passthrough = list(self.passthrough)
        return result


def read_program(text: str, axes: Sequence[str], options: ReadOptions | None = None) -> Program:
    """Interpret `text` for a machine with `axes` (canonical order, e.g. ("X","Y","Z","B","C")).

    Raises GcodeError / UnsupportedGcodeError naming the 1-based line (and column where known),
    AlreadyCompensatedError for a program with a provenance comment unless `options.force`."""
    opt = options or ReadOptions()
    ax = tuple(a.upper() for a in axes)
    if not ax or len(set(ax)) != len(ax) or any(a not in CANONICAL_AXES for a in ax):
        raise GcodeError(f"axes must be distinct letters of XYZABC, not {tuple(axes)}")
    if list(ax) != sorted(ax, key=CANONICAL_AXES.index):
        raise GcodeError(f"axes must be in canonical order X, Y, Z, A, B, C, not {ax}")
    scan = TextScan(text, ax)
    if not opt.force:
        where = find_provenance(text, scan.raw if text.isascii() else None)
        if where is not None:
            raise AlreadyCompensatedError(
                "the program already carries a vecomp provenance comment (compensated); "
                "use force to compensate it again", line=where)
    return Program(Interpreter(ax, opt).run(text, scan))
