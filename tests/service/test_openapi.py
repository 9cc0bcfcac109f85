"""The committed contract openapi/openapi.json is exactly the app's schema."""

from __future__ import annotations

import json
from pathlib import Path

from fastapi.testclient import TestClient

from service.export_openapi import document, main, render

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "openapi" / "openapi.json"


def test_committed_schema_matches_the_app() -> None:
    assert COMMITTED.is_file(), "run `make openapi` and commit openapi/openapi.json"
    committed = COMMITTED.read_text(encoding="utf-8")
    assert committed == render(document()), (
        "openapi/openapi.json differs from the app's schema: run `make openapi` and commit it"
    )


def test_export_is_stable(tmp_path: Path) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main([str(a)]) == 0 and main([str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    assert list(json.loads(a.read_text())) == sorted(json.loads(a.read_text()))


def test_schema_documents_every_operation_and_example() -> None:
    schema = document()
    ops = {(m.upper(), p) for p, item in schema["paths"].items() for m in item}
    assert {
        ("POST", "/v1/compensate"),
        ("POST", "/v1/volumetric-error"),
        ("POST", "/v1/compensability"),
        ("GET", "/v1/processes"),
        ("GET", "/v1/machines"),
        ("GET", "/health"),
        ("GET", "/ready"),
        ("GET", "/version"),
    } <= ops
    request = schema["components"]["schemas"]["CompensateRequest"]
    example = request["examples"][0]
    assert example["machine"]["name"] == "demo-wCBXbZYt" and "G1" in example["program"]
    body = schema["paths"]["/v1/compensate"]["post"]["requestBody"]["content"]
    assert set(body) == {"application/json", "multipart/form-data"}
    for path, item in schema["paths"].items():
        for method, op in item.items():
            for status, response in op["responses"].items():
                if status.startswith(("4", "5")):
                    assert set(response["content"]) == {"application/problem+json"}, (
                        method,
                        path,
                        status,
                    )


def test_request_examples_are_accepted(client: TestClient) -> None:
    components = document()["components"]["schemas"]
    for name, path in [
        ("CompensateRequest", "/v1/compensate"),
        ("VolumetricErrorRequest", "/v1/volumetric-error"),
        ("CompensabilityRequest", "/v1/compensability"),
    ]:
        for example in components[name]["examples"]:
            response = client.post(path, json=example)
            assert response.status_code == 200, (name, response.text)
