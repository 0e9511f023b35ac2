"""Does every connected viewer get frames? A viewer that silently stops receiving them
(its connection open, nothing failing) is found and reported, not left to be noticed.

Two places can stop: a client's delivery (viser's producer of the broadcast buffer for
that client no longer sends, while messages for it pile up: see `telesar.viz.wake` for the
one cause found) and the viewer's frame thread (no frame while a client is connected and
the session ticks). `Delivery` records, per client, when the producer
(`telesar.viz.wire`) last sent a window; `Liveness.check` compares that and the frame
thread's last frame with `stall_after`, logs each stall when it starts and ends, and
returns the current ones (`/api/health` lists them as `viewer_stalls`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

#: Silence [s] of a connected client, or of the frame thread, that counts as a stall (a
#: viewer of an overloaded server gets a frame every ~0.2 s; nothing healthy waits 5 s).
STALL_AFTER = 5.0


@dataclass
class Delivery:
    """One client's deliveries from a broadcast buffer: `since` [s] when its producer
    started, `last` [s] when it last sent a window (None: not yet), `windows` sent
    (time.monotonic)."""

    since: float
    last: float | None = None
    windows: int = 0


def deliveries(buffer: Any) -> dict[int, Delivery]:
    """The per-client deliveries of a viser message buffer, by client id (made on first
    use; written by the producers on the buffer's event loop)."""
    out: dict[int, Delivery] | None = getattr(buffer, "_telesar_deliveries", None)
    if out is None:
        out = buffer._telesar_deliveries = {}
    return out


@dataclass(frozen=True)
class Stall:
    """A viewer that gets no frames: `client` (viser client id; None: the frame thread
    sends none), `silent_s` [s] since its last frame (or since it connected),
    `pending_messages` pushed to the broadcast buffer after the last one it was sent."""

    client: int | None
    silent_s: float
    pending_messages: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "client": self.client,
            "silent_s": round(self.silent_s, 3),
            "pending_messages": self.pending_messages,
        }


class Liveness:
    """The stalls of one viewer: its viser server's clients and its frame thread.

    `frame_sent(tick)` is called by the frame thread after each frame (`idle()` for a
    frame skipped without clients); `check()` by the
    frame thread about once a second and by whoever asks (thread-safe). `clock` is
    time.monotonic [s] unless a test injects one."""

    def __init__(
        self,
        server: Any,
        live_tick: Callable[[], int],
        label: str = "",
        stall_after: float = STALL_AFTER,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.server, self.live_tick, self.label = server, live_tick, label
        self.stall_after, self.clock = stall_after, clock
        self._lock = threading.Lock()
        self._last_frame = (clock(), live_tick())  # (time [s], session tick) of the last frame
        self._reported: set[int | None] = set()
        #: client id -> (its cursor, clock [s]) when it was first seen with messages waiting.
        self._waiting: dict[int, tuple[int, float]] = {}

    def frame_sent(self, tick: int) -> None:
        with self._lock:
            self._last_frame = (self.clock(), tick)

    def idle(self) -> None:
        """No client to send to (the frame thread skips the frame): nothing is late."""
        self.frame_sent(self.live_tick())

    def _delivery_stalls(self, buffer: Any, now: float) -> list[Stall]:
        """Clients of `buffer` (viser's broadcast buffer) that have had messages waiting,
        with no window sent, for `stall_after` or more (seen by this and earlier checks,
        so that a client idle for long, then sent a frame, is not a stall)."""
        counter = buffer.message_counter
        cursors = dict(buffer.generator_cursors)  # one copy: the loop thread writes it
        records = dict(deliveries(buffer))
        waiting, out = {}, []
        for cid, d in records.items():
            cursor = cursors.get(cid, -1)
            pending = counter - 1 - cursor
            if pending <= 0:
                continue
            seen = self._waiting.get(cid)
            since = seen[1] if seen is not None and seen[0] == cursor else now
            waiting[cid] = (cursor, since)
            silent = now - (d.since if d.last is None else d.last)
            if min(silent, now - since) >= self.stall_after:
                out.append(Stall(cid, silent, pending))
        self._waiting = waiting
        return out

    def check(self) -> list[Stall]:
        """The current stalls; a stall is logged (warning) when it starts and when it ends."""
        now = self.clock()
        clients = self.server.get_clients()
        buffer = getattr(self.server._websock_server, "_broadcast_buffer", None)
        with self._lock:
            stalls = [] if buffer is None else self._delivery_stalls(buffer, now)
            at, tick = self._last_frame
        if clients and now - at >= self.stall_after and self.live_tick() > tick:
            stalls.append(Stall(None, now - at, 0))
        current = {s.client for s in stalls}
        with self._lock:
            started, ended = current - self._reported, self._reported - current
            self._reported = current
        for s in stalls:
            if s.client in started:
                what = "the frame thread sends no frames" if s.client is None else f"client {s.client}"
                log.warning(
                    "viewer %s: %s: no frame for %.1f s (%d messages waiting)",
                    self.label,
                    what,
                    s.silent_s,
                    s.pending_messages,
                )
        if ended:
            connected = deliveries(buffer) if buffer is not None else {}
            for c in ended:
                what = "frame thread" if c is None else f"client {c}"
                again = c is None or c in connected
                log.warning("viewer %s: %s %s", self.label, what, "sends again" if again else "left")
        return stalls
