"""POST /api/recordings/{id}/play, bounded: the file is checked first (`telesar.recording.checks`:
a bad one is a 409 naming its class), its fast-forward is capped at
`Settings.max_playback_start_s` of sim time and runs in chunks in a worker thread, outside
the session manager's lock, and stops when the server does."""

from __future__ import annotations

import threading
from pathlib import Path

import anyio.to_thread
from fastapi import HTTPException

from telesar.api import schemas
from telesar.api.manager import ManagedSession, SessionManager
from telesar.recording import checks

#: Set when the server stops: fast-forwards in progress give up.
stopping = threading.Event()


async def play_checked(manager: SessionManager, recording_id: str, path: Path) -> ManagedSession:
    """The new playback session (HTTPException 409 for a bad or too long recording)."""
    limit = int(manager.settings.max_playback_start_s * 1000)
    try:
        rec = await anyio.to_thread.run_sync(checks.load, path, 10**15)
        start = int(rec.config.get("start_tick", 0))
        if start > limit:
            raise checks.TooLongError(
                path.name, f"it starts at tick {start}; playback fast-forwards at most {limit} ticks"
            )
        cfg = rec.config["session"]
        req = schemas.SessionCreate(
            scenario=cfg["scenario"], law=cfg["law"], seed=cfg["seed"], axes=cfg["axes"]
        )
        stopping.clear()
        return await manager.adopt(lambda: checks.playback(path.name, rec, stopping), req)
    except checks.RecordingError as exc:
        raise HTTPException(409, f"recording {recording_id!r} cannot be played back: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:  # pydantic's ValidationError is a ValueError
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        raise HTTPException(409, f"recording {recording_id!r} cannot be played back: {reason}") from None
