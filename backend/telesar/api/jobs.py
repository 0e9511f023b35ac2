"""Long work off the event loop: bounded, cancellable, and never in the way of other sessions.

- `in_daemon_thread(fn)`: run blocking work in a daemon thread (a shutdown never waits
  for it) and await its result.
- `long_step(entry, n)`: POST .../step. The ticks run in chunks of `STEP_CHUNK`, each
  taking the session's locks only for itself and yielding the GIL afterwards, so an e-stop,
  a snapshot or a delete gets in within one chunk (a few ms); a deleted session (or a
  server shutting down) stops the step at the next chunk. One step per session at a time
  and at most `MAX_LONG_STEPS` in the whole server (409 otherwise).
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

from telesar.errors import StateError

if TYPE_CHECKING:
    from telesar.api.manager import ManagedSession

T = TypeVar("T")

#: Ticks per chunk of a manual step (~1-5 ms of work).
STEP_CHUNK = 20
#: Steps the server runs at once (each keeps a core busy).
MAX_LONG_STEPS = 2

_gate = threading.BoundedSemaphore(MAX_LONG_STEPS)
#: Set when the server stops: steps in progress end at their next chunk.
stopping = threading.Event()
_stepping: set[int] = set()
_stepping_lock = threading.Lock()


async def in_daemon_thread(fn: Callable[[], T]) -> T:
    """Run `fn` in a daemon thread and await it (its exception is raised here)."""
    loop = asyncio.get_running_loop()
    future: asyncio.Future[T] = loop.create_future()

    def deliver(result: Any, exc: BaseException | None) -> None:
        if future.done():
            return
        if exc is not None:
            future.set_exception(exc)
        else:
            future.set_result(result)

    def target() -> None:
        try:
            result = fn()
        except BaseException as exc:  # delivered to the awaiting request
            loop.call_soon_threadsafe(deliver, None, exc)
        else:
            loop.call_soon_threadsafe(deliver, result, None)

    threading.Thread(target=target, name="telesar-job", daemon=True).start()
    return await future


def _chunked_step(entry: ManagedSession, n: int) -> None:
    handle = entry.handle
    done = 0
    try:
        while done < n and not handle.removed and not stopping.is_set():
            k = min(STEP_CHUNK, n - done)
            handle.step_ticks(k)
            done += k
            time.sleep(0)  # hand the GIL to the realtime runner and the event loop
    finally:
        with _stepping_lock:
            _stepping.discard(id(entry))
        _gate.release()


async def long_step(entry: ManagedSession, n: int) -> None:
    """Step a manual session by `n` ticks off the loop (see the module notes)."""
    with _stepping_lock:
        if id(entry) in _stepping:
            raise StateError(f"session {entry.id!r} is being stepped already; wait for that step")
        if not _gate.acquire(blocking=False):
            raise StateError(f"the server runs {MAX_LONG_STEPS} steps already; retry in a moment")
        _stepping.add(id(entry))
    await in_daemon_thread(lambda: _chunked_step(entry, n))
