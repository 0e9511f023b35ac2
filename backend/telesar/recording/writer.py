"""Crash-safe MCAP recording of a session.

The writer finishes a chunk and flushes it to the OS at least every `flush_interval`
seconds of wall-clock time, so after a `kill -9` the file is readable up to the last
flush (the reader tolerates the missing summary). Messages are JSON on the topics of
`telesar.recording.schema`, plus the Foxglove channels of `telesar.recording.foxglove`.

Log times are wall-clock [ns]: the Unix time at which the recording started plus the sim
time elapsed since (so a realtime session's recording sits on the real timeline, and a
headless one keeps its exact 1 ms spacing); every message also carries its sim `tick`/`t`.
The recording starts from a snapshot of the session's complete state (an MCAP attachment,
`telesar.sim.state_io`), so replaying it costs what it lasts.

Limits: `max_seconds` of sim time and `max_bytes` of file; past either, the recorder writes
a `limit` event saying which, and closes (`stop_reason`); the session stays as it was.

`McapRecorder` encodes and writes in the thread that calls it. A session's recording
(`telesar.recording.queued.start_recording`) puts it behind `QueuedRecorder`: the stepping
thread only copies the raw numbers into a bounded queue, and a writer thread of the
recording's own encodes and writes them (issue 11: a recording no longer costs the tick
its encoding; issue 12: starting one holds the session lock only for copies).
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
from telesar.recording import foxglove as fox
from telesar.recording.schema import FORMAT_VERSION, SNAPSHOT_MEDIA_TYPE, SNAPSHOT_NAME, TOPICS
from telesar.sim.recorded import StateSample

if TYPE_CHECKING:
    from telesar.sim.rig import Rig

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


def length_reason(max_seconds: float) -> str:
    """Why a recording stopped at its length limit (the `limit` event's reason)."""
    return f"the recording reached its length limit of {max_seconds:g} s (sim time)"


def open_file(path: str | Path) -> IO[bytes]:
    """Create the recording's file (and its folder); OSError if it cannot be written."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return open(p, "wb")


class McapRecorder:
    """Writes one recording. Not thread-safe: call from one thread (a session's recording
    calls it from its writer thread, `telesar.recording.queued`).

    `snapshot`: the session's state blob at the start; `rig`: its worlds and arms, for the
    Foxglove channels (none without it); `max_seconds` [s of sim time], `max_bytes`: the
    limits (None: none); `clock`: Unix time [s], for the log times and for when a flush is
    due (injectable, so a test decides both); `file`: the file, already open (else `path`
    is created); `start_time` [s]: the wall clock of the recording's start (else `clock()`
    now); `colors`: the geoms' colours at the start (`foxglove.geom_colors`; else now)."""

    def __init__(
        self,
        path: str | Path,
        config: dict[str, Any],
        flush_interval: float = 0.5,
        *,
        snapshot: bytes | None = None,
        rig: Rig | None = None,
        max_seconds: float | None = None,
        max_bytes: int | None = None,
        clock: Callable[[], float] = time.time,
        file: IO[bytes] | None = None,
        start_time: float | None = None,
        colors: list[Array] | None = None,
    ) -> None:
        self.path = Path(path)
        self._file: IO[bytes] = file if file is not None else open_file(self.path)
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
        self.rig = rig
        self._frames = fox.frame_ids(rig) if rig is not None else []
        if rig is not None:
            sid = self._writer.register_schema(
                name=fox.FORCES_SCHEMA["title"], encoding="jsonschema", data=_json(fox.FORCES_SCHEMA)
            )
            self._channels["/telesar/forces"] = self._writer.register_channel(
                topic="/telesar/forces", message_encoding="json", schema_id=sid
            )
            schema_ids: dict[str, int] = {}
            for topic, cls in fox.PROTOBUF_TOPICS.items():
                sch = cls.get_schema()
                if sch.name not in schema_ids:
                    schema_ids[sch.name] = self._writer.register_schema(
                        name=sch.name, encoding=sch.encoding, data=bytes(sch.data)
                    )
                self._channels[topic] = self._writer.register_channel(
                    topic=topic, message_encoding="protobuf", schema_id=schema_ids[sch.name]
                )
        self.flush_interval = flush_interval
        self.max_seconds = max_seconds
        self.max_bytes = max_bytes
        self.stop_reason: str | None = None
        self.clock = clock  # [s]; injectable, so a test decides when a flush is due
        self._last_flush = clock()
        self._unflushed = 0  # payload bytes written since the last flush (an upper bound)
        self.messages = 0
        self.first_tick: int | None = int(config.get("start_tick", 0))
        self.last_tick: int | None = None
        self.closed = False
        self.start_time = float(clock() if start_time is None else start_time)
        self._t0_ns = int(self.start_time * 1e9)
        self.write(
            "/telesar/config",
            self.first_tick,
            {"config": config, "versions": versions(), "format": FORMAT_VERSION},
        )
        if snapshot is not None:
            t = self._log_time(self.first_tick)
            self._writer.add_attachment(t, t, SNAPSHOT_NAME, SNAPSHOT_MEDIA_TYPE, snapshot)
        if rig is not None:
            t = self._log_time(self.first_tick)
            self._add("/scene", t, fox.scene(rig, t, colors))
        self.flush()

    def _log_time(self, tick: int) -> int:
        """Wall clock at the start + sim time since [ns]."""
        return self._t0_ns + (int(tick) - (self.first_tick or 0)) * 1_000_000

    def _add(self, topic: str, t_ns: int, data: bytes) -> None:
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=data, publish_time=t_ns)
        self.messages += 1
        self._unflushed += len(data)

    def write(
        self, topic: str, tick: int, payload: dict[str, Any] | StateSample, colors: list[Array] | None = None
    ) -> None:
        """Write one message stamped at `tick` (1 ms); a state (a dict, or a `StateSample`
        whose body poses then give `/tf`) also writes the Foxglove channels; an environment
        input a new `/scene` (`colors`: the geoms' as captured then; else now). Past a
        limit, write the `limit` event and close."""
        if self.closed:
            return
        bodies = None
        if isinstance(payload, StateSample):
            bodies, payload = payload.bodies or None, payload.payload()
        t_ns = self._log_time(tick)
        self._add(topic, t_ns, _json(payload))
        self.last_tick = tick
        if topic == "/telesar/state" and self.rig is not None:
            self._write_foxglove(t_ns, payload, bodies)
        elif topic == "/telesar/input" and payload.get("kind") == "environment" and self.rig is not None:
            self._add(
                "/scene", t_ns, fox.scene(self.rig, t_ns, colors)
            )  # the wall, weight or partner came or went
        self.flush_if_due()
        self._check_limits(tick)

    def flush_if_due(self) -> None:
        """Flush if `flush_interval` of the clock has passed since the last flush."""
        if self._unflushed and self.clock() - self._last_flush >= self.flush_interval:
            self.flush()

    def _write_foxglove(
        self, t_ns: int, state: dict[str, Any], bodies: tuple[tuple[Array, Array], ...] | None
    ) -> None:
        rig = self.rig
        assert rig is not None
        self._add("/tf", t_ns, fox.transforms(rig, t_ns, self._frames, bodies))
        for topic, side, k in (("/joints/master", rig.master, "m"), ("/joints/slave", rig.slave, "s")):
            q = state.get(f"q_{k}") or []
            if len(q) == len(side.model.joint_names):
                self._add(
                    topic,
                    t_ns,
                    fox.joint_states(
                        list(side.model.joint_names), q, state[f"qd_{k}"], state[f"tau_{k}"], t_ns
                    ),
                )
        self._add("/telesar/forces", t_ns, _json(fox.forces(state)))

    def _check_limits(self, tick: int) -> None:
        reason = None
        length = (tick - (self.first_tick or 0)) * 0.001
        if self.max_seconds is not None and length >= self.max_seconds:
            reason = length_reason(self.max_seconds)
        elif self.max_bytes is not None and self._file.tell() + self._unflushed >= self.max_bytes:
            reason = f"the recording reached its size limit of {self.max_bytes} bytes"
        if reason is not None:
            self.stop_reason = reason
            self._add(
                "/telesar/event",
                self._log_time(tick),
                _json({"tick": tick, "kind": "limit", "reason": reason}),
            )
            self.close()

    def flush(self) -> None:
        """Finish the chunk in progress and hand it to the OS."""
        if not self.closed:
            self._writer.flush()
            self._last_flush = self.clock()
            self._unflushed = 0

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

    @property
    def seconds(self) -> float:
        """Sim time recorded so far [s]."""
        if self.last_tick is None or self.first_tick is None:
            return 0.0
        return (self.last_tick - self.first_tick) * 0.001
