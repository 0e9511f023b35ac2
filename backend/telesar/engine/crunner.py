"""A stepping worker whose 1 kHz loop runs in C (issue 7: the runner out of the interpreter)
(long because the window lock, the handle and the worker share the window protocol below).

`telesar.sim.runner.Runner` comes back to Python every millisecond for every session (the
pacing, the Python side of each batch), which costs ~40-60 us of the GIL per session-tick
and makes every tick wait for whatever thread holds the GIL. `CRunner` has the same
interface and pacing rules (`telesar.sim.runner` docstring: release, due, lateness,
bounded catch-up, `max_lag`), but its loop is one C call (`ts_runner_loop`, csrc/
ts_runner.c) that holds no GIL: it sleeps until the next release, steps every released tick
of its sessions from a *window* of ticks Python prepared, and books lateness and cost.

A window is what `Session.step` would do between two Python events: the ticks up to the
next scheduled input, operator watchdog transition, recorded state or head command
boundary (`telesar.engine.batch.open_window`), at most `WINDOW` ticks, with their noise and
channel delivery drawn. Python looks at a session only when
- the window runs low (`LOW` ticks left: the next one is prepared before C runs out), ends,
  or a tick trips a fault (C asks; the service thread answers);
- any Python code takes `session.lock` (an input, an e-stop, a telemetry read): the
  session's lock is a `WindowLock`, which holds the slot's C mutex (C skips the session
  meanwhile), closes the open window (`sync_out`, the rng rewound to the ticks used, a
  fault reported, a state recorded) so the Python objects are current, and on release opens
  the next window. So every reader and input path of a Session works unchanged, and a run
  is tick for tick the one `Session.step` gives (the tests compare them bit for bit).
  A snapshot does not take it: while a window is open it copies the C state in one
  GIL-free `ts_runner_copy` (`CSessionRunner._take`, `compiled.LiveCopy`) and the window
  stays open.
- the session is one the C tick does not run (the Python engine, or a batch the compiled
  engine hands to the Python tick, `CompiledEngine.supported()`): C paces it and asks the
  service thread to step its released ticks (as `Runner` does).

Threads: the C loop (`isolation="thread"`: a Python thread whose body is the GIL-free
`ts_runner_loop` call, at the priority `raise_priority` grants; `"process"`: the same call
in a worker process forked from C over the shared region of `telesar.engine.arena`, and a
thread that waits for that process to end) and a service thread (same priority) that waits
without the GIL for C's requests and for snapshot requests. With a fake clock (tests) no
C loop runs: `cycle()` / `run_pass()` make one pass at the clock's time and service it,
exactly like `Runner`.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from telesar.control.base import DT
from telesar.engine import arena, batch
from telesar.engine.compiled import LiveCopy
from telesar.engine.library import load
from telesar.sim.clock import WALL, Clock
from telesar.sim.priority import Policy, raise_priority
from telesar.sim.runner import (
    _LADDER_S,
    IDLE_WAIT,
    LATE_LADDER_MS,
    SATURATED,
    WINDOW,
    YIELD,
    ClockKind,
    Pacing,
    SessionRunner,
)
from telesar.sim.steppable import Steppable, step_all

log = logging.getLogger("telesar.runner")

I64, P, D = ctypes.c_int64, ctypes.c_void_p, ctypes.c_double
#: Longest window [ticks] (250 ms): bounds the noise drawn ahead (rewound when an input
#: closes a window early). Readers no longer close windows (`_take`), so a running session
#: costs the service thread one close and open per WINDOW_TICKS - LOW ticks.
WINDOW_TICKS = 250
#: Ticks left in a window when C asks for the next one (the service thread's deadline).
LOW = 50
#: Age [s] up to which readers share a realtime session's snapshot (a stream and a viewer
#: at 30 Hz take one snapshot between them; an input invalidates it at once).
SHARE_AGE = 0.012
#: Age [s] up to which `stats()` returns its last result (they summarise ~1 s of ticks;
#: every stream frame and viewer status line reads them): on a fake clock (tests), and on
#: the wall clock, where recomputing them (two sorts of 1000 values) for every third
#: frame of every stream cost ~10 % of the event loop.
STATS_AGE, WALL_STATS_AGE = 0.1, 0.5
#: Longest wait [s] of the service thread between requests (it also re-checks `stop`).
SERVICE_WAIT = 0.05
#: The interpreter's GIL switch interval [s] while a wall-clock C runner runs (see `start`).
SWITCH_INTERVAL = 0.001
_NO_RELEASE = 2**63 - 1
Isolation = Literal["process", "thread"]
_DT_NS = round(DT * 1e9)
_SLOTS = 256
_RTF = 40


def _ended(status: int) -> str:
    """How a child process ended, from its wait status."""
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = f"signal {sig}"
        return f"was killed by {name} ({sig})"
    return f"exited with status {os.WEXITSTATUS(status)}"


class Pace(ctypes.Structure):
    """`ts_pace` (csrc/ts_runner.h): one session's pacing state, owned here, read by C."""

    _fields_ = [
        ("s", P),
        ("live", I64),
        ("python", I64),
        ("need", I64),
        ("low", I64),
        ("due", I64),
        ("t0_ns", I64),
        ("d", I64),
        ("batch", I64),
        ("max_lag_ns", I64),
        ("ticks", I64),
        ("overruns", I64),
        ("slipped", I64),
        ("count", I64),
        ("stepping_ns", I64),
        ("hist", I64 * (len(LATE_LADDER_MS) + 1)),
        ("late", D * WINDOW),
        ("cost", D * WINDOW),
        ("rtf_n", I64),
        ("rtf_t", D * _RTF),
        ("rtf_k", D * _RTF),
    ]


