"""Running a session headless along a scripted operator motion, and metrics helpers."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from telesar.control.base import DT
from telesar.experiments.motion import Trajectory
from telesar.experiments.result import Series
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session

Array = np.ndarray
Event = tuple[float, Callable[[Session], object]]


def run_scripted(
    config: SessionConfig, trajectory: Trajectory, duration: float, events: Sequence[Event] = ()
) -> tuple[Session, dict[str, Array]]:
    """Run `config` for `duration` [s] with the operator target driven by `trajectory`;
    `events` are (time [s], action) applied once when t reaches them. Returns the session
    and its telemetry over the whole run (one row per 1 ms tick)."""
    cfg = replace(config, telemetry_seconds=duration + 0.01)
    s = Session(cfg)
    pending = sorted(events, key=lambda e: e[0])
    n = round(duration / DT)
    for k in range(n):
        t = k * DT
        while pending and pending[0][0] <= t + 1e-12:
            pending.pop(0)[1](s)
        h = trajectory(t)
        s.operator.set_target(h.p, h.R, h.v, h.w, h.swivel)
        s.step(1)
        if s.status == "faulted":
            raise RuntimeError(f"experiment session faulted at t = {s.t:.3f} s: {s.fault}")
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
