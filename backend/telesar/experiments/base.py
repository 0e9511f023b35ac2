"""Running a session headless along a scripted operator motion, and metrics helpers."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from telesar.control.base import DT
from telesar.experiments.motion import Trajectory, Waypoints
from telesar.experiments.result import Series
from telesar.sim import script
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session

Array = np.ndarray
Event = tuple[float, Callable[[Session], object]]


#: Longest batch [ticks] of a scripted run: a fault is reported within it.
_BATCH = 1000


def sample(trajectory: Trajectory, duration: float) -> Array:
    """The targets of `trajectory` at each 1 ms tick of `duration` [s], as operator script
    rows (telesar.sim.script); reusable for every run along the same motion."""
    n = round(duration / DT)
    if isinstance(trajectory, Waypoints):
        return trajectory.rows(n, DT)
    rows = np.empty((n, script.WIDTH))
    for k in range(n):
        h = trajectory(k * DT)
        rows[k] = script.pack(h.p, h.R, h.v, h.w, h.swivel)
    return rows


def run_scripted(
    config: SessionConfig,
    trajectory: Trajectory | Array,
    duration: float,
    events: Sequence[Event] = (),
) -> tuple[Session, dict[str, Array]]:
    """Run `config` for `duration` [s] with the operator target driven by `trajectory` (or
    its `sample`); `events` are (time [s], action) applied once when t reaches them, before
    that tick. Returns the session and its telemetry over the whole run (one row per 1 ms
    tick). The targets go to the session as a script, so the engine runs up to the next
    event (at most `_BATCH` ticks) per call; RuntimeError if the session faults."""
    cfg = replace(config, telemetry_seconds=duration + 0.01)
    s = Session(cfg)
    n = round(duration / DT)
    rows = sample(trajectory, duration) if callable(trajectory) else trajectory
    if rows.shape[0] < n:
        raise ValueError(f"a sampled trajectory of {rows.shape[0]} ticks for a run of {n}")
    pending = sorted(events, key=lambda e: e[0])
    faults: list[float] = []
    s.listeners.append(lambda kind, _data: faults.append(s.t) if kind == "fault" else None)
    k = 0
    while k < n:
        while pending and pending[0][0] <= k * DT + 1e-12:
            pending.pop(0)[1](s)
        end = min(n, k + _BATCH)
        if pending:  # up to the tick the next event is due at
            t_next = pending[0][0]
            end = next((j for j in range(k + 1, end) if t_next <= j * DT + 1e-12), end)
        s.set_operator_script(rows[k:end])
        s.step(end - k)
        if faults:
            raise RuntimeError(f"experiment session faulted at t = {faults[0]:.3f} s: {s.fault}")
        k = end
    return s, s.telemetry.window()


def rms(x: Array) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def norm3(w: Array) -> Array:
    """Row-wise norm of the force part of (n, 6) wrenches [N]."""
    return np.linalg.norm(np.asarray(w)[:, :3], axis=1)


def window(tel: dict[str, Array], t0: float, t1: float) -> Array:
    t = tel["t"][:, 0]
    return (t >= t0) & (t < t1)


def series(
    tel: dict[str, Array],
    signals: dict[str, tuple[str, Callable[[dict[str, Array]], Array]]],
    hz: float = 50.0,
) -> Series:
    """Downsampled time series for plotting at `hz`: `signals` maps a name to its unit and
    the function that computes it from the telemetry."""
    step = max(1, round(1.0 / (hz * DT)))
    return Series(
        t=np.round(tel["t"][::step, 0], 4).tolist(),
        signals={
            name: np.round(np.asarray(fn(tel))[::step], 5).tolist() for name, (_, fn) in signals.items()
        },
        units={name: unit for name, (unit, _) in signals.items()},
    )
