"""`telesar serve`: one process, one public port (uvicorn, single worker).

Stopping (SIGTERM or SIGINT): long jobs stop at once, open connections get
`Settings.shutdown_timeout_s`, then the lifespan closes every session and its recording
(0.2-2 s measured, clients connected or not). Whatever happens, the process is gone
`HARD_STOP_S` after the first signal: a stop that is still not done then prints every
thread's stack and exits with `EXIT_STUCK`, before a container runtime's SIGKILL (10 s)
would end it without a word, and instead of waiting forever on a lock or a thread that
never lets go."""

from __future__ import annotations

import faulthandler
import logging
import os
import sys
import threading
from types import FrameType

import uvicorn

from telesar.api import jobs, playback
from telesar.api.app import create_app
from telesar.api.limits import uvicorn_options
from telesar.config import Settings, get_settings

log = logging.getLogger("telesar.api")

#: Longest stop [s] from the first signal to the process's end (a normal one takes 0.2-2 s;
#: the margin is for closing many sessions on a loaded machine).
HARD_STOP_S = 8.0
#: Exit code of a stop that did not finish within HARD_STOP_S.
EXIT_STUCK = 70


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
    requests finish within the graceful-shutdown time instead of being cut; `hard_stop_s`
    after the first signal the process exits whatever is still running (`EXIT_STUCK`)."""

    hard_stop_s = HARD_STOP_S

    def __init__(self, config: uvicorn.Config) -> None:
        super().__init__(config)
        self._watchdog: threading.Thread | None = None

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        jobs.stopping.set()
        playback.stopping.set()
        if self._watchdog is None:
            self._watchdog = threading.Thread(target=self._hard_stop, name="telesar-stop", daemon=True)
            self._watchdog.start()
        super().handle_exit(sig, frame)

    def _hard_stop(self) -> None:
        """Thread: exit the process if the stop takes longer than `hard_stop_s` (a lock or
        thread that never lets go must not keep it alive)."""
        threading.Event().wait(self.hard_stop_s)
        log.error("shutdown not done after %.1f s: exiting; the threads' stacks follow", self.hard_stop_s)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(EXIT_STUCK)
