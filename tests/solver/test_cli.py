"""The `vecomp` command line: compensate (files, stdin/stdout, reports), machines, samples,
serve, demo; exit status 2 with the service's messages on bad input."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from service.settings import Settings
from solver import __version__, api, cli

ROOT = Path(__file__).resolve().parents[2]
DEMO_FILE = ROOT / "solver" / "data" / "demo-wCBXbZYt.json"
PROGRAM = (
    "G21 G90 G94\n"
    "G0 X0 Y0 Z50 B0 C0\n"
    "G1 X100 Y200 Z30 B20 C30 F500\n"
    "G1 X120 Y210 Z30 B25 C35\n"
    "M30\n"
)


@pytest.fixture
def service() -> TestClient:
    settings = Settings(_env_file=None, api_keys=())  # type: ignore[call-arg]
    return TestClient(create_app(settings), raise_server_exceptions=False)


@pytest.fixture(autouse=True)
def clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("VECOMP_DEFAULT_OPTIONS", "VECOMP_DEFAULT_STRATEGY", "VECOMP_DEFAULT_MACHINE"):
        monkeypatch.delenv(name, raising=False)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = cli.main(argv)
    out, err = capsys.readouterr()
    return status, out, err


def write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_compensate_to_stdout_equals_the_core(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    program = write(tmp_path, "part.nc", PROGRAM)
    status, out, err = run(["compensate", program, "--machine", "demo-wCBXbZYt"], capsys)
    assert status == 0, err
    machine = api.load_machine(api.bundled_machines()["demo-wCBXbZYt"])
    assert out == api.compensate_program(PROGRAM, machine).program
    assert "points compensated" in err


def test_compensate_equals_the_service(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], service: TestClient
) -> None:
    program = write(tmp_path, "part.nc", PROGRAM)
    ops = [{"lines": [1, 3], "process": "face_milling"}, {"lines": [4, 5], "process": "drilling"}]
    operations = write(tmp_path, "ops.json", json.dumps(ops))
    out_file, report = tmp_path / "out.nc", tmp_path / "report.json"
    status, _, err = run(
        [
            "compensate",
            program,
            "--machine",
            str(DEMO_FILE),
            "--strategy",
            "regular",
            "--operations",
            operations,
            "-o",
            str(out_file),
            "--report",
            str(report),
        ],
        capsys,
    )
    assert status == 0, err
    demo = json.loads(DEMO_FILE.read_text())
    expected = service.post(
        "/v1/compensate",
        json={"program": PROGRAM, "machine": demo, "strategy": "regular", "operations": ops},
    ).json()
    assert out_file.read_text() == expected["program"]
    data = json.loads(report.read_text())
    assert data["summary"] == expected["summary"]
    assert data["points"] == expected["points"]
    assert "program" not in data


def test_stdin_to_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sys, "stdin", types.SimpleNamespace(buffer=io.BytesIO(PROGRAM.encode())))
    out_file = tmp_path / "out.nc"
    status, out, err = run(["compensate", "-", "-m", "demo-wCBXbZYt", "-o", str(out_file)], capsys)
    assert status == 0, err
    assert out == ""
    assert "VECOMP-COMPENSATED" in out_file.read_text().splitlines()[0]


def test_bad_gcode_exits_2_with_the_service_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], service: TestClient
) -> None:
    bad = "G21\nG1 X10 (unclosed\n"
    program = write(tmp_path, "bad.nc", bad)
    status, out, err = run(["compensate", program, "-m", "demo-wCBXbZYt"], capsys)
    detail = service.post("/v1/compensate", json={"program": bad}).json()["detail"]
    assert status == 2 and out == ""
    assert err.strip() == f"vecomp: Invalid G-code: {detail}"
    assert "line 2, column 8" in err


def test_bad_machine_and_operations_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], service: TestClient
) -> None:
    program = write(tmp_path, "part.nc", PROGRAM)
    machine = json.loads(DEMO_FILE.read_text())
    machine["errors"]["EQ0B"] = 1e-3
    bad_machine = write(tmp_path, "m.json", json.dumps(machine))
    status, _, err = run(["compensate", program, "-m", bad_machine], capsys)
    detail = service.post("/v1/compensate", json={"program": PROGRAM, "machine": machine}).json()
    assert status == 2 and err.strip() == f"vecomp: Invalid calibration: {detail['detail']}"

    status, _, err = run(["compensate", program, "-m", "no-such-machine"], capsys)
    assert status == 2 and "demo-wCBXbZYt" in err

    ops = write(tmp_path, "ops.json", json.dumps([{"lines": [1, 2], "process": "milling"}]))
    status, _, err = run(
        ["compensate", program, "-m", "demo-wCBXbZYt", "--operations", ops], capsys
    )
    assert status == 2 and "operations.0.process" in err

    status, _, err = run(
        ["compensate", str(tmp_path / "missing.nc"), "-m", "demo-wCBXbZYt"], capsys
    )
    assert status == 2 and "cannot read" in err

    not_json = write(tmp_path, "broken.json", "{")
    status, _, err = run(["compensate", program, "-m", not_json], capsys)
    assert status == 2 and "not valid JSON" in err


def test_already_compensated_exits_2_unless_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    once = tmp_path / "once.nc"
    program = write(tmp_path, "part.nc", PROGRAM)
    assert run(["compensate", program, "-m", "demo-wCBXbZYt", "-o", str(once)], capsys)[0] == 0
    status, _, err = run(["compensate", str(once), "-m", "demo-wCBXbZYt"], capsys)
    assert status == 2 and "already" in err.lower()
    assert run(["compensate", str(once), "-m", "demo-wCBXbZYt", "--force"], capsys)[0] == 0


def test_progress_bar_on_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    program = write(tmp_path, "part.nc", PROGRAM)
    status, out, err = run(
        ["compensate", program, "-m", "demo-wCBXbZYt", "--progress", "on"], capsys
    )
    assert status == 0 and "100%" in err and "[" in err and "100%" not in out
    status, _, err = run(["compensate", program, "-m", "demo-wCBXbZYt"], capsys)
    assert "100%" not in err  # auto: short programs show no bar


def test_progress_bar_rendering() -> None:
    stream = io.StringIO()
    bar = cli.ProgressBar(stream, width=10)
    for f in (0.0, 0.05, 0.5, 1.0):
        bar(f)
    bar.close()
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("vecomp [..........]   0%")
    assert lines[-1].startswith("vecomp [##########] 100%")
    assert len(lines) == 3  # not a terminal: one line per 10 %


def test_machines_and_samples(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(["machines"], capsys)
    assert status == 0 and "demo-wCBXbZYt" in out and "wCBXbZYt" in out
    status, out, _ = run(["machines", "--json"], capsys)
    assert json.loads(out) == api.bundled_machines()
    status, out, _ = run(["samples"], capsys)
    assert status == 0
    for name, text in api.sample_programs().items():
        assert name in out
        assert run(["samples", name], capsys)[1] == text
    assert run(["samples", "no-such"], capsys)[0] == 2


def test_serve_runs_uvicorn(monkeypatch: pytest.MonkeyPatch) -> None:
    import uvicorn

    calls: list[tuple[Any, dict[str, Any]]] = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append((app, kw)))
    assert cli.main(["serve", "--host", "0.0.0.0", "--port", "9123", "--workers", "3"]) == 0
    assert calls == [
        ("service.main:app", {"host": "0.0.0.0", "port": 9123, "workers": 3, "log_level": "info"})
    ]
    monkeypatch.setenv("VECOMP_PORT", "8111")
    monkeypatch.setenv("VECOMP_WORKERS", "2")
    assert cli.main(["serve"]) == 0
    assert calls[-1][1]["port"] == 8111 and calls[-1][1]["workers"] == 2
    assert calls[-1][1]["host"] == "127.0.0.1"


def test_demo_hook(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    real_find_spec = cli.importlib.util.find_spec

    def no_demo(name: str, *args: Any) -> Any:
        return None if name == "solver.demo" else real_find_spec(name, *args)

    monkeypatch.setattr(cli.importlib.util, "find_spec", no_demo)
    status, _, err = run(["demo", "-o", str(tmp_path)], capsys)
    assert status == 1 and "solver.demo" in err
    monkeypatch.undo()

    seen: list[Path] = []
    fake = types.ModuleType("solver.demo")
    fake.run_demo = seen.append  # type: ignore[attr-defined]
    monkeypatch.setattr(cli.importlib.util, "find_spec", lambda name, *a: object())
    monkeypatch.setattr(cli.importlib, "import_module", lambda name: fake)
    assert run(["demo", "-o", str(tmp_path / "d")], capsys)[0] == 0
    assert seen == [tmp_path / "d"]


def test_console_entry_point() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "solver.cli", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0
    assert done.stdout.strip() == f"vecomp {__version__} (kernels: compiled)"
    done = subprocess.run(
        [sys.executable, "-m", "solver.cli", "compensate"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2 and "usage" in done.stderr
