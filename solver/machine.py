"""Machine description: topology, axes (limits, resolution, direction, pivot), tool, setup, errors.

Built from the Machine JSON object of `api.md`; every problem is a MachineError or
CalibrationError that names the field.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.calibration import Calibration, CalibrationLimits, parse_calibration
from solver.errors import MachineError
from solver.topology import LINEAR_AXES, Topology, parse_topology
from solver.transforms import Array, identity, rotation_xyz

UNIT_VECTORS = {
    "X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0),
    "A": (1.0, 0.0, 0.0), "B": (0.0, 1.0, 0.0), "C": (0.0, 0.0, 1.0),
}  # fmt: skip


@dataclass(frozen=True)
class Axis:
    """One axis. Limits and resolution in command units (mm or degrees); pivot in mm."""

    letter: str
    branch: str  # "workpiece" | "tool"
    minimum: float
    maximum: float
    resolution: float
    direction: int  # s_i: +1 or -1 (ISO 841 default: +1 tool branch, -1 workpiece branch)
    pivot: tuple[float, float, float]

    @property
    def rotary(self) -> bool:
        return self.letter not in LINEAR_AXES

    @property
    def unit(self) -> Array:
        return np.array(UNIT_VECTORS[self.letter])

    @property
    def to_internal(self) -> float:
        """Factor from command units to internal units (deg -> rad for rotary axes)."""
        return math.pi / 180.0 if self.rotary else 1.0


@dataclass(frozen=True)
class Machine:
    """A serial 3/4/5/6-axis machine with its calibration.

    `tool_offset` (3,) mm: the tool tip relative to the last tool-branch body; `setup` (4, 4):
    the workpiece frame relative to the last workpiece-branch body.
    """

    name: str
    topology: Topology
    axes: Mapping[str, Axis]
    tool_offset: Array
    setup: Array
    calibration: Calibration

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Axis letters in canonical order X, Y, Z, A, B, C: the column order everywhere."""
        return self.topology.axes

    def axis_list(self) -> list[Axis]:
        return [self.axes[a] for a in self.axis_names]

    def to_internal(self) -> Array:
        """(n,) factors from command units (mm, deg) to internal units (mm, rad)."""
        return np.array([ax.to_internal for ax in self.axis_list()])

    def limits(self) -> tuple[Array, Array]:
        """(n,) travel minima and maxima in command units."""
        axes = self.axis_list()
        return np.array([a.minimum for a in axes]), np.array([a.maximum for a in axes])

    def with_calibration(self, calibration: Calibration) -> Machine:
        return Machine(
            self.name, self.topology, self.axes, self.tool_offset, self.setup, calibration
        )


def _number(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MachineError(f"{path}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise MachineError(f"{path}: must be finite, got {value!r}")
    return v


def _vector(path: str, value: Any, n: int = 3) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise MachineError(f"{path}: expected a list of {n} numbers, got {value!r}")
    return tuple(_number(f"{path}[{i}]", v) for i, v in enumerate(value))


def _axis(letter: str, branch: str, spec: Any) -> Axis:
    path = f"axes.{letter}"
    if not isinstance(spec, Mapping):
        raise MachineError(f"{path}: expected an object with min, max, resolution")
    allowed = {"min", "max", "resolution", "direction", "pivot"}
    extra = set(spec) - allowed
    if extra:
        raise MachineError(f"{path}: unknown field(s) {sorted(extra)}; allowed: {sorted(allowed)}")
    for key in ("min", "max"):
        if key not in spec:
            raise MachineError(f"{path}: '{key}' (travel limit) is required")
    lo, hi = _number(f"{path}.min", spec["min"]), _number(f"{path}.max", spec["max"])
    if not lo < hi:
        raise MachineError(f"{path}: min ({lo:g}) must be below max ({hi:g})")
    res = _number(f"{path}.resolution", spec.get("resolution", 0.0001))
    if not res > 0:
        raise MachineError(f"{path}.resolution: must be positive, got {res:g}")
    default_dir = 1 if branch == "tool" else -1
    direction = spec.get("direction", default_dir)
    if direction not in (1, -1) or isinstance(direction, bool):
        raise MachineError(f"{path}.direction: must be +1 or -1, got {direction!r}")
    pivot = (0.0, 0.0, 0.0)
    if "pivot" in spec:
        if letter in LINEAR_AXES:
            raise MachineError(f"{path}.pivot: only rotary axes have a pivot")
        pivot = _vector(f"{path}.pivot", spec["pivot"])  # type: ignore[assignment]
    return Axis(letter, branch, lo, hi, res, int(direction), pivot)


def _setup(value: Any) -> Array:
    if value is None:
        return identity()
    if not isinstance(value, Mapping):
        raise MachineError("setup: expected {translation: [x,y,z] mm, rotation: [a,b,c] rad}")
    extra = set(value) - {"translation", "rotation"}
    if extra:
        raise MachineError(f"setup: unknown field(s) {sorted(extra)}")
    T = identity()
    if "rotation" in value:
        T = rotation_xyz(np.array(_vector("setup.rotation", value["rotation"])))
    if "translation" in value:
        T[:3, 3] = _vector("setup.translation", value["translation"])
    return T


def machine_from_dict(
    data: Mapping[str, Any], limits: CalibrationLimits | None = None
) -> Machine:
    """Build and validate a Machine from its JSON object (see api.md)."""
    if not isinstance(data, Mapping):
        raise MachineError("machine: expected a JSON object")
    allowed = {"name", "description", "topology", "axes", "tool", "setup", "errors"}
    extra = set(data) - allowed
    if extra:
        raise MachineError(f"machine: unknown field(s) {sorted(extra)}; allowed: {sorted(allowed)}")
    if "topology" not in data:
        raise MachineError("machine: 'topology' is required (e.g. 'wCBXbZYt')")
    topo = parse_topology(data["topology"])
    name = data.get("name", topo.text)
    if not isinstance(name, str):
        raise MachineError("machine.name: expected a string")
    axes_spec = data.get("axes")
    if not isinstance(axes_spec, Mapping):
        raise MachineError("machine.axes: expected an object with one entry per axis")
    given = {str(k).upper(): v for k, v in axes_spec.items()}
    missing = [a for a in topo.axes if a not in given]
    if missing:
        raise MachineError(f"machine.axes: no entry for axis {', '.join(missing)} of {topo.text}")
    unknown = [a for a in given if a not in topo.axes]
    if unknown:
        raise MachineError(
            f"machine.axes: axis {', '.join(unknown)} is not in topology {topo.text}"
        )
    axes = {a: _axis(a, topo.branch(a), given[a]) for a in topo.axes}
    tool = data.get("tool", {}) or {}
    if not isinstance(tool, Mapping) or set(tool) - {"offset"}:
        raise MachineError("machine.tool: expected {offset: [x, y, z]} in mm")
    offset = np.array(_vector("tool.offset", tool.get("offset", [0, 0, 0])))
    travel = {a: (ax.minimum, ax.maximum) for a, ax in axes.items()}
    calibration = parse_calibration(data.get("errors"), topo.axes, travel, limits)
    return Machine(name, topo, axes, offset, _setup(data.get("setup")), calibration)
