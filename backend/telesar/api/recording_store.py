"""The recordings folder: MCAP files of sessions under `<data_dir>/recordings/`, indexed
by JSON sidecars (the routes are in `telesar.api.recordings`).

Each recording `ID.mcap` has a JSON sidecar `ID.json` (written atomically: a temporary
file, then a rename), so the list survives restarts. A recording still marked in progress
when the server starts was cut short by a crash: it is listed as `interrupted` (the writer
flushes every 0.5 s, so everything up to then is readable). Deleting a session or
stopping the server stops and closes its recording cleanly.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from telesar.errors import StateError

if TYPE_CHECKING:
    from telesar.api.manager import ManagedSession

log = logging.getLogger("telesar.api")

State = Literal["recording", "complete", "interrupted"]


@dataclass
class RecordingMeta:
    """What the sidecar holds."""

    id: str
    session: str
    file: str  # the MCAP file's name, in the recordings folder
    started: float  # Unix time [s]
    ended: float | None = None
    state: State = "recording"
    bytes: int = 0
    messages: int | None = None
    seconds: float | None = None  # sim time recorded [s] (set when it stops)
    law: str | None = None  # the law when recording started
    scenario: str | None = None
    note: str | None = None  # why it stopped, when not by a request (a limit)


class RecordingStore:
    """The recordings folder and its index. Thread-safe."""

    def __init__(self, root: Path, max_seconds: float | None = None, max_bytes: int | None = None) -> None:
        self.root = Path(root)
        self.max_seconds = max_seconds  # [s of sim time] per recording (None: no limit)
        self.max_bytes = max_bytes
        self._index: dict[str, RecordingMeta] = {}
        self._active: dict[str, ManagedSession] = {}  # recording id -> its session
        self._lock = threading.Lock()

    # -- the index --------------------------------------------------------------------------
    def load(self) -> None:
        """Read the sidecars; recordings left in progress by a crash become interrupted."""
        if not self.root.is_dir():
            return
        for sidecar in sorted(self.root.glob("*.json")):
            try:
                data = json.loads(sidecar.read_text())
                meta = RecordingMeta(**{k: data[k] for k in RecordingMeta.__dataclass_fields__ if k in data})
            except (OSError, ValueError, TypeError) as exc:
                log.warning("skipping unreadable recording sidecar %s: %r", sidecar, exc)
                continue
            path = self.root / meta.file
            if meta.id != sidecar.stem or Path(meta.file).name != meta.file or not path.is_file():
                log.warning("skipping recording sidecar %s (its file is missing)", sidecar)
                continue
            if meta.state == "recording":
                stat = path.stat()
                meta.state, meta.bytes, meta.ended = "interrupted", stat.st_size, stat.st_mtime
                self._write_sidecar(meta)
            self._index[meta.id] = meta

    def _write_sidecar(self, meta: RecordingMeta) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{meta.id}.", suffix=".tmp", dir=self.root)
        try:
            os.fchmod(fd, 0o644)  # as the MCAP file
            with os.fdopen(fd, "w") as f:
                json.dump(asdict(meta), f, indent=1)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.root / f"{meta.id}.json")
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise

    def path(self, meta: RecordingMeta) -> Path:
        return self.root / meta.file

    def get(self, rec_id: str) -> RecordingMeta | None:
        self.sync()
        return self._index.get(rec_id)

    def list(self) -> list[RecordingMeta]:
        self.sync()
        return sorted(self._index.values(), key=lambda m: (m.started, m.id))

    def sync(self) -> None:
        """Mark complete the recordings whose recorder closed itself (a limit reached)."""
        with self._lock:
            for rec_id, entry in list(self._active.items()):
                rec = entry.session.recorder
                if rec is None or rec.closed:
                    self._finish(entry, rec_id, rec, getattr(rec, "stop_reason", None))

    def _finish(self, entry: ManagedSession, rec_id: str, rec: Any, note: str | None) -> RecordingMeta:
        """Close the books on a stopped recording (with the lock held)."""
        if entry.recording == rec_id:
            entry.recording = None
        entry.handle.invalidate()
        self._active.pop(rec_id, None)
        meta = self._index[rec_id]
        meta.ended = time.time()
        meta.state = "complete"
        meta.note = note
        if rec is not None:
            meta.messages = int(rec.messages)
            meta.seconds = float(rec.seconds)
        with contextlib.suppress(OSError):
            meta.bytes = self.path(meta).stat().st_size
        self._write_sidecar(meta)
        return meta

    def is_active(self, rec_id: str) -> bool:
        return rec_id in self._active

    def size(self, meta: RecordingMeta) -> int:
        """Bytes on disk now (a recording in progress grows)."""
        if meta.state != "recording":
            return meta.bytes
        try:
            return self.path(meta).stat().st_size
        except OSError:
            return 0

    def info(self, meta: RecordingMeta) -> dict[str, Any]:
        return {
            "id": meta.id,
            "session": meta.session,
            "state": meta.state,
            "bytes": self.size(meta),
            "started": meta.started,
            "ended": meta.ended,
            "messages": meta.messages,
            "seconds": self._seconds(meta),
            "law": meta.law,
            "scenario": meta.scenario,
            "note": meta.note,
            "url": f"/api/recordings/{meta.id}",
        }

    def _seconds(self, meta: RecordingMeta) -> float | None:
        """Sim time recorded [s]; a recording in progress: so far."""
        entry = self._active.get(meta.id)
        rec = None if entry is None else entry.session.recorder
        return float(rec.seconds) if rec is not None else meta.seconds

    # -- start, stop, delete (blocking: call from a worker thread) -------------------------------
    def start(self, entry: ManagedSession) -> RecordingMeta:
        """Start recording `entry` (StateError if it already records)."""
        self.sync()
        with self._lock:
            if entry.recording is not None:
                raise StateError(f"session {entry.id!r} is already recording ({entry.recording})")
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            rec_id = f"{stamp}-{secrets.token_hex(4)}"
            meta = RecordingMeta(
                id=rec_id,
                session=entry.id,
                file=f"{rec_id}.mcap",
                started=time.time(),
                law=entry.session.law.name,
                scenario=entry.session.config.scenario,
            )
            self.root.mkdir(parents=True, exist_ok=True)
            # StateError: nothing is written
            entry.session.start_recording(
                str(self.path(meta)), max_seconds=self.max_seconds, max_bytes=self.max_bytes
            )
            try:
                self._write_sidecar(meta)
            except BaseException:
                entry.session.stop_recording()
                with contextlib.suppress(OSError):
                    self.path(meta).unlink()
                raise
            entry.recording = rec_id
            self._index[rec_id] = meta
            self._active[rec_id] = entry
            entry.handle.invalidate()
            return meta

    def stop(self, entry: ManagedSession) -> RecordingMeta | None:
        """Stop and close `entry`'s recording; its meta, or None if it recorded nothing
        through the store (a recording started another way is closed all the same)."""
        with self._lock:
            rec_id, entry.recording = entry.recording, None
            rec = entry.session.stop_recording()
            entry.handle.invalidate()
            if rec_id is None or rec_id not in self._active:
                return None
            return self._finish(entry, rec_id, rec, getattr(rec, "stop_reason", None))

    def delete(self, rec_id: str) -> None:
        with self._lock:
            meta = self._index.get(rec_id)
            if meta is None:
                raise KeyError(rec_id)
            if rec_id in self._active:
                raise StateError(
                    f"recording {rec_id!r} is in progress (session {meta.session!r}); stop it first"
                )
            for p in (self.path(meta), self.root / f"{rec_id}.json"):
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
            del self._index[rec_id]
