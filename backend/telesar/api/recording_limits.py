"""Recordings have a size and a length limit: a recording in progress whose file passes
`Settings.max_recording_bytes` or that has run for `Settings.max_recording_s` of wall time
is stopped and closed cleanly (state `complete`, its summary written), as a stop would.
Checked by the session manager's sweeper (every 0.25 s)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from telesar.config import Settings

if TYPE_CHECKING:
    from telesar.api.manager import ManagedSession
    from telesar.api.recording_store import RecordingStore


def over_limit(
    store: RecordingStore, entries: list[ManagedSession], settings: Settings
) -> list[ManagedSession]:
    """The sessions whose recording in progress has passed a limit."""
    out = []
    now = time.time()
    for entry in entries:
        meta = store.get(entry.recording) if entry.recording else None
        if meta is None:
            continue
        if store.size(meta) > settings.max_recording_bytes or now - meta.started > settings.max_recording_s:
            out.append(entry)
    return out
