"""Settings from VECOMP_* environment variables."""

from __future__ import annotations

import pydantic
import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from service.settings import Settings
from solver.errors import OptionsError
from tests.service.conftest import make_settings


def test_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("VECOMP_MAX_BODY_BYTES", "VECOMP_API_KEYS", "VECOMP_DEFAULT_OPTIONS"):
        monkeypatch.delenv(name, raising=False)
    s = Settings()
    assert s.max_body_bytes == 64 * 1024 * 1024
    assert s.api_keys == () and s.default_options == {} and s.workers == 1
    assert s.default_machine == "demo-wCBXbZYt" and s.default_strategy == "optimized"


def test_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VECOMP_MAX_BODY_BYTES", "1000")
    monkeypatch.setenv("VECOMP_COMPUTE_TIME_LIMIT", "2.5")
    monkeypatch.setenv("VECOMP_WORKERS", "4")
    monkeypatch.setenv("VECOMP_API_KEYS", " one, two ,,")
    monkeypatch.setenv("VECOMP_DEFAULT_OPTIONS", '{"provenance": false, "idle_axes": "hold"}')
    monkeypatch.setenv("VECOMP_DEFAULT_STRATEGY", "regular")
    s = Settings()
    assert (s.max_body_bytes, s.compute_time_limit, s.workers) == (1000, 2.5, 4)
    assert s.api_keys == ("one", "two")
    assert s.default_options == {"provenance": False, "idle_axes": "hold"}
    assert s.default_strategy == "regular"


def test_invalid_settings_fail_at_startup(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VECOMP_MAX_BODY_BYTES", "-1")
    with pytest.raises(pydantic.ValidationError):
        Settings()
    monkeypatch.delenv("VECOMP_MAX_BODY_BYTES")
    with pytest.raises(pydantic.ValidationError):
        create_app(Settings(default_options={"arcs": "sometimes"}))
    with pytest.raises(pydantic.ValidationError):
        create_app(Settings(default_options={"no_such_option": 1}))


def test_repair_workers_start_and_stop_with_the_server(monkeypatch: pytest.MonkeyPatch) -> None:
    from solver.lp import remote

    remote.stop()
    monkeypatch.setenv("VECOMP_LP_PROCESSES", "1")
    with TestClient(create_app(make_settings())) as client:
        assert client.get("/health").status_code == 200
        assert len(remote._WORKERS) == 1 and not remote._WORKERS[0].broken
        proc = remote._WORKERS[0].proc
    assert remote._WORKERS == [] and proc.poll() is not None  # closed with the server


def test_a_bad_processes_setting_fails_at_startup(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VECOMP_LP_PROCESSES", "many")
    with (
        pytest.raises(OptionsError, match="VECOMP_LP_PROCESSES"),
        TestClient(create_app(make_settings())),
    ):
        pass
