"""Real-time pacing of sessions at 1 kHz (long because the worker and its per-session
handle share private pacing state, and the design choices below are stated here).

A `Runner` is one stepping worker: a thread that paces the realtime sessions it holds with
one `step_all` call per millisecond (`telesar.sim.steppable`). A `RunnerPool` spreads
sessions over several workers (one per core by default, `Settings.runner_workers`); a
server can also give each session its own worker (`Settings.runner = "per_session"`).
Each session gets a `SessionRunner` handle: its clock (realtime or manual),
pause/resume/reset, stats and a shared, briefly cached snapshot for viewers and streams.

Pacing of a realtime session, anchored at time t0 [s] and tick count k0: tick number d
(counted from the anchor) is released at t0 + d*DT and due at t0 + (d+1)*DT, when the sim
time it produces is reached on the clock. A worker sleeps until the next release of any
of its sessions, then steps every released tick: all sessions with a released tick go
into one `step_all` call (a session more than one tick behind gets further calls in the
same pass). Lateness of a tick = the time the call that stepped it returned minus its due
time (negative: early); an overrun is a tick that finished late.

Catch-up is bounded: a session gets at most `batch` ticks per pass (passes follow each
other without sleeping while anything is released, so a backlog of b ticks is stepped in
about b / batch passes), and a session more than `max_lag` [s] behind drops the backlog
beyond `batch` ticks (re-anchors) and counts the dropped ticks as slipped, so its sim time
never trails the clock by more than `max_lag` + `batch` ticks.

Time comes from an injected `Clock` (`telesar.sim.clock`): the wall clock in a server, a
`FakeClock` in tests, which drive a worker pass by pass with `Runner.cycle()`.

This module is the reference runner, all in Python. The server's default worker is
`telesar.engine.crunner.CRunner`: the same interface and pacing rules, its 1 kHz loop in C
without the GIL, coming back to Python only at a session's events (`Settings.runner_core`).

Why threads and not worker processes (issue 7 asks for processes with snapshots exchanged
through shared memory): a session's whole API (inputs, law switches, recordings, the
viewer, telemetry windows) works on the live `Session` object in this process; moving it
into another process means a proxy for every one of those paths. Workers are therefore
threads; with the C core they run in parallel and never wait for the GIL between a
session's events (the Python engine holds it for ~95 % of a tick, so with it more workers
add no throughput). What threads lose against processes: no isolation, a crash in native
code takes every session down (a Python exception only pauses its own session); no
separate address space or allocator per worker. A C worker whose thread ends while it runs
faults its sessions with the reason (`CRunner._died`, `/api/health` `runner_errors`); the
other workers' sessions go on. The server only uses `add` / `remove` /
`start` / `stop` / `load` / `alive` of a worker or pool and the `SessionRunner` handle
(controls, stats, snapshot), which a process worker could provide by proxy.

Each worker thread raises its own scheduling priority when permitted (`telesar.sim.
priority`: SCHED_FIFO by default, else nice, else normal) and reports what it got in
`stats()["priority"]`. A realtime session's snapshot is taken by its worker after a step
(`SessionRunner.snapshot`), so no reader holds the session lock while computing one.
"""

from __future__ import annotations

import bisect
import contextlib
import itertools
import logging
import os
import threading
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Literal, NamedTuple

import numpy as np

from telesar.control.base import DT
from telesar.errors import StateError
from telesar.sim.clock import WALL, Clock
from telesar.sim.priority import Policy, raise_priority
from telesar.sim.steppable import Steppable, step_all

log = logging.getLogger("telesar.runner")

ClockKind = Literal["realtime", "manual"]
CLOCKS: tuple[str, ...] = ("realtime", "manual")

