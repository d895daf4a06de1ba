"""The FastAPI application."""

from __future__ import annotations

import gc
import logging
import math

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import text
from sqlalchemy.exc import DBAPIError, OperationalError

from ..calibration.inputs import without_kind_tag
from ..config import settings
from ..db.accounts import HashingBusy
from ..db.session import engine
from ..jobs.queue import reachable
from .engine import EngineBusy, EngineTimeout
from .frontend import mount as mount_frontend
from .middleware import BodyLimit, ListenerGate, SecurityHeaders
from .openapi import document_common_errors
from .routers import audit, auth, jobs, models, patients, plan_candidates, reports, viewer, whatif
from .schemas import Health, Readiness

log = logging.getLogger("acldss.api")


def json_safe(value):
    """``value`` with every NaN or Infinity as its text: a refused input is echoed in the
    422's detail, and JSON has no such numbers."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def create_app() -> FastAPI:
    # no /docs or /redoc pages: FastAPI's load their scripts from a CDN into the app's origin and
    # would answer without a log-in; the OpenAPI document stays at /openapi.json (the manual renders it)
    app = FastAPI(title="acldss", version="0.1.0", docs_url=None, redoc_url=None,
                  description="ACL reconstruction decision support: patients, calibration, planning.")
    app.add_middleware(BodyLimit, limit=settings().max_body_bytes)
    app.add_middleware(ListenerGate)  # a path on the wrong listener reaches nothing
    app.add_middleware(SecurityHeaders)  # outermost: the 413s and the gate's 404s carry them too
    for router in (auth.router, audit.router, patients.router, jobs.router, models.router, reports.router,
                   viewer.router, whatif.router, plan_candidates.router):
        app.include_router(router)

    @app.exception_handler(OperationalError)
    @app.exception_handler(DBAPIError)
    async def database_down(request: Request, exc: DBAPIError):
        # the request's transaction was rolled back: nothing half-written
        log.warning("database unavailable: %s", type(exc.orig).__name__ if exc.orig else type(exc).__name__)
        return JSONResponse({"detail": "the database is unavailable; try again shortly"}, status_code=503,
                            headers={"Retry-After": "5"})

    @app.exception_handler(EngineBusy)
    async def engine_busy(request: Request, exc: EngineBusy):
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_429_TOO_MANY_REQUESTS,
                            headers={"Retry-After": str(exc.retry_after_s)})

    @app.exception_handler(EngineTimeout)
    async def engine_timeout(request: Request, exc: EngineTimeout):
        return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": "5"})

    @app.exception_handler(HashingBusy)
    async def hashing_busy(request: Request, exc: HashingBusy):
        return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": "5"})

    @app.exception_handler(RequestValidationError)
    async def invalid_input(request: Request, exc: RequestValidationError):
        errors = [{**e, "loc": without_kind_tag(e["loc"])} for e in exc.errors()]
        return JSONResponse({"detail": json_safe(jsonable_encoder(errors))},
                            status_code=status.HTTP_422_UNPROCESSABLE_ENTITY)

    @app.get("/healthz", tags=["health"], response_model=Health)
    async def healthz():
        return Health(status="ok")

    @app.get("/readyz", tags=["health"], response_model=Readiness,
             responses={503: {"model": Readiness, "description": "the database or the queue is unreachable"}})
    async def readyz():
        database = True
        try:
            with engine().connect() as connection:
                connection.execute(text("SELECT 1"))
        except DBAPIError:
            database = False
        ready = Readiness(database=database, queue=reachable())
        return JSONResponse(ready.model_dump(), status_code=200 if ready.status == "ready" else 503)

    document_common_errors(app)
    mount_frontend(app)  # last: it serves / and everything no route above claims
    # the engine's imports leave millions of objects that live as long as the process; out of
    # the collector's sight, a request's garbage collections stop scanning them (a third of a read)
    gc.freeze()
    return app
