"""Which process applies to which programmed point: operations by line range, then the inline
directives of the program, else `all`.

Inline directive (a comment a CAM post-processor can emit before each operation; it applies to
the lines after it until the next directive):

    (VECOMP PROCESS=face_milling)
    (VECOMP PROCESS=flank_milling CONE_AXIS=0,-0.5,0.866)
    (VECOMP PROCESS=slot_milling FEED_FRAME=true)
    ; VECOMP PROCESS=custom RELEVANT=EZV,EAV,EBV
    (VECOMP PROCESS=all)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from solver.errors import GcodeError, ProcessError
from solver.relevance import Process, make_process
from solver.transforms import Array

_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


@dataclass(frozen=True)
class Operation:
    """A process over a range of program lines (1-based, inclusive); None = whole program."""

    process: str = "all"
    lines: tuple[int, int] | None = None
    cone_axis: tuple[float, float, float] | None = None
    relevant: tuple[str, ...] | None = None
    feed_frame: bool = False

    def resolve(self) -> Process:
        return make_process(
            self.process, relevant=self.relevant, cone_axis=self.cone_axis,
            feed_frame=self.feed_frame,
        )  # fmt: skip


def process_from_directive(params: Mapping[str, str], line: int) -> Process:
    """Interpret the KEY=VALUE pairs of an inline directive; errors name the line."""
    known = {"process", "cone_axis", "relevant", "feed_frame"}
    unknown = set(params) - known
    if unknown:
        raise GcodeError(
            f"VECOMP directive: unknown key(s) {sorted(unknown)}; known: {sorted(known)}",
            line=line,
        )
    if "process" not in params:
        raise GcodeError("VECOMP directive without PROCESS=...", line=line)
    try:
        cone = None
        if "cone_axis" in params:
            parts = params["cone_axis"].replace(" ", "").split(",")
            if len(parts) != 3:
                raise ProcessError("CONE_AXIS needs three comma-separated numbers")
            cone = tuple(float(p) for p in parts)
        relevant = None
        if "relevant" in params:
            relevant = tuple(p for p in params["relevant"].replace(" ", "").split(",") if p)
        feed = params.get("feed_frame", "false").strip().lower()
        if feed not in _TRUE | _FALSE:
            raise ProcessError(f"FEED_FRAME must be true or false, got {feed!r}")
        return make_process(
            params["process"], relevant=relevant, cone_axis=cone, feed_frame=feed in _TRUE
        )
    except (ProcessError, ValueError) as exc:
        raise GcodeError(f"VECOMP directive: {exc}", line=line) from exc


def assign_processes(
    point_lines: Array,
    n_lines: int,
    operations: Sequence[Operation],
    directives: Sequence[tuple[int, Mapping[str, str]]],
) -> tuple[list[Process], Array]:
    """Distinct processes and, per point (by its source line), the index of its process."""
    processes: list[Process] = [make_process("all")]
    keys: dict[Process, int] = {processes[0]: 0}

    def key_of(p: Process) -> int:
        if p not in keys:
            keys[p] = len(processes)
            processes.append(p)
        return keys[p]

    # per physical line: 0 = `all`, from directives first, then operations override
    per_line = np.zeros(n_lines + 2, dtype=np.int64)
    ordered = sorted(directives, key=lambda d: d[0])
    # each directive holds from its line to the next one's (one pass, not one per directive:
    # programs carry thousands of directives)
    for j, (line, params) in enumerate(ordered):
        end = ordered[j + 1][0] if j + 1 < len(ordered) else n_lines + 2
        per_line[line:end] = key_of(process_from_directive(params, line))
    covered = np.zeros(n_lines + 2, dtype=bool)
    for i, op in enumerate(operations):
        proc = op.resolve()
        if op.lines is None:
            lo, hi = 1, n_lines
        else:
            lo, hi = op.lines
            if not (1 <= lo <= hi <= n_lines):
                raise ProcessError(
                    f"operations[{i}].lines = [{lo}, {hi}] is outside the program's "
                    f"1..{n_lines} lines (or reversed)"
                )
        if covered[lo : hi + 1].any():
            raise ProcessError(f"operations[{i}] overlaps an earlier operation")
        covered[lo : hi + 1] = True
        per_line[lo : hi + 1] = key_of(proc)
    return processes, per_line[np.asarray(point_lines, dtype=np.int64)]
