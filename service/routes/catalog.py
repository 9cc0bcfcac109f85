"""GET /v1/processes, /v1/machines, /v1/samples: what the service knows."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Response

from service import convert, problems
from service.deps import require_api_key
from service.problems import NotFoundError
from service.schemas import MachineInfo, ProcessInfo, SampleInfo
from solver import api

router = APIRouter(prefix="/v1", tags=["catalog"], dependencies=[Depends(require_api_key)])


@router.get(
    "/processes",
    summary="Every process with its relevant components and filtration matrix",
    response_model=list[ProcessInfo],
    responses=problems.responses(401),
)
def processes() -> list[ProcessInfo]:
    return [ProcessInfo.model_validate(p) for p in api.process_catalog()]


@router.get(
    "/machines",
    summary="The bundled example machines",
    response_model=list[MachineInfo],
    responses=problems.responses(401),
)
def machines() -> list[MachineInfo]:
    out = []
    for name, data in sorted(api.bundled_machines().items()):
        machine = convert.bundled_machine(name)
        out.append(
            MachineInfo(
                name=name,
                topology=str(data.get("topology", "")),
                axes=list(machine.axis_names),
                description=str(data.get("description", "")),
                machine=data,
            )
        )
    return out


@router.get(
    "/samples",
    summary="The bundled sample programs",
    response_model=list[SampleInfo],
    responses=problems.responses(401),
)
def samples() -> list[SampleInfo]:
    return [
        SampleInfo(name=name, lines=len(text.splitlines()), bytes=len(text.encode()))
        for name, text in sorted(api.sample_programs().items())
    ]


@router.get(
    "/samples/{name}",
    summary="One bundled sample program (G-code text)",
    response_class=Response,
    responses={
        200: {
            "description": "The G-code text",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        },
        **problems.responses(401, 404, 422),
    },
)
def sample(name: str) -> Response:
    programs = api.sample_programs()
    if name not in programs:
        known = ", ".join(sorted(programs))
        raise NotFoundError(f"no sample program named {name!r} (samples: {known})")
    return Response(programs[name], media_type="text/plain")
