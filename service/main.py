"""The vecomp HTTP service: `create_app()` builds it, `app` is the one uvicorn serves."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from service import openapi, problems
from service.limits import BodyLimitMiddleware
from service.routes import analysis, catalog, compensate, meta, report
from service.schemas import Options
from service.settings import Settings, get_settings
from solver import __version__
from solver.lp import remote


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    # the repair's worker processes (VECOMP_LP_PROCESSES) start with the server, so that no
    # request waits for their imports; they are closed when it stops
    remote.start()
    try:
        yield
    finally:
        remote.stop()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The application, configured by `settings` (default: from VECOMP_* environment variables)."""
    settings = settings or get_settings()
    Options.model_validate(settings.default_options)  # fail at startup, not on every request
    app = FastAPI(
        title="vecomp",
        version=__version__,
        description=openapi.DESCRIPTION,
        separate_input_output_schemas=False,
        lifespan=_lifespan,
    )
    app.state.settings = settings
    problems.install(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    for module in (compensate, report, analysis, catalog, meta):
        app.include_router(module.router)
    openapi.install(app)
    return app


app = create_app()
