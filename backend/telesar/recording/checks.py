"""Checking a recording before it is replayed or played back: every bad file gets one class
of error with its own exit code (`telesar replay`) and a one-line message, never a hang.

Exit codes: 0 replayed within tolerance, 1 deviation beyond tolerance, 2 bad command line
or another error, 3 the file cannot be opened, 4 not a telesar recording (not MCAP, or no
configuration message: e.g. cut before its first chunk), 5 invalid content (a configuration,
input or state a telesar recording cannot hold: hand-made or bit-flipped), 6 longer than
the limit (`--max-seconds`, or the server's `max_playback_start_s`).

A file cut short after its first chunk is not an error: it is replayed up to its last
flushed chunk (`Recording.complete` is False).
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

from telesar.control.base import DT
from telesar.recording import reader
from telesar.recording.reader import Recording

#: Input kinds a recording may hold (`Session.apply_input`).
KINDS = frozenset({"goal", "target", "control", "environment", "estop", "reset", "freeze", "damp"})
#: Ticks stepped per check of the cancel flag while fast-forwarding a playback.
FORWARD_CHUNK = 500


class RecordingError(Exception):
    """A recording that cannot be used; `code` is the exit code of its class."""

    code = 2
    label = "bad recording"

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: {self.label}: {reason}")


class UnreadableError(RecordingError):
    code, label = 3, "cannot open the file"


class NotARecordingError(RecordingError):
    code, label = 4, "not a telesar recording"


class BadContentError(RecordingError):
    code, label = 5, "invalid recording content"


class TooLongError(RecordingError):
    code, label = 6, "recording too long"


def _tick(value: Any) -> int | None:
    """A tick count (a non-negative integer), or None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if isinstance(value, float) and (not math.isfinite(value) or value != int(value)):
        return None
    return int(value) if value >= 0 else None


def load(path: str | Path, max_ticks: int) -> Recording:
    """Read and check a recording whose replay may take at most `max_ticks` ticks."""
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as exc:
        raise UnreadableError(path, exc.strerror or type(exc).__name__) from None
    try:
        rec = reader.read(path)
    except ValueError as exc:
        raise NotARecordingError(
            path, "no configuration message" if "config" in str(exc) else str(exc)
        ) from None
    except Exception as exc:  # the MCAP library or a decompressor on a damaged file
        raise NotARecordingError(path, f"unreadable MCAP ({type(exc).__name__})") from None
    config = rec.config
    if not isinstance(config, dict) or not isinstance(config.get("session"), dict):
        raise BadContentError(path, "the configuration has no 'session' object")
    start = _tick(config.get("start_tick", 0))
    if start is None:
        raise BadContentError(path, f"start_tick {config.get('start_tick')!r} is not a tick count")
    try:
        from telesar.sim.config import config_from_dict

        config_from_dict(config["session"])
    except Exception as exc:
        raise BadContentError(path, f"session configuration: {exc}".splitlines()[0][:300]) from None
    last = start
    for i, msg in enumerate(rec.inputs):
        tick = _tick(msg.get("tick")) if isinstance(msg, dict) else None
        if tick is None or msg.get("kind") not in KINDS or not isinstance(msg.get("data"), dict):
            raise BadContentError(
                path, f"input #{i} is not {{tick >= 0, kind in {sorted(KINDS)}, data: {{}}}}"
            )
        last = max(last, tick)
    for i, msg in enumerate(rec.states):
        tick = _tick(msg.get("tick")) if isinstance(msg, dict) else None
        if tick is None:
            raise BadContentError(path, f"state #{i} has no tick count")
        last = max(last, tick)
    if last > max_ticks:
        raise TooLongError(
            path, f"it reaches tick {last} ({last * DT:g} s); the limit is {max_ticks * DT:g} s"
        )
    return rec


def playback(path: str | Path, rec: Recording, stop: threading.Event) -> Any:
    """A session playing `rec` back (see `telesar.recording.replay.playback_session`),
    fast-forwarded in chunks that check `stop` (set: BadContentError "cancelled")."""
    from telesar.sim.config import config_from_dict
    from telesar.sim.session import Session

    try:
        session = Session(config_from_dict(rec.config["session"]))
        session.schedule(rec.inputs)
        left = int(rec.config.get("start_tick", 0))
        while left > 0:
            if stop.is_set():
                raise BadContentError(path, "cancelled: the server is stopping")
            k = min(FORWARD_CHUNK, left)
            session.step(k)
            left -= k
    except RecordingError:
        raise
    except Exception as exc:  # an input or the configuration the session refuses
        raise BadContentError(path, f"{type(exc).__name__}: {exc}".splitlines()[0][:300]) from None
    return session
