"""A session's input journal: every applied input with the tick it took effect at (which
makes a run replayable), the inputs scheduled for later ticks (a recording played back)
and the recorder the inputs, states and events go to while recording.

The recorder is given by the caller (`Recorder`, e.g. `telesar.recording.writer.McapRecorder`),
so the simulation never depends on how or where a recording is stored.
"""

from __future__ import annotations

from typing import Any, Protocol, TypeVar

from telesar.errors import StateError

#: Input-log length beyond which a session stops logging (and can no longer be recorded
#: replayably): ~0.75 KB an entry, so <= ~190 MB, 3.5 h of a gizmo at 20 Hz.
MAX_INPUT_LOG = 250_000

INPUT_TOPIC = "/telesar/input"
STATE_TOPIC = "/telesar/state"
EVENT_TOPIC = "/telesar/event"


class Recorder(Protocol):
    """Where a recording goes: messages stamped with a tick (1 ms), then `close`."""

    @property
    def path(self) -> Any: ...
    @property
    def messages(self) -> int: ...
    def write(self, topic: str, tick: int, payload: dict[str, Any]) -> None: ...
    def close(self) -> None: ...


R = TypeVar("R", bound=Recorder)

_NONE: tuple[dict[str, Any], ...] = ()


class InputJournal:
    """The input log (at most `cap` entries: past that it is dropped and the session is no
    longer `replayable`), the scheduled inputs and the recorder. Not thread-safe: the
    session calls it with its lock held."""

    def __init__(self, cap: int = MAX_INPUT_LOG) -> None:
        self.cap = cap
        self.entries: list[dict[str, Any]] = []  # every applied input: tick, kind, data
        self.replayable = True
        self.recorder: Recorder | None = None
        self._scheduled: list[dict[str, Any]] = []  # newest tick first

    # -- the log -------------------------------------------------------------------------------
    def log(self, tick: int, kind: str, data: dict[str, Any]) -> None:
        """Log an input applied at `tick` (and record it, while recording)."""
        entry = {"tick": tick, "kind": kind, "data": data}
        if self.replayable:
            if len(self.entries) >= self.cap:
                self.replayable = False
                self.entries.clear()
            else:
                self.entries.append(entry)
        if self.recorder is not None:
            self.recorder.write(INPUT_TOPIC, tick, entry)

    # -- scheduled inputs -----------------------------------------------------------------------
    def schedule(self, inputs: list[dict[str, Any]]) -> None:
        """Inputs ({"tick", "kind", "data"}) to apply when the session reaches their tick."""
        self._scheduled = sorted([*self._scheduled, *inputs], key=lambda m: int(m["tick"]), reverse=True)

    def due(self, tick: int) -> tuple[dict[str, Any], ...] | list[dict[str, Any]]:
        """The scheduled inputs due by `tick`, oldest first (removed from the schedule)."""
        s = self._scheduled
        if not s or int(s[-1]["tick"]) > tick:
            return _NONE
        out = []
        while s and int(s[-1]["tick"]) <= tick:
            out.append(s.pop())
        return out

    # -- the recorder ----------------------------------------------------------------------------
    def check_recordable(self) -> None:
        """StateError unless a recording may start now."""
        if self.recorder is not None:
            raise StateError(f"already recording to {self.recorder.path}")
        if not self.replayable:
            raise StateError("the input log overflowed: this session can no longer be recorded replayably")

    def attach(self, recorder: R, tick: int, state: dict[str, Any]) -> R:
        """Start recording to `recorder`: it gets the whole input log, then `state` at `tick`."""
        self.check_recordable()
        for entry in self.entries:
            recorder.write(INPUT_TOPIC, entry["tick"], entry)
        recorder.write(STATE_TOPIC, tick, state)
        self.recorder = recorder
        return recorder

    def detach(self) -> Recorder | None:
        """Stop recording; the recorder (not closed), or None."""
        rec, self.recorder = self.recorder, None
        return rec

    def state(self, tick: int, state: dict[str, Any]) -> None:
        if self.recorder is not None:
            self.recorder.write(STATE_TOPIC, tick, state)

    def event(self, tick: int, kind: str, reason: str) -> None:
        """A status event (fault, e-stop), while recording."""
        if self.recorder is not None:
            self.recorder.write(EVENT_TOPIC, tick, {"tick": tick, "kind": kind, "reason": reason})