#: Ticks over which lateness and tick cost are summarised (1 s at 1 kHz).
WINDOW = 1000
#: Age [s] up to which `stats()` returns its last result.
STATS_MAX_AGE = 0.02
#: Ticks stepped per lock hold when a manual session is stepped: ~10 ms of the Python
#: engine, so an e-stop or a reader waits at most that long for the session lock.
MANUAL_CHUNK = 50
#: Longest sleep [s] of an idle worker (it also wakes on add / resume).
IDLE_WAIT = 0.2
#: A worker that has stepped without sleeping for `SATURATED` [s] (it cannot keep up)
#: sleeps `YIELD` [s]: a real-time thread that never sleeps would starve the server's other
#: threads of the GIL and its core (requests then time out), so a saturated worker gives
#: up ~10 % of its time and its sessions slip instead.
SATURATED = 0.02
YIELD = 0.002
#: Longest wait [s] of a snapshot reader for the worker to take it (then it takes it).
PUBLISH_WAIT = 0.01
#: How long [s] before it reads a snapshot an event loop asks for it (`prefetch`): a
#: worker takes it within a tick, so the read finds it ready.
PREFETCH = 0.002
#: Lateness thresholds [ms] of the cumulative counts `stats()["late_ticks"]`: ticks that
#: finished more than each one late since creation, so that a client can tell exactly
#: what share of any span of ticks was within a bound (e.g. p99 <= 2 ms over 30 s).
LATE_LADDER_MS: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0, 50.0, 100.0)
_LADDER_S = [x / 1e3 for x in LATE_LADDER_MS]


def _ms(x: float) -> float:
    return round(1e3 * float(x), 4)


