"""Session snapshots as the JSON bodies of the API (see `schemas.SessionState`)."""

from __future__ import annotations

import math
from pathlib import PurePath
from typing import Any

import numpy as np

from telesar.api.head_schemas import head_dict
from telesar.api.jsonutil import array, sanitize
from telesar.api.manager import ManagedSession
from telesar.sim.explain import explain
from telesar.sim.snapshot import ArmSnapshot, Snapshot


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _list(v: Any) -> list[Any]:
    return array(np.asarray(v, dtype=float))


#: Quaternion components below this magnitude are reported as 0 (a rotation matrix's
#: rounding leaves values like -2.7e-48 that mean nothing and read badly).
TINY = 1e-12


def quat(q: Any) -> list[Any]:
    """A quaternion (w, x, y, z) for JSON, with tiny components as 0."""
    a = np.asarray(q, dtype=float)
    return array(np.where(np.abs(a) < TINY, 0.0, a))


def _arm(a: ArmSnapshot) -> dict[str, Any]:
    return {
        "q": array(a.q),
        "qd": array(a.qd),
        "tau": array(a.tau),
        "wrist": {"position": array(a.position), "wxyz": quat(a.wxyz)},
    }


def state_dict(entry: ManagedSession, snap: Snapshot | None = None) -> dict[str, Any]:
    """The state body of a session (NaN as null)."""
    s = snap if snap is not None else entry.snapshot()
    env = s.environment
    # Arrays go through `array` (NaN -> None); scalars through `_num`: no second walk.
    return {
        "id": entry.id,
        "t": _num(s.t),
        "tick": s.tick,
        "status": s.status,
        "fault": s.fault,
        "paused": entry.handle.paused,
        "clock": entry.clock,
        "scenario": entry.request.scenario,
        "axes": entry.request.axes,
        "law": s.law,
        "params": {k: _list(v) for k, v in s.params.items()},
        "master": _arm(s.master),
        "slave": _arm(s.slave),
        "forces": {"operator": array(s.F_o), "environment": array(s.F_e)},
        "tracking_error": array(s.tracking_error),
        "operator": {
            "position": array(s.target_position),
            "wxyz": quat(s.target_wxyz),
            "swivel": _num(s.swivel),
            "theta3": None if s.theta3 is None else _num(s.theta3),
            "goal": {
                "position": array(s.goal_position),
                "wxyz": quat(s.goal_wxyz),
                "swivel": _num(s.goal_swivel),
            },
            "q": None if s.operator_q is None else array(s.operator_q),
            "state": s.operator_state,
        },
        "environment": {
            "wall": bool(env.wall),
            "wall_x": _num(env.wall_x),
            "forearm_weight": bool(env.forearm_weight),
            "partner": bool(env.partner),
        },
        "saturated": bool(s.saturated),
        "driver": s.driver,
        "recording": None if s.recording is None else PurePath(s.recording).stem,
        "total_ticks": s.total_ticks,
        "runner": sanitize(entry.handle.stats()),
        "explanations": sanitize(explain(entry.session, s)),
        # network and passivity (issue 10): settings, delay applied, packets lost; energy meters
        "network": sanitize(s.network),
        "passivity": sanitize(s.passivity),
        "engine": entry.session.config.engine,
        "head": head_dict(s.head),
    }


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
