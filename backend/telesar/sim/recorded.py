"""What a recording stores of one tick, in two steps: `StateSample` copies the raw numbers
in the stepping thread (a few array copies, ~µs), and `StateSample.payload()` turns them
into the recorded JSON form later, in the recording's writer thread
(`telesar.recording.queued`), so a recording costs the tick a copy, not an encoding.

`Session.record_state()` is `sample(session).payload()`: the replay compares exactly what
the writer stored.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from telesar.sim.session import Session

Array = np.ndarray

#: The telemetry signals a recorded state holds (frames and signs: `telesar.sim.snapshot`).
STATE_SIGNALS = ("q_m", "qd_m", "tau_m", "q_s", "qd_s", "tau_s", "x_m", "x_s", "F_o", "F_e")


@dataclass(frozen=True, slots=True)
class StateSample:
    """One tick's recorded state, as copies: `tick` (the session's running tick count), `t`
    [s] since the last reset, `status`, the telemetry `row` of that tick (None before the
    first tick) with its column `slots`, the head's pan and tilt `q_head` [rad] (None
    without a head) and, per world of the rig, the bodies' poses `bodies` ((xpos (nbody, 3)
    [m], xquat (nbody, 4)) in the world frame; the Foxglove `/tf` channel)."""

    tick: int
    t: float
    status: str
    row: Array | None
    slots: Mapping[str, slice]
    q_head: Array | None
    bodies: tuple[tuple[Array, Array], ...] = ()

    def payload(self) -> dict[str, Any]:
        """The JSON-ready state (`/telesar/state`)."""
        out: dict[str, Any] = {"tick": self.tick, "t": self.t, "status": self.status}
        row = self.row
        for key in STATE_SIGNALS:
            out[key] = [] if row is None else row[self.slots[key]].tolist()
        out["q_head"] = [] if self.q_head is None else self.q_head.tolist()  # pan, tilt [rad]
        return out


def sample(session: Session, bodies: bool = True) -> StateSample:
    """Copy what a recorded state needs of `session` now (call with its lock held or from
    the thread that steps it); `bodies`: also the body poses (for the Foxglove channels)."""
    tl = session.telemetry
    row = tl._buf[(tl.count - 1) % tl.capacity].copy() if tl.count else None
    head = session.head
    return StateSample(
        tick=session.total_ticks,
        t=session.t,
        status=session.status,
        row=row,
        slots=tl._slices,
        q_head=None if head is None else head.q(),
        bodies=tuple((w.data.xpos.copy(), w.data.xquat.copy()) for w in session.rig.worlds) if bodies else (),
    )
