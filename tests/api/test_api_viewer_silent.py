"""The silent viewer: a viewer connected through the relay keeps getting frames after its
session's frame thread pushes a frame in the middle of viser's wait for new messages, and
a viewer whose frames stop reaching a connected client is reported.

The failing interleaving is forced, not waited for: viser's window generator of the
broadcast buffer checks `message_event` (unset), then registers its waiter; a push from
another thread between the two used to set the flag without waking anybody, and every
later wake-up saw the flag already set and did nothing, so that client got no frame again
while its connection stayed open. The test runs a push at exactly that point.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import msgpack
import pytest
import viser
from viser_wire import camera_message
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

from telesar.api.app import create_app
from telesar.config import Settings

pytest.importorskip("telesar.viz.hub")

#: Liveness timeouts [s] of this test (generous: a busy machine delays frames, never
#: for this long; nothing here asserts how fast a frame comes).
PATIENCE = 20.0


@pytest.fixture(scope="module")
def real(start_server: Callable[[Any], Any]) -> tuple[Any, Any]:
    """A real server with the real hub and the default (realtime) session."""
    app = create_app(Settings(viewer=True, default_session=True))
    server = start_server(app)
    return server, server.server.config.app.state.manager.hub


@pytest.fixture()
def viewer_ws(real: tuple[Any, Any]) -> Iterator[ClientConnection]:
    server, _ = real
    with connect(
        f"{server.ws_url}/viewer/default",
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        open_timeout=10,
        max_size=None,
    ) as ws:
        ws.send(msgpack.packb(camera_message((2.0, 0.0, 1.0)).as_serializable_dict()))
        yield ws


def _cleared(ws: ClientConnection, stalls: Callable[[], list[dict[str, Any]]], message: str) -> None:
    """Once frames reach `ws` again, `stalls()` empties within PATIENCE (else `message`)."""
    _frames(ws, 5)
    deadline = time.monotonic() + PATIENCE
    while stalls():
        assert time.monotonic() < deadline, message
        time.sleep(0.2)


def _frames(ws: ClientConnection, n: int) -> int:
    """Receive `n` frames (TimeoutError if one takes longer than PATIENCE)."""
    for _ in range(n):
        assert isinstance(ws.recv(timeout=PATIENCE), bytes)
    return n


@contextlib.contextmanager
def _frames_held(viewer: Any) -> Iterator[None]:
    """The viewer's frame calls wait (its frame thread blocked in them) until the block ends."""
    release = threading.Event()
    frame = viewer.frame

    def held(*args: Any, **kwargs: Any) -> None:
        release.wait(PATIENCE)
        frame(*args, **kwargs)

    viewer.frame = held
    try:
        yield
    finally:
        viewer.frame = frame
        release.set()


def _broadcast_buffer(hub: Any) -> Any:
    return hub.viewer("default").server._websock_server._broadcast_buffer


class _PushBeforeWait(collections.deque):  # type: ignore[type-arg]
    """`asyncio.Event._waiters` that, the first time a waiter registers (on the event
    loop, after `wait()` found the flag unset), first lets `push` run on another thread
    and finish: the race of a frame thread's push with viser's wait, made certain."""

    def __init__(self, items: Any, push: Callable[[], None]) -> None:
        super().__init__(items)
        self.push: Callable[[], None] | None = push
        self.fired = threading.Event()

    def append(self, item: Any) -> None:
        push, self.push = self.push, None
        if push is not None:
            t = threading.Thread(target=push)
            t.start()
            t.join()
            self.fired.set()
        super().append(item)


def test_a_push_racing_the_wait_does_not_silence_the_viewer(
    real: tuple[Any, Any], viewer_ws: ClientConnection
) -> None:
    _, hub = real
    _frames(viewer_ws, 5)  # the client's producer runs (its buffer's event hardened)
    viewer = hub.viewer("default")
    server = viewer.server
    event = _broadcast_buffer(hub).message_event
    race = _PushBeforeWait(event._waiters, lambda: server.scene.add_frame("/race_probe", show_axes=False))
    # The generator waits only once it has sent all there is. With the frame thread
    # pushing every frame it may never find the buffer empty on a busy machine, so the
    # frame thread is held (in its frame call) until the race has run.
    with _frames_held(viewer):
        event._waiters = race
        # A generator already waiting on the old deque's future: one push wakes it, and
        # its next wait registers in `race`.
        server.scene.add_frame("/race_wake", show_axes=False)
        assert race.fired.wait(PATIENCE), "the window generator never waited"
    # A frame or two sent before the race may be queued in the client: 30 are not.
    assert _frames(viewer_ws, 30) == 30  # the session's frames still arrive


def test_health_reports_a_connected_viewer_that_gets_no_frames(
    real: tuple[Any, Any], viewer_ws: ClientConnection
) -> None:
    """A client whose frames stop (here: viser's send to it never completes) while the
    session ticks is listed in /api/health, and leaves the list once frames flow again."""
    server, hub = real
    _frames(viewer_ws, 3)
    vserver = hub.viewer("default").server
    ws_server = vserver._websock_server
    (cid,) = ws_server._live_connections
    conn = ws_server._live_connections[cid]
    loop = ws_server._background_event_loop
    release = threading.Event()
    real_send = conn.send

    async def stuck_send(message: Any, *args: Any, **kwargs: Any) -> None:
        while not release.is_set():  # a send that does not complete (a stalled socket)
            await asyncio.sleep(0.05)
        await real_send(message, *args, **kwargs)

    hub.viewer("default").liveness.stall_after = 1.0  # [s] of silence that count as a stall
    loop.call_soon_threadsafe(setattr, conn, "send", stuck_send)

    def stalls() -> list[dict[str, Any]]:
        body = httpx.get(f"{server.url}/api/health", timeout=30).json()
        return [s for s in body["viewer_stalls"] if s["session"] == "default"]

    try:
        deadline = time.monotonic() + PATIENCE
        while not (found := stalls()):
            assert time.monotonic() < deadline, "the stalled viewer was never reported"
            time.sleep(0.2)
        assert found[0]["client"] == cid
        assert found[0]["silent_s"] >= 1.0
        assert found[0]["pending_messages"] > 0
    finally:
        release.set()
    _cleared(viewer_ws, stalls, "a viewer that gets frames again is still reported")


def test_health_reports_a_frame_thread_that_sends_no_frames(
    real: tuple[Any, Any], viewer_ws: ClientConnection
) -> None:
    """The viewer's frame thread blocked (here: in its frame call) while a client is
    connected and the session ticks: listed with `client` null until frames resume."""
    server, hub = real
    _frames(viewer_ws, 3)
    viewer = hub.viewer("default")
    viewer.liveness.stall_after = 1.0

    def stalls() -> list[dict[str, Any]]:
        body = httpx.get(f"{server.url}/api/health", timeout=30).json()
        return [s for s in body["viewer_stalls"] if s["session"] == "default" and s["client"] is None]

    with _frames_held(viewer):
        deadline = time.monotonic() + PATIENCE
        while not stalls():
            assert time.monotonic() < deadline, "the stopped frame thread was never reported"
            time.sleep(0.2)
    _cleared(viewer_ws, stalls, "a frame thread that sends again is still reported")
