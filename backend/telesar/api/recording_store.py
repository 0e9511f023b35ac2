"""The recordings folder: MCAP files of sessions under `<data_dir>/recordings/`, indexed
by JSON sidecars (the routes are in `telesar.api.routes.recordings`; the manager starts
and stops recordings, this module only keeps the files and their index).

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
from typing import Any, Literal

from telesar.errors import StateError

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
    seconds: float | None = None  # sim time recorded [s] (so far, while in progress)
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
        return self._index.get(rec_id)

    def list(self) -> list[RecordingMeta]:
        return sorted(self._index.values(), key=lambda m: (m.started, m.id))

    def is_active(self, rec_id: str) -> bool:
        meta = self._index.get(rec_id)
        return meta is not None and meta.state == "recording"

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
            "seconds": meta.seconds,
            "law": meta.law,
            "scenario": meta.scenario,
            "note": meta.note,
            "url": f"/api/recordings/{meta.id}",
        }

    # -- new, add, finish, delete (blocking: call from a worker thread) --------------------------
    def new(self, session_id: str, law: str | None = None, scenario: str | None = None) -> RecordingMeta:
        """The meta of a new recording of `session_id` (not in the index until `add`); the
        folder exists afterwards."""
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        rec_id = f"{stamp}-{secrets.token_hex(4)}"
        self.root.mkdir(parents=True, exist_ok=True)
        return RecordingMeta(
            id=rec_id,
            session=session_id,
            file=f"{rec_id}.mcap",
            started=time.time(),
            law=law,
            scenario=scenario,
        )

    def add(self, meta: RecordingMeta) -> None:
        """Index a recording that has started (its sidecar is written first)."""
        with self._lock:
            self._write_sidecar(meta)
            self._index[meta.id] = meta

    def progress(self, rec_id: str, seconds: float) -> None:
        """The sim time [s] a recording in progress holds so far (shown in the list)."""
        meta = self._index.get(rec_id)
        if meta is not None and meta.state == "recording":
            meta.seconds = seconds

    def finish(
        self, rec_id: str, messages: int | None, seconds: float | None = None, note: str | None = None
    ) -> RecordingMeta | None:
        """Mark a recording whose file was closed complete (`note`: why, if it stopped by
        itself at a limit); None if `rec_id` is not one of the folder's."""
        with self._lock:
            meta = self._index.get(rec_id)
            if meta is None:
                return None
            meta.ended = time.time()
            meta.state = "complete"
            meta.messages = messages
            meta.seconds = seconds if seconds is not None else meta.seconds
            meta.note = note
            with contextlib.suppress(OSError):
                meta.bytes = self.path(meta).stat().st_size
            self._write_sidecar(meta)
            return meta

    def delete(self, rec_id: str) -> None:
        with self._lock:
            meta = self._index.get(rec_id)
            if meta is None:
                raise KeyError(rec_id)
            if meta.state == "recording":
                raise StateError(
                    f"recording {rec_id!r} is in progress (session {meta.session!r}); stop it first"
                )
            for p in (self.path(meta), self.root / f"{rec_id}.json"):
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
            del self._index[rec_id]
