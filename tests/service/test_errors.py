"""Every error is an RFC 9457 problem: 401, 404, 409 (see test_compensate), 413, 415, 422, 503;
never a 500 or a traceback for bad input."""

from __future__ import annotations

import copy
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from solver import api
from tests.service.conftest import PROGRAM

PROBLEM = "application/problem+json"


def problem(response: httpx.Response, status: int, kind: str | None = None) -> dict[str, Any]:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == PROBLEM
    body: dict[str, Any] = response.json()
    assert body["status"] == status
    assert body["type"].startswith("urn:vecomp:problem:")
    assert body["title"] and body["detail"]
    assert "Traceback" not in response.text
    if kind is not None:
        assert body["kind"] == kind, body
    return body


def test_gcode_errors_carry_line_and_column(client: TestClient) -> None:
    program = "G21 G90\nG0 X0 Y0 Z50 B0 C0\nG1 X10 (unclosed\nM30\n"
    body = problem(client.post("/v1/compensate", json={"program": program}), 422, "invalid-gcode")
    assert body["line"] == 3 and body["column"] == 8
    assert "line 3" in body["detail"]


def test_request_validation_errors(client: TestClient) -> None:
    body = problem(client.post("/v1/compensate", json={"machine": "demo-wCBXbZYt"}), 422)
    assert body["kind"] == "invalid-request"
    assert body["errors"][0]["loc"] == ["body", "program"]
    body = problem(client.post("/v1/compensate", json={"program": PROGRAM, "strategy": "x"}), 422)
    assert body["errors"][0]["loc"][:2] == ["body", "strategy"]
    body = problem(
        client.post(
            "/v1/volumetric-error", json={"points": [{"X": 1}], "extra": 1, "machine": None}
        ),
        422,
    )
    assert ["body", "extra"] in [e["loc"] for e in body["errors"]]
    problem(client.post("/v1/volumetric-error", json={"points": [{"Q": 1}]}), 422)
    problem(
        client.post(
            "/v1/compensability",
            json={
                "positions": [{"X": 1}],
                "sweep": {"axis": "B", "start": 0, "stop": 1, "steps": 2},
            },
        ),
        422,
    )


def test_malformed_json_and_nan(client: TestClient) -> None:
    headers = {"content-type": "application/json"}
    problem(client.post("/v1/compensate", content=b'{"program": ', headers=headers), 422)
    problem(client.post("/v1/volumetric-error", content=b"[[[", headers=headers), 422)
    nan = b'{"points": [{"X": NaN}]}'
    problem(client.post("/v1/volumetric-error", content=nan, headers=headers), 422)
    deep = b"[" * 100_000
    problem(client.post("/v1/compensate", content=deep, headers=headers), 422)


def test_invalid_machines_and_calibrations(
    client: TestClient, demo_machine: dict[str, Any]
) -> None:
    bad = copy.deepcopy(demo_machine)
    bad["topology"] = "wQQbt"
    problem(
        client.post("/v1/compensate", json={"program": PROGRAM, "machine": bad}),
        422,
        "invalid-machine",
    )
    bad = copy.deepcopy(demo_machine)
    bad["errors"]["EQ0B"] = 0.01
    problem(
        client.post("/v1/volumetric-error", json={"machine": bad, "points": [{"X": 0}]}),
        422,
        "invalid-calibration",
    )
    body = problem(
        client.post("/v1/compensate", json={"program": PROGRAM, "machine": "no-such"}), 422
    )
    assert "demo-wCBXbZYt" in body["detail"]
    problem(client.post("/v1/volumetric-error", json={"points": [{"A": 1}]}), 422)


def test_invalid_processes_and_options(client: TestClient) -> None:
    problem(
        client.post(
            "/v1/compensate",
            json={"program": PROGRAM, "operations": [{"lines": [1, 3], "process": "custom"}]},
        ),
        422,
    )
    problem(client.post("/v1/compensate", json={"program": PROGRAM, "options": {"arcs": "x"}}), 422)
    program = PROGRAM.replace("G1 X120", "(VECOMP PROCESS=polishing)\nG1 X120")
    body = problem(client.post("/v1/compensate", json={"program": program}), 422)
    assert body["line"] == 6


