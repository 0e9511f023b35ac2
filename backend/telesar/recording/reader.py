"""Reading telesar MCAP recordings, including ones cut short by a crash."""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Message
from mcap.stream_reader import StreamReader

from telesar.recording.schema import SNAPSHOT_NAME
from telesar.recording.schema import TOPICS as TELESAR_TOPICS


@dataclass
class Recording:
    """The content of a recording. `complete` is False when the file ends without its
    summary (the writer was killed); everything up to the last flushed chunk is here."""

    config: dict[str, Any]
    versions: dict[str, str]
    inputs: list[dict[str, Any]] = field(default_factory=list)
    states: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    complete: bool = False
    snapshot: bytes | None = None  # the session's state at the start (format 2 on)

    @property
    def last_tick(self) -> int:
        ticks = [m["tick"] for m in (*self.states, *self.inputs, *self.events)]
        return max(ticks) if ticks else 0


def read(path: str | Path) -> Recording:
    """Read a recording; tolerates a truncated tail (returns what was flushed)."""
    channels: dict[int, str] = {}
    rec = Recording(config={}, versions={})
    with open(path, "rb") as f:
        reader = StreamReader(f, record_size_limit=1 << 28)
        try:
            for record in reader.records:
                if isinstance(record, Attachment):
                    if record.name == SNAPSHOT_NAME:
                        rec.snapshot = bytes(record.data)
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id)
                    if topic not in TELESAR_TOPICS:
                        continue  # the Foxglove channels (protobuf, derived from the states)
                    msg = json.loads(record.data)
                    if topic == "/telesar/config":
                        rec.config, rec.versions = msg["config"], msg["versions"]
                    elif topic == "/telesar/input":
                        rec.inputs.append(msg)
                    elif topic == "/telesar/state":
                        rec.states.append(msg)
                    elif topic == "/telesar/event":
                        rec.events.append(msg)
            rec.complete = True
        except (McapError, EOFError, ValueError, OSError, KeyError, struct.error):
            rec.complete = False
    if not rec.config:
        raise ValueError(f"{path}: not a telesar recording (no config message)")
    return rec
