"""A session's input journal: the newest applied inputs with the tick they took effect at
(bounded: a recording starts from a snapshot of the session's state and needs only the
inputs since, so the log does not grow with the session's age), the inputs scheduled for
later ticks (a recording played back) and the recorder the inputs, states and events go to
while recording.

The recorder is given by the caller (`Recorder`, e.g. `telesar.recording.queued.QueuedRecorder`),
so the simulation never depends on how or where a recording is stored. It is called with
the session lock held, from the stepping thread for states: a recorder only copies or
enqueues there (states come as `telesar.sim.recorded.StateSample`, raw copies) and
encodes elsewhere. Payloads handed to it are never changed afterwards.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from telesar.errors import StateError

if TYPE_CHECKING:
    from telesar.sim.recorded import StateSample

#: The newest inputs the log keeps (for tests and debugging; ~0.75 KB an entry).
MAX_INPUT_LOG = 10_000

INPUT_TOPIC = "/telesar/input"
STATE_TOPIC = "/telesar/state"
EVENT_TOPIC = "/telesar/event"


class Recorder(Protocol):
    """Where a recording goes: messages stamped with a tick (1 ms), then `close`. A
    payload is a JSON-ready dict, or on the state topic a `StateSample`."""

    @property
    def path(self) -> Any: ...
    @property
    def messages(self) -> int: ...
    def write(self, topic: str, tick: int, payload: Any) -> None: ...
    def close(self) -> None: ...


R = TypeVar("R", bound=Recorder)

_NONE: tuple[dict[str, Any], ...] = ()


class InputJournal:
    """The input log (the newest `cap` entries), the scheduled inputs and the recorder. Not
    thread-safe: the session calls it with its lock held."""

    def __init__(self, cap: int = MAX_INPUT_LOG) -> None:
        self.cap = cap
        self.entries: deque[dict[str, Any]] = deque(maxlen=cap)  # tick, kind, data
        self.recorder: Recorder | None = None
        self._scheduled: list[dict[str, Any]] = []  # newest tick first

    # -- the log -------------------------------------------------------------------------------
    def log(self, tick: int, kind: str, data: dict[str, Any]) -> None:
        """Log an input applied at `tick` (and record it, while recording)."""
        entry = {"tick": tick, "kind": kind, "data": data}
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
        """StateError unless a recording may start now (a recorder that closed itself at a
        limit counts as stopped)."""
        if self.recorder is not None and not getattr(self.recorder, "closed", False):
            raise StateError(f"already recording to {self.recorder.path}")

    def attach(self, recorder: R, tick: int, state: StateSample | dict[str, Any]) -> R:
        """Start recording to `recorder` (opened with the session's state snapshot): it
        gets `state` at `tick`, then every input and state from here."""
        self.check_recordable()
        recorder.write(STATE_TOPIC, tick, state)
        self.recorder = recorder
        return recorder

    def detach(self) -> Recorder | None:
        """Stop recording; the recorder (not closed), or None."""
        rec, self.recorder = self.recorder, None
        return rec

    def state(self, tick: int, state: StateSample | dict[str, Any]) -> None:
        """A recorded state (raw copies, `Session.record_sample`), while recording."""
        if self.recorder is not None:
            self.recorder.write(STATE_TOPIC, tick, state)

    def event(self, tick: int, kind: str, reason: str) -> None:
        """A status event (fault, e-stop), while recording."""
        if self.recorder is not None:
            self.recorder.write(EVENT_TOPIC, tick, {"tick": tick, "kind": kind, "reason": reason})