def test_unsupported_media_types(client: TestClient) -> None:
    problem(
        client.post("/v1/compensate", content=PROGRAM, headers={"content-type": "text/plain"}),
        415,
        "unsupported-media-type",
    )
    problem(
        client.post(
            "/v1/volumetric-error", content=b"<x/>", headers={"content-type": "application/xml"}
        ),
        415,
    )
    problem(
        client.post(
            "/v1/compensability",
            content=b"a=1",
            headers={"content-type": "application/x-www-form-urlencoded"},
        ),
        415,
    )
    problem(client.post("/v1/compensate"), 422)


def test_multipart_errors(client: TestClient) -> None:
    problem(client.post("/v1/compensate", files={"program": ("p.nc", b"\xff\xfe\x00G1", "x")}), 422)
    problem(
        client.post(
            "/v1/compensate",
            files={"program": ("p.nc", b"G1 X1\n", "x")},
            data={"machine": "{not json"},
        ),
        422,
    )
    problem(
        client.post(
            "/v1/compensate", files={"program": ("p.nc", b"G1 X1\n", "x")}, data={"unknown": "1"}
        ),
        422,
    )
    problem(
        client.post(
            "/v1/compensate",
            content=b"--x\r\nbroken",
            headers={"content-type": "multipart/form-data; boundary=x"},
        ),
        422,
    )


def test_body_over_the_limit(app_factory: Any) -> None:
    client = app_factory(max_body_bytes=1000)
    big = {"program": "G1 X1\n" * 400}
    body = problem(client.post("/v1/compensate", json=big), 413, "content-too-large")
    assert "1000" in body["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while streaming
        yield b'{"program": "'
        for _ in range(50):
            yield b"G1 X1 " * 10
        yield b'"}'

    problem(
        client.post(
            "/v1/compensate", content=chunks(), headers={"content-type": "application/json"}
        ),
        413,
    )
    assert client.post("/v1/compensate", json={"program": PROGRAM}).status_code == 200


def test_api_keys(app_factory: Any) -> None:
    client = app_factory(api_keys=("k-one", "k-two"))
    problem(client.get("/v1/processes"), 401, "unauthorized")
    problem(client.get("/v1/processes", headers={"X-API-Key": "wrong"}), 401)
    problem(client.post("/v1/compensate", json={"program": PROGRAM}), 401)
    assert client.get("/v1/processes", headers={"X-API-Key": "k-two"}).status_code == 200
    ok = client.post("/v1/compensate", json={"program": PROGRAM}, headers={"X-API-Key": "k-one"})
    assert ok.status_code == 200
    for path in ("/health", "/ready", "/version"):
        assert client.get(path).status_code == 200


def test_compute_time_limit(app_factory: Any) -> None:
    client = app_factory(compute_time_limit=1e-9)
    long_program = "G21 G90\n" + "".join(
        f"G1 X{k % 200} Y{k % 100} Z{-(k % 50)} B{k % 90} C{k % 360} F1000\n" for k in range(3000)
    )
    body = problem(
        client.post("/v1/compensate", json={"program": long_program}), 503, "compute-time-limit"
    )
    assert "VECOMP_COMPUTE_TIME_LIMIT" in body["detail"]
    problem(client.post("/v1/volumetric-error", json={"points": [{"X": 1}]}), 503)
    problem(
        client.post(
            "/v1/compensability", json={"sweep": {"axis": "B", "start": 0, "stop": 90, "steps": 10}}
        ),
        503,
    )


def test_not_found_and_method_not_allowed(client: TestClient) -> None:
    problem(client.get("/v1/nothing"), 404, "not-found")
    problem(client.get("/v1/compensate"), 405)
    problem(client.get("/v1/samples/no-such-sample"), 404)


def test_unexpected_errors_are_500_problems_without_traceback(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("secret internal state")

    monkeypatch.setattr(api, "volumetric_error", broken)
    body = problem(client.post("/v1/volumetric-error", json={"points": [{"X": 1}]}), 500)
    assert "secret" not in body["detail"] and body["kind"] == "internal-error"


def test_compute_time_limit_ends_the_request_on_time(
    app_factory: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    import time

    def slow(*args: Any, **kwargs: Any) -> Any:  # a core that never reports progress
        time.sleep(1.5)
        raise AssertionError("the result of an abandoned computation is not used")

    monkeypatch.setattr(api, "compensate_program", slow)
    client = app_factory(compute_time_limit=0.2)
    start = time.monotonic()
    problem(client.post("/v1/compensate", json={"program": PROGRAM}), 503, "compute-time-limit")
    assert time.monotonic() - start < 1.0
