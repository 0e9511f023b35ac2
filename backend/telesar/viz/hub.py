"""`ViewerHub`: one viser server and one `SessionViewer` per session, their frames taken in
turn on one thread (`telesar.viz.frame_clock`).

Each server binds 127.0.0.1 on an ephemeral port (`port=0`; viser reports the bound one),
so sessions never collide and nothing is reachable from outside: the FastAPI app relays the
client page and its websocket under /viewer/{id}/. The client page connects to its own URL,
so no port is written into it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import viser

from telesar.sim.controls import Controls
from telesar.sim.session import Session
from telesar.viz import guard, shared_loop, wire
from telesar.viz.frame_clock import FrameClock
from telesar.viz.viewer import SessionViewer, ViewerOptions


@dataclass
class _Entry:
    session: Session
    server: viser.ViserServer
    viewer: SessionViewer


class ViewerHub:
    """The 3D viewers of all sessions (thread-safe)."""

    def __init__(self, host: str = "127.0.0.1", options: ViewerOptions | None = None) -> None:
        self.host = host
        self.options = options
        self._lock = threading.Lock()
        self._entries: dict[str, _Entry] = {}
        self._clock: FrameClock | None = None  # made with the first viewer

    def open(self, session_id: str, session: Session, controls: Controls) -> int:
        """Start the viewer of a session; returns its port. Opening an open session again
        returns the same port; a different session under the same id is an error."""
        with self._lock:
            entry = self._entries.get(session_id)
            if entry is not None:
                if entry.session is not session:
                    raise ValueError(f"viewer {session_id!r} is open for another session")
                return entry.server.get_port()
            guard.install()  # reachable only through the relay (telesar.viz.guard)
            wire.install()  # a frame encoded once for all its viewers (telesar.viz.wire)
            shared_loop.install()  # all servers on one event loop (telesar.viz.shared_loop)
            server = viser.ViserServer(host=self.host, port=0, label=f"telesar {session_id}", verbose=False)
            guard.register(server.get_port())
            guard.harden(server)
            try:
                viewer = SessionViewer(server, session, controls, self.options)
                viewer.liveness.label = session_id
                if self._clock is None:
                    self._clock = FrameClock()
                viewer.start(self._clock)
                viewer.head_view.link(session_id)  # the HMD page of this session
            except BaseException:
                guard.unregister(server.get_port())
                server.stop()
                raise
            self._entries[session_id] = _Entry(session, server, viewer)
            return server.get_port()

    def close(self, session_id: str) -> None:
        """Stop a session's viewer and its server (no-op if not open)."""
        with self._lock:
            entry = self._entries.pop(session_id, None)
        if entry is not None:
            guard.unregister(entry.server.get_port())
            entry.viewer.stop()
            entry.viewer.head_view.stop()  # issue 9: its eye-image thread
            entry.server.stop()

    def relay_secret(self, session_id: str) -> str | None:
        """The secret the relay presents to the session's viser server."""
        port = self.port_of(session_id)
        return None if port is None else guard.secret_of(port)

    def port_of(self, session_id: str) -> int | None:
        with self._lock:
            entry = self._entries.get(session_id)
            return None if entry is None else entry.server.get_port()

    def viewer(self, session_id: str) -> SessionViewer | None:
        with self._lock:
            entry = self._entries.get(session_id)
            return None if entry is None else entry.viewer

    def stalls(self) -> list[dict[str, Any]]:
        """Viewers that get no frames while connected (`telesar.viz.liveness`), each with
        its `session`; logged when a stall starts and ends."""
        with self._lock:
            entries = list(self._entries.items())
        return [{"session": sid, **s.as_dict()} for sid, e in entries for s in e.viewer.liveness.check()]

    def session_ids(self) -> list[str]:
        with self._lock:
            return list(self._entries)

    def stop_all(self) -> None:
        """Stop every viewer and server (call on shutdown)."""
        with self._lock:
            entries, self._entries = list(self._entries.values()), {}
            clock, self._clock = self._clock, None
        for entry in entries:
            guard.unregister(entry.server.get_port())
            entry.viewer.stop()
            entry.viewer.head_view.stop()  # issue 9: its eye-image thread
            entry.server.stop()
        if clock is not None:
            clock.stop()
