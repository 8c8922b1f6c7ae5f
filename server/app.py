"""The FastAPI application: routers discovered from `server/api/routes/`, error mapping, embedded worker."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import APIRouter, FastAPI, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse

import server.api.routes as routes_package
from model.formats.errors import FormatError
from server.api.deps import TOTAL_HEADER
from server.config import Settings, get_settings
from server.safezip import LimitExceeded


def discover_routers() -> list[APIRouter]:
    """Every module under server/api/routes/ that defines `router`, so a new resource edits no shared file."""
    routers = []
    for info in sorted(pkgutil.iter_modules(routes_package.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{routes_package.__name__}.{info.name}")
        router = getattr(module, "router", None)
        if isinstance(router, APIRouter):
            routers.append(router)
    return routers


async def _format_error(_request: Request, error: Exception) -> JSONResponse:
    """Bad input names the file, line and field; the client gets them as structured fields."""
    assert isinstance(error, FormatError)
    code = 413 if isinstance(error, LimitExceeded) else 422
    return JSONResponse(status_code=code, content={"detail": {"error": str(error), **error.to_dict()}})


def create_app(settings: Settings | None = None, run_embedded_worker: bool | None = None) -> FastAPI:
    """`run_embedded_worker` defaults to "no broker configured": then this process executes the jobs."""
    settings = settings or get_settings()
    embedded = settings.embedded if run_embedded_worker is None else run_embedded_worker

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        if not embedded:
            yield
            return
        from worker.embedded import EmbeddedRunner

        runner = EmbeddedRunner.start(settings.embedded_workers)
        try:
            yield
        finally:
            runner.stop()

    app = FastAPI(title="P3DTrack service", version="0.1.0", lifespan=lifespan,
                  description="2D multi-object tracking through a 3D representation learned from the video.")
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
                           allow_headers=["*"], expose_headers=[TOTAL_HEADER, "Content-Disposition"])

    @app.middleware("http")
    async def limit_upload_size(request: Request, call_next):
        length = request.headers.get("content-length")
        if length is not None and length.isdigit() and int(length) > settings.max_upload_bytes:
            return JSONResponse(status_code=413, content={"detail": {
                "error": f"request body of {int(length)} bytes exceeds the limit of {settings.max_upload_bytes}",
                "field": "content-length"}})
        return await call_next(request)

    app.add_exception_handler(FormatError, _format_error)

    for router in discover_routers():
        app.include_router(router)
    return app
