"""Compensability ratios against B at one fixed position (the seed paper's Figs. 3 and 4).

The paper sweeps B at X = 100, Y = 200, Z = 300 mm, C = 30 deg. The demo machine's Z travel is
[-500, 100] mm, so Z = 300 lies outside it; the ratios do not depend on the travel (it only bounds
the corrections, and the calibration has no Z-dependent error), so the sweep runs on a copy of
the machine whose travel is widened to contain the point, and says so in the report.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.api import CompensateOptions, Operation, compensability, load_machine
from solver.machine import Machine
from solver.transforms import Array

TRAVEL_MARGIN = 50.0  # mm or deg beyond a point that lies outside the travel
PAPER_POINT = {"X": 100.0, "Y": 200.0, "Z": 300.0, "C": 30.0}


@dataclass(frozen=True)
class SweepCase:
    """One curve: a label, the operation (None: `all`) and the strategy."""

    label: str
    operation: Operation | None
    strategy: str


@dataclass
class Sweep:
    """Ratios (cases, M) mm/mm and rad/rad against the swept values (M,) deg; flags per case."""

    axis: str
    values: Array
    fixed: dict[str, float]
    widened: list[str]
    labels: list[str]
    ratio_linear: Array
    ratio_angular: Array
    flags: list[list[list[str]]]


def widened_machine(
    data: Mapping[str, Any], ranges: Mapping[str, tuple[float, float]]
) -> tuple[Machine, list[str]]:
    """The machine of `data` with each named axis' travel stretched to contain its (low, high)
    range (mm / deg), and the letters of the axes that were stretched."""
    d = copy.deepcopy(dict(data))
    changed = []
    for letter, (lo, hi) in ranges.items():
        ax = d["axes"][letter]
        if hi > ax["max"] or lo < ax["min"]:
            # a margin: a point at the very end of the travel could not be corrected outwards
            ax["max"] = max(ax["max"], hi + TRAVEL_MARGIN)
            ax["min"] = min(ax["min"], lo - TRAVEL_MARGIN)
            changed.append(letter)
    return load_machine(d), changed


def ratio_sweep(
    machine_data: Mapping[str, Any],
    cases: Sequence[SweepCase],
    values: Array,
    axis: str = "B",
    fixed: Mapping[str, float] = PAPER_POINT,
    options: CompensateOptions | None = None,
) -> Sweep:
    """Ratios of each case at independent positions: `axis` at `values` (deg or mm), the other
    axes at `fixed` (mm / deg; the axis' own travel is widened too, if needed)."""
    values = np.asarray(values, dtype=float)
    ranges = {a: (v, v) for a, v in fixed.items()}
    ranges[axis] = (float(values.min()), float(values.max()))
    machine, changed = widened_machine(machine_data, ranges)
    names = machine.axis_names
    pos = np.zeros((len(values), len(names)))
    for j, a in enumerate(names):
        pos[:, j] = values if a == axis else fixed.get(a, 0.0)
    lin, ang, flags = [], [], []
    for case in cases:
        res = compensability(machine, pos, case.operation, options, strategy=case.strategy)
        lin.append(res.ratio_linear)
        ang.append(res.ratio_angular)
        flags.append(res.flags)
    return Sweep(
        axis, values, dict(fixed), changed,
        [c.label for c in cases], np.array(lin), np.array(ang), flags,
    )  # fmt: skip