class SessionRunner:
    """The runner's handle on one session. Provides the viewer controls `pause()`,
    `resume()`, `reset()`, `paused` and `stats()`; `step_ticks(n)` for manual sessions."""

    def __init__(
        self,
        session: Steppable,
        clock: ClockKind = "realtime",
        mode: str = "shared",
        timebase: Clock = WALL,
    ) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
        self.session = session
        self.clock: ClockKind = clock
        self.mode = mode
        self.timebase = timebase
        self.lock = threading.Lock()  # pacing state; held by the runner while stepping
        self.removed = False
        self.error: str | None = None  # why the runner stopped stepping this session
        self.worker: int | None = None  # index of the worker in a pool
        self.priority: str | None = None  # what the stepping thread was granted
        self._wake: threading.Event | None = None
        self._paused = False
        self._late = np.zeros(WINDOW)  # [s]
        self._cost = np.zeros(WINDOW)  # [s]
        self._count = 0  # ticks recorded in the ring buffers
        self.ticks = 0  # ticks stepped through this handle
        self.overruns = 0
        self.slipped = 0
        self._late_hist = [0] * (len(_LADDER_S) + 1)  # ticks per lateness bracket of the ladder
        self._rtf: deque[tuple[float, float]] = deque(maxlen=40)  # (time [s], ticks)
        self._snap: tuple[float, int, int, Any] | None = None  # (time, tick, gen, snap)
        self._snap_lock = threading.Lock()
        self._published = threading.Condition(self._snap_lock)
        self._wanted = False  # a reader waits for the worker to take a snapshot
        self._publisher: Callable[[], bool] | None = None  # is a worker thread taking them?
        self.publish_wait = PUBLISH_WAIT  # [s]
        self._gen = 0  # bumped by every session event: a cached snapshot older is stale
        session.listeners.append(self._on_event)
        self._manual_speed: float | None = None  # sim time / wall time of the last step_ticks
        self._stats: tuple[float, dict[str, Any]] | None = None
        self._due = 0  # ticks released to the current pass
        self._anchor()

    # -- controls --------------------------------------------------------------------------
    @property
    def paused(self) -> bool:
        return self._paused

    def pause(self) -> None:
        """Stop advancing time (a realtime session stops being stepped)."""
        with self.lock:
            self._paused = True
            self._mark_paused(True)
            self.invalidate()
            self._rtf.clear()
            self._stats = None

    def resume(self) -> None:
        """Continue from the current state; the realtime clock is re-anchored to now."""
        with self.lock:
            if self._paused:
                self._paused = False
                self._mark_paused(False)
                self.invalidate()
                self.error = None
                self._anchor()
        self._notify()

    def reset(self) -> None:
        """Session back to home, time 0 (law and parameters kept); clock re-anchored."""
        with self.lock:
            self.session.reset()
            self._anchor()
            self.invalidate()
        self._notify()

    def step_ticks(self, n: int) -> None:
        """Advance a manual session by n ticks of DT [s] (StateError if realtime or paused).
        The session lock is taken per chunk of ticks so readers interleave."""
        if self.clock != "manual":
            raise StateError("session has a realtime clock; only manual sessions are stepped")
        if n < 1:
            raise ValueError("n must be >= 1")
        now = self.timebase.monotonic
        with self.lock:
            if self._paused:
                raise StateError("session is paused; resume it before stepping")
            self.session.require_manual()
            start = now()
            done = 0
            while done < n and not self.removed:
                k = min(MANUAL_CHUNK, n - done)
                t = now()
                self.session.step(k)
                self._record_cost((now() - t) / k, k)
                done += k
            self.ticks += done
            self._manual_speed = done * DT / max(now() - start, 1e-9)
            self.invalidate()
            self._stats = None

    def _mark_paused(self, paused: bool) -> None:
        """Tell the session (its status reads `paused`)."""
        with self.session.lock:
            self.session.paused = paused

    def _fail(self, exc: BaseException, what: str = "tick failed") -> None:
        """Stop stepping after an error (with self.lock held); the session shows paused."""
        self._paused, self.error = True, f"{what}: {exc!r}"
        self._mark_paused(True)
        self.invalidate()

    # -- pacing (worker thread, with self.lock held) ---------------------------------------
    def _anchor(self) -> None:
        self._t0 = self.timebase.monotonic()
        self._k0 = self.session.tick
        self._rtf.clear()
        self._stats = None

    def _notify(self) -> None:
        if self._wake is not None:
            self._wake.set()

    def _record_cost(self, cost: float, n: int = 1) -> None:
        for _ in range(n):
            i = self._count % WINDOW
            self._cost[i] = cost
            self._count += 1

    @property
    def _live(self) -> bool:
        return not (self._paused or self.removed or self.clock != "realtime")

    def _release(self, now: float, batch: int, max_lag: float) -> float:
        """Count the ticks released at `now` (at most `batch`, into `_due`), dropping a
        backlog beyond `max_lag` [s]; return the time of the next release after those."""
        self._due = 0
        if not self._live:
            return float("inf")
        d = self.session.tick - self._k0
        # The 1e-9 keeps a release computed as t0 + d*DT from rounding down to tick d-1.
        released = int((now - self._t0) / DT + 1e-9) + 1 - d
        if released * DT > max_lag:
            drop = released - batch
            self.slipped += drop
            self._t0 += drop * DT
            released = batch
        self._due = max(0, min(released, batch))
        if not self._rtf or now - self._rtf[-1][0] >= 0.05:
            self._rtf.append((now, float(self.session.tick)))
        return self._t0 + (d + self._due) * DT

    def _stepped(self, k: int, end: float, cost: float) -> None:
        """Book k ticks that a call returning at `end` stepped; `cost` [s] is this
        session's share of the call per tick."""
        d = self.session.tick - self._k0  # after the step
        for j in range(k):
            due = self._t0 + (d - k + j + 1) * DT
            late = end - due
            i = self._count % WINDOW
            self._late[i] = late
            self._cost[i] = cost
            self._count += 1
            self._late_hist[bisect.bisect_left(_LADDER_S, late)] += 1
            if late > 0:
                self.overruns += 1
        self.ticks += k
        self._due -= k

    def live_tick(self) -> int:
        """The session's tick count now (a C runner's state may be ahead of `session.tick`)."""
        return int(self.session.tick)

    # -- outputs ---------------------------------------------------------------------------
    def snapshot(self, max_age: float = 0.005, min_tick: int | None = None, wait: float | None = None) -> Any:
        """The session's snapshot, shared by all readers while the session has neither
        ticked nor changed (an input, a pause) or for `max_age` [s] of a realtime run, and
        not older than tick `min_tick`.

        A realtime session's snapshot is taken by its worker thread right after a step
        (`_publish`), never by the reader: a reader that held the session lock while
        computing one (~0.2 ms) and was then preempted by another process would hold up
        the tick. The reader waits up to `wait` [s] (default `publish_wait`; an event loop
        passes 0 after `prefetch`) for it, then takes it itself."""
        with self._snap_lock:
            cached = self._fresh(max_age, min_tick)
            if cached is not None:
                return cached
            publisher = self._publisher
            timeout = self.publish_wait if wait is None else wait
            if timeout > 0 and self._live and publisher is not None and publisher():
                self._wanted = True
                self._published.wait_for(lambda: self._fresh(max_age, min_tick) is not None, timeout)
                cached = self._fresh(max_age, min_tick)
                if cached is not None:
                    return cached
            return self._take()

    def prefetch(self) -> bool:
        """Ask the worker for a snapshot after its next tick, without waiting: an event
        loop calls this, sleeps `PREFETCH` s if it returns True, then reads `snapshot()`
        without blocking (False: a read is cheap and takes nothing from the tick, no need
        to ask)."""
        self._wanted = True
        return True

    def _fresh(self, max_age: float, min_tick: int | None) -> Any:
        """The cached snapshot if still valid, else None (with `_snap_lock` held)."""
        cached = self._snap
        if cached is None or cached[2] != self._gen:
            return None
        if min_tick is not None and cached[1] < min_tick:
            return None
        young = self.clock == "realtime" and self.timebase.monotonic() - cached[0] <= max_age
        if young or cached[1] == self.session.tick:
            return cached[3]
        return None

    def _take(self) -> Any:
        """Take and cache a snapshot now (with `_snap_lock` held)."""
        now, gen = self.timebase.monotonic(), self._gen
        snap = self.session.snapshot()
        self._snap = (now, snap.tick, gen, snap)
        self._wanted = False
        self._published.notify_all()
        return snap

    def _publish(self) -> None:
        """Worker thread, after a step: take the snapshot a reader waits for (unless a
        reader is taking one right now: the worker never waits for a reader)."""
        if not self._snap_lock.acquire(blocking=False):
            return
        try:
            if self._wanted:
                self._take()
        finally:
            self._snap_lock.release()

    def invalidate(self) -> None:
        """Make the next `snapshot()` a fresh one (state changed outside a tick)."""
        self._gen += 1

    def _on_event(self, event: str, data: dict[str, Any]) -> None:
        self._gen += 1  # a session listener: runs in the thread that changed the session

    # -- the figures `stats()` summarises (the C-core handle reads them from its C struct) --
    core = "python"  # where the pacing loop runs (`stats()["core"]`)
    stats_age = STATS_MAX_AGE  # [s] a `stats()` result is reused for

    def _pace(self) -> Pacing:
        """The pacing figures `stats()` summarises, as booked by this runner."""
        samples = list(self._rtf)
        span = None
        if len(samples) >= 2 and samples[-1][0] > samples[0][0]:
            (w0, k0), (w1, k1) = samples[0], samples[-1]
            span = (w0, k0, w1, k1)
        n = min(self._count, WINDOW)
        done = self.session.tick - self._k0
        return Pacing(
            self.ticks, self.overruns, self.slipped, self._cost[:n], self._late[:n],
            self._late_hist, span, lambda now: (now - self._t0) / DT - done,
        )  # fmt: skip

    def stats(self) -> dict[str, Any]:
        """Runner figures: real-time factor (sim time / wall time over the last ~2 s),
        overruns and slipped ticks (totals), lateness and tick cost [ms] over the last
        `WINDOW` ticks, the worker and its scheduling priority. Recomputed at most every
        `stats_age` s (viewers poll it)."""
        now = self.timebase.monotonic()
        cached = self._stats
        if cached is not None and now - cached[0] < self.stats_age:
            return dict(cached[1])
        pace = self._pace()
        n = len(pace.cost)
        out: dict[str, Any] = {
            "clock": self.clock,
            "mode": self.mode,
            "paused": self._paused,
            "ticks": pace.ticks,
            "overruns": pace.overruns,
            "slipped_ticks": pace.slipped,
            "window_ticks": n,
            "rtf": None,
            "behind_ms": None,
            "lateness_ms": None,
            "tick_ms": None,
            "error": self.error,
            "worker": self.worker,
            "priority": self.priority,
            "late_ticks": None,
            "core": self.core,
        }
        if n:
            cost = np.sort(pace.cost)
            out["tick_ms"] = {"mean": _ms(cost.mean()), "p99": _ms(_quantile(cost, 0.99))}
        if self.clock == "realtime":
            beyond = list(itertools.accumulate(reversed(pace.hist[1:])))[::-1]
            out["late_ticks"] = {f"{t:g}": int(c) for t, c in zip(LATE_LADDER_MS, beyond, strict=True)}
            if pace.rtf_span is not None and not self._paused:
                w0, k0, w1, k1 = pace.rtf_span
                out["rtf"] = round((k1 - k0) * DT / (w1 - w0), 4)
            if not self._paused:
                out["behind_ms"] = _ms(max(0.0, pace.behind(now)) * DT)
            if n:
                late = np.sort(pace.late)
                out["lateness_ms"] = {
                    "p50": _ms(_quantile(late, 0.5)),
                    "p99": _ms(_quantile(late, 0.99)),
                    "max": _ms(late[-1]),
                }
        else:
            speed = self._manual_speed
            out["rtf"] = None if speed is None else round(speed, 4)
        self._stats = (now, out)
        return dict(out)


