"""`FrameClock`: one thread that runs the frame loops of many viewers.

A viewer per session with a frame thread each made 16 viewers 16 threads that, with the
state streams' event loop, queued for the interpreter's lock at 30 Hz each: the event loop,
which takes and gives back the lock at every turn, waited behind them and its streams fell
to a fraction of their rate while the machine still had idle CPU. One thread for all the
hub's viewers takes their frames one after the other in one hold of the lock, so the event
loop waits for at most one holder.

A viewer on the clock is stepped by `turn(now) -> due`: the clock calls it when `due`
[s, `time.monotonic`] has come or the viewer was woken (`Wake.set`), and sleeps until the
earliest due of all. A turn that raises is logged, and the viewer keeps its place.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Protocol

from telesar.viz.wake import WakeBatch

log = logging.getLogger(__name__)

#: Longest sleep [s] of the clock with nothing due (it also re-checks `stop`).
IDLE_WAIT = 0.5


class Turns(Protocol):
    """What the clock runs: a viewer's frame loop, one turn at a time."""

    @property
    def wake(self) -> Wake:
        """The flag that wakes the viewer."""
        ...

    def turn(self, now: float) -> float:
        """One turn at `now` [s, monotonic]; returns when [s] the next one is due."""
        ...


class Wake:
    """A viewer's wake-up flag that also wakes whoever runs its turns (`notify`)."""

    def __init__(self, notify: threading.Event | None = None) -> None:
        self._flag = threading.Event()
        self.notify = notify

    def set(self) -> None:
        self._flag.set()
        if self.notify is not None:
            self.notify.set()

    def is_set(self) -> bool:
        return self._flag.is_set()

    def clear(self) -> None:
        self._flag.clear()

    def wait(self, timeout: float) -> bool:
        return self._flag.wait(timeout)


class FrameClock:
    """Runs the turns of its viewers on one thread (`add`, `remove`, `stop`)."""

    def __init__(self, name: str = "telesar-frames") -> None:
        self._event = threading.Event()
        self._lock = threading.Lock()  # the viewer list
        self._turning = threading.Lock()  # held during a turn: `remove` waits for it to end
        self._viewers: dict[int, tuple[Turns, list[float]]] = {}
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def add(self, viewer: Turns) -> None:
        """Run `viewer`'s turns from now on (its first turn at once)."""
        viewer.wake.notify = self._event
        with self._lock:
            self._viewers[id(viewer)] = (viewer, [0.0])
        self._event.set()

    def remove(self, viewer: Turns) -> None:
        """Stop running `viewer`'s turns; returns once a turn of it under way has ended
        (call it from another thread than the clock's)."""
        with self._lock:
            self._viewers.pop(id(viewer), None)
        if threading.current_thread() is not self._thread:
            with self._turning:
                pass

    def __len__(self) -> int:
        with self._lock:
            return len(self._viewers)

    def stop(self) -> None:
        self._stopping = True
        self._event.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stopping:
            now = time.monotonic()
            soonest = now + IDLE_WAIT
            with self._lock:
                viewers = list(self._viewers.values())
            with WakeBatch() as batch:  # the frames' wake-ups of viser's loop, sent together
                soonest = self._round(viewers, now, soonest, batch)
            if self._stopping:
                return
            # A wake-up after the scan above sets the event: the wait below returns at once.
            self._event.wait(max(0.0, soonest - time.monotonic()))
            self._event.clear()

    def _round(
        self, viewers: list[tuple[Turns, list[float]]], now: float, soonest: float, batch: WakeBatch
    ) -> float:
        """The turns due at `now`; returns the earliest next due."""
        for viewer, due in viewers:
            if due[0] <= now or viewer.wake.is_set():
                with self._turning:
                    if self._stopping:
                        return soonest
                    with self._lock:
                        gone = id(viewer) not in self._viewers
                    if gone:
                        continue
                    try:
                        due[0] = viewer.turn(now)
                    except Exception:
                        log.exception("viewer frame loop failed")
                        due[0] = now + IDLE_WAIT
                if batch.due():
                    batch.send()
                now = time.monotonic()
            soonest = min(soonest, due[0])
        return soonest
