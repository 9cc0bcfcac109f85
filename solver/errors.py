"""The one exception hierarchy of the core; the service maps it to problem+json in one place."""

from __future__ import annotations


class VecompError(Exception):
    """Base of every error the core raises on bad input or an impossible request.

    `kind` is a short stable slug (used as the problem type by the service); `line` and
    `column` are 1-based positions in the submitted program when a program line is at fault.
    """

    kind = "vecomp-error"
    status = 422

    def __init__(self, detail: str, *, line: int | None = None, column: int | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.line = line
        self.column = column

    def __str__(self) -> str:
        where = ""
        if self.line is not None:
            where = f"line {self.line}"
            if self.column is not None:
                where += f", column {self.column}"
            where += ": "
        return where + self.detail


class MachineError(VecompError):
    """A machine description is malformed: topology, axes, limits, tool or setup."""

    kind = "invalid-machine"


class CalibrationError(VecompError):
    """A calibration is malformed or implausible: unknown error name, NaN, magnitude, table."""

    kind = "invalid-calibration"


class ProcessError(VecompError):
    """An operation / process / feature-frame specification is invalid."""

    kind = "invalid-process"


class OptionsError(VecompError):
    """A compensation option is invalid (weights, bounds, policy names, tolerances)."""

    kind = "invalid-options"


class GcodeError(VecompError):
    """A program line cannot be read, interpreted or safely compensated; names line and column."""

    kind = "invalid-gcode"


class UnsupportedGcodeError(GcodeError):
    """A program uses a construct that cannot be compensated safely as text (refused)."""

    kind = "unsupported-gcode"


class AlreadyCompensatedError(GcodeError):
    """The program already carries a vecomp provenance comment (refused unless forced)."""

    kind = "already-compensated"
    status = 409


class SolverError(VecompError):
    """A numerical backend failed on a well-formed problem (never expected on valid input)."""

    kind = "solver-failure"
    status = 500
