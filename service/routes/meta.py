"""GET /health, /ready, /version (never behind an API key)."""

from __future__ import annotations

import platform

import fastapi
import numpy as np
from fastapi import APIRouter

from service import convert, problems
from service.deps import SettingsDep
from service.problems import NotReadyError
from service.schemas import Health, Ready, Version
from solver import __version__, api
from solver.errors import VecompError

router = APIRouter(tags=["meta"])


@router.get("/health", summary="Liveness", response_model=Health)
def health() -> Health:
    return Health()


@router.get(
    "/ready",
    summary="Readiness: the core loads and the default machine is valid",
    response_model=Ready,
    responses=problems.responses(503),
)
def ready(settings: SettingsDep) -> Ready:
    try:
        convert.bundled_machine(settings.default_machine)
        machines = len(api.bundled_machines())
        processes = len(api.process_catalog())
    except VecompError as exc:
        raise NotReadyError(
            f"the default machine {settings.default_machine!r} is unusable: {exc}"
        ) from exc
    return Ready(machines=machines, processes=processes, default_machine=settings.default_machine)


@router.get(
    "/version", summary="Versions of vecomp, the API and the runtime", response_model=Version
)
def version() -> Version:
    return Version(
        vecomp=__version__,
        api="v1",
        python=platform.python_version(),
        numpy=np.__version__,
        fastapi=fastapi.__version__,
    )
