"""POST /v1/report: the HTML comparison report (regular against optimized) for any program."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Response

from service import convert, problems
from service.deps import SettingsDep, require_api_key
from service.limits import Deadline
from service.routes.compensate import REQUEST_BODY, compensate_body
from service.schemas import CompensateRequest
from solver.demo import report_html

router = APIRouter(prefix="/v1", tags=["compensation"], dependencies=[Depends(require_api_key)])


@router.post(
    "/report",
    summary="HTML report: regular against optimized compensation of a program",
    response_class=Response,
    responses={
        200: {
            "description": "A self-contained HTML page with SVG plots: ratios, 1-norms of the "
            "corrections per point for both strategies, relevant errors before and after, flags.",
            "content": {"text/html": {"schema": {"type": "string"}}},
        },
        **problems.responses(401, 409, 413, 415, 422, 503),
    },
    openapi_extra={"requestBody": REQUEST_BODY},
)
def report(
    body: Annotated[CompensateRequest, Depends(compensate_body)], settings: SettingsDep
) -> Response:
    """Compensate `program` with both strategies and return the comparison as HTML.

    The request is that of POST /v1/compensate; `strategy` is ignored (both are run).
    """
    deadline = Deadline(settings.compute_time_limit)
    machine = convert.resolve_machine(body.machine, settings)
    opts = convert.options(body.options, settings)
    operations = [convert.operation(op) for op in body.operations]
    html = deadline.run(lambda: report_html(body.program, machine, operations, opts))
    return Response(html, media_type="text/html; charset=utf-8")
