"""The numbers behind a comparison report: both strategies on one program, per group of points.

Units: corrections and l1 sums in mm (linear axes) and rad (rotary axes) unless a name says deg;
twists in mm and rad. "Relevant" always means the relevance of each point's process in its
feature frame, for every strategy, so that the regular strategy is judged by what matters for
the part even though it does not filter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from solver.api import CompensateOptions, ProgramCompensation, compensate_program
from solver.compensation import Outcome
from solver.gcode import ReadOptions, read_program
from solver.kinematics import Kinematics
from solver.machine import Machine
from solver.operations import Operation, assign_processes
from solver.relevance import COMPONENTS, Process, feature_frames, to_feature_frame
from solver.result import FLAG_NAMES
from solver.transforms import Array

# The paper's regular compensation read as "cancel the tool position and the tool-axis
# orientation exactly" (five equations for five axes; the roll about the tool axis is left).
FIVE_COMPONENTS = ("EXV", "EYV", "EZV", "EAV", "EBV")
REVERSAL_TOL = 1e-9  # mm / rad: a compensated step against the nominal one beyond this reverses
IDLE_EPS = 1e-12  # mm / rad: a nominal step below this is no motion


@dataclass(frozen=True)
class Group:
    """Points reported together (a feature or an operation): mask (N,) over the program's points."""

    name: str
    label: str
    mask: Array


@dataclass
class Run:
    """One strategy's compensation, and its residual in each point's feature frame (N, 6)."""

    key: str
    label: str
    compensation: ProgramCompensation
    outcome: Outcome
    residual_f: Array


@dataclass
class Analysis:
    """Both strategies on one program. Arrays have one row per programmed point (N)."""

    machine: Machine
    options: CompensateOptions
    lines: Array  # (N,) 1-based physical lines
    commands: Array  # (N, n) mm / deg
    process_names: list[str]
    relevant: Array  # (N, 6) bool, the process relevance
    error_f: Array  # (N, 6) mm / rad, feature frames
    pole: Array  # (N,) smallest singular value of the tool-axis rows of the rotary Jacobian
    groups: list[Group]
    runs: dict[str, Run] = field(default_factory=dict)


def _line_count(text: str) -> int:
    return text.count("\n") + (1 if text and not text.endswith("\n") else 0)


def _frames(machine: Machine, q: Array, processes: Sequence[Process], index: Array) -> Array:
    """Feature-frame rotations (N, 3, 3) as the core builds them (rows i_f, j_f, k_f)."""
    k = Kinematics(machine)
    T = k.nominal_pose(q) if len(q) else np.zeros((0, 4, 4))
    R = np.broadcast_to(np.eye(3), (len(q), 3, 3)).copy()
    for i, proc in enumerate(processes):
        sel = np.flatnonzero(index == i)
        if sel.size:
            R[sel] = feature_frames(proc, T[sel, :3, :3], T[sel, :3, 3])
    return R


def pole_measure(machine: Machine, commands: Array) -> Array:
    """(N,) how well the rotary axes can tilt the tool axis: the smallest singular value of the
    EAV, EBV rows of the Jacobian's rotary columns (rad / rad). For wCBXbZYt it is |sin B|; 0 at
    the kinematic pole and for machines with fewer than two rotary axes."""
    rotary = np.array([a.rotary for a in machine.axis_list()])
    if rotary.sum() < 2 or len(commands) == 0:
        return np.zeros(len(commands))
    k = Kinematics(machine)
    J = k.jacobian(k.to_internal(commands))[:, 3:5][:, :, rotary]
    out: Array = np.linalg.svd(J, compute_uv=False)[:, -1]
    return out


def reversals(commands: Array, corrected: Array) -> Array:
    """(N-1, n) bool: steps where the compensated motion of an axis runs against the nominal one
    (the nominal axis moves; idle axes have no direction to reverse). Units mm / deg."""
    s = np.diff(commands, axis=0)
    d = np.diff(corrected, axis=0)
    moving = np.abs(s) > IDLE_EPS
    out: Array = moving & (np.sign(s) * d < -REVERSAL_TOL)
    return out


def default_groups(lines: Array, process_names: Sequence[str], index: Array) -> list[Group]:
    """Contiguous runs of points with the same process: one group each."""
    groups: list[Group] = []
    n_pts = len(index)
    start = 0
    for i in range(1, n_pts + 1):
        if i == n_pts or index[i] != index[start]:
            mask = np.zeros(n_pts, dtype=bool)
            mask[start:i] = True
            name = f"group{len(groups) + 1}"
            label = f"lines {int(lines[start])}-{int(lines[i - 1])}: {process_names[start]}"
            groups.append(Group(name, label, mask))
            start = i
    return groups


