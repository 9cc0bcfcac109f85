"""POST /v1/volumetric-error and POST /v1/compensability: the model at given axis positions."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from fastapi import APIRouter, Depends

from service import convert, problems
from service.deps import SettingsDep, require_api_key, require_json
from service.limits import Deadline
from service.schemas import (
    CompensabilityPoint,
    CompensabilityRequest,
    CompensabilityResponse,
    VolumetricErrorRequest,
    VolumetricErrorResponse,
)
from solver import api

router = APIRouter(
    prefix="/v1",
    tags=["analysis"],
    dependencies=[Depends(require_api_key), Depends(require_json)],
)

CHUNK = 4096  # points per core call between compute-time checks

ERRORS = problems.responses(401, 413, 415, 422, 503)


def _chunked(q: np.ndarray, deadline: Deadline, compute: Callable[[np.ndarray], Any]) -> list[Any]:
    def work() -> list[Any]:
        parts = []
        for start in range(0, len(q), CHUNK):
            deadline.check()
            parts.append(compute(q[start : start + CHUNK]))
        return parts

    return deadline.run(work)


@router.post(
    "/volumetric-error",
    summary="Volumetric error twists and Jacobians",
    response_model=VolumetricErrorResponse,
    responses=ERRORS,
)
def volumetric_error(
    body: VolumetricErrorRequest, settings: SettingsDep
) -> VolumetricErrorResponse:
    """The error twist [EXV, EYV, EZV, EAV, EBV, ECV] (DCL frame, mm and rad) and the 6 x n body
    Jacobian (columns in the order of `axes`, rotary columns per radian) at each point."""
    deadline = Deadline(settings.compute_time_limit)
    machine = convert.resolve_machine(body.machine, settings)
    q = convert.positions(body.points, machine)
    parts = _chunked(q, deadline, lambda block: api.volumetric_error(machine, block))
    twists = np.concatenate([p[0] for p in parts])
    jacobians = np.concatenate([p[1] for p in parts])
    return VolumetricErrorResponse(
        axes=list(machine.axis_names), twists=twists.tolist(), jacobians=jacobians.tolist()
    )


@router.post(
    "/compensability",
    summary="Compensability ratios and flags at positions or along a sweep of one axis",
    response_model=CompensabilityResponse,
    responses=ERRORS,
)
def compensability(body: CompensabilityRequest, settings: SettingsDep) -> CompensabilityResponse:
    """R_linear = (|dx|+|dy|+|dz|) / (|EXV|+|EYV|+|EZV|) and R_angular = (sum of |rotary
    corrections|, rad) / (|EAV|+|EBV|+|ECV|), from the components relevant to `operation`, with
    the flags of each position (the data of the seed paper's Figs. 3 and 4). Ratios are null
    where undefined (zero error)."""
    deadline = Deadline(settings.compute_time_limit)
    machine = convert.resolve_machine(body.machine, settings)
    if body.sweep is not None:
        q = convert.sweep_positions(body.sweep, machine)
    else:
        q = convert.positions(body.positions or [], machine)
    op = convert.operation(body.operation)
    opts = convert.options(body.options, settings)
    parts = _chunked(q, deadline, lambda block: api.compensability(machine, block, op, opts))
    names = list(machine.axis_names)
    points: list[CompensabilityPoint] = []
    offset = 0
    for part in parts:
        for k in range(len(part.ratio_linear)):
            points.append(
                CompensabilityPoint(
                    axes=dict(zip(names, q[offset + k].tolist(), strict=True)),
                    ratio_linear=convert.finite_or_none(part.ratio_linear[k]),
                    ratio_angular=convert.finite_or_none(part.ratio_angular[k]),
                    flags=list(part.flags[k]),
                    error=convert.finite_list(part.error[k]),
                    correction=dict(
                        zip(names, convert.finite_list(part.correction[k]), strict=True)
                    ),
                )
            )
        offset += len(part.ratio_linear)
    return CompensabilityResponse(axes=names, process=body.operation.process, points=points)
