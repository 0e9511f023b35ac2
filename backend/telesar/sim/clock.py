"""The runner's time source: the wall clock, or a fake one that tests move by hand.

A `Clock` reads a monotonic time [s] and sleeps until a deadline or until an event is
set, whichever comes first. Pacing code takes one by injection, so tests never depend on
how fast the machine happens to be.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """A monotonic time source [s] that can sleep."""

    def monotonic(self) -> float: ...

    def sleep_until(self, deadline: float, wake: threading.Event | None = None) -> None:
        """Return at `deadline` [s] (monotonic()) or as soon as `wake` is set."""
        ...


class WallClock:
    """`time.perf_counter`, with `Event.wait` for sleeping (wakes early on `wake`)."""

    def monotonic(self) -> float:
        return time.perf_counter()

    def sleep_until(self, deadline: float, wake: threading.Event | None = None) -> None:
        wait = deadline - time.perf_counter()
        if wait <= 0:
            return
        if wake is None:
            time.sleep(wait)
        else:
            wake.wait(wait)


class FakeClock:
    """A clock that moves only when told: `advance(dt)`, or `sleep_until`, which jumps to
    the deadline at once (unless `wake` is already set: then it returns without moving).
    Thread-safe; for tests and simulations of a loaded machine."""

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)
        self._lock = threading.Lock()
        self.sleeps = 0  # sleep_until calls that moved the clock

    def monotonic(self) -> float:
        with self._lock:
            return self._now

    def advance(self, dt: float) -> None:
        """Move the clock forward by `dt` >= 0 [s]."""
        if dt < 0:
            raise ValueError(f"dt must be >= 0 s, got {dt}")
        with self._lock:
            self._now += dt

    def sleep_until(self, deadline: float, wake: threading.Event | None = None) -> None:
        if wake is not None and wake.is_set():
            return
        with self._lock:
            if deadline > self._now:
                self._now = deadline
                self.sleeps += 1


#: The process-wide wall clock.
WALL = WallClock()
