"""`telesar serve`: one process, one public port (uvicorn, single worker)."""

from __future__ import annotations

from types import FrameType

import uvicorn

from telesar.api import jobs, playback
from telesar.api.app import create_app
from telesar.api.limits import uvicorn_options
from telesar.config import Settings, get_settings


def serve(host: str | None = None, port: int | None = None, settings: Settings | None = None) -> None:
    """Serve the console on host:port (None: from the settings / TELESAR_HOST, TELESAR_PORT)."""
    base = settings or get_settings()
    changes = {k: v for k, v in (("host", host), ("port", port)) if v is not None}
    settings = base.model_copy(update=changes) if changes else base
    app = create_app(settings)
    shown = "localhost" if settings.host in ("0.0.0.0", "::") else settings.host
    print(f"telesar: console at http://{shown}:{settings.port}/  (API docs at /docs)", flush=True)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        workers=1,
        log_level=settings.log_level,
        **uvicorn_options(settings),  # limits: telesar.api.limits
    )
    StoppingServer(config).run()


class StoppingServer(uvicorn.Server):
    """On SIGTERM/SIGINT, long jobs (steps, playback fast-forwards) stop at once, so their
    requests finish within the graceful-shutdown time instead of being cut."""

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        jobs.stopping.set()
        playback.stopping.set()
        super().handle_exit(sig, frame)
