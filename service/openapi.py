"""The OpenAPI document of the service: FastAPI's, plus the models the routes parse by hand."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic.json_schema import models_json_schema

from service.problems import Problem
from service.schemas import CompensateRequest

DESCRIPTION = """\
Optimized volumetric error compensation of five-axis G-code programs (Givi & Mayer 2015):
the axis words are corrected so that the error components relevant to the machining process
vanish, with the smallest weighted 1-norm of axis motion, within travel limits.

**Units.** Axis values in mm and degrees, whatever units the program uses (inch programs are
converted); twists `[EXV, EYV, EZV, EAV, EBV, ECV]` in the DCL frame, mm and rad; Jacobian rotary
columns per radian; line numbers are 1-based physical lines of the submitted program.

**Machines.** Every `machine` field takes a Machine object (topology, axes, tool, setup, ISO 230
errors), or the name of a bundled machine (`GET /v1/machines`), or may be left out for the
service's default machine (`demo-wCBXbZYt` unless `VECOMP_DEFAULT_MACHINE` says otherwise).

**Inline process directives.** Lines that no entry of `operations` covers take the process of the
latest directive comment above them (else `all`), so a CAM post-processor can emit one before
each operation:

    (VECOMP PROCESS=face_milling)
    (VECOMP PROCESS=flank_milling CONE_AXIS=0,-0.5,0.866)
    (VECOMP PROCESS=slot_milling FEED_FRAME=true)
    ; VECOMP PROCESS=custom RELEVANT=EZV,EAV,EBV
    (VECOMP PROCESS=all)

A directive is a comment, `(...)` or `;`, any case, starting with the word `VECOMP` and holding
blank-separated `KEY=VALUE` pairs; `PROCESS=` is required (a directive without it, or with an
unknown process, is a 422 naming its line and column). It applies from its line to the next
directive; `operations` given in the request take precedence over directives for their lines.

Processes: `all`, `face_milling`, `drilling`, `slot_milling`, `flank_milling`, `custom`
(`GET /v1/processes` lists their relevant components and filtration matrices).

**Multipart.** `POST /v1/compensate` also takes `multipart/form-data`: `program` (the G-code
file), `machine` (Machine JSON text or file, or a bundled name), `strategy`, and `operations` /
`options` as JSON text. With `Accept: text/plain` it answers the compensated G-code alone, the
summary in the `X-Vecomp-*` headers.

**Errors.** RFC 9457 `application/problem+json` with `type`, `title`, `status`, `detail` (and
`line`, `column` where a program line is at fault): 401 missing or wrong `X-API-Key` (only when
the service has keys), 409 program already compensated, 413 body over the limit, 415 wrong
content type, 422 invalid input, 503 past the compute-time limit.
"""


def build(app: FastAPI) -> dict[str, Any]:
    """The schema of `app`, with the Problem and CompensateRequest components."""
    schema = get_openapi(
        title=app.title,
        version=app.version,
        openapi_version=app.openapi_version,
        description=app.description,
        routes=app.routes,
        separate_input_output_schemas=False,
    )
    _, defs = models_json_schema(
        [(CompensateRequest, "validation"), (Problem, "validation")],
        ref_template="#/components/schemas/{model}",
    )
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for name, model_schema in defs.get("$defs", {}).items():
        components.setdefault(name, model_schema)
    return schema


def install(app: FastAPI) -> None:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = build(app)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
