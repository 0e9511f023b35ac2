"""A fixed-size ring buffer of per-tick telemetry, one numpy column block per signal, and
a session's layout of it (`session_fields`) and row writer (`SessionRow`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from telesar.control.base import Measurement
    from telesar.sim.operator import Operator
    from telesar.sim.rig import Rig

Array = np.ndarray


class Telemetry:
    """Ring buffer of `capacity` ticks. `fields` maps a signal name to its width."""

    def __init__(self, fields: dict[str, int], capacity: int) -> None:
        self.fields = dict(fields)
        self.capacity = capacity
        self._slices: dict[str, slice] = {}
        col = 0
        for name, width in self.fields.items():
            self._slices[name] = slice(col, col + width)
            col += width
        self._buf = np.full((capacity, col), np.nan)
        self._row = np.zeros(col)
        self.count = 0  # total rows ever written
        self._columns: dict[tuple[str, ...], Array] = {}  # `columns`' column indices

    def set(self, name: str, value: Array | float) -> None:
        """Set a signal of the row being built."""
        self._row[self._slices[name]] = value

    @property
    def row(self) -> Array:
        """The row being built (writable): a writer that knows `slot(name)` can fill it
        without a `set` call per signal."""
        return self._row

    def slot(self, name: str) -> slice:
        """The columns of a signal in `row`."""
        return self._slices[name]

    def commit(self) -> None:
        """Store the row being built."""
        self._buf[self.count % self.capacity] = self._row
        self.count += 1

    def clear(self) -> None:
        self._buf[:] = np.nan
        self.count = 0

    def window(self, rows: int | None = None, stride: int = 1) -> dict[str, Array]:
        """The most recent `rows` rows (all stored if None), oldest first, per signal; with
        `stride` > 1 every stride-th of them, ending at the newest."""
        n = min(self.count, self.capacity) if rows is None else min(rows, self.count, self.capacity)
        idx = (np.arange(self.count - n, self.count)[::-1][:: max(1, int(stride))][::-1]) % self.capacity
        block = self._buf[idx]
        return {name: block[:, s].copy() for name, s in self._slices.items()}

    def columns(self, rows: int, names: tuple[str, ...], end: int | None = None) -> Array:
        """The `rows` rows (at most the stored ones) before row `end` (default: the newest),
        oldest first, of the signals `names` side by side (rows x their widths): a copy of
        those columns only, from at most two contiguous runs of the ring."""
        end = self.count if end is None else end
        n = min(rows, end, self.capacity)
        cols = self._columns.get(names)
        if cols is None:
            cols = np.concatenate([np.arange(self._slices[k].start, self._slices[k].stop) for k in names])
            self._columns[names] = cols
        start = (end - n) % self.capacity
        stop = start + n
        if stop <= self.capacity:
            return self._buf[start:stop, cols]
        return np.concatenate([self._buf[start:, cols], self._buf[: stop - self.capacity, cols]])


def session_fields(rig: Rig) -> dict[str, int]:
    """A session's signals and their widths: time [s]; joint q [rad], qd [rad/s], tau
    [N m] of master (_m) and slave (_s); the wrists x_m, x_s (position [m], rotation
    vector [rad]); F_o, F_e filtered and true [N, N m]; the task forces and positions;
    the task error; the operator target (position, rotation vector), swivel [rad], the
    swivel IK's theta3 [rad] and the accelerometer's measured swivel [rad]."""
    nm, ns = rig.master.model.nv, rig.slave.model.nv
    dm, ds = rig.master.task.dim, rig.slave.task.dim
    return {
        "t": 1,
        "q_m": nm,
        "qd_m": nm,
        "tau_m": nm,
        "q_s": ns,
        "qd_s": ns,
        "tau_s": ns,
        "x_m": 6,
        "x_s": 6,
        "F_o": 6,
        "F_e": 6,
        "F_o_true": 6,
        "F_e_true": 6,
        "f_task_m": dm,
        "f_task_s": ds,
        "x_task_m": dm if dm == 1 else 3,
        "x_task_s": ds if ds == 1 else 3,
        "error": dm,
        "target": 6,
        "swivel": 1,
        "theta3": 1,
        "phi_measured": 1,
    }


class SessionRow:
    """Writes one tick's row of `session_fields` into `telemetry` and commits it."""

    def __init__(self, telemetry: Telemetry, rig: Rig) -> None:
        self.telemetry, self.rig = telemetry, rig
        # `write` fills "t", then q_m..target as one block, then the three scalars.
        names = list(telemetry.fields)
        if names[:2] != ["t", "q_m"] or names[-4:] != ["target", "swivel", "theta3", "phi_measured"]:
            raise AssertionError(f"telemetry layout changed: {names}")
        self._block = telemetry.row[telemetry.slot("q_m").start : telemetry.slot("target").stop]

    def write(
        self,
        t: float,
        mm: Measurement,
        sm: Measurement,
        tau_m: Array,
        tau_s: Array,
        op: Operator,
        theta3: float | None,
        phi_measured: float,
    ) -> None:
        rig, row = self.rig, self.telemetry.row
        ms, ss = rig.master, rig.slave
        bm, bs = ms.binding, ss.binding
        dm, ds = bm.world.data, bs.world.data
        i, j = bm.wrist_site, bs.wrist_site
        row[0] = t
        # The signals from q_m to target, in `session_fields` order, in one copy; the
        # wrists x_m, x_s as MuJoCo has them (position, rotation vector).
        np.concatenate(
            (
                mm.q,
                mm.qd,
                tau_m,
                sm.q,
                sm.qd,
                tau_s,
                dm.site_xpos[i],
                pin.log3(dm.site_xmat[i].reshape(3, 3)),
                ds.site_xpos[j],
                pin.log3(ds.site_xmat[j].reshape(3, 3)),
                ms.ft.filter.y,
                -ss.ft.filter.y,
                op.wrench,
                -ss.ft.last_true,
                mm.f_ext,
                sm.f_ext,
                mm.task.x,
                sm.task.x,
                ms.task_error(mm.task, sm.task),
                op.p,
                pin.log3(op.R),
            ),
            out=self._block,
        )
        row[-3] = op.swivel
        row[-2] = np.nan if theta3 is None else theta3
        row[-1] = phi_measured
        self.telemetry.commit()
