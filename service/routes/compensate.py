"""POST /v1/compensate: JSON or multipart in; JSON or plain G-code (summary in headers) out."""

from __future__ import annotations

import dataclasses
import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import StreamingResponse
from pydantic import ValidationError
from starlette.background import BackgroundTask
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from service import convert, problems
from service.deps import SettingsDep, is_json, media_type, require_api_key
from service.limits import Deadline
from service.problems import InvalidRequestError, UnsupportedMediaTypeError
from service.schemas import CompensateRequest, CompensateResponse, Summary
from service.settings import Settings
from solver import api
from solver.memory import release_free_memory
from solver.points import PointTable

router = APIRouter(prefix="/v1", tags=["compensation"], dependencies=[Depends(require_api_key)])

FORM_FIELDS = ("program", "machine", "strategy", "operations", "options")

SUMMARY_HEADERS: dict[str, str] = {
    "X-Vecomp-Strategy": "the strategy used",
    "X-Vecomp-Points": "programmed points",
    "X-Vecomp-Compensated": "points compensated",
    "X-Vecomp-Flags": 'counts per flag, a JSON object (e.g. {"uncompensable":4})',
    "X-Vecomp-L1-Linear": "sum of |dX|+|dY|+|dZ|, mm",
    "X-Vecomp-L1-Rotary": "sum of |rotary corrections|, rad",
    "X-Vecomp-Max-Residual-Linear": "largest relevant residual after compensation, mm",
    "X-Vecomp-Max-Residual-Angular": "largest relevant residual after compensation, rad",
    "X-Vecomp-Warnings": "number of warnings",
    "X-Vecomp-Summary": "the whole summary, a JSON object",
}

FORM_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["program"],
    "properties": {
        "program": {"type": "string", "format": "binary", "description": "the G-code file"},
        "machine": {
            "type": "string",
            "description": "a Machine as JSON text (or file), or the name of a bundled machine",
        },
        "strategy": {"type": "string", "enum": ["optimized", "regular"]},
        "operations": {"type": "string", "description": "JSON array of operations"},
        "options": {"type": "string", "description": "JSON object of options"},
    },
}

REQUEST_BODY: dict[str, Any] = {
    "required": True,
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/CompensateRequest"}},
        "multipart/form-data": {"schema": FORM_SCHEMA},
    },
}


def _parse_json(raw: bytes | str, where: tuple[str, ...]) -> Any:
    try:
        return json.loads(raw)
    except (ValueError, RecursionError) as exc:
        raise RequestValidationError(
            [{"type": "json_invalid", "loc": where, "msg": f"JSON decode error: {exc}"}]
        ) from exc


async def _text(value: UploadFile | str, name: str) -> str:
    if isinstance(value, str):
        return value
    raw = await value.read()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidRequestError(f"{name}: the file is not UTF-8 text ({exc})") from exc


async def _form_data(request: Request, settings: Settings) -> dict[str, Any]:
    try:
        form = await request.form(
            max_files=len(FORM_FIELDS),
            max_fields=len(FORM_FIELDS),
            max_part_size=settings.max_body_bytes,
        )
    except StarletteHTTPException as exc:
        raise InvalidRequestError(f"multipart body: {exc.detail}") from exc
    data: dict[str, Any] = {}
    for key, value in form.multi_items():
        if key in data:
            raise InvalidRequestError(f"multipart body: field {key!r} given more than once")
        text = await _text(value, key)
        if key == "machine":
            stripped = text.strip()
            if stripped.startswith(("{", '"')):
                data[key] = _parse_json(stripped, ("body", key))
            elif stripped:
                data[key] = stripped
        elif key in ("operations", "options"):
            if text.strip():
                data[key] = _parse_json(text, ("body", key))
        elif key == "strategy":
            if text.strip():
                data[key] = text.strip()
        else:
            data[key] = text
    return data


