"""Routes of the recordings (the folder and its index: `telesar.api.recording_store`;
starting and stopping: `SessionManager.start_recording` / `stop_recording`).

POST /api/sessions/{id}/recording {"action": "start" | "stop"} starts or stops a session's
recording and returns it (its `id`); it is a write of the session, guarded by the control
lock (409 `LockConflict` naming the holder when another client holds it); GET /api/recordings lists them (id, session, bytes,
start and end times, state); GET /api/recordings/{id} downloads the MCAP file (one in
progress: up to its last flushed chunk, which `telesar.recording.reader` reads); DELETE
/api/recordings/{id} deletes a finished one (409 while in progress).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import anyio.to_thread
from fastapi import APIRouter, HTTPException
from fastapi.responses import Response, StreamingResponse

from telesar.api import schemas
from telesar.api.deps import Driven, Manager
from telesar.api.errors import StrictJSONRoute
from telesar.api.manager import ManagedSession
from telesar.api.playback import play_checked
from telesar.api.state import info_dict
from telesar.errors import StateError

router = APIRouter(tags=["recordings"], route_class=StrictJSONRoute)
log = logging.getLogger("telesar.api")

MEDIA_TYPE = "application/x-mcap"
CHUNK = 256 * 1024

Responses = dict[int | str, dict[str, Any]]
_404: Responses = {404: {"model": schemas.ErrorBody, "description": "unknown session or recording"}}
_409: Responses = {409: {"model": schemas.ErrorBody, "description": "does not fit the recording's state"}}
#: A 409 of a lock-guarded write: the holder (null when the conflict is with the state).
_409_LOCK: Responses = {
    409: {
        "model": schemas.LockConflict,
        "description": "another client holds the control lock (holder), or the session records "
        "already / records nothing (holder null)",
    }
}
_422: Responses = {422: {"model": schemas.ValidationErrorBody, "description": "a value is invalid"}}


def _unknown(rec_id: str) -> HTTPException:
    return HTTPException(404, f"unknown recording {rec_id!r} (GET /api/recordings lists them)")


@router.post(
    "/api/sessions/{session_id}/recording",
    response_model=schemas.RecordingInfo,
    responses={
        **_404,
        **_409_LOCK,
        **_422,
        503: {"model": schemas.ErrorBody, "description": "data folder not writable"},
    },
    summary="Start or stop the session's recording",
)
async def recording(entry: Driven, manager: Manager, body: schemas.RecordingAction) -> dict[str, Any]:
    """{"action": "start"} records the session to a new MCAP file (409 if it records
    already); {"action": "stop"} stops and closes it (409 if it records nothing). Returns
    the recording, with its `id`. A write: 409 naming the holder if another client holds
    the control lock (send your X-Telesar-Lease)."""
    store = manager.recordings
    if body.action == "start" and body.eyes_hz is not None and entry.session.head is None:
        raise StateError(f"scenario {entry.request.scenario!r} has no robot head: no eyes to record")
    if body.action == "start":
        try:
            meta = await anyio.to_thread.run_sync(manager.start_recording, entry)
        except OSError as exc:
            log.error("cannot start a recording in %s: %r", store.root, exc)
            raise HTTPException(
                503, f"cannot write a recording in the data folder ({exc.strerror or type(exc).__name__})"
            ) from None
        if body.eyes_hz is not None:  # issue 9: eye images in the recording
            await anyio.to_thread.run_sync(_start_eyes, entry, body)
    else:
        await anyio.to_thread.run_sync(_stop_eyes, entry)
        stopped = await anyio.to_thread.run_sync(manager.stop_recording, entry) if entry.recording else None
        if stopped is None:
            raise StateError(f"session {entry.id!r} is not recording")
        meta = stopped
    return store.info(meta)


_EYES: dict[str, Any] = {}  # session id -> its EyeRecording (issue 9)


def _start_eyes(entry: ManagedSession, body: schemas.RecordingAction) -> None:
    from telesar.recording.eyes import EyeRecording

    _stop_eyes(entry)
    _EYES[entry.id] = EyeRecording(
        entry.session, float(body.eyes_hz or 0), body.eyes_width, body.eyes_height
    ).start()


def _stop_eyes(entry: ManagedSession) -> None:
    rec = _EYES.pop(entry.id, None)
    if rec is not None:
        rec.stop()


@router.get("/api/recordings", response_model=list[schemas.RecordingInfo])
async def list_recordings(manager: Manager) -> list[dict[str, Any]]:
    """Every recording in the data folder, oldest first (one that stopped by itself at a
    length or size limit is complete, with a `note` saying which)."""
    store = manager.recordings
    await anyio.to_thread.run_sync(manager.sync_recordings)
    return [store.info(m) for m in store.list()]


@router.get(
    "/api/recordings/{recording_id}",
    response_class=StreamingResponse,
    responses={200: {"content": {MEDIA_TYPE: {}}, "description": "the MCAP file"}, **_404},
    summary="Download a recording (MCAP)",
)
async def download(recording_id: str, manager: Manager) -> StreamingResponse:
    """The MCAP file. A recording in progress is sent up to its last flushed chunk."""
    store = manager.recordings
    meta = store.get(recording_id)
    if meta is None:
        raise _unknown(recording_id)
    path = store.path(meta)
    try:
        size = path.stat().st_size
    except OSError:
        raise HTTPException(404, f"the file of recording {recording_id!r} is gone") from None
    return StreamingResponse(
        _read(path, size),
        media_type=MEDIA_TYPE,
        headers={"content-length": str(size), "content-disposition": f'attachment; filename="{meta.file}"'},
    )


@router.post(
    "/api/recordings/{recording_id}/play",
    status_code=201,
    response_model=schemas.SessionInfo,
    responses={**_404, **_409},
    summary="Play a recording back in a new realtime session (open its viewer_url)",
)
async def play(recording_id: str, manager: Manager) -> dict[str, Any]:
    """A new realtime session that re-enacts the recording: the recorded configuration,
    fast-forwarded to where the recording started, then the recorded inputs at their ticks
    (`telesar.recording.replay.playback_session`). Its 3D view shows the recorded run."""
    meta = manager.recordings.get(recording_id)
    if meta is None:
        raise _unknown(recording_id)
    path = manager.recordings.path(meta)
    if not path.exists():
        raise HTTPException(404, f"the file of recording {recording_id!r} is gone")
    entry = await play_checked(manager, recording_id, path)  # telesar.api.playback: bounded, 409 if bad
    return info_dict(entry)


@router.delete("/api/recordings/{recording_id}", status_code=204, responses={**_404, **_409})
async def delete_recording(recording_id: str, manager: Manager) -> Response:
    """Delete a recording and its file (409 while it is in progress)."""
    try:
        await anyio.to_thread.run_sync(manager.recordings.delete, recording_id)
    except KeyError:
        raise _unknown(recording_id) from None
    return Response(status_code=204)


def _read(path: Path, size: int) -> Iterator[bytes]:
    """The first `size` bytes of `path`, in chunks (a recording in progress grows)."""
    left = size
    with open(path, "rb") as f:
        while left > 0:
            chunk = f.read(min(CHUNK, left))
            if not chunk:
                return
            left -= len(chunk)
            yield chunk
