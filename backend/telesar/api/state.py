"""Session snapshots as the JSON bodies of the API (see `schemas.SessionState`)."""

from __future__ import annotations

import time
from pathlib import PurePath
from typing import Any

import numpy as np

from telesar.api.head_schemas import head_dict
from telesar.api.jsonutil import dumpb
from telesar.api.manager import ManagedSession
from telesar.sim.explain import explain
from telesar.sim.snapshot import ArmSnapshot, Snapshot

#: Quaternion components below this magnitude are reported as 0 (a rotation matrix's
#: rounding leaves values like -2.7e-48 that mean nothing and read badly).
TINY = 1e-12


def quat(q: Any) -> list[float]:
    """A quaternion (w, x, y, z) for JSON, with tiny components as 0."""
    values = q.tolist() if isinstance(q, np.ndarray) else [float(x) for x in q]
    if min(map(abs, values)) >= TINY:  # most quaternions (False for a NaN: the path below)
        return values
    return [0.0 if abs(x) < TINY else x for x in values]  # NaN stays (written as null)


def _arm(a: ArmSnapshot) -> dict[str, Any]:
    return {
        "q": a.q.tolist(),
        "qd": a.qd.tolist(),
        "tau": a.tau.tolist(),
        "wrist": {"position": a.position.tolist(), "wxyz": quat(a.wxyz)},
    }


def state_dict(entry: ManagedSession, snap: Snapshot | None = None) -> dict[str, Any]:
    """The state body of a session. Numbers are plain floats, non-finite ones included:
    `telesar.api.jsonutil.dumps` (msgspec) writes those as null, so the body is built
    without a second walk (a stream sends ~1000 of them per second)."""
    s = snap if snap is not None else entry.snapshot()
    env = s.environment
    return {
        "id": entry.id,
        "t": float(s.t),
        "tick": s.tick,
        "status": s.status,
        "fault": s.fault,
        "paused": entry.handle.paused,
        "clock": entry.clock,
        "scenario": entry.request.scenario,
        "axes": entry.request.axes,
        "law": s.law,
        "params": s.params,  # lists of floats already (Session.build_snapshot)
        "master": _arm(s.master),
        "slave": _arm(s.slave),
        "forces": {"operator": s.F_o.tolist(), "environment": s.F_e.tolist()},
        "tracking_error": s.tracking_error.tolist(),
        "operator": {
            "position": s.target_position.tolist(),
            "wxyz": quat(s.target_wxyz),
            "swivel": float(s.swivel),
            "theta3": None if s.theta3 is None else float(s.theta3),
            "goal": {
                "position": s.goal_position.tolist(),
                "wxyz": quat(s.goal_wxyz),
                "swivel": float(s.goal_swivel),
            },
            "q": None if s.operator_q is None else s.operator_q.tolist(),
            "state": s.operator_state,
        },
        "environment": {
            "wall": bool(env.wall),
            "wall_x": float(env.wall_x),
            "forearm_weight": bool(env.forearm_weight),
            "partner": bool(env.partner),
        },
        "saturated": bool(s.saturated),
        "driver": s.driver,
        "recording": None if s.recording is None else PurePath(s.recording).stem,
        "total_ticks": s.total_ticks,
        "runner": entry.handle.stats(),
        "explanations": _explanations(entry, s),
        # network and passivity (issue 10): settings, delay applied, packets lost; energy meters
        "network": s.network,
        "passivity": s.passivity,
        "engine": entry.session.config.engine,
        "head": head_dict(s.head),
    }


#: Age [s] up to which a realtime session's explanations are reused: they say what holds an
#: arm back, for people; a change of status, operator state, law or environment (or, on a
#: manual clock, of the tick) recomputes them at once. (Computing them is ~25 us of Python
#: on a quiet core, several times that beside busy real-time threads, at every stream's rate.)
EXPLAIN_AGE = 0.5


def _explanations(entry: ManagedSession, s: Snapshot) -> list[dict[str, Any]]:
    key = (s.status, s.operator_state, s.law, s.environment, None if entry.clock == "realtime" else s.tick)
    now = time.monotonic()
    kept = entry.explained
    if kept is not None and kept[0] == key and now - kept[1] <= EXPLAIN_AGE:
        return kept[2]
    out = explain(entry.session, s)
    entry.explained = (key, now, out)
    return out


def state_json(entry: ManagedSession, snap: Snapshot) -> bytes:
    """`state_dict` as UTF-8 JSON, shared by every reader of the session (its streams and
    GET .../state) while the snapshot is the same one."""
    paused = entry.handle.paused
    cached = entry.frame
    if cached is not None and cached[0] is snap and cached[1] == paused:
        return cached[2]
    text = dumpb(state_dict(entry, snap))
    entry.frame = (snap, paused, text)
    return text


def info_dict(entry: ManagedSession) -> dict[str, Any]:
    """The summary of a session (`schemas.SessionInfo`)."""
    s = entry.session
    return {
        "id": entry.id,
        "scenario": entry.request.scenario,
        "axes": entry.request.axes,
        "clock": entry.clock,
        "seed": entry.request.seed,
        "law": s.law.name,
        "status": s.status,
        "paused": entry.handle.paused,
        "t": s.t,
        "rtf": entry.handle.stats()["rtf"],
        "created": entry.created,
        "default": entry.default,
        "viewer_url": f"/viewer/{entry.id}/",
        "stream_url": f"/api/sessions/{entry.id}/stream",
        "engine": s.config.engine,
    }
