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
"""

from __future__ import annotations

import asyncio
from typing import Any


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
    new = LoopEvent(buffer.event_loop)
    new._value = True  # one spurious wake-up: a waiter of the new event rescans the buffer
    buffer.message_event = new
    _wake(old)  # a generator already waiting on the old event (none in telesar) rescans too