async def compensate_body(request: Request, settings: SettingsDep) -> CompensateRequest:
    """The request as a CompensateRequest, from JSON or multipart form data."""
    media = media_type(request)
    if is_json(media):
        # read as a stream, not request.body(): that would keep a copy of the body (tens of MB
        # on a large program) cached on the request while the program is compensated
        body = b"".join([chunk async for chunk in request.stream()])
        data = _parse_json(body, ("body",))
        del body
    elif media == "multipart/form-data":
        data = await _form_data(request, settings)
    elif media is None and not await request.body():
        raise RequestValidationError(
            [{"type": "missing", "loc": ("body",), "msg": "Field required"}]
        )
    else:
        raise UnsupportedMediaTypeError(
            "POST /v1/compensate accepts application/json or multipart/form-data, "
            f"not {media or 'a body without Content-Type'}"
        )
    try:
        return CompensateRequest.model_validate(data)
    except ValidationError as exc:
        errors = [{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]
        raise RequestValidationError(errors) from exc


def wants_text(accept: str | None) -> bool:
    """True when `Accept` prefers text/plain over application/json."""
    if not accept:
        return False
    best: dict[str, float] = {}
    for part in accept.split(","):
        fields = [f.strip() for f in part.split(";")]
        media, q = fields[0].lower(), 1.0
        for param in fields[1:]:
            if param.lower().startswith("q="):
                try:
                    q = float(param[2:])
                except ValueError:
                    q = 0.0
        best[media] = max(q, best.get(media, 0.0))
    text = best.get("text/plain", best.get("text/*", 0.0))
    js = best.get("application/json", best.get("application/*", best.get("*/*", 0.0)))
    return text > 0 and text > js


def summary_headers(summary: Summary, warnings: int) -> dict[str, str]:
    def num(v: float | None) -> str:
        return "" if v is None else repr(float(v))

    return {
        "X-Vecomp-Strategy": summary.strategy,
        "X-Vecomp-Points": str(summary.points),
        "X-Vecomp-Compensated": str(summary.compensated),
        "X-Vecomp-Flags": json.dumps(summary.flags, separators=(",", ":"), sort_keys=True),
        "X-Vecomp-L1-Linear": num(summary.l1_linear),
        "X-Vecomp-L1-Rotary": num(summary.l1_rotary),
        "X-Vecomp-Max-Residual-Linear": num(summary.max_residual_relevant.get("linear")),
        "X-Vecomp-Max-Residual-Angular": num(summary.max_residual_relevant.get("angular")),
        "X-Vecomp-Warnings": str(warnings),
        "X-Vecomp-Summary": summary.model_dump_json(),
    }


@router.post(
    "/compensate",
    summary="Compensate a G-code program",
    response_model=CompensateResponse,
    responses={
        200: {
            "description": "The compensated program: JSON, or the G-code alone when the client "
            "sends `Accept: text/plain` (the summary then comes in the `X-Vecomp-*` headers).",
            "content": {"text/plain": {"schema": {"type": "string"}}},
            "headers": {
                name: {"description": text, "schema": {"type": "string"}}
                for name, text in SUMMARY_HEADERS.items()
            },
        },
        **problems.responses(401, 409, 413, 415, 422, 503),
    },
    openapi_extra={"requestBody": REQUEST_BODY},
)
def compensate(
    request: Request,
    body: Annotated[CompensateRequest, Depends(compensate_body)],
    settings: SettingsDep,
) -> Response:
    """Correct the axis words of `program` so that the relevant error components vanish.

    Lines not covered by `operations` take the process of the latest inline directive
    `(VECOMP PROCESS=...)` above them, else `all`.
    """
    deadline = Deadline(settings.compute_time_limit)
    machine = convert.resolve_machine(body.machine, settings)
    opts = convert.options(body.options, settings)
    plain = wants_text(request.headers.get("accept"))
    if plain:  # the per-point records would not be sent
        opts = dataclasses.replace(opts, include_points=False)
    operations = [convert.operation(op) for op in body.operations]
    result = deadline.run(
        lambda: api.compensate_program(
            body.program,
            machine,
            strategy=body.strategy or settings.default_strategy,
            operations=operations,
            options=opts,
            progress=deadline.progress(),
        )
    )
    response = convert.compensation(result)
    # once the response is sent: its text and the request's, freed by then, go back to the
    # system (after a 10^6-line request the server stayed ~500 MB resident, ~230 MB with this)
    trim = BackgroundTask(release_free_memory, response.summary.points)
    if plain:
        headers = summary_headers(response.summary, len(response.warnings))
        return Response(response.program, media_type="text/plain", headers=headers,
                        background=trim)  # fmt: skip
    points = None
    if opts.include_points:
        assert isinstance(result.points, PointTable)  # the core's records come as columns
        points = result.points
    # streamed: the records of a long program are written while they are sent (at 10^6
    # points ~650 MB of JSON that need not be held at once)
    return StreamingResponse(convert.compensation_json(response, points),
                             media_type="application/json", background=trim)  # fmt: skip