def analyse(
    program: str,
    machine: Machine,
    operations: Sequence[Operation] = (),
    options: CompensateOptions | None = None,
    groups: Sequence[tuple[str, str, tuple[int, int]]] | None = None,
    five_component: bool = False,
) -> Analysis:
    """Compensate `program` with both strategies (and, if asked, the five-component regular
    reading) and collect what the report shows. `groups`: (name, label, (first, last line)),
    else one group per contiguous process."""
    options = options or CompensateOptions()
    read_options = ReadOptions(
        arcs=options.arcs, arc_tolerance=options.arc_tolerance,
        passthrough_unsupported=options.passthrough_unsupported, force=options.force,
        max_segment=options.max_segment,
    )  # fmt: skip
    prog = read_program(program, machine.axis_names, read_options)
    processes, index = assign_processes(
        prog.line, _line_count(program), operations, [(d.line, d.params) for d in prog.directives]
    )
    lines = np.asarray(prog.line, dtype=np.int64)
    commands = np.asarray(prog.positions, dtype=float)
    q = commands * machine.to_internal()
    R = _frames(machine, q, processes, index)
    names = [processes[i].name for i in index]
    relevant = np.stack([p.mask() for p in processes])[index] > 0 if len(index) else np.zeros(
        (0, 6), dtype=bool)  # fmt: skip
    if groups is None:
        group_list = default_groups(lines, names, index)
    else:
        group_list = [Group(n, lab, (lines >= a) & (lines <= b)) for n, lab, (a, b) in groups]
    an = Analysis(
        machine, options, lines, commands, names, relevant, np.zeros((len(lines), 6)),
        pole_measure(machine, commands), group_list,
    )  # fmt: skip
    plan: list[tuple[str, str, str, Sequence[Operation], CompensateOptions]] = [
        ("regular", "regular (six components, least squares)", "regular", operations, options),
        ("optimized", "optimized (relevant components, min l1)", "optimized", operations, options),
    ]
    if five_component:
        five = [Operation("custom", relevant=FIVE_COMPONENTS)]
        # a baseline cancels what it can, whatever the axes do: no direction constraints
        plan.append(("regular5", "regular (tool position and axis, five components)",
                     "optimized", five, replace(options, direction_constraints=False)))  # fmt: skip
    if len(lines) == 0:
        return an  # nothing to compensate (the core needs at least one point)
    for key, label, strategy, ops, opts in plan:
        comp = compensate_program(program, machine, strategy, ops, opts)
        assert comp.outcome is not None
        residual_f = to_feature_frame(R, comp.outcome.residual)
        an.runs[key] = Run(key, label, comp, comp.outcome, residual_f)
    an.error_f = to_feature_frame(R, an.runs["optimized"].outcome.error)
    return an


def group_stats(an: Analysis, group: Group, key: str) -> dict[str, Any]:
    """Totals of one run over one group: l1 in mm and rad, weighted l1 (mm, rotary times the
    characteristic length), flag counts, largest relevant residual (mm, rad), reversals."""
    run = an.runs[key]
    m = group.mask
    delta = run.outcome.correction[m] * an.machine.to_internal()
    rotary = np.array([a.rotary for a in an.machine.axis_list()])
    l1_lin = float(np.abs(delta[:, ~rotary]).sum())
    l1_rot = float(np.abs(delta[:, rotary]).sum())
    rel = an.relevant[m]
    res = np.abs(run.residual_f[m]) * rel
    corrected = an.commands + run.outcome.correction
    rev = reversals(an.commands, corrected)
    step_in = m[1:] & m[:-1]
    return {
        "points": int(m.sum()),
        "l1_linear_mm": l1_lin,
        "l1_rotary_rad": l1_rot,
        "l1_weighted_mm": l1_lin + an.options.characteristic_length * l1_rot,
        "flags": {f: int(run.outcome.flags[f][m].sum()) for f in FLAG_NAMES},
        "max_relevant_residual": {
            "linear_mm": float(res[:, :3].max()) if res.size else 0.0,
            "angular_rad": float(res[:, 3:].max()) if res.size else 0.0,
        },
        "reversals": int(rev[step_in].sum()),
    }


def reduction(regular: float, optimized: float) -> float | None:
    """Percent less of `optimized` than `regular` (negative: more); None if regular is zero."""
    return None if regular == 0 else 100.0 * (1.0 - optimized / regular)


def pole_rows(an: Analysis, group: Group, count: int = 5) -> list[dict[str, Any]]:
    """The `count` points of a group nearest the kinematic pole (smallest pole measure), in
    program order: nominal axes, and per relevant component the error and each run's residual
    (feature frame, mm / rad), with each run's flags."""
    idx = np.flatnonzero(group.mask)
    if idx.size == 0:
        return []
    near = np.sort(idx[np.argsort(an.pole[idx], kind="stable")[:count]])
    rows = []
    for i in near:
        comps = [c for c, r in zip(COMPONENTS, an.relevant[i], strict=True) if r]
        cols = [COMPONENTS.index(c) for c in comps]
        rows.append({
            "line": int(an.lines[i]),
            "axes": dict(zip(an.machine.axis_names, an.commands[i].tolist(), strict=True)),
            "pole": float(an.pole[i]),
            "components": comps,
            "error": [float(an.error_f[i, c]) for c in cols],
            "residual": {k: [float(r.residual_f[i, c]) for c in cols] for k, r in an.runs.items()},
            "flags": {
                k: [f for f in FLAG_NAMES if r.outcome.flags[f][i]] for k, r in an.runs.items()
            },
        })  # fmt: skip
    return rows
