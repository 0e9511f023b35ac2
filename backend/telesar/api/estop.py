"""The e-stop's fast path: answered without waiting behind other work on the event loop.

The stop itself is a flag set under the session lock. If the lock is free (between two
ticks) it is set at once, on the loop (microseconds); if a tick batch or a long request
holds it, a thread of this module's own pool waits for it, so the loop never waits for a
lock and the e-stop never queues behind the shared worker threads (telemetry bodies,
viewers, steps). The state in the answer is taken in that pool too (a fresh snapshot
takes the session lock and ~1-5 ms of Python). `snapshot` is the same for state reads.
"""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

from telesar.api.manager import ManagedSession
from telesar.sim.snapshot import Snapshot

#: Threads for e-stops whose session lock is held (a few at once: one per stuck session).
WORKERS = 4


@lru_cache(maxsize=1)
def _pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="telesar-estop")


def _stop(entry: ManagedSession, source: str) -> None:
    entry.session.estop(source)
    entry.handle.invalidate()


def _stop_and_snapshot(entry: ManagedSession, source: str) -> Snapshot:
    _stop(entry, source)
    snap: Snapshot = entry.handle.snapshot()  # the worker's, right after its next tick
    return snap


async def snapshot(entry: ManagedSession) -> Snapshot:
    """`entry.snapshot()` without waiting on the loop for the session lock: taken here if
    the lock is free, else in this module's pool (GET .../state)."""
    lock = entry.session.lock
    if lock.acquire(blocking=False):
        try:
            return entry.snapshot()
        finally:
            lock.release()
    return await asyncio.get_running_loop().run_in_executor(_pool(), entry.snapshot)


async def estop(entry: ManagedSession, source: str = "api") -> Snapshot:
    """E-stop `entry` now; the state after it (taken off the loop)."""
    loop = asyncio.get_running_loop()
    lock = entry.session.lock
    if lock.acquire(blocking=False):  # between ticks: latched now, on the loop
        try:
            _stop(entry, source)
        finally:
            lock.release()
        return await loop.run_in_executor(_pool(), entry.handle.snapshot)
    return await loop.run_in_executor(_pool(), _stop_and_snapshot, entry, source)