class Pacing(NamedTuple):
    """What a runner booked of one session's pacing (`SessionRunner._pace`)."""

    ticks: int  # stepped through the handle
    overruns: int
    slipped: int
    cost: np.ndarray  # [s] per tick, the last <= WINDOW ticks
    late: np.ndarray  # [s] per tick, the same ticks
    hist: Sequence[int]  # ticks per bracket of the lateness ladder
    rtf_span: tuple[float, float, float, float] | None  # (time [s], ticks) at both ends
    behind: Callable[[float], float]  # ticks due at a clock time [s] but not stepped


def _quantile(ordered: np.ndarray, q: float) -> float:
    """The q-quantile of sorted values, linearly interpolated (as np.percentile)."""
    x = q * (len(ordered) - 1)
    i = int(x)
    j = min(i + 1, len(ordered) - 1)
    return float(ordered[i] + (ordered[j] - ordered[i]) * (x - i))


class Runner:
    """One stepping worker: a thread that paces a set of realtime sessions at 1 kHz."""

    def __init__(
        self,
        name: str = "telesar-runner",
        batch: int = 4,
        max_lag: float = 0.1,
        mode: str = "shared",
        clock: Clock = WALL,
        priority: Policy = "fifo",
        index: int | None = None,
    ) -> None:
        if batch < 1:
            raise ValueError(f"batch must be >= 1 tick, got {batch}")
        self.name = name
        self.batch = batch
        self.max_lag = max_lag  # [s]
        self.mode = mode
        self.clock = clock
        self.policy: Policy = priority
        self.index = index
        self.priority: str | None = None  # granted, once the thread runs
        self._handles: tuple[SessionRunner, ...] = ()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.busy = 0.0  # time spent stepping [s]
        self.calls = 0  # step_all calls made
        self.yields = 0  # sleeps of a saturated worker
        self._awake_since = clock.monotonic()  # end of the last sleep [s]
        self._started = clock.monotonic()

    def add(self, session: Steppable, clock: ClockKind = "realtime") -> SessionRunner:
        """Hold `session`; a realtime one starts advancing at once."""
        handle = SessionRunner(session, clock, self.mode, self.clock)
        handle._wake = self._wake
        handle._publisher = self.alive
        handle.worker = self.index
        handle.priority = self.priority
        with self._lock:
            self._handles = (*self._handles, handle)
        self._wake.set()
        return handle

    def remove(self, handle: SessionRunner) -> None:
        """Stop stepping `handle`'s session (waits for a call in progress)."""
        with handle.lock:
            handle.removed = True
        with self._lock:
            self._handles = tuple(h for h in self._handles if h is not handle)

    def __len__(self) -> int:
        return len(self._handles)

    def alive(self) -> bool:
        """Whether the worker thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._started = self.clock.monotonic()
            self.busy = 0.0
            self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def load(self) -> float:
        """Fraction of time the worker spent stepping since start."""
        return self.busy / max(self.clock.monotonic() - self._started, 1e-9)

    def busy_s(self) -> float:
        """Time [s] the worker spent stepping since start."""
        return self.busy

    def loop_tids(self) -> list[int]:
        """Native ids of the worker's threads that step without the GIL: none (this
        loop is Python; it stays with the interpreter's threads, `telesar.sim.cpu_split`)."""
        return []

    # -- the loop ---------------------------------------------------------------------------
    def _loop(self) -> None:
        self.priority = raise_priority(self.policy)
        for h in self._handles:
            h.priority = self.priority
        log.info("runner %s: priority %s", self.name, self.priority)
        while not self._stop.is_set():
            try:
                self.cycle()
            except Exception as exc:  # a bug in pacing: stop its sessions, keep the worker
                log.exception("runner %s failed", self.name)
                for h in self._handles:
                    with h.lock:
                        h._fail(exc, "runner failed")
                self.clock.sleep_until(self.clock.monotonic() + 0.01, self._stop)

    def cycle(self) -> float:
        """One pass (`run_pass`), then sleep until the next release (or a wake-up: an
        add or a resume), or for `YIELD` if saturated. Returns that release's time [s]."""
        self._wake.clear()
        next_release = self.run_pass()
        clock = self.clock
        now = clock.monotonic()
        if next_release > now:
            clock.sleep_until(min(next_release, now + IDLE_WAIT), self._wake)
            self._awake_since = clock.monotonic()
        elif now - self._awake_since > SATURATED:
            self.yields += 1
            clock.sleep_until(now + YIELD)
            self._awake_since = clock.monotonic()
        return next_release

    def run_pass(self) -> float:
        """Step every tick released now (at most `batch` per session): one `step_all`
        call for all sessions with a released tick, further calls for those still
        behind. Returns the next release time [s] of any session (inf: none)."""
        clock = self.clock
        start = clock.monotonic()
        handles = self._handles
        next_release = float("inf")
        due: list[SessionRunner] = []
        for h in handles:
            with h.lock:
                next_release = min(next_release, h._release(start, self.batch, self.max_lag))
                if h._due > 0:
                    due.append(h)
        while due:
            k = min(h._due for h in due)
            due = self._call(due, k)
        first = self.calls % max(len(handles), 1)  # rotate: each waiting reader gets its turn
        for h in handles[first:] + handles[:first]:
            if h._wanted:
                h._publish()  # after the tick, in this (high-priority) thread
                if clock.monotonic() >= next_release:
                    break  # the rest next pass: snapshots never hold up a tick by more than one
        self.busy += clock.monotonic() - start
        return next_release

    def _call(self, due: Sequence[SessionRunner], k: int) -> list[SessionRunner]:
        """One `step_all(sessions, k)` with every handle's lock held; returns the handles
        that still have released ticks."""
        with contextlib.ExitStack() as held:
            live: list[SessionRunner] = []
            for h in due:
                held.enter_context(h.lock)
                if h._live:
                    live.append(h)
            if not live:
                return []
            t = self.clock.monotonic()
            errors = step_all([h.session for h in live], k)
            end = self.clock.monotonic()
            self.calls += 1
            share = (end - t) / (k * len(live))
            for h, err in zip(live, errors, strict=True):
                if err is None:
                    h._stepped(k, end, share)
                else:
                    log.error("session tick failed; pausing it: %r", err)
                    h._fail(err)
            return [h for h in live if h._due > 0 and h._live]


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class RunnerPool:
    """Sessions spread over `workers` stepping workers (threads, or the C runner's worker
    processes); a new session goes to the live worker holding the fewest sessions.
    `worker` makes a worker (default `Runner`)."""

    def __init__(
        self,
        workers: int = 0,
        batch: int = 4,
        max_lag: float = 0.1,
        mode: str = "shared",
        clock: Clock = WALL,
        priority: Policy = "fifo",
        worker: Callable[..., Any] | None = None,
    ) -> None:
        count = workers if workers > 0 else default_workers()
        make = Runner if worker is None else worker  # e.g. telesar.engine.crunner.CRunner
        self.workers = [
            make(f"telesar-runner-{i}", batch, max_lag, mode, clock, priority, index=i) for i in range(count)
        ]
        # Workers whose ticks are released on a grid (the C runner's) get grids staggered
        # by DT / count: with the grids aligned, all workers stepped in the same part of
        # each millisecond and, at real-time priority, took every core from the server's
        # event loop there (its stream frames then came in bursts over a period late).
        for i, w in enumerate(self.workers):
            if hasattr(w, "phase_ns"):
                w.phase_ns = round(DT * 1e9) * i // count

    def add(self, session: Steppable, clock: ClockKind = "realtime") -> SessionRunner:
        # Not on a worker that died (its process was killed, its loop failed) while others run.
        live = [w for w in self.workers if getattr(w, "died", None) is None] or self.workers
        worker = min(live, key=len)
        return worker.add(session, clock)

    def remove(self, handle: SessionRunner) -> None:
        for w in self.workers:
            if handle in w._handles:
                w.remove(handle)
        handle.removed = True

    def __len__(self) -> int:
        return sum(len(w) for w in self.workers)

    def alive(self) -> bool:
        return all(w.alive() for w in self.workers)

    def start(self) -> None:
        for w in self.workers:
            w.start()

    def stop(self, timeout: float = 2.0) -> None:
        for w in self.workers:
            w.stop(timeout)

    def load(self) -> float:
        """Stepping time summed over workers, per unit of time (up to `len(workers)`)."""
        return sum(w.load() for w in self.workers)

    def busy_s(self) -> float:
        """Stepping time [s] summed over workers since they started."""
        return sum(w.busy_s() for w in self.workers)

    def loop_tids(self) -> list[int]:
        """Native ids of the workers' GIL-free loop threads."""
        return [tid for w in self.workers for tid in w.loop_tids()]
