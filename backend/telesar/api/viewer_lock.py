"""What a 3D viewer may do to its session: the runner's controls (pause, resume, reset,
stats) and the control lock, per viewer client (`telesar.api.driving`, kind "viewer").

A viewer client takes the lock with its "Take control" button and then drives (GUI inputs,
gizmo, Pause, Reset) like any holder; while another client holds the lock, its inputs are
refused. Its lease is released by "Release control" or when it disconnects (a suspended
browser stops answering pings and is disconnected by the public port within ~10 s).
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from telesar.api.driving import Lease, LockHeldError

if TYPE_CHECKING:
    from telesar.api.manager import ManagedSession
    from telesar.sim.snapshot import Snapshot


class ViewerControls:
    """The `Controls` of a session's viewer, with the control lock per viewer client."""

    def __init__(self, entry: ManagedSession) -> None:
        self.entry = entry
        self._leases: dict[int, Lease] = {}
        self._lock = threading.Lock()

    # -- the runner's controls ---------------------------------------------------------------
    @property
    def paused(self) -> bool:
        return bool(self.entry.handle.paused)

    def pause(self) -> None:
        self.entry.handle.pause()

    def resume(self) -> None:
        self.entry.handle.resume()

    def reset(self) -> None:
        self.entry.handle.reset()

    def live_tick(self) -> int:
        return self.entry.handle.live_tick()

    def stats(self) -> dict[str, Any]:
        return self.entry.handle.stats()

    def snapshot(
        self, max_age: float = 0.005, min_tick: int | None = None, wait: float | None = None
    ) -> Snapshot:
        return self.entry.handle.snapshot(max_age, min_tick, wait)

    # -- the control lock ------------------------------------------------------------------------
    @staticmethod
    def name(client_id: int) -> str:
        return f"viewer-{client_id}"

    def take(self, client_id: int, takeover: bool = False) -> None:
        """Take (or renew) the lock for viewer client `client_id` (LockHeldError if held)."""
        with self._lock:
            mine = self._leases.get(client_id)
            token = mine.token if mine is not None else None
            lease = self.entry.driving.acquire(self.name(client_id), "viewer", takeover=takeover, token=token)
            self._leases[client_id] = lease

    def release(self, client_id: int) -> None:
        """Give the client's lease back (no-op if it holds none)."""
        with self._lock:
            lease = self._leases.pop(client_id, None)
        if lease is not None:
            self.entry.driving.release(lease)

    def check(self, client_id: int | None) -> None:
        """A viewer input: allowed if nobody holds the lock or this client does."""
        holder = self.entry.driving.holder
        if holder is None:
            return
        with self._lock:
            mine = self._leases.get(client_id) if client_id is not None else None
        if mine is None or not self.entry.driving.owns(mine):
            raise LockHeldError(self.entry.id, holder.client, " (this viewer watches: Take control to drive)")
