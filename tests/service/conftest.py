"""Fixtures of the service tests: apps with chosen settings, clients, machines, a live server."""

from __future__ import annotations

import copy
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from service.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
DEMO_FILE = ROOT / "solver" / "data" / "demo-wCBXbZYt.json"

PROGRAM = (
    "%\n"
    "(TEST)\n"
    "G21 G90 G94\n"
    "G0 X0 Y0 Z50 B0 C0\n"
    "G1 X100 Y200 Z30 B20 C30 F500\n"
    "G1 X120 Y210 Z30 B25 C35\n"
    "G1 X140 Y220 Z25 B30 C40\n"
    "M30\n"
    "%\n"
)


def make_settings(**overrides: Any) -> Settings:
    """Settings independent of the environment of the test run."""
    values: dict[str, Any] = {"api_keys": (), **overrides}
    return Settings(_env_file=None, **values)  # type: ignore[call-arg]


@pytest.fixture
def app_factory() -> Callable[..., TestClient]:
    def factory(**overrides: Any) -> TestClient:
        return TestClient(create_app(make_settings(**overrides)), raise_server_exceptions=False)

    return factory


@pytest.fixture
def client(app_factory: Callable[..., TestClient]) -> TestClient:
    return app_factory()


@pytest.fixture
def demo_machine() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(DEMO_FILE.read_text())
    return data


@pytest.fixture
def zero_machine(demo_machine: dict[str, Any]) -> dict[str, Any]:
    machine = copy.deepcopy(demo_machine)
    machine["name"] = "zero-error"
    machine["errors"] = {}
    return machine


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture(scope="session")
def live_server() -> Iterator[str]:
    """A real uvicorn server with `service.main:app` on 127.0.0.1 and a free port."""
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("VECOMP_")}
    env["VECOMP_COMPUTE_TIME_LIMIT"] = "60"
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "service.main:app",
         "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while True:
            if proc.poll() is not None:
                err = proc.stderr.read().decode() if proc.stderr else ""
                raise RuntimeError(f"uvicorn exited with {proc.returncode}: {err}")
            try:
                if httpx.get(url + "/health", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not answer /health within 30 s")
            time.sleep(0.1)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
