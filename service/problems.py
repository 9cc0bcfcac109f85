"""The one mapping from errors to RFC 9457 `application/problem+json` responses.

Every error response of the service is built here: the core's `VecompError` hierarchy (its
`.kind`, `.status`, `.detail`, `.line`, `.column`), request validation errors of pydantic, the
service's own limits (`ServiceError`) and Starlette's HTTP errors. Unexpected exceptions become
a 500 problem without a traceback (the traceback goes to the log only).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from solver.errors import VecompError

log = logging.getLogger("vecomp.service")

PROBLEM_MEDIA_TYPE = "application/problem+json"
TYPE_PREFIX = "urn:vecomp:problem:"

TITLES: dict[str, str] = {
    "invalid-machine": "Invalid machine",
    "invalid-calibration": "Invalid calibration",
    "invalid-process": "Invalid process",
    "invalid-options": "Invalid options",
    "invalid-gcode": "Invalid G-code",
    "unsupported-gcode": "Unsupported G-code",
    "already-compensated": "Program already compensated",
    "solver-failure": "Solver failure",
    "vecomp-error": "Invalid input",
    "invalid-request": "Invalid request",
    "unauthorized": "Missing or wrong API key",
    "content-too-large": "Content too large",
    "unsupported-media-type": "Unsupported media type",
    "compute-time-limit": "Compute time limit exceeded",
    "not-found": "Not found",
    "method-not-allowed": "Method not allowed",
    "internal-error": "Internal error",
    "not-ready": "Not ready",
}

STATUS_KINDS: dict[int, str] = {
    400: "invalid-request",
    401: "unauthorized",
    404: "not-found",
    405: "method-not-allowed",
    413: "content-too-large",
    415: "unsupported-media-type",
    422: "invalid-request",
    503: "compute-time-limit",
}


class Problem(BaseModel):
    """An RFC 9457 problem: `type`, `title`, `status`, `detail`; `line` and `column` (1-based)
    when a program line is at fault; `errors` lists each invalid field of a request."""

    model_config = ConfigDict(
        extra="allow",
        json_schema_extra={
            "examples": [
                {
                    "type": "urn:vecomp:problem:invalid-gcode",
                    "title": "Invalid G-code",
                    "status": 422,
                    "detail": "line 3, column 5: malformed number 'X1.2.3'",
                    "kind": "invalid-gcode",
                    "line": 3,
                    "column": 5,
                }
            ]
        },
    )

    type: str = Field(description="URI of the problem type, `urn:vecomp:problem:<kind>`.")
    title: str
    status: int
    detail: str
    kind: str = Field(description="The problem type's short slug.")
    instance: str | None = Field(default=None, description="The request path.")
    line: int | None = Field(default=None, description="1-based program line at fault.")
    column: int | None = Field(default=None, description="1-based column in that line.")
    errors: list[dict[str, Any]] | None = Field(
        default=None, description="Request validation: one entry per invalid field."
    )


class ServiceError(Exception):
    """An error of the service itself (limits, media types, keys), rendered as a problem."""

    kind = "invalid-request"
    status = 400

    def __init__(self, detail: str, *, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = headers


class UnauthorizedError(ServiceError):
    kind = "unauthorized"
    status = 401


class NotFoundError(ServiceError):
    kind = "not-found"
    status = 404


class ContentTooLargeError(ServiceError):
    kind = "content-too-large"
    status = 413


class UnsupportedMediaTypeError(ServiceError):
    kind = "unsupported-media-type"
    status = 415


class InvalidRequestError(ServiceError):
    kind = "invalid-request"
    status = 422


class ComputeTimeLimitError(ServiceError):
    kind = "compute-time-limit"
    status = 503


class NotReadyError(ServiceError):
    kind = "not-ready"
    status = 503


def problem_response(
    status: int,
    kind: str,
    detail: str,
    *,
    instance: str | None = None,
    headers: dict[str, str] | None = None,
    **extensions: Any,
) -> JSONResponse:
    """A problem+json response; extension members that are None are left out."""
    body: dict[str, Any] = {
        "type": TYPE_PREFIX + kind,
        "title": TITLES.get(kind, "Error"),
        "status": status,
        "detail": detail,
        "kind": kind,
    }
    if instance is not None:
        body["instance"] = instance
    body.update({k: v for k, v in extensions.items() if v is not None})
    return JSONResponse(body, status_code=status, media_type=PROBLEM_MEDIA_TYPE, headers=headers)


def _location(loc: Sequence[Any]) -> str:
    return ".".join(str(part) for part in loc) or "body"


def validation_errors(errors: Iterable[Any]) -> list[dict[str, Any]]:
    """Pydantic errors as plain JSON records (no echoed input, no non-serializable context)."""
    out = []
    for err in errors:
        loc = [p if isinstance(p, int | str) else str(p) for p in err.get("loc", ())]
        out.append({"loc": loc, "msg": str(err.get("msg", "")), "type": str(err.get("type", ""))})
    return out


def validation_detail(records: Sequence[dict[str, Any]]) -> str:
    """One line for a list of validation records: the first field at fault and a count."""
    if not records:
        return "the request is invalid"
    first = records[0]
    detail = f"{_location(first['loc'])}: {first['msg']}"
    if len(records) > 1:
        detail += f" (and {len(records) - 1} more)"
    return detail


def validation_problem(errors: Iterable[Any], instance: str | None = None) -> JSONResponse:
    records = validation_errors(errors)
    detail = validation_detail(records)
    return problem_response(422, "invalid-request", detail, instance=instance, errors=records)


def vecomp_problem(exc: VecompError, instance: str | None = None) -> JSONResponse:
    status = exc.status if 400 <= exc.status <= 599 else 422
    return problem_response(
        status, exc.kind, str(exc), instance=instance, line=exc.line, column=exc.column
    )


def install(app: FastAPI) -> None:
    """Register the handlers of every error the service can answer with."""

    async def on_vecomp(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, VecompError)
        if exc.status >= 500:
            log.error("core failure on %s: %s", request.url.path, exc, exc_info=exc)
        return vecomp_problem(exc, request.url.path)

    async def on_service(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, ServiceError)
        return problem_response(
            exc.status, exc.kind, exc.detail, instance=request.url.path, headers=exc.headers
        )

    async def on_validation(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        return validation_problem(exc.errors(), request.url.path)

    async def on_http(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        if exc.status_code == 400:  # FastAPI could not read the body (e.g. not UTF-8 JSON)
            detail = f"the request body cannot be read: {exc.detail}"
            return problem_response(422, "invalid-request", detail, instance=request.url.path)
        kind = STATUS_KINDS.get(exc.status_code, "invalid-request")
        if exc.status_code >= 500 and exc.status_code not in STATUS_KINDS:
            kind = "internal-error"
        headers = dict(exc.headers) if exc.headers else None
        return problem_response(
            exc.status_code, kind, str(exc.detail), instance=request.url.path, headers=headers
        )

    async def on_unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.error("unexpected error on %s", request.url.path, exc_info=exc)
        return problem_response(
            500,
            "internal-error",
            "the service failed unexpectedly; the error is logged",
            instance=request.url.path,
        )

    app.add_exception_handler(VecompError, on_vecomp)
    app.add_exception_handler(ServiceError, on_service)
    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(StarletteHTTPException, on_http)
    app.add_exception_handler(Exception, on_unexpected)


def responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI `responses` entries for the given error statuses (problem+json bodies)."""
    descriptions = {
        401: "API keys are configured and the request has none or a wrong one (`X-API-Key`).",
        404: "No such resource.",
        409: "The program already carries a vecomp provenance comment (set `options.force`).",
        413: "The request body is larger than the limit (`VECOMP_MAX_BODY_BYTES`).",
        415: "The request's content type is not accepted by this operation.",
        422: "Invalid input: request fields, machine, calibration, process, options or G-code "
        "(G-code problems carry `line` and `column`).",
        503: "The computation ran past the compute-time limit (`VECOMP_COMPUTE_TIME_LIMIT`), "
        "or the service is not ready.",
    }
    ref = {"$ref": "#/components/schemas/Problem"}
    return {
        s: {"description": descriptions[s], "content": {PROBLEM_MEDIA_TYPE: {"schema": ref}}}
        for s in statuses
    }
