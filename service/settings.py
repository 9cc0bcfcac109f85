"""Service settings, read from environment variables with the prefix `VECOMP_`.

| variable | default | meaning |
|---|---|---|
| `VECOMP_MAX_BODY_BYTES` | 67108864 (64 MiB) | largest request body; larger ones get 413 |
| `VECOMP_COMPUTE_TIME_LIMIT` | 300 | seconds of computation per request; past it, 503 |
| `VECOMP_WORKERS` | 1 | uvicorn worker processes (`vecomp serve`) |
| `VECOMP_HOST`, `VECOMP_PORT` | 127.0.0.1, 8000 | where `vecomp serve` listens |
| `VECOMP_API_KEYS` | empty | comma-separated keys; when set, `/v1/*` needs header `X-API-Key` |
| `VECOMP_DEFAULT_MACHINE` | demo-wCBXbZYt | bundled machine used when a request names none |
| `VECOMP_DEFAULT_STRATEGY` | optimized | strategy used when a request names none |
| `VECOMP_DEFAULT_OPTIONS` | {} | JSON object of options overriding the built-in defaults |
"""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

MiB = 1024 * 1024


class Settings(BaseSettings):
    """Every setting of the service; one instance per app (see `service.main.create_app`)."""

    model_config = SettingsConfigDict(env_prefix="VECOMP_", extra="ignore")

    max_body_bytes: int = Field(default=64 * MiB, gt=0)
    compute_time_limit: float = Field(default=300.0, gt=0)
    workers: int = Field(default=1, ge=1)
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    api_keys: Annotated[tuple[str, ...], NoDecode] = ()
    default_machine: str = "demo-wCBXbZYt"
    default_strategy: Literal["optimized", "regular"] = "optimized"
    default_options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value: Any) -> Any:
        if isinstance(value, str):
            return tuple(k.strip() for k in value.split(",") if k.strip())
        return value


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of the environment (cached; tests pass their own to `create_app`)."""
    return Settings()
