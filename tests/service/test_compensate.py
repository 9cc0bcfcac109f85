"""POST /v1/compensate over HTTP: JSON, multipart, text/plain, operations and directives."""

from __future__ import annotations

import json
import math
import re
from typing import Any

import pytest
from fastapi.testclient import TestClient

from solver import api
from tests.service.conftest import PROGRAM

PROVENANCE = "VECOMP-COMPENSATED"


def post(client: TestClient, **body: Any) -> Any:
    response = client.post("/v1/compensate", json=body)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/json"
    return response.json()


def without_provenance(text: str) -> str:
    return "".join(line for line in text.splitlines(keepends=True) if PROVENANCE not in line)


def test_zero_error_machine_returns_the_program_unchanged(
    client: TestClient, zero_machine: dict[str, Any]
) -> None:
    out = post(client, program=PROGRAM, machine=zero_machine)
    first = out["program"].splitlines()[0]
    assert PROVENANCE in first and "zero-error" in first
    assert without_provenance(out["program"]) == PROGRAM
    assert out["summary"]["l1_linear"] == 0 and out["summary"]["l1_rotary"] == 0
    plain = post(client, program=PROGRAM, machine=zero_machine, options={"provenance": False})
    assert plain["program"] == PROGRAM


def test_summary_and_points_follow_the_api_fields(
    client: TestClient, demo_machine: dict[str, Any]
) -> None:
    out = post(client, program=PROGRAM, machine=demo_machine, options={"provenance": False})
    summary = out["summary"]
    for key in (
        "strategy",
        "points",
        "compensated",
        "flags",
        "l1_linear",
        "l1_rotary",
        "max_residual_relevant",
    ):
        assert key in summary
    assert summary["strategy"] == "optimized"
    points = out["points"]
    assert len(points) == summary["points"] > 0
    assert [p["line"] for p in points] == sorted(p["line"] for p in points)
    for p in points:
        assert set(p["axes"]) == {"X", "Y", "Z", "B", "C"}
        assert len(p["error"]) == 6 and len(p["residual"]) == 6
        for key in ("correction", "ratio_linear", "ratio_angular", "flags"):
            assert key in p
    # the 1-norms, recomputed from the per-point corrections (mm; rotary in rad)
    l1_lin = sum(abs(p["correction"][a]) for p in points for a in "XYZ")
    l1_rot = sum(math.radians(abs(p["correction"][a])) for p in points for a in "BC")
    assert l1_lin == pytest.approx(summary["l1_linear"], rel=1e-9, abs=1e-12)
    assert l1_rot == pytest.approx(summary["l1_rotary"], rel=1e-9, abs=1e-15)
    assert summary["l1_linear"] > 0


def test_output_words_are_the_nominal_commands_plus_the_corrections(
    client: TestClient, demo_machine: dict[str, Any]
) -> None:
    out = post(client, program=PROGRAM, machine=demo_machine, options={"provenance": False})
    lines = out["program"].splitlines()
    checked = 0
    for p in out["points"]:
        words = dict(re.findall(r"([XYZABC])(-?\d+(?:\.\d*)?)", lines[p["line"] - 1]))
        for axis, text in words.items():
            expected = p["axes"][axis] + p["correction"][axis]
            assert float(text) == pytest.approx(expected, abs=0.51e-4), (p["line"], axis)
            checked += 1
    assert checked >= 10


def test_the_result_equals_the_core_called_directly(
    client: TestClient, demo_machine: dict[str, Any]
) -> None:
    for strategy in ("optimized", "regular"):
        out = post(client, program=PROGRAM, machine=demo_machine, strategy=strategy)
        direct = api.compensate_program(PROGRAM, api.load_machine(demo_machine), strategy)
        assert out["program"] == direct.program
        assert out["summary"]["strategy"] == strategy
        assert out["summary"]["points"] == direct.summary.points
        assert out["summary"]["l1_linear"] == pytest.approx(direct.summary.l1_linear, rel=1e-12)

        # the response's records (written from the core's columns) are the core's, exactly
        def plain(v: Any) -> Any:
            if isinstance(v, float):
                return v if math.isfinite(v) else None
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            if isinstance(v, list):
                return [plain(x) for x in v]
            return v

        assert out["points"] == [plain(vars(p)) for p in direct.points]


def test_default_and_bundled_machines(client: TestClient, demo_machine: dict[str, Any]) -> None:
    explicit = post(client, program=PROGRAM, machine=demo_machine)
    assert post(client, program=PROGRAM)["program"] == explicit["program"]
    assert post(client, program=PROGRAM, machine="demo-wCBXbZYt")["program"] == explicit["program"]


def test_include_points_false(client: TestClient) -> None:
    out = post(client, program=PROGRAM, options={"include_points": False})
    assert out["points"] is None and out["summary"]["points"] > 0


def test_operations_by_line_range_select_the_process(client: TestClient) -> None:
    ops = [
        {"lines": [1, 5], "process": "face_milling"},
        {"lines": [6, 9], "process": "flank_milling", "cone_axis": [0.0, -0.5, 0.866]},
    ]
    out = post(client, program=PROGRAM, operations=ops)
    by_line = {p["line"]: p["process"] for p in out["points"]}
    assert by_line[5] == "face_milling"
    assert by_line[6] == by_line[7] == "flank_milling"


