"""What the writer needs to know about each interpreted line that moves axes or sets an offset."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from solver.gcode.runs import RunInfo

# Block kinds besides motions (Block.event).
EVENT_MOTION = 0  #: the line produced `count` points
EVENT_G92 = 1  #: G92 set the offset of the axes in `axes_set` from the current position
EVENT_G92_RESET = 2  #: G92.1 / G92.2 zeroed every offset
EVENT_CYCLE_STICKY = 3  #: a cycle line without a hole (no point) that still sets sticky R / Z


@dataclass(slots=True)
class ArcInfo:
    """Geometry of one G2/G3 (machine coordinates, mm / deg).

    `plane` holds the machine-axis indices of the first and second plane axes (G17 X,Y; G18 Z,X;
    G19 Y,Z); `center` the nominal center in those two coordinates; `cw` True for G2; `turns`
    the P word (full turns, 1 = less than one turn); `r_form` True when written with R.
    """

    plane: tuple[int, int]
    center: tuple[float, float]
    cw: bool
    turns: int
    r_form: bool
    r_sign: float
    absolute_center: bool  #: G90.1 (I/J/K absolute) instead of G91.1
    inverse_time_feed: float | None  #: F of a G93 arc, recomputed per chord when linearizing


@dataclass(slots=True)
class CycleInfo:
    """A canned-cycle line: drill axis index, its R and bottom levels as word values in program
    units (the sticky values in effect on this line), retract to R plane (G99) or to the initial
    level (G98: the drill-axis position before the first block of the cycle run, or R if higher;
    G91 R words are relative to that initial level)."""

    drill: int
    r_word: float
    z_word: float
    retract_to_r: bool
    repeats: int
    starts_il: bool  #: this block set the initial level (the drill position before it)
    #: nominal initial level and R level of the drill axis, machine units (G98 retracts to the
    #: higher one, which the corrections can change where the two are close)
    initial: float
    r_level: float


@dataclass(slots=True)
class Block:
    """One source line with points (`first`..`first+count` rows of `positions`) or an event.

    `scale` is mm per program unit of the linear axes (1 or 25.4); `offset` the nominal origin
    offset (G92 / G52, mm / deg per machine axis) in effect; `incremental` G91; `g53` machine
    coordinates for this block only; `replace` the line is rewritten as several generated lines
    (linearized arc, subdivided move); `feed` the block's F in program units (G93: inverse time).
    """

    index: int
    first: int
    count: int
    event: int
    incremental: bool
    scale: float
    g53: bool
    offset: tuple[float, ...]
    replace: bool = False
    arc: ArcInfo | None = None
    cycle: CycleInfo | None = None
    axes_set: tuple[int, ...] = ()
    inverse_time: bool = False
    feed: float = 0.0
    run: RunInfo | None = None  #: a run of `count` simple lines from `index` (solver.gcode.runs)
    #: nominal position before the block when it is not the previous point (after a cycle)
    start: tuple[float, ...] | None = None
