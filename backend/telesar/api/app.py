"""The FastAPI application: REST under /api, the state stream, the viewer relay and the
console page at /. Sessions, the runner and the viewers start and stop in the lifespan.
In front of it: the token, body-size and rate limits (`telesar.api.security`) and, only
if `Settings.cors_origins` lists origins, CORS.

Run it with `telesar serve`, or `uvicorn --factory telesar.api.app:create_app`.
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

import telesar
from telesar.api import docs, errors, playback
from telesar.api.jsonutil import SafeJSONResponse
from telesar.api.limits import redact_access_logs
from telesar.api.looplag import LoopLag
from telesar.api.manager import DEFAULT_ID, Hub, SessionManager
from telesar.api.origin import OriginGuard
from telesar.api.routes import (
    experiment_jobs,
    experiments,
    figures,
    health,
    laws,
    network,
    recordings,
    sessions,
    stream,
    viewer,
)
from telesar.api.routes import head as head_routes  # issue 9: robot head, eyes, scene
from telesar.api.routes.experiment_jobs import Jobs
from telesar.api.schemas import SessionCreate
from telesar.api.security import CLIENT_HEADER, Guard, RateLimiter
from telesar.api.warmup import warm_routes
from telesar.config import Settings, get_settings
from telesar.sim.eyes import close_shared as close_eye_renderer

log = logging.getLogger("telesar.api")

#: The console page: frontend_static/ at the root of the checkout.
STATIC_DIR = Path(__file__).resolve().parents[3] / "frontend_static"

PLACEHOLDER = """<!doctype html><html><head><meta charset="utf-8"><title>telesar</title></head>
<body><h1>telesar</h1><p>The console page (frontend_static/) is not installed.</p>
<p>API: <a href="/docs">/docs</a>, <a href="/api/sessions">/api/sessions</a>;
viewer of the default session: <a href="/viewer/default/">/viewer/default/</a>.</p>
</body></html>"""


def default_hub() -> Hub | None:
    """The viser viewer hub, or None if `telesar.viz.hub` is not available."""
    try:
        from telesar.viz.hub import ViewerHub
    except ImportError as exc:
        log.warning("3D viewer disabled: telesar.viz.hub not available (%s)", exc)
        return None
    return ViewerHub()


def create_app(
    settings: Settings | None = None,
    hub_factory: Callable[[], Hub | None] | None = None,
    static_dir: Path | None = None,
) -> FastAPI:
    """The application. `hub_factory` makes the viewer hub (default: the viser one, if
    settings.viewer); `static_dir` holds the console page (default: frontend_static/)."""
    settings = settings or get_settings()
    static = static_dir or STATIC_DIR

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        redact_access_logs()  # after uvicorn configured logging: no ?token= in the access log
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(settings.switch_interval_ms / 1000.0)  # the runner waits less for the GIL
        hub = (hub_factory or default_hub)() if settings.viewer else None
        manager = SessionManager(settings, hub)
        manager.start()
        app.state.manager = manager
        app.state.settings = settings
        app.state.started = time.time()
        app.state.experiment_jobs = Jobs(manager.cpus.cpus)  # experiments run as jobs, one at a time
        app.state.telemetry = asyncio.Semaphore(1)  # telemetry bodies are built one at a time
        app.state.loop_lag = LoopLag()  # reported by GET /api/health
        app.state.loop_lag.start()
        try:
            await asyncio.to_thread(warm_routes, app.router.routes)  # not on the first request's loop
            # The OpenAPI schema too (~0.4 s of CPU, cached by FastAPI): built here, the first
            # GET /openapi.json (or /docs) would hold the loop, and every e-stop, that long.
            await asyncio.to_thread(app.openapi)
            if settings.default_session:
                await manager.create(SessionCreate(), session_id=DEFAULT_ID, default=True)
            yield
        finally:
            playback.stopping.set()  # fast-forwards in progress give up
            await app.state.loop_lag.stop()
            await app.state.experiment_jobs.close()
            await manager.close()
            await asyncio.to_thread(close_eye_renderer)  # frees the GL context, if one was made
            sys.setswitchinterval(switch_interval)

    app = FastAPI(
        title="telesar",
        version=telesar.__version__,
        description="Teleoperation console and digital twin of the TELESAR II master-slave "
        "arm. SI units throughout; frames and signs in the SessionState schema.",
        lifespan=lifespan,
        default_response_class=SafeJSONResponse,
        docs_url=None,  # served offline by telesar.api.docs
        redoc_url=None,
    )
    errors.install(app)
    docs.install(app)
    for module in (
        health,
        laws,
        sessions,
        network,
        recordings,
        experiments,
        experiment_jobs,
        figures,
        stream,
        viewer,
    ):
        app.include_router(module.router)
    app.include_router(head_routes.router)
    writes = RateLimiter(settings.rate_limit, settings.rate_burst) if settings.rate_limit > 0 else None
    reads = (
        RateLimiter(settings.read_rate_limit, settings.read_rate_burst)
        if settings.read_rate_limit > 0
        else None
    )
    app.state.write_limiter = writes  # the state stream's messages take from it too
    app.add_middleware(Guard, settings=settings, limiter=writes, read_limiter=reads)
    app.add_middleware(OriginGuard, settings=settings)  # outermost: Host and Origin first
    if settings.origins:  # closed by default: no CORS headers at all
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.origins,
            allow_methods=["GET", "POST", "PUT", "DELETE"],
            allow_headers=["Authorization", "Content-Type", CLIENT_HEADER, "X-Telesar-Lease"],
            expose_headers=["Retry-After"],
        )
    if (static / "index.html").is_file():
        app.mount("/", StaticFiles(directory=static, html=True), name="console")
    else:

        @app.get("/", include_in_schema=False)
        async def placeholder() -> HTMLResponse:
            return HTMLResponse(PLACEHOLDER)

    return app
