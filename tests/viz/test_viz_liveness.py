"""The viewer's liveness checks with an injected clock (telesar.viz.liveness), and the
wake-up of viser's buffers that another thread cannot lose (telesar.viz.wake)."""

from __future__ import annotations

import asyncio
import threading
from types import SimpleNamespace
from typing import Any

import pytest

from telesar.viz import liveness, wake


def _run(coro: Any) -> Any:
    """`asyncio.run` in a thread of its own: in the whole suite an earlier test (the
    browser's) can leave this thread inside a running event loop."""
    out: list[Any] = []
    errors: list[BaseException] = []

    def body() -> None:
        try:
            out.append(asyncio.run(coro))
        except BaseException as exc:  # re-raised in the test's thread
            errors.append(exc)

    t = threading.Thread(target=body, name="liveness-test-loop")
    t.start()
    t.join(60)
    if errors:
        raise errors[0]
    assert out, "the event loop did not finish"
    return out[0]


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _server(clients: dict[int, Any]) -> Any:
    buffer = SimpleNamespace(message_counter=0, generator_cursors={})
    return SimpleNamespace(
        get_clients=lambda: dict(clients), _websock_server=SimpleNamespace(_broadcast_buffer=buffer)
    )


def test_a_client_with_messages_waiting_and_no_window_sent_is_a_stall() -> None:
    clock, tick = Clock(), [0]
    server = _server({0: object()})
    buffer = server._websock_server._broadcast_buffer
    live = liveness.Liveness(server, lambda: tick[0], "s", stall_after=5.0, clock=clock)
    record = liveness.Delivery(since=clock.t)
    liveness.deliveries(buffer)[0] = record
    buffer.message_counter, buffer.generator_cursors[0] = 10, 9  # all sent
    clock.t += 60.0
    live.frame_sent(tick[0])
    assert live.check() == []  # silent but nothing to send: a paused twin
    buffer.message_counter = 25  # 15 more messages, the cursor does not move
    assert live.check() == []  # waiting since now, not since its last window
    clock.t += 4.9
    assert live.check() == []
    clock.t += 0.2
    (stall,) = live.check()
    assert (stall.client, stall.pending_messages) == (0, 15)
    assert stall.silent_s == pytest.approx(65.1)  # since its last window
    buffer.message_counter, buffer.generator_cursors[0] = 26, 24  # the cursor moved
    assert live.check() == []  # waiting again, from now
    record.last, buffer.generator_cursors[0] = clock.t, 24  # a window goes out
    assert live.check() == []


def test_a_frame_thread_that_sends_nothing_while_the_session_ticks_is_a_stall() -> None:
    clock, tick = Clock(), [0]
    clients: dict[int, Any] = {}
    live = liveness.Liveness(_server(clients), lambda: tick[0], "s", stall_after=5.0, clock=clock)
    clock.t += 10.0
    tick[0] = 10_000
    assert live.check() == []  # nobody connected
    clients[0] = object()
    live.idle()  # the frame thread skipped frames until now: nothing is late yet
    assert live.check() == []
    clock.t += 6.0
    assert live.check() == []  # the session did not tick (paused): no frame is due
    tick[0] += 6000
    (stall,) = live.check()
    assert stall.client is None and stall.silent_s == pytest.approx(6.0)
    live.frame_sent(tick[0])
    assert live.check() == []


def test_a_set_from_another_thread_between_the_check_and_the_wait_is_not_lost() -> None:
    """asyncio.Event.wait checks the flag, then registers its waiter; the flag raised by
    another thread in between, then the loop's own set(): a plain Event stays asleep, a
    LoopEvent wakes."""

    async def race(event: asyncio.Event, patience: float) -> bool:
        """Whether `event.wait()` returns within `patience` [s] (a bound, not a speed: a
        woken waiter returns at the loop's next turn, a lost one never)."""
        loop = asyncio.get_running_loop()

        class Racing(type(event._waiters)):  # type: ignore[misc]
            def append(self, item: Any) -> None:
                t = threading.Thread(target=event.set)  # a frame thread's push
                t.start()
                t.join()
                loop.call_soon_threadsafe(event.set)  # and the wake-up it asks for
                super().append(item)

        event._waiters = Racing()  # type: ignore[attr-defined]
        try:
            await asyncio.wait_for(event.wait(), timeout=patience)
        except TimeoutError:
            return False
        return True

    async def main() -> tuple[bool, bool]:
        loop = asyncio.get_running_loop()
        return await race(asyncio.Event(), 1.0), await race(wake.LoopEvent(loop), 30.0)

    plain, hardened = _run(main())
    assert not plain  # the bug, as asyncio.Event has it
    assert hardened


def test_harden_swaps_the_event_once_and_wakes_an_old_waiter() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        old = asyncio.Event()
        buffer = SimpleNamespace(message_event=old, event_loop=loop)
        waiter = asyncio.ensure_future(old.wait())
        await asyncio.sleep(0)
        wake.harden(buffer)
        new = buffer.message_event
        assert isinstance(new, wake.LoopEvent) and new.is_set()
        await asyncio.wait_for(waiter, timeout=30.0)  # the old waiter rescans
        wake.harden(buffer)
        assert buffer.message_event is new

    _run(main())
