"""The core's public entry points: what the service, the CLI, the benchmarks and the demo call.

Units at this boundary are those of G-code: axis values in mm and degrees; twists in mm and rad.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np

from solver import __version__
from solver.calibration import CalibrationLimits
from solver.commanded import known_positions
from solver.compensation import CAUSE_NAMES, Outcome, compensate_points, make_settings
from solver.errors import OptionsError
from solver.gcode import KIND_HOLE, Program, ReadOptions, make_provenance, read_program
from solver.gcode.program import ARC_MODES, WriteResult
from solver.kinematics import Kinematics
from solver.lp import remote
from solver.lp.problem import IDLE_POLICIES
from solver.machine import Machine, machine_from_dict
from solver.memory import release_free_memory
from solver.operations import Operation, assign_processes
from solver.points import PointTable
from solver.relevance import (
    COMPONENTS,
    PROCESS_DESCRIPTIONS,
    PROCESS_RELEVANCE,
    PROCESSES,
    make_process,
)
from solver.result import FLAG_NAMES, PointResult, Summary
from solver.transforms import Array

STRATEGIES = ("optimized", "regular")

__all__ = [
    "ARC_MODES",
    "IDLE_POLICIES",
    "STRATEGIES",
    "CompensabilityResult",
    "CompensateOptions",
    "Machine",
    "Operation",
    "ProgramCompensation",
    "bundled_machines",
    "compensability",
    "compensate_program",
    "load_machine",
    "process_catalog",
    "sample_programs",
    "volumetric_error",
]


@dataclass(frozen=True)
class CompensateOptions:
    """Every option of a compensation, with its default.

    `weights` per axis letter (linear per mm; rotary per rad, default characteristic_length);
    `max_correction` per axis letter in command units (mm / deg; defaults 1 mm, 5 mrad).
    """

    include_points: bool = True
    arcs: str = "linearize"
    arc_tolerance: float = 0.001
    provenance: bool = True
    force: bool = False
    passthrough_unsupported: bool = False
    direction_constraints: bool = True
    idle_axes: str = "monotone"
    weights: Mapping[str, float] | None = None
    max_correction: Mapping[str, float] | None = None
    characteristic_length: float = 100.0
    tol_linear: float = 1e-6
    tol_angular: float = 1e-9
    ratio_threshold: float = 20.0
    backend: str = "highs"
    max_segment: float | None = None


@dataclass
class ProgramCompensation:
    """A compensated program with its report."""

    program: str
    summary: Summary
    points: PointTable | list[PointResult]  #: [] when options.include_points is false
    inserted_words: int = 0
    passthrough: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    outcome: Outcome | None = None


@dataclass
class CompensabilityResult:
    """Ratios (N,) (NaN where undefined), flags per point, error (N, 6) mm/rad and correction
    (N, n) mm/deg at independent positions (no direction coupling between them)."""

    axes: tuple[str, ...]
    positions: Array
    ratio_linear: Array
    ratio_angular: Array
    flags: list[list[str]]
    error: Array
    correction: Array
    residual: Array


def load_machine(data: Mapping[str, Any], limits: CalibrationLimits | None = None) -> Machine:
    """Validate a Machine JSON object (api.md); raises MachineError / CalibrationError."""
    return machine_from_dict(data, limits)


def bundled_machines() -> dict[str, dict[str, Any]]:
    """Bundled example machines: name -> machine JSON."""
    out: dict[str, dict[str, Any]] = {}
    for entry in sorted(resources.files("solver.data").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".json"):
            data = json.loads(entry.read_text())
            out[data["name"]] = data
    return out


def sample_programs() -> dict[str, str]:
    """Bundled sample programs: file name -> G-code text."""
    folder = resources.files("solver.data").joinpath("samples")
    return {
        e.name: e.read_text()
        for e in sorted(folder.iterdir(), key=lambda e: e.name)
        if e.name.endswith(".nc")
    }


def _settings(machine: Machine, options: CompensateOptions, direction: bool | None = None) -> Any:
    return make_settings(
        machine,
        weights=options.weights,
        max_correction=options.max_correction,
        characteristic_length=options.characteristic_length,
        tol_linear=options.tol_linear,
        tol_angular=options.tol_angular,
        ratio_threshold=options.ratio_threshold,
        direction_constraints=options.direction_constraints if direction is None else direction,
        idle_axes=options.idle_axes,
        backend=options.backend,
    )


def _line_count(text: str) -> int:
    return text.count("\n") + (1 if text and not text.endswith("\n") else 0)


def _flag_lists(outcome: Outcome) -> list[list[str]]:
    n_pts = len(outcome.cause)
    lists: list[list[str]] = [[] for _ in range(n_pts)]
    for name in FLAG_NAMES:
        for i in np.flatnonzero(outcome.flags[name]):
            lists[i].append(name)
    return lists


def _summary(outcome: Outcome, machine: Machine, backend: str) -> Summary:
    rotary = np.array([a.rotary for a in machine.axis_list()])
    delta_int = outcome.correction * machine.to_internal()

    def largest(values: Array, cols: slice) -> float:
        sel = np.abs(values[:, cols]) * outcome.relevant[:, cols]
        return float(sel.max()) if sel.size else 0.0

    return Summary(
        strategy=outcome.strategy,
        points=len(outcome.cause),
        compensated=int(np.count_nonzero(outcome.cause == 0)),
        flags={name: int(np.count_nonzero(outcome.flags[name])) for name in FLAG_NAMES},
        l1_linear=float(np.abs(delta_int[:, ~rotary]).sum()),
        l1_rotary=float(np.abs(delta_int[:, rotary]).sum()),
        max_residual_relevant={
            "linear": largest(outcome.residual_f, slice(0, 3)),
            "angular": largest(outcome.residual_f, slice(3, 6)),
        },
        max_error_relevant={
            "linear": largest(outcome.error_f, slice(0, 3)),
            "angular": largest(outcome.error_f, slice(3, 6)),
        },
        iterations=outcome.iterations,
        backend=backend if outcome.strategy == "optimized" else "numpy-lstsq",
    )


def point_results(
    outcome: Outcome, machine: Machine, lines: Array, process_names: Sequence[str], index: Array
) -> PointTable:
    """Per-point records (api.md `points`), as columns (`solver.points`): point k has line
    lines[k] and the process named process_names[index[k]]."""
    causes = tuple(CAUSE_NAMES.get(c) for c in range(max(CAUSE_NAMES) + 1))
    return PointTable(
        axis_names=tuple(machine.axis_names),
        line=np.asarray(lines, dtype=np.int64),
        axes=outcome.commands,
        correction=outcome.correction,
        error=outcome.error,
        residual=outcome.residual,
        ratio_linear=outcome.ratio_linear,
        ratio_angular=outcome.ratio_angular,
        flags=np.stack([np.asarray(outcome.flags[f], dtype=bool) for f in FLAG_NAMES], axis=1)
        if len(outcome.cause) else np.zeros((0, len(FLAG_NAMES)), dtype=bool),
        process=np.asarray(index, dtype=np.int64),
        process_names=tuple(process_names),
        cause=np.asarray(outcome.cause, dtype=np.int64),
        cause_names=causes,
    )


def _cycle_runs(kind: Array) -> list[tuple[int, int]]:
    """[start, end) of each run of consecutive canned-cycle holes."""
    hole = kind == KIND_HOLE
    starts = np.flatnonzero(hole & ~np.concatenate([[False], hole[:-1]]))
    ends = np.flatnonzero(hole & ~np.concatenate([hole[1:], [False]])) + 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _cycle_holds(
    machine: Machine, kind: Array, drill: Array
) -> tuple[Array | None, Array | None, Array | None]:
    """The canned-cycle conditions for the optimized LP.

    Returns hold rules (N-1, n) that keep the rotary correction of the point before each cycle
    on all its holes (a cycle line cannot carry rotary words); imposed zero rotary corrections
    (N, n, NaN = free) for a cycle at the very start, before which no rotary correction exists;
    and free steps (N-1, n): the drill axis (`drill`, (N,), -1 off the holes) from one hole to
    the next, which the direction rules must not treat as idle although both holes have the
    same depth: the tool retracts after a hole and plunges into the next one, so a change of
    the depth correction between holes reverses nothing. Without that, the holes of one depth
    would form one idle run of the drill axis as long as the cycle, and its monotone rule would
    couple every hole into one problem (30 s and more at 10^5 holes). (None, None, None)
    without cycles."""
    runs = _cycle_runs(kind)
    if not runs:
        return None, None, None
    rotary = np.array([a.rotary for a in machine.axis_list()])
    n_pts = len(kind)
    holds = np.zeros((max(n_pts - 1, 0), len(rotary)), dtype=bool)
    zero = np.full((n_pts, len(rotary)), np.nan)
    for start, end in runs:
        if start == 0:
            zero[:end, rotary] = 0.0
        else:
            holds[start - 1 : end - 1, rotary] = True  # steps before -> start, ..., end-2 -> end-1
    free = np.zeros_like(holds)
    step = np.flatnonzero((drill[:-1] >= 0) & (drill[:-1] == drill[1:]))
    free[step, drill[step]] = True
    return holds, (zero if np.isfinite(zero).any() else None), (free if free.any() else None)


def _cycle_rotary(machine: Machine, kind: Array, first: Outcome) -> Array | None:
    """(N, n) imposed corrections (NaN = free): on the holes of each canned cycle and on the
    point before it, the rotary axes keep the correction that `first` (a solve without this
    condition) gives that point before the cycle. A cycle line cannot carry rotary words, so the
    rotary correction in force when the cycle starts is the holes' one; the holes stand at the
    rotary position of that point, where the orientation error is the same for a
    position-independent calibration (and nearly so otherwise). None when there is no cycle or
    `first` already satisfies the condition."""
    runs = _cycle_runs(kind)
    if not runs:
        return None
    rotary = np.array([a.rotary for a in machine.axis_list()])
    out = np.full(first.correction.shape, np.nan)
    for start, end in runs:
        before = int(max(start - 1, 0))
        value = first.correction[before] if start > 0 else np.zeros(len(rotary))
        out[before:end, rotary] = value[rotary]
    imposed = np.isfinite(out)
    if np.array_equal(out[imposed], first.correction[imposed]):
        return None  # the first solve already keeps them: no second solve needed
    return out


def compensate_program(
    program: str,
    machine: Machine,
    strategy: str = "optimized",
    operations: Sequence[Operation] = (),
    options: CompensateOptions | None = None,
    progress: Callable[[float], None] | None = None,
) -> ProgramCompensation:
    """Read, compensate and write back a G-code program (api.md POST /v1/compensate)."""
    options = options or CompensateOptions()
    if strategy not in STRATEGIES:
        raise OptionsError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    read_options = ReadOptions(
        arcs=options.arcs,
        arc_tolerance=options.arc_tolerance,
        passthrough_unsupported=options.passthrough_unsupported,
        force=options.force,
        max_segment=options.max_segment,
    )
    settings = _settings(machine, options)
    if strategy == "optimized":
        # lines bound the points from above; the workers' start overlaps the reading
        remote.start_for(program.count("\n") + 1)
    prog = read_program(program, machine.axis_names, read_options)
    if progress:
        progress(0.1)
    processes, index = assign_processes(
        prog.line, _line_count(program), operations, [(d.line, d.params) for d in prog.directives]
    )
    known = known_positions(program, machine.axis_names, prog.line)
    prog.release_scan()  # made again for writing: not held while the points are compensated
    release_free_memory(len(prog.line))  # the parser's temporaries
    step = None if progress is None else (lambda f: progress(0.1 + 0.7 * f))
    provenance = (
        make_provenance(__version__, machine.name, machine.calibration.digest(), strategy)
        if options.provenance
        else None
    )
    writer = _BackgroundWrite(prog, provenance)
    if strategy == "optimized":
        # one solve: the cycle condition enters the LP as hold rules
        holds, zero, free = _cycle_holds(machine, prog.kind, prog.drill_axes())
        try:
            outcome = compensate_points(
                machine, prog.positions, processes, index, strategy, settings, known, step,
                zero, holds, free, on_correction=writer.start,
            )  # fmt: skip
        except BaseException:
            writer.wait()  # not left running; the compensation's error is the one raised
            raise
    else:
        outcome = compensate_points(
            machine, prog.positions, processes, index, strategy, settings, known, step
        )
        fixed = _cycle_rotary(machine, prog.kind, outcome)
        if fixed is not None:
            outcome = compensate_points(
                machine, prog.positions, processes, index, strategy, settings, known, step, fixed
            )
    points: PointTable | list[PointResult] = []
    try:
        if progress:
            progress(0.8)
        if options.include_points:
            points = point_results(outcome, machine, prog.line, [p.name for p in processes],
                                   index)  # fmt: skip
        summary = _summary(outcome, machine, options.backend)
    except BaseException:
        writer.wait()
        raise
    # the optimized strategy's write started with the final corrections, beside the outcome,
    # the records and the summary (numpy and compiled code, much of it without the GIL)
    written = writer.result()
    if written is None:
        written = prog.write(outcome.correction, provenance)
    if progress:
        progress(1.0)
    return ProgramCompensation(
        program=written.text,
        summary=summary,
        points=points,
        inserted_words=written.inserted_words,
        passthrough=[{"line": p.line, "reason": p.reason} for p in prog.passthrough],
        outcome=outcome,
    )


class _BackgroundWrite:
    """`Program.write` on a thread of its own, started with the final corrections
    (`compensate_points(on_correction=...)`); `result()` waits for it and raises what it
    raised, or returns None when it was never started."""

    def __init__(self, prog: Program, provenance: str | None) -> None:
        self._prog = prog
        self._provenance = provenance
        self._thread: threading.Thread | None = None
        self._written: WriteResult | None = None
        self._error: BaseException | None = None

    def start(self, correction: Array) -> None:
        def run() -> None:
            try:
                self._written = self._prog.write(correction, self._provenance)
            except BaseException as e:  # handed to the caller by result()
                self._error = e

        self._thread = threading.Thread(target=run, name="vecomp-write", daemon=True)
        self._thread.start()

    def wait(self) -> None:
        """Wait for a started write, whatever it gives (the caller raises its own error)."""
        if self._thread is not None:
            self._thread.join()

    def result(self) -> WriteResult | None:
        if self._thread is None:
            return None
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._written


def _positions(machine: Machine, positions: Any) -> Array:
    arr = np.asarray(positions, dtype=float)
    n = len(machine.axis_names)
    if arr.ndim != 2 or arr.shape[1] != n:
        raise OptionsError(
            f"positions must have shape (N, {n}) with columns {machine.axis_names}, "
            f"got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
        raise OptionsError(f"positions[{bad}] has a non-finite value")
    return arr


def volumetric_error(machine: Machine, positions: Any) -> tuple[Array, Array]:
    """Error twists (N, 6) mm/rad and body Jacobians (N, 6, n) at positions (N, n) mm/deg."""
    k = Kinematics(machine)
    q = k.to_internal(_positions(machine, positions))
    twist, _ = k.error_twist(q)
    return twist, k.jacobian(q)


def compensability(
    machine: Machine,
    positions: Any,
    operation: Operation | None = None,
    options: CompensateOptions | None = None,
    strategy: str = "optimized",
) -> CompensabilityResult:
    """Seed eq. 19, 20 at independent positions (N, n) mm/deg: ratios, flags, corrections."""
    options = options or CompensateOptions()
    arr = _positions(machine, positions)
    process = (operation or Operation()).resolve()
    outcome = compensate_points(
        machine, arr, [process], np.zeros(len(arr), dtype=np.int64), strategy,
        _settings(machine, options, direction=False),
    )  # fmt: skip
    return CompensabilityResult(
        machine.axis_names, arr, outcome.ratio_linear, outcome.ratio_angular,
        _flag_lists(outcome), outcome.error, outcome.correction, outcome.residual,
    )  # fmt: skip


def process_catalog() -> list[dict[str, Any]]:
    """Every process with its relevant components and filtration matrix F (rows of 6)."""
    out = []
    for name in PROCESSES:
        if name == "custom":
            relevant: tuple[str, ...] = ()
            F: list[list[float]] = []
        else:
            extra: dict[str, Any] = {}
            if name == "flank_milling":
                extra["cone_axis"] = (0.0, 0.0, 1.0)
            proc = make_process(name, **extra)
            relevant = proc.relevant_names
            F = proc.filtration().tolist()
        frame = {
            "flank_milling": "cone frame: i_f = tool axis, j_f = k_cone x k_tool, k_f = i_f x j_f",
            "slot_milling": "tool frame (or x along the feed direction with feed_frame=true)",
        }.get(name, "tool frame")
        params = {
            "flank_milling": ["cone_axis"],
            "slot_milling": ["feed_frame"],
            "custom": ["relevant"],
        }.get(name, [])
        out.append(
            {
                "name": name,
                "relevant": list(relevant or PROCESS_RELEVANCE.get(name, ())),
                "filtration": F,
                "feature_frame": frame,
                "description": PROCESS_DESCRIPTIONS[name],
                "parameters": params,
                "components": list(COMPONENTS),
            }
        )
    return out
