"""The core's public entry points: what the service, the CLI, the benchmarks and the demo call.

Units at this boundary are those of G-code: axis values in mm and degrees; twists in mm and rad.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from solver.result import PointResult, Summary

STRATEGIES = ("optimized", "regular")
IDLE_POLICIES = ("monotone", "hold", "free")
ARC_MODES = ("linearize", "keep", "reject")


@dataclass(frozen=True)
class Operation:
    """A process applied to a range of program lines (1-based, inclusive)."""

    process: str = "all"
    lines: tuple[int, int] | None = None
    cone_axis: tuple[float, float, float] | None = None
    relevant: tuple[str, ...] | None = None
    feed_frame: bool = False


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
    backend: str = "clarabel"
    max_segment: float | None = None


@dataclass
class ProgramCompensation:
    """A compensated program with its report."""

    program: str
    summary: Summary
    points: list[PointResult]
    inserted_words: int = 0
    passthrough: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
