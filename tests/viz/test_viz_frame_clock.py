"""The hub's shared frame thread (telesar.viz.frame_clock), the viser servers' shared event
loop (telesar.viz.shared_loop) and the batched wake-ups of viser's loop (telesar.viz.wake).

Nothing here asserts how fast anything happens: events say when a turn ran, and every wait
is bounded only to fail a broken build instead of hanging it."""

from __future__ import annotations

import asyncio
import threading
from types import SimpleNamespace
from typing import Any

import pytest
import viser
from viser_wire import ViserClient

from telesar.viz import guard, shared_loop, wake
from telesar.viz.frame_clock import FrameClock, Wake
from telesar.viz.viewer import FRAME_OFFSET, SessionViewer

PATIENCE = 30.0  # [s] a wait that only a broken build reaches


class _Viewer:
    """Turns recorded; each returns a due far away, so only a wake-up brings the next."""

    def __init__(self, block: threading.Event | None = None, fail: bool = False) -> None:
        self.wake = Wake()
        self.turns = 0
        self.turned = threading.Event()
        self.inside = threading.Event()
        self.block, self.fail = block, fail

    def turn(self, now: float) -> float:
        self.inside.set()
        if self.block is not None:
            self.block.wait(PATIENCE)
        self.wake.clear()
        self.turns += 1
        self.turned.set()
        if self.fail:
            raise RuntimeError("a broken frame")
        return now + 3600.0


def _next_turn(v: _Viewer) -> None:
    v.turned.clear()
    v.wake.set()
    assert v.turned.wait(PATIENCE)


def test_the_clock_runs_each_viewer_when_woken_and_only_then() -> None:
    clock = FrameClock()
    try:
        a, b = _Viewer(), _Viewer()
        clock.add(a)
        clock.add(b)
        assert a.turned.wait(PATIENCE) and b.turned.wait(PATIENCE)  # a first turn at once
        _next_turn(a)
        _next_turn(a)
        assert (a.turns, b.turns) == (3, 1)  # b, not woken and not due, had no turn
        clock.remove(b)
        b.wake.set()
        _next_turn(a)
        assert b.turns == 1 and len(clock) == 1
    finally:
        clock.stop()


def test_a_failing_turn_is_logged_and_the_others_go_on(caplog: pytest.LogCaptureFixture) -> None:
    clock = FrameClock()
    try:
        bad, good = _Viewer(fail=True), _Viewer()
        clock.add(bad)
        clock.add(good)
        assert bad.turned.wait(PATIENCE) and good.turned.wait(PATIENCE)
        _next_turn(bad)
        _next_turn(good)
        assert bad.turns == 2 and good.turns == 2
        assert "viewer frame loop failed" in caplog.text
    finally:
        clock.stop()


def test_remove_waits_for_a_turn_under_way() -> None:
    """A viewer being stopped (its server next) is not in a frame once `remove` returns."""
    clock = FrameClock()
    release = threading.Event()
    try:
        v = _Viewer(block=release)
        clock.add(v)
        assert v.inside.wait(PATIENCE)
        removed = threading.Event()
        t = threading.Thread(target=lambda: (clock.remove(v), removed.set()))
        t.start()
        assert not removed.wait(0.2)  # still inside the turn
        release.set()
        assert removed.wait(PATIENCE) and v.turns == 1
        t.join(PATIENCE)
    finally:
        release.set()
        clock.stop()


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_frames_are_due_on_the_streams_grid(fps: float) -> None:
    """A viewer's frames fall FRAME_OFFSET after the whole periods of the monotonic clock,
    where a state stream of the same rate takes its snapshot."""
    v = SimpleNamespace(options=SimpleNamespace(fps=fps))
    for t in (1000.0, 1000.0 + FRAME_OFFSET, 1000.01, 1234.5678):
        due = SessionViewer._grid_after(v, t)  # type: ignore[arg-type]
        k = (due - FRAME_OFFSET) * fps
        assert abs(k - round(k)) < 1e-6 and t < due <= t + 1.0 / fps + 1e-9


# -- wake-ups of viser's loop in batches ---------------------------------------------------------
class _Loop:
    def __init__(self) -> None:
        self.calls: list[tuple[Any, tuple[Any, ...]]] = []

    def call_soon_threadsafe(self, fn: Any, *args: Any) -> None:
        self.calls.append((fn, args))


def _buffer(loop: Any) -> Any:
    buffer = SimpleNamespace(
        message_event=asyncio.Event(),
        flush_event=asyncio.Event(),
        event_loop=loop,
        buffer_lock=threading.Lock(),
        atomic_counter=0,
    )
    wake.harden(buffer)
    return buffer


def test_a_batch_sends_its_wake_ups_as_one_call_per_loop() -> None:
    loop = _Loop()
    a, b = _buffer(loop), _buffer(loop)
    with wake.WakeBatch():
        for buf in (a, b, a):
            buf.atomic_counter += 1
            buf.atomic_end()  # as `server.atomic()` ends
        b.flush()
        assert loop.calls == []  # held
    assert len(loop.calls) == 1
    fn, (items,) = loop.calls[0]
    assert sorted((id(buf), flush) for buf, flush in items) == sorted([(id(a), False), (id(b), True)])
    fn(items)  # on the loop: the events the wake-ups would have set
    assert a.message_event.is_set() and b.message_event.is_set() and b.flush_event.is_set()
    assert not a.flush_event.is_set()
    a.flush()  # outside a batch: at once, as viser does
    assert len(loop.calls) == 2 and loop.calls[1] == (a.flush_event.set, ())


# -- one event loop for every viser server -------------------------------------------------------
def _serves(server: viser.ViserServer, name: str) -> None:
    """A client of `server` (as the relay: a guarded server turns everyone else away,
    `telesar.viz.guard`) gets the scene node `name`."""
    port = server.get_port()
    guard.register(port)
    try:
        with ViserClient.to_port(port) as c:
            c.wait_for(lambda c: name in c.nodes, timeout=PATIENCE)
    finally:
        guard.unregister(port)


def test_viser_servers_share_one_loop_and_each_serves_on_it() -> None:
    shared_loop.install()
    servers = [viser.ViserServer(host="127.0.0.1", port=0, verbose=False) for _ in range(2)]
    try:
        loops = [s._websock_server._background_event_loop for s in servers]
        assert all(isinstance(lp, shared_loop.LoopProxy) for lp in loops)
        assert shared_loop.real_loop(loops[0]) is shared_loop.real_loop(loops[1]) is shared_loop.shared_loop()
        for s in servers:
            s.scene.add_frame("/probe", show_axes=False)
            _serves(s, "/probe")
        servers[0].stop()
        servers[1].scene.add_frame("/after", show_axes=False)
        _serves(servers[1], "/after")  # one server's stop leaves the loop running
        assert shared_loop.shared_loop().is_running()
    finally:
        for s in servers[1:]:
            s.stop()
