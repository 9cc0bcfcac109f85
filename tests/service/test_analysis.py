"""POST /v1/volumetric-error and /v1/compensability, GET catalogs and meta, over HTTP, against
the core called directly and against closed forms."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

import solver
from solver import api

POINTS: list[dict[str, float]] = [
    {"X": 100, "Y": 200, "Z": 300, "B": 20, "C": 30},
    {"X": -350.5, "Y": 12.25, "Z": -40, "B": 0, "C": -720},
    {"X": 0, "Y": 0, "Z": 0, "B": 119, "C": 1e4},
]


def ok(response: Any) -> Any:
    assert response.status_code == 200, response.text
    return response.json()


def test_volumetric_error_equals_the_core(client: TestClient, demo_machine: dict[str, Any]) -> None:
    out = ok(client.post("/v1/volumetric-error", json={"machine": demo_machine, "points": POINTS}))
    machine = api.load_machine(demo_machine)
    assert out["axes"] == list(machine.axis_names) == ["X", "Y", "Z", "B", "C"]
    q = np.array([[p[a] for a in out["axes"]] for p in POINTS], dtype=float)
    twists, jacobians = api.volumetric_error(machine, q)
    np.testing.assert_array_equal(np.array(out["twists"]), twists)
    np.testing.assert_array_equal(np.array(out["jacobians"]), jacobians)
    assert np.array(out["jacobians"]).shape == (3, 6, 5)


def test_volumetric_error_closed_forms(client: TestClient, zero_machine: dict[str, Any]) -> None:
    # no errors: no twist; b = 0 is the kinematic pole of wCBXbZYt (the EAV row of J vanishes)
    out = ok(
        client.post(
            "/v1/volumetric-error",
            json={
                "machine": zero_machine,
                "points": [
                    {"X": 10, "Y": 20, "Z": 30, "B": 0, "C": 40},
                    {"X": 10, "B": 30, "C": 40},
                ],
            },
        )
    )
    np.testing.assert_allclose(np.array(out["twists"]), 0.0, atol=1e-12)
    J0, J1 = np.array(out["jacobians"])
    np.testing.assert_allclose(J0[3], 0.0, atol=1e-12)
    assert np.abs(J1[3]).max() > 0.1
    # linear axes move the tool along the base axes: unit translation columns, no rotation
    # (at b = c = 0 the DCL frame is the base frame)
    out = ok(
        client.post(
            "/v1/volumetric-error",
            json={"machine": zero_machine, "points": [{"X": 10, "Y": 20, "Z": 30}]},
        )
    )
    J = np.array(out["jacobians"][0])
    np.testing.assert_allclose(J[:, :3], np.vstack([np.eye(3), np.zeros((3, 3))]), atol=1e-12)
    # axes left out are zero
    a = ok(client.post("/v1/volumetric-error", json={"points": [{"X": 5}]}))
    b = ok(
        client.post(
            "/v1/volumetric-error", json={"points": [{"X": 5, "Y": 0, "Z": 0, "B": 0, "C": 0}]}
        )
    )
    assert a == b


def test_volumetric_error_many_points_in_chunks(client: TestClient) -> None:
    n = 9000  # more than one chunk of the route
    rng = np.random.default_rng(7)
    q = np.column_stack(
        [
            rng.uniform(-300, 300, n),
            rng.uniform(-200, 200, n),
            rng.uniform(-400, 50, n),
            rng.uniform(-30, 120, n),
            rng.uniform(-360, 360, n),
        ]
    )
    points = [dict(zip("XYZBC", row, strict=True)) for row in q.tolist()]
    out = ok(client.post("/v1/volumetric-error", json={"points": points}))
    twists, _ = api.volumetric_error(api.load_machine(api.bundled_machines()["demo-wCBXbZYt"]), q)
    np.testing.assert_array_equal(np.array(out["twists"]), twists)


def _nan_to_none(values: np.ndarray) -> list[float | None]:
    return [None if math.isnan(v) else float(v) for v in values]


@pytest.mark.parametrize("process", ["all", "face_milling", "flank_milling"])
def test_compensability_sweep_equals_the_core(client: TestClient, process: str) -> None:
    operation: dict[str, Any] = {"process": process}
    if process == "flank_milling":
        operation["cone_axis"] = [0.0, -0.5, 0.866]
    fixed = {"X": 100, "Y": 200, "Z": 300, "C": 30}
    out = ok(
        client.post(
            "/v1/compensability",
            json={
                "operation": operation,
                "sweep": {"axis": "B", "start": -30, "stop": 120, "steps": 151, "fixed": fixed},
            },
        )
    )
    assert out["axes"] == ["X", "Y", "Z", "B", "C"] and out["process"] == process
    points = out["points"]
    assert len(points) == 151
    assert [p["axes"]["B"] for p in points] == pytest.approx(np.linspace(-30, 120, 151).tolist())
    assert all(p["axes"]["C"] == 30 and p["axes"]["X"] == 100 for p in points)
    machine = api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])
    q = np.array([[p["axes"][a] for a in out["axes"]] for p in points])
    cone = tuple(operation["cone_axis"]) if "cone_axis" in operation else None
    direct = api.compensability(machine, q, api.Operation(process=process, cone_axis=cone))
    assert [p["ratio_linear"] for p in points] == _nan_to_none(direct.ratio_linear)
    assert [p["ratio_angular"] for p in points] == _nan_to_none(direct.ratio_angular)
    assert [p["flags"] for p in points] == [list(f) for f in direct.flags]
    np.testing.assert_array_equal(np.array([p["error"] for p in points]), direct.error)
    corr = np.array([[p["correction"][a] for a in out["axes"]] for p in points])
    np.testing.assert_array_equal(corr, direct.correction)


def test_compensability_ratios_follow_eq_19_20(client: TestClient) -> None:
    # process `all`: every component is relevant, so the ratios are those of eq. 19 and 20
    positions = [{"X": 100, "Y": 200, "Z": -100, "B": b, "C": 30} for b in (5, 20, 45, 90)]
    out = ok(client.post("/v1/compensability", json={"positions": positions}))
    assert len(out["points"]) == 4
    for p in out["points"]:
        e, d = p["error"], p["correction"]
        r_lin = sum(abs(d[a]) for a in "XYZ") / sum(abs(v) for v in e[:3])
        r_ang = sum(math.radians(abs(d[a])) for a in "BC") / sum(abs(v) for v in e[3:])
        assert p["ratio_linear"] == pytest.approx(r_lin, rel=1e-6)
        assert p["ratio_angular"] == pytest.approx(r_ang, rel=1e-6)


def test_compensability_positions_and_sweep_agree(client: TestClient) -> None:
    fixed = {"X": 100, "Y": 200, "Z": -100, "C": 30}
    sweep = ok(
        client.post(
            "/v1/compensability",
            json={"sweep": {"axis": "B", "start": 5, "stop": 35, "steps": 4, "fixed": fixed}},
        )
    )
    positions = [{**fixed, "B": b} for b in (5, 15, 25, 35)]
    out = ok(client.post("/v1/compensability", json={"positions": positions}))
    assert sweep["points"] == out["points"]


def test_processes_list_the_catalog(client: TestClient) -> None:
    out = ok(client.get("/v1/processes"))
    names = [p["name"] for p in out]
    assert {"all", "face_milling", "drilling", "slot_milling", "flank_milling"} <= set(names)
    assert names == [p["name"] for p in api.process_catalog()]
    face = next(p for p in out if p["name"] == "face_milling")
    assert face["relevant"] == ["EZV", "EAV", "EBV"]
    assert len(face["filtration"]) == 3 and all(len(row) == 6 for row in face["filtration"])
    everything = next(p for p in out if p["name"] == "all")
    np.testing.assert_array_equal(np.array(everything["filtration"]), np.eye(6))


def test_machines_list_the_bundled_ones(client: TestClient, demo_machine: dict[str, Any]) -> None:
    out = ok(client.get("/v1/machines"))
    demo = next(m for m in out if m["name"] == "demo-wCBXbZYt")
    assert demo["topology"] == "wCBXbZYt" and demo["axes"] == ["X", "Y", "Z", "B", "C"]
    assert demo["machine"] == demo_machine
    assert {m["name"] for m in out} == set(api.bundled_machines())


def test_samples_are_served_and_compensate(client: TestClient) -> None:
    listing = ok(client.get("/v1/samples"))
    assert {s["name"] for s in listing} == set(api.sample_programs())
    for sample in listing:
        text = client.get(f"/v1/samples/{sample['name']}")
        assert text.status_code == 200 and text.headers["content-type"].startswith("text/plain")
        assert text.text == api.sample_programs()[sample["name"]]
        assert len(text.text.splitlines()) == sample["lines"]
    if listing:
        program = client.get(f"/v1/samples/{listing[0]['name']}").text
        assert client.post("/v1/compensate", json={"program": program}).status_code == 200


def test_health_ready_version(client: TestClient) -> None:
    assert ok(client.get("/health")) == {"status": "ok"}
    ready = ok(client.get("/ready"))
    assert ready["status"] == "ready" and ready["default_machine"] == "demo-wCBXbZYt"
    version = ok(client.get("/version"))
    assert version["vecomp"] == solver.__version__ and version["api"] == "v1"


def test_not_ready_with_a_broken_default_machine(app_factory: Any) -> None:
    response = app_factory(default_machine="no-such-machine").get("/ready")
    assert response.status_code == 503
    assert response.headers["content-type"] == "application/problem+json"


def test_live_server_answers_every_operation(live_server: str) -> None:
    import httpx

    with httpx.Client(base_url=live_server, timeout=60) as http:
        assert http.get("/health").json() == {"status": "ok"}
        assert http.get("/ready").status_code == 200
        assert http.get("/version").status_code == 200
        assert http.get("/v1/processes").status_code == 200
        assert http.get("/v1/machines").status_code == 200
        r = http.post("/v1/compensate", json={"program": "G0 X0 Y0 Z0 B0 C0\nG1 X10 B10 F100\n"})
        assert r.status_code == 200 and "VECOMP-COMPENSATED" in r.json()["program"]
        r = http.post("/v1/volumetric-error", json={"points": POINTS})
        assert r.status_code == 200 and len(r.json()["twists"]) == 3
        r = http.post("/v1/compensability", json={"positions": POINTS[:1]})
        assert r.status_code == 200
        sample = api.sample_programs()["five_axis_demo.nc"]
        r = http.post(
            "/v1/compensate",
            files={"program": ("five_axis_demo.nc", sample.encode(), "text/plain")},
            data={"machine": "demo-wCBXbZYt"},
            headers={"Accept": "text/plain"},
        )
        assert r.status_code == 200 and r.text.startswith("(VECOMP-COMPENSATED")
        assert int(r.headers["X-Vecomp-Points"]) > 0
        r = http.post("/v1/compensate", content=b"x", headers={"content-type": "text/csv"})
        assert r.status_code == 415 and r.headers["content-type"] == "application/problem+json"
