"""GET /api/health."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter, Request

import telesar
from telesar.api import schemas
from telesar.api.deps import Manager
from telesar.api.errors import StrictJSONRoute

router = APIRouter(prefix="/api", tags=["health"], route_class=StrictJSONRoute)


@router.get("/health", response_model=schemas.Health)
async def health(request: Request, manager: Manager) -> dict[str, Any]:
    """Liveness and a few figures."""
    return {
        "status": "ok",
        "version": telesar.__version__,
        "sessions": len(manager.sessions),
        "uptime_s": round(time.time() - request.app.state.started, 3),
        "viewer": manager.hub is not None,
        "runner_load": manager.load(),
        "runner_errors": manager.runner_errors(),
        "workers": manager.workers(),
        "idle": manager.idle.granted,
        "cpus": manager.cpus.state,
        "loop_lag_ms": round(request.app.state.loop_lag.worst() * 1e3, 2),
        # Connected viewers that get no frames (telesar.viz.liveness), [] when all do.
        "viewer_stalls": getattr(manager.hub, "stalls", list)(),
    }
