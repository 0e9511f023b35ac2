"""A session's recording, written off the stepping thread (issue 11).

`QueuedRecorder` is the `Recorder` a session writes to (`telesar.sim.journal`, under the
session lock). Its `write` only puts the message into a bounded queue: a state arrives as
raw copies (`telesar.sim.recorded.StateSample`), an environment input gets a copy of the
geoms' colours (what it changes of the Foxglove scene). A writer thread of the recording's
own encodes the snapshot, the JSON and the Foxglove messages and writes them
(`telesar.recording.writer.McapRecorder`), flushing a chunk at least every
`flush_interval` seconds even while nothing new comes.

Nothing is lost and memory is bounded: when the queue holds `max_queued` messages or
`max_queued_bytes`, `write` waits for the writer (the session then steps at the writer's
pace, which only a session stepped faster than real time meets) and the wait is reported:
counted (`stalls`, `stalled_s`), logged once, and noted in the recordings list. The writer
takes the whole queue at once, so a wait lasts at most one batch's encoding; a writer that
makes no room for `max_wait` seconds (a stuck disk) would hold the session's lock, so the
recording stops there instead, with a `limit` event and `stop_reason` saying so (everything
queued before is written; an e-stop is never kept waiting for a disk). `close()`
(the session's `stop_recording`, a delete, the server's shutdown on SIGTERM, the
interpreter's exit) writes everything queued, then the summary. The length limit is
applied where the message is queued, at the same tick as the writer applies it, so the
recording counts as stopped at once; the size limit is the writer's (it knows the file).
"""

from __future__ import annotations

import atexit
import logging
import threading
import time
import weakref
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from telesar.recording import foxglove as fox
from telesar.recording.writer import McapRecorder, length_reason, open_file
from telesar.sim.journal import INPUT_TOPIC
from telesar.sim.recorded import StateSample

if TYPE_CHECKING:
    from telesar.sim.rig import Rig
    from telesar.sim.session import Session

log = logging.getLogger("telesar.recording")

Array = np.ndarray

#: Most messages waiting for the writer (~0.3 s of states at 100 Hz: a `kill -9` loses at
#: most that plus the unflushed chunk), and most bytes (eye images are large).
MAX_QUEUED = 32
MAX_QUEUED_BYTES = 32 * 1024 * 1024
#: Longest a write waits for room [s] before the recording stops (the writer is stuck).
MAX_WAIT = 0.5
#: The writer takes what is queued at least this often [s] (sooner once half the queue is
#: full): in batches, so that it hands the GIL to and fro less often than per message.
POLL_S = 0.05

_LIVE: weakref.WeakSet[QueuedRecorder] = weakref.WeakSet()


def _close_all() -> None:
    """At the interpreter's exit: finish every recording still open (nothing queued lost)."""
    for rec in list(_LIVE):
        rec.close()


atexit.register(_close_all)


def _size(payload: Any) -> int:
    """Bytes a queued message holds, roughly."""
    if isinstance(payload, StateSample):
        arrays = [a for pair in payload.bodies for a in pair]
        return 256 + (0 if payload.row is None else payload.row.nbytes) + sum(a.nbytes for a in arrays)
    data = payload.get("data") if isinstance(payload, dict) else None
    return 256 + (len(data) if isinstance(data, str) else 0)


