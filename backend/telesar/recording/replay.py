"""Replaying a recording headless: the same configuration and seed, the recorded inputs
applied at the recorded ticks, and the largest deviation from the recorded states."""

from __future__ import annotations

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


def replay(path: str | Path) -> ReplayReport:
    """Re-run a recording from its session's creation and compare.

    A recording holds every input since the session was created (or last reset), stamped
    with the session's running tick count when the input was applied, and the states from
    the moment recording started. The replay applies the same inputs at the same ticks.
    """
    rec = reader.read(path)
    session = Session(config_from_dict(rec.config["session"]))
    by_tick: dict[int, list[dict[str, Any]]] = {}
    for msg in rec.inputs:
        by_tick.setdefault(int(msg["tick"]), []).append(msg)
    states = {int(s["tick"]): s for s in rec.states}
    last = max([*states, *by_tick, 0])
    dev = dict.fromkeys(COMPARED, 0.0)
    while session.total_ticks < last:
        for msg in by_tick.get(session.total_ticks, []):
            session.apply_input(msg["kind"], msg["data"])
        session.step(1)
        theirs = states.get(session.total_ticks)
        if theirs is not None:
            mine = session.record_state()
            for key in COMPARED:
                a, b = np.asarray(mine[key], float), np.asarray(theirs[key], float)
                both = np.isfinite(a) & np.isfinite(b)
                if a.shape == b.shape and both.any():
                    dev[key] = max(dev[key], float(np.max(np.abs(a[both] - b[both]))))
    return ReplayReport(
        path=str(path),
        ticks=last,
        states=len(states),
        complete=rec.complete,
        deviation=dev,
        versions_match=rec.versions == versions(),
        recorded_versions=rec.versions,
    )


def playback_session(path: str | Path) -> Session:
    """A session that plays a recording back: built from its configuration, fast-forwarded
    (headless) to where the recording started, with the recorded inputs scheduled from
    there. Stepped in real time (the console's runner), it re-enacts the recorded run."""
    rec = reader.read(path)
    session = Session(config_from_dict(rec.config["session"]))
    start = int(rec.config.get("start_tick", 0))
    session.schedule(rec.inputs)
    if start:
        session.step(start)
    return session