_READY: list[ctypes.CDLL] = []  # libraries whose runner functions have their signatures
_SIGNAL: dict[int, ctypes.PyDLL] = {}  # the same library, called with the GIL held (below)


def _signal_lib(lib: ctypes.CDLL) -> ctypes.PyDLL:
    """`lib` for the calls made without releasing the GIL: `ts_runner_wake` and
    `ts_runner_post_service` only signal a condition variable (no wait), and a thread that
    drops the GIL for them has to queue for it again behind the other Python threads (a
    stream frame's prefetch did, ~30 times a second per session); the window lock's
    `ts_runner_lock` / `ts_runner_unlock` (`CSessionRunner._hold`). The C loop never takes
    the GIL. (`ts_snapshot_take` must drop it: it waits for the session's slot, which a
    thread closing the window holds while it runs Python, `_hold`; with the GIL held that
    wait deadlocked a server at 16 viewer sessions.)"""
    got = _SIGNAL.get(id(lib))
    if got is None:
        got = ctypes.PyDLL(lib._name)
        for name in ("ts_runner_wake", "ts_runner_post_service"):
            fn = getattr(got, name)
            fn.restype, fn.argtypes = None, [P]
        for name in ("ts_runner_lock", "ts_runner_unlock"):  # `CSessionRunner._hold`
            fn = getattr(got, name)
            fn.restype, fn.argtypes = None, [P, I64]
        _SIGNAL[id(lib)] = got
    return got


