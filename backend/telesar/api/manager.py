"""The session manager: creates and deletes sessions and attaches them to the runner, the
viewer hub, the control lock and the recordings folder; starts and stops recordings (the
folder, `RecordingStore`, only keeps the files and their index).

(long because it is the one owner of a session's lifetime: creation off the lock, the
runner pool, viewers, control locks, recordings and their limits, memory return on delete)"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import gc
import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import PurePath
from typing import Any, Protocol

import anyio.to_thread
import numpy as np

from telesar.api import memory
from telesar.api.driving import ControlLock
from telesar.api.recording_store import RecordingMeta, RecordingStore
from telesar.api.schemas import OperatorUpdate, SessionCreate
from telesar.config import Settings
from telesar.errors import ParameterError, StateError
from telesar.recording.queued import QueuedRecorder, start_recording
from telesar.sim.config import Environment, SessionConfig
from telesar.sim.controls import Controls
from telesar.sim.cpu_idle import IdlePolling
from telesar.sim.cpu_split import CpuSplit
from telesar.sim.priority import raise_server_priority
from telesar.sim.runner import Runner, RunnerPool, SessionRunner
from telesar.sim.session import Session
from telesar.sim.snapshot import Snapshot

log = logging.getLogger("telesar.api")

DEFAULT_ID = "default"


class Hub(Protocol):
    """The viewer hub (`telesar.viz.hub.ViewerHub`)."""

    def open(self, session_id: str, session: Session, controls: Controls) -> int: ...
    def close(self, session_id: str) -> None: ...
    def port_of(self, session_id: str) -> int | None: ...
    def stop_all(self) -> None: ...


@dataclass
class ManagedSession:
    """One session as the server holds it."""

    id: str
    session: Session
    handle: SessionRunner
    runner: Runner | None  # its own runner (per_session mode), else None
    request: SessionCreate
    created: float = field(default_factory=time.time)  # Unix time [s]
    default: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)  # serialises edits
    driving: ControlLock = field(init=False)  # the control lock (telesar.api.driving)
    lease_timeout: float = 10.0  # [s] a REST control lease lasts without a write
    frame: tuple[Snapshot, bool, bytes] | None = None  # last stream frame: (snapshot, paused, JSON)
    explained: tuple[Any, float, list[dict[str, Any]]] | None = None  # (key, time, explanations)

    def __post_init__(self) -> None:
        self.driving = ControlLock(self.id, self.lease_timeout, self._driver_changed)

    def _driver_changed(self, holder: str | None) -> None:
        """The control lock changed hands: the holder drives the session (None: nobody;
        the master holds)."""
        if holder is None:
            self.session.detach_driver()
        else:
            self.session.attach_driver(holder)
        self.handle.invalidate()  # attach_driver emits no event

    @property
    def clock(self) -> str:
        return self.handle.clock

    @property
    def recording(self) -> str | None:
        """The id of the recording in progress (the stem of its file), or None. The
        session's recorder is the only record of it."""
        path = self.session.recording_path
        return None if path is None else PurePath(path).stem

    def snapshot(self, max_age: float = 0.005) -> Snapshot:
        """The shared snapshot (taken at most `max_age` [s] ago while the session ticks),
        without waiting for the runner (an event loop calls this)."""
        return self.handle.snapshot(max_age, wait=0.0)

    def set_goal(self, body: OperatorUpdate) -> None:
        """Give the session the operator goal `body`; omitted wxyz / swivel keep the current
        goal's (ParameterError: nothing changes)."""
        with self.lock:
            goal = self.session.operator_goal()
            wxyz = body.wxyz if body.wxyz is not None else goal["wxyz"]
            swivel = body.swivel if body.swivel is not None else goal["swivel"]
            self.session.set_operator_goal(
                np.asarray(body.position),
                np.asarray(wxyz),
                swivel,
                max_speed=body.max_speed,
                ramp_time=body.ramp_time,
            )


def _freeze_heap() -> None:
    """Move every object alive now (modules, the app, models: ~100k objects) out of the
    garbage collector's scans (`gc.freeze`). A full collection of them holds the GIL for
    ~100-200 ms, long enough to stall the runner past its lag limit; sessions made later
    stay collectable (a few hundred tracked objects each)."""
    gc.collect()
    gc.freeze()


