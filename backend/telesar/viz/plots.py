"""Live uPlot charts: F_o against F_e (x, y, z and the norm) and the tracking error.

Data come from the session's 1 kHz telemetry, read incrementally (only the rows added
since the last read: `Session.telemetry_since`) and block-averaged to `rate_hz`; each update
replaces the charts' data with the last `seconds`.
"""

from __future__ import annotations

import numpy as np
import viser
from viser.uplot import Axis, Scale, Series

from telesar.control.base import DT
from telesar.sim.session import Session
from telesar.viz.gui import send_prop

Array = np.ndarray

_FIELDS = ("t", "F_o", "F_e", "error")
#: Tick spacings the y axes may use (1-2-5 steps from 0.001 up): on a nearly flat signal
#: uPlot would otherwise pick a spacing below the labels' resolution and print the same
#: label several times (e.g. "0.00" on every tick of a 1e-6 N range).
Y_INCRS = tuple(m * 10.0**e for e in range(-3, 6) for m in (1.0, 2.0, 5.0))
F_O_STROKE = "#ff8c00"
F_E_STROKE = "#dc28a0"


class TelemetryTail:
    """The last `seconds` of some telemetry signals, block-averaged from 1 kHz to `rate_hz`."""

    def __init__(self, session: Session, seconds: float = 6.0, rate_hz: float = 50.0) -> None:
        self.session = session
        self.block = max(1, round(1.0 / (rate_hz * DT)))
        tl = session.telemetry
        self.slices: dict[str, slice] = {}
        col = 0
        for name in _FIELDS:
            self.slices[name] = slice(col, col + tl.fields[name])
            col += tl.fields[name]
        self.capacity = max(2, int(seconds * rate_hz))
        self.data = np.empty((0, col))
        self._partial = np.empty((0, col))
        self._count = 0

    def pull(self) -> bool:
        """Read new telemetry rows; True if the window changed."""
        count, block = self._read()
        if count < self._count:  # the session was reset
            self.clear()
        self._count = count
        if block is None:
            return False
        t = self.slices["t"].start
        last = self._partial if len(self._partial) else self.data
        if len(last) and block[0, t] < last[-1, t]:  # reset, then ticked past the old count
            self.clear()
        raw = np.concatenate([self._partial, block])
        n = (len(raw) // self.block) * self.block
        self._partial = raw[n:]
        if n == 0:
            return False
        means = raw[:n].reshape(-1, self.block, raw.shape[1]).mean(axis=1)
        self.data = np.concatenate([self.data, means])[-self.capacity :]
        return True

    def _read(self) -> tuple[int, Array | None]:
        """(rows written so far, the rows added since the last read as one block of the
        charted signals or None), counted as `Session.telemetry_since` does (a count below
        the last means a reset: the rows since it).

        Read without the session lock: a lock taken from outside closes and reopens the
        C runner's window of ticks (`telesar.engine.crunner.WindowLock`), and the ring is
        only appended to: the rows below `count` are complete (the count is published
        after its rows: by the Python tick, by the C runner when a window closes, at
        least every ~0.25 s of ticks and at every input) and stay so until the ring
        wraps, so at most half the ring (>= 5 s of ticks at 10 s of telemetry) behind the
        count is read. The charts may so trail the status line's sim time by up to a
        window. A reset during the read (the count falls) drops it.
        """
        tl, seen = self.session.telemetry, self._count
        count = tl.count
        new = min(count - (seen if count >= seen else 0), tl.capacity // 2, self.capacity * self.block)
        if new <= 0:
            return count, None
        block = tl.columns(new, _FIELDS, end=count)
        if tl.count < count:  # reset meanwhile: what was read may be cleared rows
            return tl.count, None
        return count, block

    def clear(self) -> None:
        self.data, self._partial = self.data[:0], self._partial[:0]

    def column(self, name: str) -> Array:
        return self.data[:, self.slices[name]]


class Plots:
    """The charts of one session's panel."""

    def __init__(
        self, server: viser.ViserServer, session: Session, seconds: float = 6.0, rate_hz: float = 50.0
    ) -> None:
        self.tail = TelemetryTail(session, seconds, rate_hz)
        self.error_dim = session.telemetry.fields["error"]
        gui = server.gui
        empty = np.zeros(2)
        t_series = Series(label="t [s]")
        scales = {"x": Scale(time=False)}
        self.force: list[viser.GuiUplotHandle] = []
        with gui.add_folder("Forces: F_o vs F_e", order=5):
            for axis in ("x", "y", "z", "|F|"):
                self.force.append(
                    gui.add_uplot(
                        (empty, empty, empty),
                        (
                            t_series,
                            Series(label=f"F_o {axis} [N]", stroke=F_O_STROKE, width=2),
                            Series(label=f"F_e {axis} [N]", stroke=F_E_STROKE, width=2),
                        ),
                        title=f"force {axis} [N]",
                        scales=scales,
                        axes=(Axis(label="sim time [s]"), Axis(label="N", incrs=Y_INCRS)),
                        height=150,
                    )
                )
        with gui.add_folder("Tracking error", order=6):
            if self.error_dim >= 3:
                series = tuple(
                    Series(label=f"e {a} [mm]", stroke=c, width=1.5)
                    for a, c in (("x", "#e03131"), ("y", "#2f9e44"), ("z", "#1971c2"))
                )
                series += (Series(label="|e| [mm]", stroke="#343a40", width=2),)
            else:
                series = (Series(label="e (arc) [mm]", stroke="#343a40", width=2),)
            self.error = gui.add_uplot(
                (empty,) * (1 + len(series)),
                (t_series, *series),
                title="position error X_m - X_s [mm]",
                scales=scales,
                axes=(Axis(label="sim time [s]"), Axis(label="mm", incrs=Y_INCRS)),
                height=170,
            )

    def pull(self) -> bool:
        """Read new telemetry (takes the session lock); True if the charts need a push."""
        return self.tail.pull() and len(self.tail.data) >= 2

    def push(self) -> None:
        """Replace the charts' data with the current window."""
        tail = self.tail
        if len(tail.data) < 2:
            return
        # Fresh contiguous float64 columns (the prop's type): sent without the setter's casts.
        t = np.ascontiguousarray(tail.column("t")[:, 0])
        fo, fe = tail.column("F_o")[:, :3].T.copy(), tail.column("F_e")[:, :3].T.copy()
        for i, h in enumerate(self.force[:3]):
            send_prop(h, "data", (t, fo[i], fe[i]))
        send_prop(self.force[3], "data", (t, np.sqrt((fo * fo).sum(axis=0)), np.sqrt((fe * fe).sum(axis=0))))
        e = 1000.0 * tail.column("error").T
        if self.error_dim >= 3:
            p = e[:3].copy()
            send_prop(self.error, "data", (t, p[0], p[1], p[2], np.sqrt((p * p).sum(axis=0))))
        else:
            send_prop(self.error, "data", (t, e[0].copy()))
