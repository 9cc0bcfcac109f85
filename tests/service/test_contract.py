"""Contract tests (schemathesis) of every operation: against the ASGI app in process and
against a real uvicorn server on 127.0.0.1. Checks: no server errors, responses conform to the
schema, status codes are documented."""

from __future__ import annotations

import os
from typing import Any

import httpx
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    response_schema_conformance,
    status_code_conformance,
)

from service.main import create_app
from service.settings import Settings

CHECKS = [not_a_server_error, response_schema_conformance, status_code_conformance]
EXAMPLES = int(os.environ.get("VECOMP_CONTRACT_EXAMPLES", "25"))

# a modest compute-time limit: a pathological input ends as a failing 503, not a hung run
LIMIT = 60.0
app = create_app(Settings(_env_file=None, api_keys=(), compute_time_limit=LIMIT))  # type: ignore[call-arg]
asgi_schema = schemathesis.openapi.from_asgi("/openapi.json", app)

HYPOTHESIS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
    database=None,
)


# The live server serves this same document (test_live_server_serves_the_contract); the
# requests of test_live_server_conforms go to that server over TCP. (schemathesis' lazy
# `from_fixture` schemas do not work with pytest 9, hence a schema from the document itself.)
live_schema = schemathesis.openapi.from_dict(app.openapi())


@asgi_schema.parametrize()
@HYPOTHESIS
def test_asgi_app_conforms(case: Any) -> None:
    case.call_and_validate(checks=CHECKS)


def test_live_server_serves_the_contract(live_server: str) -> None:
    served = httpx.get(live_server + "/openapi.json", timeout=30)
    assert served.status_code == 200 and served.json() == app.openapi()


@live_schema.parametrize()
@HYPOTHESIS
def test_live_server_conforms(case: Any, live_server: str) -> None:
    case.call_and_validate(base_url=live_server, checks=CHECKS, timeout=60)
