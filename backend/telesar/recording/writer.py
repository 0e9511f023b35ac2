"""Crash-safe MCAP recording of a session.

The writer finishes a chunk and flushes it to the OS at least every `flush_interval`
seconds of wall-clock time, so after a `kill -9` the file is readable up to the last
flush (the reader tolerates the missing summary). Messages are JSON on the topics of
`telesar.recording.schema`; log times are simulated time [ns].
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import mujoco
import numpy as np
import pinocchio as pin
from mcap.writer import CompressionType, Writer

import telesar
from telesar.recording.schema import FORMAT_VERSION, TOPICS

if TYPE_CHECKING:
    from telesar.sim.session import Session

Array = np.ndarray


def versions() -> dict[str, str]:
    """Versions of the software that produced a run (replay checks them)."""
    return {
        "telesar": telesar.__version__,
        "mujoco": mujoco.__version__,
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "format": str(FORMAT_VERSION),
    }


def _json(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=True, default=_default).encode()


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


class McapRecorder:
    """Writes one recording. Not thread-safe: call from the thread that steps the session."""

    def __init__(
        self,
        path: str | Path,
        config: dict[str, Any],
        flush_interval: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115  (closed in close())
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"telesar {telesar.__version__}")
        self._channels: dict[str, int] = {}
        for topic, schema in TOPICS.items():
            sid = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=_json(schema)
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        self.flush_interval = flush_interval
        self.clock = clock  # [s]; injectable, so a test decides when a flush is due
        self._last_flush = clock()
        self.messages = 0
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self.closed = False
        self.write("/telesar/config", 0, {"config": config, "versions": versions(), "format": FORMAT_VERSION})
        self.flush()

    def write(self, topic: str, tick: int, payload: dict[str, Any]) -> None:
        """Write one message stamped at `tick` (1 ms)."""
        if self.closed:
            return
        t_ns = int(tick) * 1_000_000
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=_json(payload), publish_time=t_ns)
        self.messages += 1
        if self.first_tick is None:
            self.first_tick = tick
        self.last_tick = tick
        if self.clock() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Finish the chunk in progress and hand it to the OS."""
        if not self.closed:
            self._writer.flush()
            self._last_flush = self.clock()

    def close(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if self.closed:
            return
        self._writer.finish()
        self._file.close()
        self.closed = True

    @property
    def bytes(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0


def start_recording(session: Session, path: str | Path) -> McapRecorder:
    """Record `session` to a new MCAP file at `path` (`Session.start_recording`); stop
    with `session.stop_recording()`."""
    return session.start_recording(lambda header: McapRecorder(path, header))
