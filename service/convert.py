"""Translation between the API models and the core's objects (solver.api)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from service import schemas
from service.problems import InvalidRequestError
from service.settings import Settings
from solver import api
from solver.errors import MachineError, OptionsError
from solver.points import PointTable

OPTION_FIELDS = {f.name for f in dataclasses.fields(api.CompensateOptions)}


@lru_cache(maxsize=32)
def bundled_machine(name: str) -> Any:
    machines = api.bundled_machines()
    if name not in machines:
        known = ", ".join(sorted(machines)) or "none"
        raise MachineError(f"machine: no bundled machine named {name!r} (bundled: {known})")
    return api.load_machine(machines[name])


def resolve_machine(spec: schemas.Machine | str | None, settings: Settings) -> Any:
    """The core Machine for a request's `machine`: an object, a bundled name or the default."""
    if spec is None:
        return bundled_machine(settings.default_machine)
    if isinstance(spec, str):
        return bundled_machine(spec)
    try:
        return api.load_machine(spec.raw())
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        # a machine the core cannot read is invalid input, never a server error
        raise MachineError(f"machine: {exc}") from exc


def operation(spec: schemas.ProcessSpec) -> api.Operation:
    lines = getattr(spec, "lines", None)
    return api.Operation(
        process=spec.process,
        lines=(int(lines[0]), int(lines[1])) if lines is not None else None,
        cone_axis=spec.cone_axis,
        relevant=tuple(spec.relevant) if spec.relevant is not None else None,
        feed_frame=spec.feed_frame,
    )


def options(spec: schemas.Options | None, settings: Settings) -> api.CompensateOptions:
    """Built-in defaults, overridden by VECOMP_DEFAULT_OPTIONS, overridden by the request."""
    merged: dict[str, Any] = dict(settings.default_options)
    if spec is not None:
        merged.update(spec.model_dump(exclude_unset=True))
    unknown = sorted(set(merged) - OPTION_FIELDS)
    if unknown:
        raise OptionsError(f"options: unknown option(s) {unknown}")
    try:
        return api.CompensateOptions(**merged)
    except (TypeError, ValueError) as exc:
        raise OptionsError(f"options: {exc}") from exc


def positions(points: Sequence[Mapping[Any, float]], machine: Any) -> np.ndarray:
    """(N, n) axis commands in machine.axis_names order; axes left out are 0."""
    names: tuple[str, ...] = tuple(machine.axis_names)
    index = {a: i for i, a in enumerate(names)}
    out = np.zeros((len(points), len(names)))
    for k, point in enumerate(points):
        for axis, value in point.items():
            if axis not in index:
                raise InvalidRequestError(
                    f"points[{k}]: axis {axis} is not an axis of machine {machine.name} "
                    f"({', '.join(names)})"
                )
            out[k, index[axis]] = value
    return out


def sweep_positions(sweep: schemas.Sweep, machine: Any) -> np.ndarray:
    base = positions([sweep.fixed], machine)[0]
    if sweep.axis not in machine.axis_names:
        raise InvalidRequestError(
            f"sweep.axis: {sweep.axis} is not an axis of machine {machine.name} "
            f"({', '.join(machine.axis_names)})"
        )
    values = np.linspace(sweep.start, sweep.stop, sweep.steps)
    out = np.tile(base, (sweep.steps, 1))
    out[:, list(machine.axis_names).index(sweep.axis)] = values
    return out


def finite_or_none(value: Any) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def finite_list(values: Iterable[Any]) -> list[float | None]:
    return [finite_or_none(v) for v in values]


def compensation(result: api.ProgramCompensation) -> schemas.CompensateResponse:
    """The response without its per-point records (`points` null): `compensation_json` adds
    them."""
    summary = dataclasses.asdict(result.summary)
    summary["max_residual_relevant"] = {
        k: finite_or_none(v) for k, v in summary["max_residual_relevant"].items()
    }
    summary["max_error_relevant"] = {
        k: finite_or_none(v) for k, v in summary.get("max_error_relevant", {}).items()
    }
    return schemas.CompensateResponse(
        program=result.program,
        summary=schemas.Summary.model_validate(summary),
        points=None,
        inserted_words=result.inserted_words,
        warnings=list(result.warnings),
        passthrough=list(result.passthrough),
    )


# The response's JSON holds `"points":null` exactly once: after "program" and "summary", whose
# strings escape every quote, and before the fields that may hold other text.
_NO_POINTS = b',"points":null,'


def compensation_json(
    response: schemas.CompensateResponse,
    points: PointTable | None,
    exclude: set[str] | None = None,
    one_per_line: bool = False,
) -> Iterator[bytes]:
    """The JSON text of `response` with `points` (None: null), in pieces: the records come
    from the core's columns (`PointTable.json_chunks`), not from a model per point, which for
    10^6 points cost ~25 s and ~4 GB (the JSON is the same, tested). `exclude`: fields left
    out (not "summary" or "points"); one_per_line: a line feed before each record."""
    # made now, sent as it is read: what can fail does before a streamed response has begun
    text = response.model_dump_json(exclude=exclude).encode()
    if points is None:
        return iter([text])
    at = text.find(_NO_POINTS)
    if at < 0 or text.find(_NO_POINTS, at + 1) >= 0:  # pragma: no cover - schema order
        raise RuntimeError("the response's JSON does not hold one points:null")
    records = points.json_chunks(one_per_line=one_per_line)
    return itertools.chain([text[: at + len(b',"points":')]], records,
                           [text[at + len(b',"points":null') :]])  # fmt: skip
