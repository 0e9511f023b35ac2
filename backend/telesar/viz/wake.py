"""A wake-up of viser's message buffers that no thread can lose.

viser 1.1.1's `AsyncMessageBuffer` wakes the window generators of its clients with an
`asyncio.Event`, `message_event`, which the thread that pushes a message (a viewer's frame
thread) sets directly and then asks the event loop to set as well
(`call_soon_threadsafe(message_event.set)`, at once, or at the end of an atomic block).
`asyncio.Event` is not thread-safe: `wait()` reads the flag, then registers its waiter. A
push from another thread between the two raises the flag with no waiter to wake; the
loop's own `set()` then finds the flag raised and does nothing, and so does every later
one (only a waiter clears the flag). That client's generator never wakes again: it gets
no frame for the rest of the server's life while its connection stays open, and nothing
fails. With one viewer per session (nobody else clears the flag) it is permanent; it was
seen under load, when the frame thread preempts the event loop at that point.

`harden(buffer)` gives a buffer a `LoopEvent`: set() from another thread only raises the
flag (what synchronous readers of `is_set()` see) and touches no future of the loop; set()
on the loop wakes every waiter even if the flag was already raised. viser follows every
push from another thread with a set() on the loop, so a wake-up is never lost.

It also routes the loop wake-ups that end an atomic block and a flush through `WakeBatch`:
inside one (on the thread that made it) they are collected and sent as one call per loop
when it ends, or once it has held one for `WakeBatch.max_delay`. Each wake-up is a write
to the loop's self-pipe (a system call that drops the GIL, then a wait to get it back
behind the other threads) and a turn of the loop: a `FrameClock` that took 16 viewers'
frames made 32 of them per round, now one or a few.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
import types
from typing import Any

from telesar.viz.shared_loop import real_loop


class LoopEvent(asyncio.Event):
    """An `asyncio.Event` of `loop` that any thread may set (see the module notes)."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self._home = loop

    def set(self) -> None:
        self._value = True
        if asyncio._get_running_loop() is self._home:
            _wake(self)
        # Another thread: the set() viser schedules on the loop next wakes the waiters.


def _wake(event: asyncio.Event) -> None:
    """Resolve every waiter of `event` (on its loop), whether or not its flag was set."""
    for fut in getattr(event, "_waiters", ()):
        if not fut.done():
            fut.set_result(True)


def harden(buffer: Any) -> None:
    """Give a viser `AsyncMessageBuffer` a `LoopEvent` (idempotent). Call on the buffer's
    event loop (a producer task does, before its generator first waits)."""
    old = buffer.message_event
    if isinstance(old, LoopEvent):
        return
    new = LoopEvent(real_loop(buffer.event_loop))
    new._value = True  # one spurious wake-up: a waiter of the new event rescans the buffer
    buffer.message_event = new
    _wake(old)  # a generator already waiting on the old event (none in telesar) rescans too
    buffer.atomic_end = types.MethodType(_atomic_end, buffer)
    buffer.flush = types.MethodType(_flush, buffer)


_local = threading.local()


class WakeBatch:
    """The loop wake-ups of hardened buffers made on this thread while it is active
    (`with WakeBatch() as batch:`), sent as one call per loop at its end, or by `send`
    (`due()`: one has waited `max_delay` [s])."""

    def __init__(self, max_delay: float = 0.002) -> None:
        self.max_delay = max_delay
        self._items: dict[int, tuple[Any, bool]] = {}  # id(buffer) -> (buffer, flush)
        self._first = 0.0  # [s, monotonic] of the oldest wake-up held

    def __enter__(self) -> WakeBatch:
        _local.batch = self
        return self

    def __exit__(self, *exc: object) -> None:
        _local.batch = None
        self.send()

    def add(self, buffer: Any, flush: bool) -> None:
        if not self._items:
            self._first = time.monotonic()
        held = self._items.get(id(buffer))
        self._items[id(buffer)] = (buffer, flush or (held is not None and held[1]))

    def due(self) -> bool:
        return bool(self._items) and time.monotonic() - self._first >= self.max_delay

    def send(self) -> None:
        """Send the wake-ups held: one call per loop."""
        by_loop: dict[int, tuple[asyncio.AbstractEventLoop, list[tuple[Any, bool]]]] = {}
        for buffer, flush in self._items.values():
            loop = real_loop(buffer.event_loop)
            by_loop.setdefault(id(loop), (loop, []))[1].append((buffer, flush))
        self._items.clear()
        for loop, items in by_loop.values():
            with contextlib.suppress(RuntimeError):  # a closed loop has nobody to wake
                loop.call_soon_threadsafe(_pulse, items)


def _pulse(items: list[tuple[Any, bool]]) -> None:
    """On the loop: what the held wake-ups would have done."""
    for buffer, flush in items:
        buffer.message_event.set()
        if flush:
            buffer.flush_event.set()


def request(buffer: Any, flush: bool) -> None:
    """Wake `buffer`'s loop for a new message (or, `flush`, to skip its windowing delay):
    held by this thread's `WakeBatch` if one is active, else at once."""
    batch: WakeBatch | None = getattr(_local, "batch", None)
    if batch is not None:
        batch.add(buffer, flush)
        return
    event = buffer.flush_event if flush else buffer.message_event
    with contextlib.suppress(RuntimeError):  # a closed loop has nobody to wake
        buffer.event_loop.call_soon_threadsafe(event.set)


def _atomic_end(buffer: Any) -> None:
    """viser's `AsyncMessageBuffer.atomic_end`, its wake-up through `request`."""
    with buffer.buffer_lock:
        buffer.atomic_counter -= 1
        should_flush = buffer.atomic_counter == 0
    if should_flush:
        request(buffer, flush=False)


def _flush(buffer: Any) -> None:
    """viser's `AsyncMessageBuffer.flush`, through `request`."""
    request(buffer, flush=True)
