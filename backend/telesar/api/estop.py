"""The e-stop's fast path: answered without waiting behind other work on the event loop.

The stop itself is a flag set under the session lock. If the lock is free (between two
ticks) it is set at once, on the loop (microseconds); if a tick batch or a long request
holds it, a thread of this module's own pool waits for it, so the loop never waits for a
lock and the e-stop never queues behind the shared worker threads (telemetry bodies,
viewers, steps). The state in the answer is taken in that pool too (a fresh snapshot
takes the session lock and ~1-5 ms of Python), by the pool's thread itself: a realtime
session's reader otherwise waits up to `SessionRunner.publish_wait` (10 ms) for the runner
to take it, which was most of an e-stop's time. `snapshot` is the same for state reads.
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
    return entry.snapshot()  # taken by this thread now, not waited for


async def snapshot(entry: ManagedSession) -> Snapshot:
    """`entry.snapshot()` without waiting on the loop for the session lock: taken here if
    the lock is free, else in this module's pool (GET .../state)."""
    if lock_is_free(entry):
        return entry.snapshot()
    return await asyncio.get_running_loop().run_in_executor(_pool(), entry.snapshot)


def lock_is_free(entry: ManagedSession) -> bool:
    """Whether `entry`'s session lock is free now (probed, not kept: a reader must not hold
    it while the runner takes its snapshot lock, which is taken before it there).
    Between this and a read the runner may take it: the read then waits one tick batch."""
    lock = entry.session.lock
    probe = getattr(lock, "is_free", None)  # a C runner's window lock: probed without its window
    if probe is not None:
        return bool(probe())
    if not lock.acquire(blocking=False):
        return False
    lock.release()
    return True


async def estop(entry: ManagedSession, source: str = "api") -> Snapshot:
    """E-stop `entry` now; the state after it (taken off the loop)."""
    loop = asyncio.get_running_loop()
    if lock_is_free(entry):  # between ticks: latched now, on the loop
        _stop(entry, source)
        return await loop.run_in_executor(_pool(), entry.snapshot)  # taken there, not waited for
    return await loop.run_in_executor(_pool(), _stop_and_snapshot, entry, source)
