"""Event-loop lag: how late the server's loop runs a callback that is due, sampled every
`PERIOD` s. A loop kept busy by one request (a big message parsed, a body built on the
loop, a lock waited for) shows here before it shows as a slow e-stop.

`GET /api/health` reports the worst lag of the last `WINDOW` s (`loop_lag_ms`).
"""

from __future__ import annotations

import asyncio
import contextlib
import time

#: Sampling period [s]: a callback is due every PERIOD; its lateness is the lag.
PERIOD = 0.01
#: The reported figure is the worst lag of the last WINDOW [s], in SLOTS slots.
WINDOW, SLOTS = 1.0, 10


class LoopLag:
    """Samples the running loop's lag [s] (start() from the loop, stop() to end)."""

    def __init__(self, period: float = PERIOD, window: float = WINDOW, slots: int = SLOTS) -> None:
        self.period, self.slot_s = period, window / slots
        self._worst = [0.0] * slots  # worst lag of each slot of the ring
        self._slot = 0  # index (time // slot_s) of the slot written last
        self._task: asyncio.Task[None] | None = None

    def record(self, lag: float, now: float) -> None:
        """Count a sample of `lag` [s] taken at `now` [s, monotonic]."""
        slot = int(now / self.slot_s)
        n = len(self._worst)
        for k in range(self._slot + 1, min(slot, self._slot + n) + 1):  # slots passed since: empty
            self._worst[k % n] = 0.0
        self._slot = max(self._slot, slot)
        i = slot % n
        self._worst[i] = max(self._worst[i], lag)

    def worst(self, now: float | None = None) -> float:
        """The worst lag [s] of the last window."""
        self.record(0.0, time.monotonic() if now is None else now)  # forget slots that passed
        return max(self._worst)

    async def _run(self) -> None:
        while True:
            due = time.monotonic() + self.period
            await asyncio.sleep(self.period)
            now = time.monotonic()
            self.record(max(0.0, now - due), now)

    def start(self) -> None:
        self._slot = int(time.monotonic() / self.slot_s)
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
