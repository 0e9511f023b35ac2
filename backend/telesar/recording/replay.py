"""Replaying a recording headless: the same configuration and seed, the recorded inputs
applied at the recorded ticks, and the largest deviation from the recorded states."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from telesar.recording import reader
from telesar.recording.writer import versions
from telesar.sim.config import config_from_dict
from telesar.sim.session import Session

#: Signals compared between the recording and the replay, with their units.
COMPARED = {
    "q_m": "rad",
    "q_s": "rad",
    "qd_m": "rad/s",
    "qd_s": "rad/s",
    "tau_m": "N m",
    "tau_s": "N m",
    "F_o": "N",
    "F_e": "N",
    "q_head": "rad",  # the robot head (issue 9); empty without one
}


@dataclass(frozen=True)
class ReplayReport:
    """Largest absolute deviation per signal over all recorded states, and context."""

    path: str
    ticks: int
    states: int
    complete: bool
    deviation: dict[str, float]
    versions_match: bool
    recorded_versions: dict[str, str]

    @property
    def max_deviation(self) -> float:
        return max(self.deviation.values()) if self.deviation else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "ticks": self.ticks,
            "states": self.states,
            "complete": self.complete,
            "deviation": self.deviation,
            "units": COMPARED,
            "max_deviation": self.max_deviation,
            "versions_match": self.versions_match,
            "recorded_versions": self.recorded_versions,
        }


#: Ticks between two progress reports of a replay.
PROGRESS_EVERY = 1000


def start_session(rec: reader.Recording) -> Session:
    """A session at the recording's start: built from its configuration and, when the
    recording has a start snapshot, restored from it (cost independent of the session's
    age); an older recording without one is re-run from the session's creation."""
    session = Session(config_from_dict(rec.config["session"]))
    if rec.snapshot is not None:
        session.restore_state(rec.snapshot)
    return session


def replay(path: str | Path, progress: Callable[[int, int], None] | None = None) -> ReplayReport:
    """Re-run a recording from its start snapshot and compare.

    The recording holds the session's state when recording started, every input applied
    since (stamped with the session's running tick count) and the states at the record
    rate. The replay restores the state and applies the same inputs at the same ticks;
    `progress(done, total)` is called every PROGRESS_EVERY ticks and at the end.
    """
    rec = reader.read(path)
    session = start_session(rec)
    first = session.total_ticks
    by_tick: dict[int, list[dict[str, Any]]] = {}
    for msg in rec.inputs:
        by_tick.setdefault(int(msg["tick"]), []).append(msg)
    states = {int(s["tick"]): s for s in rec.states}
    last = max([*states, *by_tick, first])
    dev = dict.fromkeys(COMPARED, 0.0)
    while session.total_ticks < last:
        for msg in by_tick.get(session.total_ticks, []):
            session.apply_input(msg["kind"], msg["data"])
        session.step(1)
        done = session.total_ticks - first
        if progress is not None and (done % PROGRESS_EVERY == 0 or session.total_ticks == last):
            progress(done, last - first)
        theirs = states.get(session.total_ticks)
        if theirs is not None:
            mine = session.record_state()
            for key in COMPARED:
                a, b = np.asarray(mine.get(key, []), float), np.asarray(theirs.get(key, []), float)
                both = np.isfinite(a) & np.isfinite(b)
                if a.shape == b.shape and both.any():
                    dev[key] = max(dev[key], float(np.max(np.abs(a[both] - b[both]))))
    return ReplayReport(
        path=str(path),
        ticks=last - first,
        states=len(states),
        complete=rec.complete,
        deviation=dev,
        versions_match=rec.versions == versions(),
        recorded_versions=rec.versions,
    )


def playback_session(path: str | Path) -> Session:
    """A session that plays a recording back: at the recording's start (its snapshot), with
    the recorded inputs scheduled from there. Stepped in real time (the console's runner),
    it re-enacts the recorded run."""
    rec = reader.read(path)
    session = start_session(rec)
    start = int(rec.config.get("start_tick", 0))
    session.schedule(rec.inputs)
    if session.total_ticks < start:  # no snapshot: fast-forward from the creation
        session.step(start - session.total_ticks)
    return session