class QueuedRecorder:
    """One session's recording to the MCAP file `path` (see the module docstring).

    `rig`: the session's worlds (Foxglove channels); `max_seconds` [s of sim time],
    `max_bytes`: the limits; `clock`: Unix time [s] (log times, flushes; injectable);
    `max_queued`, `max_queued_bytes`: the queue's bounds; `max_wait` [s]: the longest a
    write waits for room. Opening creates the file (OSError if it cannot be written)."""

    def __init__(
        self,
        path: str | Path,
        *,
        rig: Rig | None = None,
        flush_interval: float = 0.5,
        max_seconds: float | None = None,
        max_bytes: int | None = None,
        clock: Callable[[], float] = time.time,
        max_queued: int = MAX_QUEUED,
        max_queued_bytes: int = MAX_QUEUED_BYTES,
        max_wait: float = MAX_WAIT,
    ) -> None:
        if max_queued < 1 or max_queued_bytes < 1:
            raise ValueError("max_queued and max_queued_bytes must be >= 1")
        self.path = Path(path)
        self._file = open_file(self.path)
        self.rig, self.flush_interval, self.clock = rig, flush_interval, clock
        self.max_seconds, self.max_bytes = max_seconds, max_bytes
        self.max_queued, self.max_queued_bytes, self.max_wait = max_queued, max_queued_bytes, max_wait
        self._wake_at = max(1, max_queued // 2)  # queued messages that wake the writer at once
        self.closed = False  # accepts nothing more (stopped, a limit, a writer error)
        self.error: BaseException | None = None
        self.first_tick = 0
        self.start_time = 0.0
        self.stalls = 0  # writes that waited for room in the queue ...
        self.stalled_s = 0.0  # ... and how long they waited in all [s]
        self.written = 0  # messages the writer has handled
        self.writer_cpu_s = 0.0  # the writer thread's CPU time [s] (once it has ended)
        self._reason: str | None = None
        self._header: dict[str, Any] | None = None
        self._colors: list[Array] | None = None
        self._inner: McapRecorder | None = None
        self._queue: deque[tuple[str, int, Any, list[Array] | None, int]] = deque()
        self._queued_bytes = 0
        self._closing = False
        self._cond = threading.Condition()
        self._opened = threading.Event()
        self._thread = threading.Thread(target=self._run, name="telesar-recording-writer", daemon=True)

    @classmethod
    def start(cls, session: Session, path: str | Path, **options: Any) -> QueuedRecorder:
        """Record `session` (`Session.start_recording`: under its lock only copies are
        made); returns once the writer has put the header into the file."""
        rec = cls(path, rig=session.rig, **options)
        try:
            session.start_recording(rec._begin)
        except BaseException:
            rec._abandon()
            raise
        _LIVE.add(rec)
        rec._thread.start()
        rec._opened.wait()
        if rec._inner is None:  # the header could not be written
            session.stop_recording()
            raise rec.error or OSError(f"cannot write {rec.path}")
        return rec

    def _begin(self, header: dict[str, Any]) -> QueuedRecorder:
        """`open_recorder` of `Session.start_recording` (lock held): keep the header and the
        geoms' colours at the start; no I/O."""
        self._header = header
        self.first_tick = int(header.get("start_tick", 0))
        self.start_time = float(self.clock())
        self._colors = None if self.rig is None else fox.geom_colors(self.rig)
        return self

    def _abandon(self) -> None:
        """The recording never started: close and remove its file."""
        self.closed = True
        self._file.close()
        self.path.unlink(missing_ok=True)

    # -- the producer side (the session's threads, under its lock) ------------------------------
    def write(self, topic: str, tick: int, payload: Any) -> None:
        """Queue one message (see the module docstring); waits while the queue is full."""
        if self.closed:
            return
        colors = None
        if topic == INPUT_TOPIC and self.rig is not None and payload.get("kind") == "environment":
            colors = fox.geom_colors(self.rig)  # the scene as this input left it
        size = _size(payload)
        with self._cond:
            if self._full(size) and not self._wait_for_room(size, tick):
                return  # stopped: the writer made no room (its `limit` event is queued)
            if self.closed:  # the writer failed or hit the size limit meanwhile
                return
            self._queue.append((topic, tick, payload, colors, size))
            self._queued_bytes += size
            if len(self._queue) >= self._wake_at:  # else the writer's poll takes it (fewer GIL handoffs)
                self._cond.notify_all()
        if self.max_seconds is not None and (tick - self.first_tick) * 0.001 >= self.max_seconds:
            # The writer writes the `limit` event at this very message and closes the file.
            self._reason = length_reason(self.max_seconds)
            self.closed = True

    def _full(self, size: int) -> bool:
        q = self._queue
        return len(q) >= self.max_queued or (bool(q) and self._queued_bytes + size > self.max_queued_bytes)

    def _wait_for_room(self, size: int, tick: int) -> bool:
        """Wait (condition held) until the writer has made room: True; counted and
        reported. False if it made none for `max_wait` s: the recording stops at `tick`."""
        if self.stalls == 0:
            log.warning(
                "recording %s: the writer falls behind (queue full); the session waits for it", self.path.name
            )
        self.stalls += 1
        self._cond.notify_all()  # the writer takes the queue now
        t0 = time.monotonic()
        deadline = t0 + self.max_wait
        while self._full(size) and not (self.closed or self._closing):
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self._cond.wait(min(left, 0.1))
        self.stalled_s += time.monotonic() - t0
        if not self._full(size) or self.closed or self._closing:
            return True
        self._reason = (
            f"the recording's writer made no room for {self.max_wait:g} s (a stuck disk?): "
            f"stopped at tick {tick}, everything before it is in the file"
        )
        log.error("recording %s: %s", self.path.name, self._reason)
        event = {"tick": tick, "kind": "limit", "reason": self._reason}
        self._queue.append(("/telesar/event", tick, event, None, 256))  # one over the bound
        self.closed = True
        self._cond.notify_all()
        return False

    # -- the writer thread --------------------------------------------------------------------------
    def _run(self) -> None:
        cpu0 = time.thread_time()
        try:
            try:
                assert self._header is not None
                header, self._header = dict(self._header), None
                saved = header.pop("snapshot", None)
                snapshot = saved if saved is None or isinstance(saved, bytes) else saved.encode()
                inner = McapRecorder(
                    self.path,
                    header,
                    self.flush_interval,
                    snapshot=snapshot,
                    rig=self.rig,
                    max_seconds=self.max_seconds,
                    max_bytes=self.max_bytes,
                    clock=self.clock,
                    file=self._file,
                    start_time=self.start_time,
                    colors=self._colors,
                )
                self._inner = inner
            finally:
                self._opened.set()
            self._drain(inner)
        except BaseException as exc:  # a full disk, a bad payload: reported, never raised into the session
            self._fail(exc)
        finally:
            self.writer_cpu_s = time.thread_time() - cpu0

    def _drain(self, inner: McapRecorder) -> None:
        while True:
            with self._cond:
                if not self._queue and not self._closing:
                    self._cond.wait(POLL_S)  # or woken by a filling queue, a waiting writer, the close
                batch = list(self._queue)
                self._queue.clear()
                self._queued_bytes = 0
                done = self._closing and not batch
                self._cond.notify_all()  # room for waiting writers
            for topic, tick, payload, colors, _ in batch:
                inner.write(topic, tick, payload, colors)
                self.written += 1
                # Hand the GIL back between messages: the stepping thread, returning from
                # its GIL-free C batch, would otherwise wait out the interpreter's 5 ms
                # switch interval behind this thread.
                time.sleep(0)
            if inner.closed and not self.closed:  # the size limit
                self.closed = True
            if done:
                inner.close()
                return
            inner.flush_if_due()  # also while nothing comes (a paused session)

    def _fail(self, exc: BaseException) -> None:
        log.error("recording %s: the writer failed: %r", self.path.name, exc)
        self.error = exc
        self._reason = (
            f"the recording's writer failed ({type(exc).__name__}: {exc}); the file holds what was flushed"
        )
        self.closed = True
        with self._cond:
            self._queue.clear()
            self._cond.notify_all()
        try:
            if self._inner is not None and not self._inner.closed:
                self._inner.close()
            else:
                self._file.close()
        except Exception:  # the file is what it is
            log.exception("recording %s: closing after a failure", self.path.name)

    # -- stopping and what it holds ---------------------------------------------------------------
    def close(self) -> None:
        """Stop accepting, write everything queued and the summary, close the file
        (idempotent; blocks until the writer is done)."""
        self.closed = True
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self._thread.ident is None:  # never started
            if not self._file.closed:
                self._file.close()
        elif self._thread is not threading.current_thread():
            self._thread.join()
        _LIVE.discard(self)

    @property
    def finished(self) -> bool:
        """The file is complete (summary written) or the writer has given up."""
        return self._thread.ident is not None and not self._thread.is_alive()

    @property
    def stop_reason(self) -> str | None:
        """Why the recording stopped by itself (a limit, a writer error), else None."""
        inner = self._inner.stop_reason if self._inner is not None else None
        return self._reason or inner

    @property
    def note(self) -> str | None:
        """For the recordings list: the stop reason, and any wait for the writer."""
        parts = [p for p in (self.stop_reason,) if p]
        if self.stalls:
            parts.append(
                f"the writer fell behind {self.stalls} time(s); the session waited {self.stalled_s:.2f} s "
                "for it (nothing was lost)"
            )
        return "; ".join(parts) or None

    @property
    def messages(self) -> int:
        return 0 if self._inner is None else self._inner.messages

    @property
    def seconds(self) -> float:
        """Sim time written so far [s]."""
        return 0.0 if self._inner is None else self._inner.seconds

    @property
    def bytes(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0

    @property
    def queued(self) -> int:
        """Messages waiting for the writer now."""
        return len(self._queue)


def start_recording(session: Session, path: str | Path, **options: Any) -> QueuedRecorder:
    """Record `session` to a new MCAP file at `path` (`Session.start_recording`), from a
    snapshot of its state, with the Foxglove channels of its rig, written by a thread of
    the recording's own (`telesar.recording.queued.QueuedRecorder`); `options`: the limits
    (`max_seconds`, `max_bytes`), `clock` and the queue's bounds. OSError (nothing left
    behind) if the file cannot be created. Returns once the file holds the header. Stop
    with `session.stop_recording()` (which writes everything queued, then the summary)."""
    return QueuedRecorder.start(session, path, **options)