def _lib() -> ctypes.CDLL:
    lib = load()
    if lib in _READY:
        return lib
    sig: dict[str, tuple[Any, list[Any]]] = {
        "ts_runner_new": (P, [P, I64, I64]),
        "ts_runner_free": (None, [P]),
        "ts_runner_add": (I64, [P, P]),
        "ts_runner_remove": (None, [P, I64]),
        "ts_runner_lock": (None, [P, I64]),
        "ts_runner_unlock": (None, [P, I64]),
        "ts_runner_copy": (None, [P, I64, I64, P, P, P]),
        "ts_snapshot_take": (None, [P, I64, I64, P, P, P, P, P]),
        "ts_runner_pass": (I64, [P, I64]),
        "ts_runner_loop": (None, [P, I64, I64, I64]),
        "ts_runner_wake": (None, [P]),
        "ts_runner_stop": (None, [P]),
        "ts_runner_rearm": (None, [P]),
        "ts_runner_wait_service": (I64, [P, I64]),
        "ts_runner_post_service": (None, [P]),
        "ts_pace_book": (None, [P, P, I64, I64, D]),
        "ts_runner_busy_ns": (I64, [P]),
        "ts_runner_passes": (I64, [P]),
        "ts_runner_yields": (I64, [P]),
        "ts_monotonic_ns": (I64, []),
        "ts_worker_spawn": (I64, [P, I64, I64, I64]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    _READY.append(lib)
    return lib


class WindowLock:
    """`session.lock` of a session a `CRunner` holds: a re-entrant lock that, held from
    outside, also holds the session's C slot (so C does not step it) with its window closed
    (the Python objects current), and opens the next window when released."""

    def __init__(self, handle: CSessionRunner, inner: Any) -> None:
        self._handle = handle
        self._inner = inner  # the session's own re-entrant lock
        self._depth = 0
        self.detached = False  # removed from the runner: a plain lock again

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
        if not self._inner.acquire(blocking, timeout):
            return False
        self._depth += 1
        if self._depth == 1 and not self.detached:
            try:
                self._handle._hold()
            except BaseException:
                self._depth -= 1
                self._inner.release()
                raise
        return True

    def release(self) -> None:
        try:
            if self._depth == 1 and not self.detached:
                self._handle._let_go()
        finally:
            self._depth -= 1
            self._inner.release()

    def is_free(self) -> bool:
        """Whether no other thread holds it now (probed, not kept; the C loop's brief hold
        of the slot between ticks does not count)."""
        if not self._inner.acquire(blocking=False):
            return False
        self._inner.release()
        return True

    __enter__ = acquire

    def __exit__(self, *exc: object) -> None:
        self.release()


class CSessionRunner(SessionRunner):
    """The `CRunner`'s handle on one session: `SessionRunner`'s interface, its pacing
    state in a C `Pace` struct."""

    def __init__(self, session: Steppable, runner: CRunner, clock: ClockKind = "realtime") -> None:
        self._runner = runner
        # a worker process reads and writes it: in the shared region then (engine.arena)
        self.pace = arena.struct(Pace) if runner.isolation == "process" else Pace()
        self.pace.batch = runner.batch
        self.pace.max_lag_ns = round(runner.max_lag * 1e9)
        self.slot = -1
        self._window = False  # a window is open in the C state
        self._pending: BaseException | None = None  # an error of opening a window
        self._late_v = np.ctypeslib.as_array(self.pace.late)
        self._cost_v = np.ctypeslib.as_array(self.pace.cost)
        self.stepping = 0.0  # [s] Python stepped for it (python mode)
        self._copy: LiveCopy | None = None  # a reader's copy of the open window's state
        super().__init__(session, clock, runner.mode, runner.clock)
        self.wlock = WindowLock(self, session.lock)
        if not runner.fake:
            self.stats_age = WALL_STATS_AGE

    # -- the window (with the session's inner lock held, depth 1) ---------------------------
    def _hold(self) -> None:
        # With the GIL held (PyDLL): a thread that dropped it to wait for the slot would,
        # once it had the slot, wait for the GIL again while C is kept from the session.
        # Safe: the slot's other holders are C (the tick, `ts_runner_copy`), never a thread
        # that needs the GIL (those queue on the session's inner lock first).
        lib = self._runner.signal
        if self.slot >= 0:
            lib.ts_runner_lock(self._runner.core, self.slot)
        try:
            self._close()
        except BaseException:
            if self.slot >= 0:
                lib.ts_runner_unlock(self._runner.core, self.slot)
            raise

    def _let_go(self) -> None:
        try:
            self._open()
        finally:
            if self.slot >= 0:
                self._runner.signal.ts_runner_unlock(self._runner.core, self.slot)
                self._runner.signal.ts_runner_wake(self._runner.core)

    def _close(self) -> None:
        if not self._window:
            return
        self._window = False
        e = getattr(self.session, "_engine", None)
        if e is not None:
            batch.close_window(self.session, e)  # type: ignore[arg-type]

    def _open(self) -> None:
        p = self.pace
        p.live = int(self._live and self.slot >= 0)
        p.need = 0
        if not p.live or self._pending is not None:
            return
        e = getattr(self.session, "_engine", None)
        if e is None or e.supported() is not None:
            p.python, p.s = 1, None  # C paces it, Python steps its ticks
            return
        try:
            k = batch.open_window(self.session, e, WINDOW_TICKS)  # type: ignore[arg-type]
        except Exception as exc:  # an input due now failed: the service thread pauses it
            self._pending = exc
            p.live = 0
            p.need = 1
            self._runner.signal.ts_runner_post_service(self._runner.core)
            return
        if self._runner.isolation == "process" and (why := arena.unshared(e.ptr.value)) is not None:
            # The worker process would read the server's memory as it was when it forked.
            batch.close_window(self.session, e)  # type: ignore[arg-type]
            self._pending = RuntimeError(f"a worker process cannot step this session: {why} is not shared")
            p.live, p.need = 0, 1
            self._runner.signal.ts_runner_post_service(self._runner.core)
            return
        p.python, p.s = 0, e.ptr.value
        p.low = LOW if k > LOW else 0
        self._window = True

    # -- pacing -----------------------------------------------------------------------------
    def _anchor(self) -> None:
        """Re-anchor at now (with the slot held, or before it is added)."""
        if not hasattr(self, "pace"):
            return
        p = self.pace
        now = self._runner.now_ns()
        # On the wall clock every session of a worker has its ticks released on one grid
        # of whole milliseconds (shifted by the worker's `phase_ns`): the C loop wakes once
        # per millisecond for all of them instead of once per session (each wake-up of a
        # sleeping thread costs ~50 us of CPU in a VM).
        phase = self._runner.phase_ns
        p.t0_ns = now if self._runner.fake else now - (now - phase) % _DT_NS
        p.d = 0
        p.rtf_n = 0
        self._stats = None

    def pause(self) -> None:
        with self.lock:
            self._paused = True
            self._mark_paused(True)  # takes session.lock: the window closes, none opens
            self.invalidate()
            self._stats = None

    def resume(self) -> None:
        with self.lock:
            if self._paused:
                with self.session.lock:
                    self._paused = False
                    self.session.paused = False
                    self.error = None
                    self._pending = None
                    self._anchor()
                self.invalidate()
        self._notify()

    def reset(self) -> None:
        with self.lock, self.session.lock:
            self.session.reset()
            self._anchor()
            self.invalidate()
        self._notify()

    def _notify(self) -> None:
        if self.slot >= 0:
            self._runner.signal.ts_runner_wake(self._runner.core)

    def live_tick(self) -> int:
        """The session's tick count now (the C state's while a window is open)."""
        e = getattr(self.session, "_engine", None)
        if self._window and e is not None:
            return int(e.state.tick)
        return int(self.session.tick)

    def snapshot(
        self, max_age: float = SHARE_AGE, min_tick: int | None = None, wait: float | None = None
    ) -> Any:
        if self._reads_in_place():
            wait = 0.0  # C's state is copied in place: no need to wait for the service thread
        return super().snapshot(max(max_age, SHARE_AGE) if max_age > 0 else 0.0, min_tick, wait)

    def _reads_in_place(self) -> bool:
        """A reader copies C's state itself (`_take`): a window is open on a slot. Such a
        read holds the slot only for the copies (~5 us of C) and costs the reader ~50 us
        of Python, less than the service thread's round trip it would otherwise wait on
        (a wake-up and two hand-overs of the GIL)."""
        return self._window and self.slot >= 0 and getattr(self.session, "_engine", None) is not None

    def prefetch(self) -> bool:
        if self._reads_in_place():
            return False
        self._wanted = True
        self._runner.signal.ts_runner_post_service(self._runner.core)
        return True

    def _fresh(self, max_age: float, min_tick: int | None) -> Any:
        cached = self._snap
        if cached is None or cached[2] != self._gen:
            return None
        tick = self.live_tick()
        if min_tick is not None and cached[1] < min_tick:
            return None
        young = self.clock == "realtime" and self.timebase.monotonic() - cached[0] <= max_age
        if young or cached[1] == tick:
            return cached[3]
        return None

    def _take(self) -> Any:
        """Take and cache a snapshot now (with `_snap_lock` held). While a window is open
        C's state is copied (`LiveCopy`: the slot held only for the `memcpy`s) instead of
        closing the window: the Python objects stay as they are, C goes on."""
        e = getattr(self.session, "_engine", None)
        if e is None or not self._window or self.slot < 0:
            return super()._take()
        now, gen = self.timebase.monotonic(), self._gen
        if self._copy is None or self._copy.e is not e:
            self._copy = LiveCopy(e)
        lib, core, slot = self._runner.lib, self._runner.core, self.slot
        got = self._copy.take(
            lambda n, src, dst, size, spec, out: lib.ts_snapshot_take(
                core, slot, n, src, dst, size, spec, out
            )
        )
        if got is None or not self._window:  # a fault or script in it, or closed meanwhile
            return super()._take()
        snap = self._copy.overlay(self.session.build_snapshot(*got))  # type: ignore[attr-defined]
        self._snap = (now, snap.tick, gen, snap)
        self._wanted = False
        self._published.notify_all()
        return snap

    # -- service (the service thread, or the pass of a fake-clock test) ---------------------
    def _service(self) -> None:
        """Answer C's request: close the window that ran low, ended or tripped and open
        the next one; pause the session if opening one failed."""
        if self._pending is not None:
            exc, self._pending = self._pending, None
            with self.lock:
                log.error("session tick failed; pausing it: %r", exc)
                self._fail(exc)
            return
        with self.lock, self.session.lock:  # holds the slot: the window closes, then opens
            self.pace.due = 0

    core = "c"
    stats_age = STATS_AGE

    def _pace(self) -> Pacing:
        """The figures the C loop booked in the `Pace` struct."""
        p = self.pace
        n = min(int(p.count), WINDOW)
        m = min(int(p.rtf_n), _RTF)
        span = None
        if m >= 2:
            first, last = (int(p.rtf_n) - m) % _RTF, (int(p.rtf_n) - 1) % _RTF
            if p.rtf_t[last] > p.rtf_t[first]:
                span = (p.rtf_t[first], p.rtf_k[first], p.rtf_t[last], p.rtf_k[last])
        ticks = int(p.ticks) if self.clock == "realtime" else self.ticks
        t0, done, now_ns = p.t0_ns, int(p.d), self._runner.now_ns
        return Pacing(
            ticks, int(p.overruns), int(p.slipped), self._cost_v[:n], self._late_v[:n],
            list(p.hist), span, lambda _now: (now_ns() - t0) * 1e-9 / DT - done,
        )  # fmt: skip


class CRunner:
    """One stepping worker with its loop in C; the interface of `telesar.sim.runner.Runner`."""

    def __init__(
        self,
        name: str = "telesar-runner",
        batch: int = 4,
        max_lag: float = 0.1,
        mode: str = "shared",
        clock: Clock = WALL,
        priority: Policy = "fifo",
        index: int | None = None,
        isolation: Isolation = "thread",
    ) -> None:
        """`isolation`: "process" runs the 1 kHz loop in a worker process of its own (see
        `_process_loop`; a fake clock, or no shared memory, keeps it in-process: the
        reason is in `isolation_reason`), "thread" in a thread of this process."""
        if batch < 1:
            raise ValueError(f"batch must be >= 1 tick, got {batch}")
        if isolation not in ("process", "thread"):
            raise ValueError(f"isolation must be 'process' or 'thread', got {isolation!r}")
        self.lib = _lib()
        self.signal = _signal_lib(self.lib)
        self.name, self.batch, self.max_lag, self.mode = name, batch, max_lag, mode
        self.clock = clock
        self.policy: Policy = priority
        self.index = index
        #: Offset [ns] of this worker's 1 kHz grid from whole milliseconds (`RunnerPool`
        #: staggers its workers' grids so that they do not all step at once).
        self.phase_ns = 0
        self.priority: str | None = None
        self.fake = clock is not WALL
        self.died: str | None = None  # why a thread of the worker ended unexpectedly (`_died`)
        self.isolation_reason: str | None = None  # why a process was asked for and not given
        if isolation == "process" and self.fake:
            isolation, self.isolation_reason = "thread", "a fake clock steps in the calling thread"
        elif isolation == "process" and (why := arena.install()) is not None:
            isolation, self.isolation_reason = "thread", why
            log.warning("runner %s: no worker process (%s): its loop runs in a thread", name, why)
        self.isolation: Isolation = isolation
        self.pid: int | None = None  # the worker process while it runs
        ladder = (ctypes.c_double * len(_LADDER_S))(*_LADDER_S)
        shared = int(isolation == "process")
        self.core = ctypes.c_void_p(self.lib.ts_runner_new(ladder, int(self.fake), shared))
        if not self.core.value:
            raise MemoryError("ts_runner_new failed")
        self._handles: tuple[CSessionRunner, ...] = ()
        self._lock = threading.Lock()
        self._wake = threading.Event()  # fake-clock loop only
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._awake_since = clock.monotonic()
        self._started = clock.monotonic()
        self._busy0 = 0
        self.calls = 0  # step_all calls of python-mode sessions
        self._turn = 0
        self._yields = 0

    def __del__(self) -> None:
        core, self.core = getattr(self, "core", None), ctypes.c_void_p(None)
        if core is not None and core.value and not self._threads:
            self.lib.ts_runner_free(core)

    # -- time -------------------------------------------------------------------------------
    def now_ns(self) -> int:
        return time.monotonic_ns() if not self.fake else self.to_ns(self.clock.monotonic())

    def to_ns(self, t: float) -> int:
        """A time of the runner's clock [s] in the C core's nanoseconds."""
        if not self.fake:
            return round(t * 1e9)  # WALL is time.monotonic: CLOCK_MONOTONIC, as C reads it
        return round(t * 1e9)

    # -- sessions ---------------------------------------------------------------------------
    def add(self, session: Steppable, clock: ClockKind = "realtime") -> CSessionRunner:
        """Hold `session`; a realtime one starts advancing at once."""
        if len(self._handles) >= _SLOTS:
            raise RuntimeError(f"a worker holds at most {_SLOTS} sessions")
        h = CSessionRunner(session, self, clock)
        h._wake = self._wake
        h._publisher = self.alive
        h.worker, h.priority = self.index, self.priority
        session.lock = h.wlock  # type: ignore[misc,assignment]  # from now on the window's lock
        with h.wlock:
            slot = int(self.lib.ts_runner_add(self.core, ctypes.byref(h.pace)))
            if slot < 0:
                raise RuntimeError("the C runner has no free slot")
            h.slot = slot
            self.lib.ts_runner_lock(self.core, slot)  # as `_hold` would have: released below
            h._anchor()
        with self._lock:
            self._handles = (*self._handles, h)
        self._kick()
        return h

    def remove(self, handle: SessionRunner) -> None:
        """Stop stepping `handle`'s session (waits for a pass stepping it)."""
        assert isinstance(handle, CSessionRunner)
        with handle.lock:
            with handle.session.lock:  # the window closes; none opens once removed
                handle.removed = True
            if handle.slot >= 0:
                self.lib.ts_runner_remove(self.core, handle.slot)
            with handle.wlock._inner:  # not the window lock itself: the slot is gone
                handle.wlock.detached = True
                handle.slot = -1
                handle.session.lock = handle.wlock._inner  # type: ignore[misc]
        with self._lock:
            self._handles = tuple(h for h in self._handles if h is not handle)

    def __len__(self) -> int:
        return len(self._handles)

    def alive(self) -> bool:
        return bool(self._threads) and all(t.is_alive() for t in self._threads)

    def load(self) -> float:
        """Fraction of time the worker spent stepping since start."""
        return self.busy_s() / max(self.clock.monotonic() - self._started, 1e-9)

    def busy_s(self) -> float:
        """Time [s] the worker spent stepping since start (its C passes, and the ticks of
        sessions the Python tick steps)."""
        busy = (self.lib.ts_runner_busy_ns(self.core) - self._busy0) * 1e-9
        return busy + sum(h.stepping for h in self._handles)

    def loop_tids(self) -> list[int]:
        """Native id of the thread running the GIL-free C loop, or the worker process's pid
        (none with a fake clock)."""
        if self.isolation == "process":
            return [self.pid] if self.pid is not None else []
        if self.fake or not self._threads or self._threads[0].native_id is None:
            return []
        return [self._threads[0].native_id]

    @property
    def yields(self) -> int:
        """Sleeps of a saturated worker (the C loop's and the fake-clock loop's)."""
        return self._yields + int(self.lib.ts_runner_yields(self.core))

    def _kick(self) -> None:
        self.signal.ts_runner_wake(self.core)
        self.signal.ts_runner_post_service(self.core)
        self._wake.set()

    # -- threads ----------------------------------------------------------------------------
    def start(self) -> None:
        if self._threads:
            return
        self._stop.clear()
        self.lib.ts_runner_rearm(self.core)
        self._started = self.clock.monotonic()
        self._busy0 = self.lib.ts_runner_busy_ns(self.core)
        if self.fake:
            targets = [(self._fake_loop, self.name)]
        else:
            loop = (
                ("worker process", self._process_loop)
                if self.isolation == "process"
                else ("1 kHz loop", self._c_loop)
            )
            targets = [
                (lambda: self._watched(*loop), self.name),
                (lambda: self._watched("service thread", self._service_loop), f"{self.name}-service"),
            ]
            # A thread that holds a session's slot (a window being closed and opened) and
            # is made to wait for the GIL keeps C from that session until it gets it back:
            # at most the switch interval. Python's 5 ms would make ticks late; 1 ms does not.
            if sys.getswitchinterval() > SWITCH_INTERVAL:
                sys.setswitchinterval(SWITCH_INTERVAL)
        self._threads = [threading.Thread(target=f, name=n, daemon=True) for f, n in targets]
        for t in self._threads:
            t.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._wake.set()
        self.lib.ts_runner_stop(self.core)
        for t in self._threads:
            t.join(timeout)
        pid = self.pid
        if pid is not None:  # a worker process that did not stop: it holds no Python state
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
            for t in self._threads:
                t.join(timeout)
        self._threads = []

    def _granted(self) -> None:
        self.priority = raise_priority(self.policy)
        for h in self._handles:
            h.priority = self.priority

    def _watched(self, what: str, body: Callable[[], None]) -> None:
        """Run `body`, the body of one of this worker's threads (`what`); if it ends while
        the worker runs (returns or raises), the worker's sessions are faulted (`_died`)."""
        why = f"its {what} returned"
        try:
            body()
        except BaseException as exc:
            why = f"its {what} failed: {exc!r}"
            raise
        finally:
            if not self._stop.is_set():
                self._died(why)

    def _c_loop(self) -> None:
        self._granted()
        log.info("runner %s (C loop): priority %s", self.name, self.priority)
        ns = 1_000_000_000
        self.lib.ts_runner_loop(self.core, round(IDLE_WAIT * ns), round(SATURATED * ns), round(YIELD * ns))

    def _process_loop(self) -> None:
        """Fork the worker process (C only: `ts_worker_spawn`) that runs the 1 kHz loop over
        the shared region, give it the priority asked for, and wait for it to end. It ends
        when `stop` stops the core; an end before that (a crash, a kill) faults the
        worker's sessions with how it ended."""
        ns = 1_000_000_000
        pid = int(
            self.lib.ts_worker_spawn(
                self.core, round(IDLE_WAIT * ns), round(SATURATED * ns), round(YIELD * ns)
            )
        )
        if pid < 0:
            raise OSError(-pid, f"could not fork a worker process: {os.strerror(-pid)}")
        self.pid = pid
        self.priority = raise_priority(self.policy, tid=pid)
        for h in self._handles:
            h.priority = self.priority
        log.info("runner %s: worker process %d, priority %s", self.name, pid, self.priority)
        try:
            _, status = os.waitpid(pid, 0)
            how = _ended(status)
        except ChildProcessError:  # reaped elsewhere (SIGCHLD ignored): how it ended is lost
            how = "ended (its exit status was reaped elsewhere)"
        self.pid = None
        if not self._stop.is_set():
            self._died(f"its worker process {pid} {how}")

    def _service_loop(self) -> None:
        raise_priority(self.policy)
        wait = round(SERVICE_WAIT * 1e9)
        while not self._stop.is_set():
            self.lib.ts_runner_wait_service(self.core, wait)  # without the GIL
            if self._stop.is_set():
                break
            try:
                self.service()
            except Exception:  # a bug here must not stop the worker's other sessions
                log.exception("runner %s: service failed", self.name)

    def _died(self, why: str) -> None:
        """A thread of this worker ended while the worker runs: none of its sessions steps
        any more. Each is faulted with the reason (status "faulted", `stats()["error"]`);
        the sessions of the other workers go on. Called by the thread that ended."""
        if self.died is not None:
            return
        self.died = f"runner {self.name} stopped: {why}"
        log.error("%s; faulting its %d sessions", self.died, len(self._handles))
        self._stop.set()
        self.lib.ts_runner_stop(self.core)  # the worker's other thread ends too
        for h in self._handles:
            try:
                with h.lock, h.session.lock:  # the C loop is gone: the slots are free
                    h.session._trip(self.died)  # type: ignore[attr-defined]
                    h._fail(RuntimeError(self.died), "worker stopped")
            except Exception:
                log.exception("could not fault session of %s", self.name)

    def _fake_loop(self) -> None:
        self._granted()
        while not self._stop.is_set():
            try:
                self.cycle()
            except Exception:
                log.exception("runner %s failed", self.name)
                self.clock.sleep_until(self.clock.monotonic() + 0.01, self._stop)

    # -- passes -----------------------------------------------------------------------------
    def service(self, publish: bool = True) -> None:
        """Answer every slot that asks: step the released ticks of the sessions C does not
        tick (in one `step_all` per round, as `Runner` does), close and open the windows of
        the others; then take the snapshots readers want."""
        handles = self._handles
        asking = [h for h in handles if h.pace.need and not h.removed]
        stepped = [h for h in asking if h.pace.python and h.pace.due > 0 and h._pending is None]
        if stepped:
            self._step_python(stepped)
        for h in asking:
            if h not in stepped:
                h._service()
        if not publish:
            return
        first = self._turn % max(len(handles), 1)
        self._turn += 1
        for h in handles[first:] + handles[:first]:
            if h._wanted and not h.removed:
                h._publish()

    def _step_python(self, due: list[CSessionRunner]) -> None:
        """Step the released ticks of python-mode sessions: `step_all` rounds of the
        fewest ticks any of them has due, with every handle's and session's lock held
        (the slots too), lateness booked at each call's end."""
        clock = self.clock
        with contextlib.ExitStack() as held:
            for h in due:
                held.enter_context(h.lock)
                held.enter_context(h.session.lock)
            live = [h for h in due if h._live]
            while live:
                k = min(int(h.pace.due) for h in live)
                t = clock.monotonic()
                errors = step_all([h.session for h in live], k)
                end = clock.monotonic()
                self.calls += 1
                share = (end - t) / (k * len(live))
                for h, err in zip(live, errors, strict=True):
                    h.stepping += share * k
                    if err is None:
                        self.lib.ts_pace_book(self.core, ctypes.byref(h.pace), k, self.to_ns(end), share)
                        h.pace.due -= k
                    else:
                        log.error("session tick failed; pausing it: %r", err)
                        h.pace.due = 0
                        h._fail(err)
                live = [h for h in live if h.pace.due > 0 and h._live]
            for h in due:
                h.pace.due = 0

    def run_pass(self) -> float:
        """One pass at the clock's time: open windows, step every released tick (at most
        `batch` per session), service. Returns the next release time [s] (inf: none)."""
        self.service(publish=False)  # snapshots are taken after the ticks, below
        nxt = int(self.lib.ts_runner_pass(self.core, self.now_ns()))
        self.service()
        return float("inf") if nxt >= _NO_RELEASE else nxt * 1e-9

    def cycle(self) -> float:
        """One pass, then sleep until the next release (or a wake-up), or for `YIELD` if
        saturated; as `Runner.cycle`."""
        self._wake.clear()
        next_release = self.run_pass()
        clock = self.clock
        now = clock.monotonic()
        if next_release > now:
            clock.sleep_until(min(next_release, now + IDLE_WAIT), self._wake)
            self._awake_since = clock.monotonic()
        elif now - self._awake_since > SATURATED:
            self._yields += 1
            clock.sleep_until(now + YIELD)
            self._awake_since = clock.monotonic()
        return next_release
