"""Telemetry as files: CSV and Parquet tables of a session's telemetry window.

One row per kept tick, oldest first; one column per signal component, named `name` for
1-wide signals and `name[i]` otherwise, with its unit: in the CSV header as `name (unit)`,
in Parquet as the field's `unit` metadata (the table's `telesar.units` metadata too).
Numbers are written exactly (CSV: 17 significant digits; Parquet: float64); a missing
value (e.g. theta3 before the swivel IK has run) is `nan` in CSV and NaN in Parquet.
Units and frames are those of `schemas.Telemetry`.
"""

from __future__ import annotations

import io
import json

import numpy as np

Array = np.ndarray

#: The unit of each telemetry signal (6-wide poses and wrenches: translation, rotation).
UNITS: dict[str, str] = {
    "t": "s",
    "q_m": "rad",
    "qd_m": "rad/s",
    "tau_m": "N m",
    "q_s": "rad",
    "qd_s": "rad/s",
    "tau_s": "N m",
    "x_m": "m, rad",
    "x_s": "m, rad",
    "F_o": "N, N m",
    "F_e": "N, N m",
    "F_o_true": "N, N m",
    "F_e_true": "N, N m",
    "f_task_m": "N, N m",
    "f_task_s": "N, N m",
    "x_task_m": "m",
    "x_task_s": "m",
    "error": "m, rad",
    "target": "m, rad",
    "swivel": "rad",
    "theta3": "rad",
    "phi_measured": "rad",
}

MEDIA_TYPES = {"csv": "text/csv", "parquet": "application/vnd.apache.parquet"}


def unit_of(name: str, width: int, i: int) -> str:
    """The unit of component i of a signal ("m, rad" -> m for 0..2, rad for 3..5)."""
    unit = UNITS.get(name, "")
    parts = [u.strip() for u in unit.split(",")]
    if len(parts) == 2 and width == 6:
        return parts[0] if i < 3 else parts[1]
    return parts[0]


def columns(window: dict[str, Array]) -> list[tuple[str, str, Array]]:
    """(column name, unit, values) of every component of every signal."""
    out = []
    for name, a in window.items():
        a = a if a.ndim == 2 else a.reshape(-1, 1)  # (rows, width), also with no rows
        width = a.shape[1]
        for i in range(width):
            col = name if width == 1 else f"{name}[{i}]"
            out.append((col, unit_of(name, width, i), a[:, i]))
    return out


def to_csv(window: dict[str, Array]) -> bytes:
    """A CSV table: header `name (unit)`, then one row per tick."""
    cols = columns(window)
    buf = io.StringIO()
    buf.write(",".join(f"{c} ({u})" if u else c for c, u, _ in cols) + "\n")
    if cols:
        table = np.column_stack([v for _, _, v in cols])
        np.savetxt(buf, table, fmt="%.17g", delimiter=",")
    return buf.getvalue().encode()


def to_parquet(window: dict[str, Array], hz: float) -> bytes:
    """A Parquet table: float64 columns with their unit as field metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(window)
    fields = [pa.field(c, pa.float64(), metadata={"unit": u}) for c, u, _ in cols]
    meta = {"telesar.units": json.dumps({c: u for c, u, _ in cols}), "telesar.hz": repr(float(hz))}
    table = pa.table([pa.array(v, pa.float64()) for _, _, v in cols], schema=pa.schema(fields, metadata=meta))
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()