def worker_class(settings: Settings) -> Any:
    """The stepping worker's class: the C-core `CRunner` when asked for and built, else
    the Python `Runner`."""
    if settings.runner_core == "c":
        from telesar import engine

        if engine.available():
            from telesar.engine.crunner import CRunner

            return functools.partial(CRunner, isolation=settings.runner_isolation)
        log.warning("runner_core=c but the compiled engine is not built: the Python runner steps")
    return Runner


class SessionManager:
    """All sessions of the process."""

    def __init__(self, settings: Settings, hub: Hub | None = None) -> None:
        self.settings = settings
        self.hub = hub
        self.sessions: dict[str, ManagedSession] = {}
        self.shared = RunnerPool(  # the stepping workers (threads) of the "shared" mode
            settings.runner_workers,
            batch=settings.batch_ticks,
            max_lag=settings.max_lag_s,
            mode=settings.runner,
            priority=settings.runner_priority,
            worker=worker_class(settings),
        )
        self.recordings = RecordingStore(
            settings.recordings_dir, settings.max_recording_seconds, settings.max_recording_bytes
        )
        self._recording_lock = threading.Lock()  # serialises starting and stopping recordings
        self._starting: set[str] = set()  # ids of sessions whose recording is starting
        self._lock = asyncio.Lock()
        self._reserved: set[str] = set()  # ids of sessions being built
        self._sweeper: asyncio.Task[None] | None = None
        self._frozen = False  # heap frozen after the first session
        self.priority: str | None = None  # granted to the server's threads at start
        self.idle = IdlePolling()  # idle cores poll while the runner runs (settings.runner_idle_poll)
        self.cpus = CpuSplit(settings.runner_cpus)  # the workers' CPUs and the others' (checked by _sweep)

    def start(self) -> None:
        """Start the runner, read the recordings index and (inside an event loop) the task
        that expires idle control leases."""
        _freeze_heap()
        # Before the runner threads start: the threads started from here inherit it.
        self.priority = raise_server_priority(self.settings.server_priority, self.settings.server_nice)
        log.info("server threads: %s", self.priority)
        if self.settings.runner_idle_poll:
            log.info("idle cores: %s", self.idle.acquire())
        if self.settings.runner == "shared":
            self.shared.start()
        try:
            self.recordings.load()
        except OSError:
            log.exception("could not read the recordings folder %s", self.recordings.root)
        with contextlib.suppress(RuntimeError):  # no running loop: leases expire on access
            self._sweeper = asyncio.get_running_loop().create_task(self._sweep())

    async def _sweep(self, period: float = 0.25) -> None:
        """Expire idle REST control leases (their holder stops driving: the master holds)
        and lay the threads out over the CPUs for the workers' load (`CpuSplit`)."""
        while True:
            await asyncio.sleep(period)
            for entry in list(self.sessions.values()):
                try:
                    entry.driving.expire()
                except Exception:
                    log.exception("control lock of session %s", entry.id)
            if self.settings.runner == "shared":
                try:
                    self.cpus.update(time.monotonic(), self.shared.busy_s(), self.shared.loop_tids())
                except Exception:
                    log.exception("CPU layout")

    def runners(self) -> list[Runner]:
        if self.settings.runner == "shared":
            return list(self.shared.workers)
        return [e.runner for e in self.sessions.values() if e.runner is not None]

    def workers(self) -> list[dict[str, object]]:
        """Each stepping worker's isolation (a process and its pid, or a thread), sessions
        and priority, for GET /api/health."""
        out: list[dict[str, object]] = []
        for r in self.runners():
            isolation = getattr(r, "isolation", "thread")
            out.append(
                {
                    "name": getattr(r, "name", None),
                    "isolation": isolation,
                    "pid": getattr(r, "pid", None),
                    "isolation_reason": getattr(r, "isolation_reason", None),
                    "sessions": len(r),
                    "priority": getattr(r, "priority", None),
                    "alive": r.alive(),
                }
            )
        return out

    def runner_errors(self) -> list[str]:
        """Why a stepping worker stopped, for each that did (its sessions are faulted)."""
        return [str(d) for r in self.runners() if (d := getattr(r, "died", None)) is not None]

    def load(self) -> float:
        """Fraction of wall time spent stepping (summed over runner threads)."""
        return round(sum(r.load() for r in self.runners()), 4)

    def get(self, session_id: str) -> ManagedSession | None:
        return self.sessions.get(session_id)

    def list(self) -> list[ManagedSession]:
        return list(self.sessions.values())

    async def create(
        self, req: SessionCreate, session_id: str | None = None, default: bool = False
    ) -> ManagedSession:
        """Build a session (ParameterError / UnknownNameError: nothing is created), start
        its clock and open its viewer."""
        env = Environment(**{k: v for k, v in req.environment.model_dump().items() if v is not None})
        config = SessionConfig(
            scenario=req.scenario,
            law=req.law or "impedance",
            params=req.params,
            seed=req.seed,
            axes=req.axes,
            environment=env,
            telemetry_seconds=self._telemetry_seconds(req),
        )
        if req.engine is not None:
            config = replace(config, engine=req.engine)
        return await self.adopt(lambda: Session(config), req, session_id, default)

    def _telemetry_seconds(self, req: SessionCreate) -> float:
        """The telemetry buffer [s] a new session asks for, within the server's limit."""
        limit = self.settings.max_telemetry_seconds
        seconds = (
            req.telemetry_seconds if req.telemetry_seconds is not None else self.settings.telemetry_seconds
        )
        if seconds > limit:
            raise ParameterError(
                "telemetry_seconds", f"{seconds:g} s", f"0 < telemetry_seconds <= {limit:g} s"
            )
        return float(seconds)

    async def adopt(
        self,
        build: Callable[[], Session],
        req: SessionCreate,
        session_id: str | None = None,
        default: bool = False,
    ) -> ManagedSession:
        """Register a session made by `build` (run in a worker thread; it validates), start
        its clock and open its viewer. Also used to play a recording back."""
        async with self._lock:  # held for bookkeeping only: building runs outside it
            if len(self.sessions) + len(self._reserved) >= self.settings.max_sessions:
                raise StateError(f"too many sessions ({self.settings.max_sessions}); delete one first")
            sid = session_id or uuid.uuid4().hex[:8]
            while sid in self.sessions or sid in self._reserved:
                sid = uuid.uuid4().hex[:8]
            self._reserved.add(sid)
        try:
            session = await anyio.to_thread.run_sync(build)
            async with self._lock:
                entry = self._attach(sid, session, req, default)
                self.sessions[sid] = entry
                if not self._frozen:  # the first session imported the models and the viewer
                    _freeze_heap()
                    self._frozen = True
        finally:
            self._reserved.discard(sid)
        if self.hub is not None:
            try:
                from telesar.api.viewer_lock import ViewerControls  # (imports this module)

                controls = ViewerControls(entry)
                await anyio.to_thread.run_sync(self.hub.open, sid, session, controls)
                self._attach_recordings(entry, controls)
            except Exception:
                log.exception("viewer for session %s failed to open", sid)
        return entry

    def _attach_recordings(self, entry: ManagedSession, controls: Any) -> None:
        """Give the session's 3D viewer its Recordings folder (a viewer that has one);
        `controls`: the viewer's `ViewerControls` (its start/stop obey the control lock)."""
        from telesar.api.viewer_recordings import ViewerRecordings

        viewer = getattr(self.hub, "viewer", lambda _sid: None)(entry.id)
        attach = getattr(getattr(viewer, "insight", None), "attach_recordings", None)
        if callable(attach):
            attach(ViewerRecordings(self, entry, asyncio.get_running_loop(), controls))

    def _attach(self, sid: str, session: Session, req: SessionCreate, default: bool) -> ManagedSession:
        runner: Runner | None = None
        if req.clock == "manual":
            handle = SessionRunner(session, "manual", self.settings.runner)
        elif self.settings.runner == "shared":
            handle = self.shared.add(session, "realtime")
        else:
            runner = worker_class(self.settings)(
                name=f"telesar-runner-{sid}",
                batch=self.settings.batch_ticks,
                max_lag=self.settings.max_lag_s,
                mode="per_session",
                priority=self.settings.runner_priority,
            )
            handle = runner.add(session, "realtime")
            runner.start()
        timeout = session.config.operator_timeout * self.settings.lease_factor
        return ManagedSession(sid, session, handle, runner, req, default=default, lease_timeout=timeout)

    async def delete(self, session_id: str) -> None:
        async with self._lock:
            entry = self.sessions.pop(session_id, None)
        if entry is None:
            return
        entry.handle.removed = True  # a step in progress stops at its next chunk (no lock: a flag)
        await anyio.to_thread.run_sync(self._detach, entry)  # waits for that chunk, off the loop
        try:  # nothing recorded is lost: the recording is closed with its summary
            await anyio.to_thread.run_sync(self.stop_recording, entry)
        except Exception:
            log.exception("recording of session %s failed to close", session_id)
        if self.hub is not None:
            try:
                await anyio.to_thread.run_sync(self.hub.close, session_id)
            except Exception:
                log.exception("viewer for session %s failed to close", session_id)
        del entry
        await anyio.to_thread.run_sync(memory.release)  # its cycles freed, the pages back to the OS

    # -- recordings (blocking: call from a worker thread) -------------------------------------
    def start_recording(self, entry: ManagedSession) -> RecordingMeta:
        """Record `entry` to a new file in the recordings folder (StateError if it records
        already; OSError if the folder is not writable: nothing is left behind)."""
        with self._recording_lock:  # bookkeeping only: the history is written outside it
            if entry.recording is not None or entry.id in self._starting:
                raise StateError(
                    f"session {entry.id!r} is already recording ({entry.recording or 'starting'})"
                )
            self._starting.add(entry.id)
        try:
            store = self.recordings
            self._sync_recordings()
            meta = store.new(entry.id, entry.session.law.name, entry.session.config.scenario)
            path = store.path(meta)
            start_recording(entry.session, path, max_seconds=store.max_seconds, max_bytes=store.max_bytes)
            try:
                store.add(meta)
            except BaseException:
                entry.session.stop_recording()
                with contextlib.suppress(OSError):
                    path.unlink()
                raise
            entry.handle.invalidate()
            if entry.handle.removed:  # deleted while starting: close it as a delete would
                return self.stop_recording(entry) or meta
            return meta
        finally:
            with self._recording_lock:
                self._starting.discard(entry.id)

    def stop_recording(self, entry: ManagedSession) -> RecordingMeta | None:
        """Stop and close `entry`'s recording; its meta, or None if it recorded nothing
        the folder knows of (a recording started another way is closed all the same)."""
        with self._recording_lock:
            rec = entry.session.stop_recording()
            entry.handle.invalidate()
            if rec is None:
                return None
            return self._finish(rec)

    async def play_recording(self, rec_id: str) -> ManagedSession:
        """A new realtime session that re-enacts recording `rec_id` from its start snapshot
        (`telesar.recording.replay.playback_session`). KeyError: unknown recording;
        FileNotFoundError: its file is gone; ValueError: it cannot be played back."""
        from telesar.recording import reader
        from telesar.recording.replay import playback_session

        meta = self.recordings.get(rec_id)
        if meta is None:
            raise KeyError(rec_id)
        path = self.recordings.path(meta)
        if not path.exists():
            raise FileNotFoundError(path)
        try:
            cfg = reader.read(path).config["session"]
        except KeyError as exc:
            raise ValueError(f"no {exc} in its configuration") from None
        req = SessionCreate(scenario=cfg["scenario"], law=cfg["law"], seed=cfg["seed"], axes=cfg["axes"])
        return await self.adopt(lambda: playback_session(path), req)

    def _finish(self, rec: Any) -> RecordingMeta | None:
        """The index's record of a closed recorder (its sim time, why it stopped, whether
        the session had to wait for its writer)."""
        return self.recordings.finish(
            PurePath(rec.path).stem,
            int(rec.messages),
            getattr(rec, "seconds", None),
            getattr(rec, "note", None) or getattr(rec, "stop_reason", None),
        )

    def sync_recordings(self) -> None:
        """Bring the recordings index up to date: the sim time of those in progress, and
        those whose recorder stopped by itself at a limit marked complete with the reason
        (blocking: call from a worker thread or a route)."""
        with self._recording_lock:
            self._sync_recordings()

    def _sync_recordings(self) -> None:
        for entry in list(self.sessions.values()):
            rec = entry.session.recorder
            if not isinstance(rec, QueuedRecorder):
                continue
            if rec.closed:
                entry.session.stop_recording()  # detach (closing again is a no-op)
                entry.handle.invalidate()
                self._finish(rec)
            else:
                self.recordings.progress(PurePath(rec.path).stem, float(rec.seconds))

    def _detach(self, entry: ManagedSession) -> None:
        if entry.runner is not None:
            entry.runner.stop()
        else:
            self.shared.remove(entry.handle)
        entry.handle.removed = True

    async def close(self) -> None:
        """Delete every session (closing their recordings) and stop the viewers, the
        runner threads and the lease sweeper."""
        if self._sweeper is not None:
            self._sweeper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._sweeper
            self._sweeper = None
        for sid in list(self.sessions):
            await self.delete(sid)
        if self.hub is not None:
            try:
                await anyio.to_thread.run_sync(self.hub.stop_all)
            except Exception:
                log.exception("viewer hub failed to stop")
        self.shared.stop()
        self.cpus.restore()
        self.idle.release()
