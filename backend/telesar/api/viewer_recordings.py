"""The recordings as the 3D viewer's Recordings folder sees them (`telesar.viz.recordings_panel`):
one session's start/stop, the list, play and delete, through the manager's store. Play
runs on the server's event loop (it opens a new session and its viewer). Start and stop
are writes of the session: allowed to the viewer client only if nobody else holds its
control lock (`ViewerControls.check`, as the viewer's other inputs)."""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING, Any

from telesar.errors import StateError

if TYPE_CHECKING:
    from telesar.api.manager import ManagedSession, SessionManager
    from telesar.api.viewer_lock import ViewerControls

#: Seconds a play request may take (building the session, opening its viewer).
PLAY_TIMEOUT = 60.0


class ViewerRecordings:
    """`Recordings` for the viewer of `entry` (methods block: call from a worker thread)."""

    def __init__(
        self,
        manager: SessionManager,
        entry: ManagedSession,
        loop: asyncio.AbstractEventLoop,
        controls: ViewerControls,
    ) -> None:
        self.manager = manager
        self.entry = entry
        self.loop = loop
        self.controls = controls  # the viewer's control lock per client
        self.session_id = entry.id

    def start(self, client_id: int | None) -> str:
        """Start recording for viewer client `client_id` (LockHeldError if another holds the lock)."""
        self.controls.check(client_id)
        return self.manager.start_recording(self.entry).id

    def stop(self, client_id: int | None) -> str | None:
        self.controls.check(client_id)
        meta = self.manager.stop_recording(self.entry)
        if meta is None:
            raise StateError(f"session {self.entry.id!r} is not recording")
        return meta.id

    def list(self) -> list[dict[str, Any]]:
        self.manager.sync_recordings()
        store = self.manager.recordings
        return [store.info(m) for m in store.list()]

    def play(self, rec_id: str) -> str:
        """Open a playback session of `rec_id`; its viewer URL."""
        future = asyncio.run_coroutine_threadsafe(self.manager.play_recording(rec_id), self.loop)
        try:
            entry = future.result(timeout=PLAY_TIMEOUT)
        except KeyError:
            raise StateError(f"unknown recording {rec_id!r}") from None
        except FileNotFoundError:
            raise StateError(f"the file of recording {rec_id!r} is gone") from None
        return f"/viewer/{entry.id}/"

    def delete(self, rec_id: str) -> None:
        try:
            self.manager.recordings.delete(rec_id)
        except KeyError:
            raise StateError(f"unknown recording {rec_id!r}") from None
