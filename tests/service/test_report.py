"""POST /v1/report and `vecomp report`: the HTML comparison for any program."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from solver import api
from solver.cli import main
from tests.service.conftest import PROGRAM


def _l1_cells(html: str) -> list[float]:
    """The 'l1 linear (mm)' column of the totals table (4th cell of each data row)."""
    table = html.split("<h2>Totals</h2>", 1)[1].split("</table>", 1)[0]
    rows = re.findall(r"<tr><td class=l>.*?</tr>", table)
    return [float(re.findall(r"<td>([-0-9.]+)</td>", row)[1]) for row in rows]


def test_report_is_html_with_plots_and_the_core_totals(
    client: TestClient, demo_machine: dict[str, Any]
) -> None:
    r = client.post("/v1/report", json={"program": PROGRAM, "machine": demo_machine})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/html")
    assert "<svg" in r.text and "optimized" in r.text and "regular" in r.text
    # the totals equal the core's own compensation of the same program, for both strategies
    machine = api.load_machine(demo_machine)
    expected = []
    for strategy in ("regular", "optimized"):
        out = api.compensate_program(PROGRAM, machine, strategy)
        expected.append(out.summary.l1_linear)
    cells = _l1_cells(r.text)
    assert len(cells) == 2
    assert abs(cells[0] - expected[0]) < 1e-4 and abs(cells[1] - expected[1]) < 1e-4


def test_report_bad_input_is_a_problem(client: TestClient, demo_machine: dict[str, Any]) -> None:
    r = client.post("/v1/report", json={"program": "G1 X1 A5\n", "machine": demo_machine})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["line"] == 1


def test_cli_report_writes_html(tmp_path: Path) -> None:
    prog = tmp_path / "p.nc"
    prog.write_text(PROGRAM)
    out = tmp_path / "r.html"
    assert main(["report", str(prog), "--machine", "demo-wCBXbZYt", "-o", str(out)]) == 0
    html = out.read_text()
    assert html.startswith("<!DOCTYPE html") or html.lstrip().startswith("<")
    assert "<svg" in html
    assert main(["report", str(tmp_path / "missing.nc"), "--machine", "demo-wCBXbZYt"]) == 2
