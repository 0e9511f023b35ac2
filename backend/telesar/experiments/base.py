"""Running a session headless along a scripted operator motion, and metrics helpers."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from telesar.control.base import DT
from telesar.experiments.motion import Trajectory
from telesar.sim.session import Session, SessionConfig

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


#: Units of series by the suffix of their name (F_o_N -> N), longest suffix first.
UNIT_SUFFIXES = (("_mm", "mm"), ("_rad", "rad"), ("_Nm", "N m"), ("_N", "N"), ("_m", "m"), ("_s", "s"))


def unit_of(name: str) -> str:
    """The unit of a series from its name's suffix ("" if it has none); t is [s]."""
    if name in ("t", "time"):
        return "s"
    return next((u for suffix, u in UNIT_SUFFIXES if name.endswith(suffix)), "")


def series(
    tel: dict[str, Array], names: dict[str, Callable[[dict[str, Array]], Array]], hz: float = 50.0
) -> dict[str, Any]:
    """Downsampled time series for plotting: {"t": [...] (sim time [s]), name: [...],
    "units": {"t": "s", name: unit}} at `hz`; a name ends in its unit (F_o_N)."""
    step = max(1, round(1.0 / (hz * DT)))
    out: dict[str, Any] = {"t": np.round(tel["t"][::step, 0], 4).tolist()}
    for name, fn in names.items():
        out[name] = np.round(np.asarray(fn(tel))[::step], 5).tolist()
    out["units"] = {name: unit_of(name) for name in ("t", *names)}
    return out
