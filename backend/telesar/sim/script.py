"""A scripted operator target handed to the tick ahead of time (experiments, scripts).

Stepping one tick per call to set the target each tick costs more than the tick itself on
the compiled engine. A script gives the targets of many ticks at once: row i is the
`Operator.set_target` of tick `first + i` (its `total_ticks`), applied at the start of that
tick after its due inputs, by the Python tick (`apply`) and the compiled one (ts_tick.c)
alike. Layout of a row (`WIDTH` doubles, shoulder frame of the master): target position
p [m] (3), rotation R (9, row-major), velocity v [m/s] (3), angular velocity w [rad/s] (3),
swivel [rad], swivel rate [rad/s]. A script is not logged as inputs (as `Operator.set_target`
called directly is not) and is not part of a saved state.
"""

from __future__ import annotations

import numpy as np

from telesar.errors import ParameterError
from telesar.sim.operator import Operator

Array = np.ndarray

WIDTH = 20


def pack(p: Array, R: Array, v: Array, w: Array, swivel: float = 0.0, swivel_rate: float = 0.0) -> Array:
    """One row from a target's parts (units as the module says)."""
    row = np.empty(WIDTH)
    row[0:3], row[3:12], row[12:15], row[15:18] = p, np.asarray(R).ravel(), v, w
    row[18], row[19] = swivel, swivel_rate
    return row


class OperatorScript:
    """Rows of targets (n, WIDTH) for the ticks first, first + 1, ... first + n - 1."""

    def __init__(self, first: int, rows: Array) -> None:
        data = np.ascontiguousarray(rows, dtype=np.float64)  # the C tick reads it in place
        if data.ndim != 2 or data.shape[1] != WIDTH:
            raise ParameterError("rows", f"shape {np.shape(rows)}", f"(n, {WIDTH}) targets, one per tick")
        if not np.all(np.isfinite(data)):
            raise ParameterError("rows", "not all finite", "finite targets")
        self.first, self.rows = first, data
        self.end = first + len(data)

    def apply(self, operator: Operator, tick: int) -> None:
        """Set the target of tick `tick` (nothing outside the script's ticks)."""
        i = tick - self.first
        if 0 <= i < len(self.rows):
            r = self.rows[i]
            operator.set_target(r[0:3], r[3:12].reshape(3, 3), r[12:15], r[15:18], float(r[18]), float(r[19]))