def test_inline_directives_select_the_process(client: TestClient) -> None:
    program = PROGRAM.replace("G1 X120", "(VECOMP PROCESS=drilling)\nG1 X120").replace(
        "G1 X140", "(VECOMP PROCESS=custom RELEVANT=EZV,EAV,EBV)\nG1 X140"
    )
    out = post(client, program=program)
    processes = [p["process"] for p in out["points"]]
    lines = program.splitlines()
    by_line = {p["line"]: p["process"] for p in out["points"]}
    assert by_line[lines.index("G1 X120 Y210 Z30 B25 C35") + 1] == "drilling"
    assert by_line[lines.index("G1 X140 Y220 Z25 B30 C40") + 1] == "custom"
    assert processes[0] == "all"


def test_multipart_form_equals_json(client: TestClient, demo_machine: dict[str, Any]) -> None:
    expected = post(client, program=PROGRAM, machine=demo_machine, strategy="regular")
    response = client.post(
        "/v1/compensate",
        files={"program": ("part.nc", PROGRAM.encode(), "text/plain")},
        data={
            "machine": json.dumps(demo_machine),
            "strategy": "regular",
            "options": json.dumps({"include_points": True}),
        },
    )
    assert response.status_code == 200, response.text
    assert response.json()["program"] == expected["program"]
    by_name = client.post(
        "/v1/compensate",
        files={
            "program": ("part.nc", PROGRAM.encode(), "text/plain"),
            "machine": ("m.json", json.dumps(demo_machine).encode(), "application/json"),
        },
        data={"strategy": "regular"},
    )
    assert by_name.status_code == 200, by_name.text
    assert by_name.json()["program"] == expected["program"]


def test_text_plain_returns_gcode_and_summary_headers(client: TestClient) -> None:
    expected = post(client, program=PROGRAM)
    response = client.post(
        "/v1/compensate", json={"program": PROGRAM}, headers={"Accept": "text/plain"}
    )
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/plain")
    assert response.text == expected["program"]
    summary = expected["summary"]
    h = response.headers
    assert h["X-Vecomp-Strategy"] == summary["strategy"]
    assert int(h["X-Vecomp-Points"]) == summary["points"]
    assert int(h["X-Vecomp-Compensated"]) == summary["compensated"]
    assert json.loads(h["X-Vecomp-Flags"]) == summary["flags"]
    assert float(h["X-Vecomp-L1-Linear"]) == summary["l1_linear"]
    assert json.loads(h["X-Vecomp-Summary"]) == summary
    # multipart in, plain G-code out: the curl use case
    curl = client.post(
        "/v1/compensate",
        files={"program": ("part.nc", PROGRAM.encode(), "text/plain")},
        data={"machine": "demo-wCBXbZYt"},
        headers={"Accept": "text/plain"},
    )
    assert curl.status_code == 200 and curl.text == expected["program"]


def test_json_is_preferred_unless_text_plain_ranks_higher(client: TestClient) -> None:
    for accept, media in [
        ("application/json, text/plain;q=0.5", "application/json"),
        ("text/plain;q=0.9, application/json;q=0.1", "text/plain"),
        ("*/*", "application/json"),
    ]:
        r = client.post("/v1/compensate", json={"program": PROGRAM}, headers={"Accept": accept})
        assert r.status_code == 200 and r.headers["content-type"].startswith(media), accept


def test_a_compensated_program_is_refused_unless_forced(client: TestClient) -> None:
    once = post(client, program=PROGRAM)["program"]
    again = client.post("/v1/compensate", json={"program": once})
    assert again.status_code == 409
    assert again.headers["content-type"] == "application/problem+json"
    problem = again.json()
    assert problem["kind"] == "already-compensated" and problem["status"] == 409
    assert problem["line"] == 1
    forced = client.post("/v1/compensate", json={"program": once, "options": {"force": True}})
    assert forced.status_code == 200


def test_default_options_from_settings(app_factory: Any) -> None:
    client = app_factory(default_options={"provenance": False}, default_strategy="regular")
    out = post(client, program=PROGRAM)
    assert PROVENANCE not in out["program"] and out["summary"]["strategy"] == "regular"
    # a request's own options still win
    out = post(client, program=PROGRAM, options={"provenance": True}, strategy="optimized")
    assert PROVENANCE in out["program"] and out["summary"]["strategy"] == "optimized"


@pytest.mark.parametrize("accept", ["application/json", "text/plain"])
def test_the_heap_is_trimmed_once_the_response_is_sent(
    client: TestClient, demo_machine: dict[str, Any], monkeypatch: pytest.MonkeyPatch,
    accept: str,
) -> None:
    import service.routes.compensate as route

    calls: list[int | None] = []
    monkeypatch.setattr(route, "release_free_memory", lambda points=None: calls.append(points))
    response = client.post("/v1/compensate", json={"program": PROGRAM, "machine": demo_machine},
                           headers={"Accept": accept})  # fmt: skip
    assert response.status_code == 200, response.text
    points = int(response.headers["X-Vecomp-Points"]) if accept == "text/plain" else len(
        response.json()["points"])  # fmt: skip
    # after the body (the background task); with the request's point count, so that a small
    # request is not trimmed (release_free_memory's threshold)
    assert calls == [points] and points > 0
