"""Geometric error parameters (ISO 230-1 / 230-7 names) and their evaluation.

Location errors `EX0C` (direction X, axis C, constant) and component errors `EXC` (direction X,
function of the C command) are accepted with or without the leading `E`. Values: mm for X/Y/Z
directions, rad for A/B/C. Component errors are a constant, a table
`{"positions": [...], "values": [...], "interpolation": "linear" | "cubic", "periodic": bool}`
(positions in command units: mm, or degrees for rotary axes) or a polynomial
`{"polynomial": [c0, c1, ...]}` in powers of the command (mm or degrees).
Outside a table the value is held at the end value and the point is flagged.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from solver.errors import CalibrationError
from solver.topology import CANONICAL_ORDER, ROTARY_AXES
from solver.transforms import Array

DIRECTIONS = CANONICAL_ORDER  # X Y Z (translations) A B C (rotations)
_NAME = re.compile(r"^E?([XYZABC])(0?)([XYZABC])$")


@dataclass(frozen=True)
class CalibrationLimits:
    """Plausibility limits: |translation| in mm and |angle| in rad."""

    max_translation: float = 1.0
    max_angle: float = 0.010


@dataclass(frozen=True)
class ComponentError:
    """One component error e(q) of an axis, q in command units (mm or degrees)."""

    name: str
    direction: int  # 0..5 index into (x, y, z, a, b, c)
    kind: str  # "constant" | "table" | "polynomial"
    positions: tuple[float, ...] = ()
    values: tuple[float, ...] = ()
    interpolation: str = "linear"
    periodic: bool = False

    def evaluate(self, q: Array) -> tuple[Array, Array]:
        """Values (N,) at commands q (N,), and a mask (N,) of points outside the table range."""
        outside = np.zeros(q.shape, dtype=bool)
        if self.kind == "constant":
            return np.full(q.shape, self.values[0]), outside
        if self.kind == "polynomial":
            return np.polynomial.polynomial.polyval(q, np.asarray(self.values)), outside
        pos = np.asarray(self.positions)
        val = np.asarray(self.values)
        x = q
        if self.periodic:
            x = pos[0] + np.mod(q - pos[0], 360.0)
        outside = (x < pos[0]) | (x > pos[-1])
        xc = np.clip(x, pos[0], pos[-1])
        if self.interpolation == "cubic" and len(pos) >= 3:
            return CubicSpline(pos, val, bc_type="natural")(xc), outside
        return np.interp(xc, pos, val), outside


@dataclass(frozen=True)
class Calibration:
    """The errors of a machine: location errors per axis and component errors per axis.

    `location[axis]` is (6,) = (EX0, EY0, EZ0 in mm, EA0, EB0, EC0 in rad).
    """

    location: Mapping[str, Array]
    components: Mapping[str, tuple[ComponentError, ...]]
    source: Mapping[str, Any] = field(default_factory=dict)

    def is_zero(self) -> bool:
        loc_zero = all(not np.any(v) for v in self.location.values())
        comp_zero = all(
            all(not any(c.values) for c in comps) for comps in self.components.values()
        )
        return loc_zero and comp_zero

    def digest(self) -> str:
        """A stable hash of the calibration (sha256 of canonical JSON, 16 hex digits): names in
        canonical form, numbers as floats, so `400` and `400.0` or `X0C` and `EX0C` agree."""
        text = json.dumps(_canonical(self.source), sort_keys=True, separators=(",", ":"))
        return "sha256:" + hashlib.sha256(text.encode()).hexdigest()[:16]

    def component_errors(self, axis: str, q: Array) -> tuple[Array, Array]:
        """e_axis(q), (N, 6) mm / rad, at commands q (N,) in mm or deg; and the outside mask."""
        out = np.zeros((q.shape[0], 6))
        outside = np.zeros(q.shape[0], dtype=bool)
        for comp in self.components.get(axis, ()):
            v, o = comp.evaluate(q)
            out[:, comp.direction] += v
            outside |= o
        return out, outside


def _canonical(value: Any) -> Any:
    if isinstance(value, bool):
        return value
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    return value


def valid_names(axes: Sequence[str]) -> list[str]:
    """Every accepted error name for a machine with these axes (with the leading E)."""
    names = []
    for axis in axes:
        names += [f"E{d}0{axis}" for d in DIRECTIONS]
        names += [f"E{d}{axis}" for d in DIRECTIONS]
    return names


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CalibrationError(f"error {name}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise CalibrationError(f"error {name}: value must be finite, got {value!r}")
    return v


def _check_magnitude(name: str, direction: int, value: float, limits: CalibrationLimits) -> None:
    if direction < 3 and abs(value) > limits.max_translation:
        raise CalibrationError(
            f"error {name}: |{value}| mm exceeds the plausible {limits.max_translation} mm "
            "(values are in mm; raise the limit if this is really the machine)"
        )
    if direction >= 3 and abs(value) > limits.max_angle:
        raise CalibrationError(
            f"error {name}: |{value}| rad exceeds the plausible {limits.max_angle} rad "
            "(angles are in radians, not degrees or urad; raise the limit if this is real)"
        )


def _component(
    name: str,
    direction: int,
    axis: str,
    spec: Any,
    limits: CalibrationLimits,
    travel: tuple[float, float],
) -> ComponentError:
    if isinstance(spec, int | float) and not isinstance(spec, bool):
        v = _finite(name, spec)
        _check_magnitude(name, direction, v, limits)
        return ComponentError(name, direction, "constant", values=(v,))
    if not isinstance(spec, Mapping):
        raise CalibrationError(
            f"error {name}: expected a number, a table {{positions, values}} or "
            f"{{polynomial: [...]}}, got {type(spec).__name__}"
        )
    if "polynomial" in spec:
        extra = set(spec) - {"polynomial"}
        if extra:
            raise CalibrationError(f"error {name}: unknown field(s) {sorted(extra)}")
        coeffs = spec["polynomial"]
        if not isinstance(coeffs, list) or not coeffs:
            raise CalibrationError(f"error {name}: polynomial must be a non-empty list")
        cs = tuple(_finite(f"{name} polynomial[{i}]", c) for i, c in enumerate(coeffs))
        comp = ComponentError(name, direction, "polynomial", values=cs)
        lo, hi = travel
        grid = np.linspace(lo, hi, 257)
        vals, _ = comp.evaluate(grid)
        k = int(np.argmax(np.abs(vals)))
        _check_magnitude(f"{name} (at {grid[k]:g} within the travel)", direction, vals[k], limits)
        return comp
    allowed = {"positions", "values", "interpolation", "periodic"}
    extra = set(spec) - allowed
    if extra:
        raise CalibrationError(f"error {name}: unknown field(s) {sorted(extra)}")
    if "positions" not in spec or "values" not in spec:
        raise CalibrationError(f"error {name}: a table needs 'positions' and 'values'")
    pos_raw, val_raw = spec["positions"], spec["values"]
    if not isinstance(pos_raw, list) or not isinstance(val_raw, list):
        raise CalibrationError(f"error {name}: 'positions' and 'values' must be lists")
    if len(pos_raw) != len(val_raw):
        raise CalibrationError(
            f"error {name}: {len(pos_raw)} positions but {len(val_raw)} values"
        )
    if len(pos_raw) < 2:
        raise CalibrationError(f"error {name}: a table needs at least 2 points")
    pos = tuple(_finite(f"{name} positions[{i}]", p) for i, p in enumerate(pos_raw))
    val = tuple(_finite(f"{name} values[{i}]", v) for i, v in enumerate(val_raw))
    for i in range(1, len(pos)):
        if not pos[i] > pos[i - 1]:
            raise CalibrationError(
                f"error {name}: positions must be strictly increasing "
                f"(positions[{i}] = {pos[i]:g} after {pos[i - 1]:g})"
            )
    for v in val:
        _check_magnitude(name, direction, v, limits)
    interp = spec.get("interpolation", "linear")
    if interp not in ("linear", "cubic"):
        raise CalibrationError(f"error {name}: interpolation must be 'linear' or 'cubic'")
    periodic = spec.get("periodic", False)
    if not isinstance(periodic, bool):
        raise CalibrationError(f"error {name}: 'periodic' must be true or false")
    if periodic and axis not in ROTARY_AXES:
        raise CalibrationError(f"error {name}: only rotary-axis tables can be periodic")
    if periodic and pos[-1] - pos[0] > 360.0 + 1e-9:
        raise CalibrationError(f"error {name}: a periodic table spans at most 360 degrees")
    return ComponentError(name, direction, "table", pos, val, interp, periodic)


def parse_calibration(
    errors: Mapping[str, Any] | None,
    axes: Sequence[str],
    travel: Mapping[str, tuple[float, float]],
    limits: CalibrationLimits | None = None,
) -> Calibration:
    """Validate an `errors` object (name -> value) for a machine with `axes`.

    Raises CalibrationError naming the parameter and the problem; an unknown name lists the
    valid names for this machine.
    """
    limits = limits or CalibrationLimits()
    errors = errors or {}
    if not isinstance(errors, Mapping):
        raise CalibrationError("errors must be an object mapping ISO 230 names to values")
    location = {a: np.zeros(6) for a in axes}
    components: dict[str, list[ComponentError]] = {a: [] for a in axes}
    seen: dict[str, str] = {}
    for raw_name, spec in errors.items():
        m = _NAME.match(str(raw_name).strip().upper())
        if m is None or m.group(3) not in axes:
            raise CalibrationError(
                f"unknown error name {raw_name!r} for a machine with axes {''.join(axes)}; "
                f"valid names: {', '.join(valid_names(axes))}"
            )
        direction_letter, zero, axis = m.groups()
        canonical = f"E{direction_letter}{zero}{axis}"
        if canonical in seen:
            raise CalibrationError(
                f"error {canonical} is given twice (as {seen[canonical]!r} and {raw_name!r})"
            )
        seen[canonical] = str(raw_name)
        direction = DIRECTIONS.index(direction_letter)
        if zero:
            v = _finite(canonical, spec)
            _check_magnitude(canonical, direction, v, limits)
            location[axis][direction] = v
        else:
            components[axis].append(
                _component(canonical, direction, axis, spec, limits, travel[axis])
            )
    source = {seen_name: errors[raw] for seen_name, raw in seen.items()}
    return Calibration(location, {a: tuple(c) for a, c in components.items()}, source)
