"""Which CPUs the stepping workers' 1 kHz loops and the interpreter's threads run on.

The C workers' loops hold no GIL and run at real-time priority; the interpreter's threads
(the event loop with its streams, the viewers' frame thread, viser's loop, the workers'
service threads) take turns on the GIL, so together they never use more than about one
core. Left to the scheduler, a worker woken every millisecond preempts whichever core it
lands on, often the event loop's: measured at 17 sessions with viewers on 2 cores, the event
loop was preempted ~1000 times a second, ran on cold caches and spent 0.24-0.27 ms of CPU
per frame sent; with the workers on one core and the interpreter on the other it spent
0.15-0.17 ms, and the viewers held 30 fps instead of 22-26.

So while the workers' stepping fits in their share, they get the last `reserve` CPUs of
the process's set and every other thread the rest ("split"); when their load passes
`leave_above` of their CPUs (more sessions than one core steps in time), all threads get
all CPUs again ("shared") until it falls below `enter_below` (hysteresis: a load near one
threshold does not flip the layout every check). Threads created later inherit their
creator's set, so an interpreter thread started while split stays off the workers' CPUs.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable
from typing import Literal

log = logging.getLogger("telesar.runner")

Mode = Literal["auto", "off"]

#: Load of the workers' CPUs [busy fraction] above which they share all CPUs again, and
#: below which they get their own (one core steps ~25 sessions at ~28 us per tick).
LEAVE_ABOVE, ENTER_BELOW = 0.75, 0.7


def _set(tid: int, cpus: set[int]) -> bool:
    try:
        os.sched_setaffinity(tid, cpus)
        return True
    except OSError:  # the thread ended meanwhile, or a set the process may not use
        return False


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []


class CpuSplit:
    """The layout of one process's threads over its CPUs (`update` decides and applies it;
    `restore` gives every thread the process's CPUs back)."""

    def __init__(
        self,
        mode: Mode = "auto",
        cpus: Iterable[int] | None = None,
        reserve: int | None = None,
        threads: Callable[[], list[int]] = _threads,
        apply: Callable[[int, set[int]], bool] = _set,
        period: float = 1.0,
    ) -> None:
        self.mode, self.period = mode, period  # period: shortest span [s] a load is measured over
        self.cpus = set(os.sched_getaffinity(0) if cpus is None else cpus)
        order = sorted(self.cpus)
        k = max(1, len(order) // 2) if reserve is None else reserve
        self.worker_cpus = set(order[len(order) - k :]) if len(order) >= 2 else set()
        self.other_cpus = self.cpus - self.worker_cpus
        self._threads, self._apply = threads, apply
        self.split = False
        self._pinned: frozenset[int] = frozenset()  # worker threads given their CPUs
        self._last: tuple[float, float] | None = None  # (time [s], busy [s]) at the last check
        self.load = 0.0  # the workers' busy fraction of their CPUs over the last check
        self.reason = self._off_reason() or "shared (no load measured yet)"

    def _off_reason(self) -> str | None:
        if self.mode == "off":
            return "off (settings.runner_cpus)"
        if not self.worker_cpus or not self.other_cpus:
            return f"off ({len(self.cpus)} CPU: nothing to split)"
        return None

    @property
    def state(self) -> dict[str, object]:
        """What is in force, for GET /api/health."""
        return {
            "layout": "split" if self.split else "shared",
            "worker_cpus": sorted(self.worker_cpus if self.split else self.cpus),
            "other_cpus": sorted(self.other_cpus if self.split else self.cpus),
            "worker_load": round(self.load, 3),
            "reason": self.reason,
        }

    def update(self, now: float, busy: float, workers: Iterable[int]) -> None:
        """Check at `now` [s]: `busy` [s], the workers' stepping time so far (summed);
        `workers`: the native ids of their loop threads (GIL-free: the only ones moved)."""
        off = self._off_reason()
        tids = frozenset(workers)
        if off is not None or not tids:
            self.reason = off or "shared (no C worker loop running)"
            if self.split:
                self._layout(False, tids)
            return
        last = self._last
        if last is not None and now - last[0] < self.period:
            return  # the load over a shorter span is mostly noise
        self._last = (now, busy)
        if last is None:
            return
        self.load = (busy - last[1]) / (now - last[0]) / len(self.worker_cpus)
        want = self.load < (LEAVE_ABOVE if self.split else ENTER_BELOW)
        if want != self.split or (want and tids != self._pinned):
            self._layout(want, tids)
        share = f"{self.load:.0%} of CPU {sorted(self.worker_cpus)}"
        self.reason = (
            f"split (worker load {share})" if want else f"shared (worker load {share} is too much for them)"
        )

    def _layout(self, split: bool, workers: frozenset[int]) -> None:
        mine = self.worker_cpus if split else self.cpus
        others = self.other_cpus if split else self.cpus
        # The workers' loops are threads of this process or worker processes of their own.
        for tid in set(self._threads()) | workers | self._pinned:
            self._apply(tid, mine if tid in workers else others)
        if split != self.split:
            log.info("stepping workers on CPU %s, other threads on CPU %s", sorted(mine), sorted(others))
        self.split, self._pinned = split, workers if split else frozenset()

    def restore(self) -> None:
        """Every thread on all the process's CPUs (at shutdown)."""
        if self.split:
            self._layout(False, frozenset())
