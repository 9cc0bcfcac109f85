"""Plain result records of a compensation, serializable by the service (dataclasses.asdict)."""

from __future__ import annotations

from dataclasses import dataclass, field

FLAG_NAMES = (
    "uncompensable",
    "ratio_high",
    "below_resolution",
    "axis_limit",
    "reversal_held",
    "outside_calibration",
)


@dataclass
class PointResult:
    """One programmed point.

    `axes` nominal absolute commands and `correction` in mm / degrees keyed by axis letter;
    `error` and `residual` are twists [EXV, EYV, EZV, EAV, EBV, ECV] in the DCL frame (mm, rad),
    before and after compensation, on the full nonlinear model. `cause` is "singular" or
    "constrained" when the point is flagged uncompensable, else None.
    """

    line: int
    axes: dict[str, float]
    correction: dict[str, float]
    error: list[float]
    residual: list[float]
    ratio_linear: float | None
    ratio_angular: float | None
    flags: list[str]
    process: str
    cause: str | None = None


@dataclass
class Summary:
    """Totals over a program: counts per flag, 1-norms of corrections, largest relevant residuals.

    `l1_linear` = sum over points of |dX|+|dY|+|dZ| (mm); `l1_rotary` = sum of |rotary
    corrections| (rad). `max_residual_relevant` holds the largest relevant residual component after
    compensation, in the feature frame: "linear" in mm, "angular" in rad.
    """

    strategy: str
    points: int
    compensated: int
    flags: dict[str, int]
    l1_linear: float
    l1_rotary: float
    max_residual_relevant: dict[str, float]
    max_error_relevant: dict[str, float] = field(default_factory=dict)
    iterations: int = 0
    backend: str = ""
