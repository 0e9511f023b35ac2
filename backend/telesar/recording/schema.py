"""Topics of a telesar recording. Messages are JSON (Foxglove reads the JSON schemas)."""

from __future__ import annotations

from typing import Any

#: Bumped when the layout of a recording changes. 2: the recording starts from a state
#: snapshot (attachment) and holds only the inputs since; log times are wall clock.
FORMAT_VERSION = 2

#: The MCAP attachment holding the session's state at the start (`telesar.sim.state_io`).
SNAPSHOT_NAME = "session_state.npz"
SNAPSHOT_MEDIA_TYPE = "application/x-telesar-session-state"

_VEC = {"type": "array", "items": {"type": "number"}}

TOPICS: dict[str, dict[str, Any]] = {
    "/telesar/config": {
        "title": "telesar.Config",
        "description": "The session configuration, seed and software versions (first message).",
        "type": "object",
    },
    "/telesar/input": {
        "title": "telesar.Input",
        "description": "An input as applied at a tick boundary: operator goal or target, control, environment, "
        "reset, estop. Replaying the inputs at the same ticks reproduces the run.",
        "type": "object",
        "properties": {"tick": {"type": "integer"}, "kind": {"type": "string"}, "data": {"type": "object"}},
    },
    "/telesar/state": {
        "title": "telesar.State",
        "description": "Both arms' joint states [rad, rad/s], applied torques [N m], wrist poses [m], F_o and F_e "
        "[N, N m] (see telesar.sim.snapshot for frames and signs), the head's pan and tilt q_head [rad].",
        "type": "object",
        "properties": {
            "tick": {"type": "integer"},
            "t": {"type": "number"},
            "status": {"type": "string"},
            "q_m": _VEC,
            "qd_m": _VEC,
            "tau_m": _VEC,
            "q_s": _VEC,
            "qd_s": _VEC,
            "tau_s": _VEC,
            "x_m": _VEC,
            "x_s": _VEC,
            "F_o": _VEC,
            "F_e": _VEC,
            "q_head": _VEC,
        },
    },
    # Issue 9: the robot's eyes, when a recording asks for them (telesar.recording.eyes).
    **{
        f"/telesar/eyes/{eye}": {
            "title": "foxglove.CompressedImage",
            "description": f"The {eye} eye of the robot head (MuJoCo offscreen), JPEG, base64 in JSON.",
            "type": "object",
            "properties": {
                "tick": {"type": "integer"},
                "timestamp": {
                    "type": "object",
                    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
                },
                "frame_id": {"type": "string"},
                "format": {"type": "string"},
                "data": {"type": "string", "contentEncoding": "base64"},
            },
        }
        for eye in ("left", "right")
    },
    "/telesar/event": {
        "title": "telesar.Event",
        "description": "Faults, e-stops, limits reached and other status changes.",
        "type": "object",
        "properties": {"tick": {"type": "integer"}, "kind": {"type": "string"}, "reason": {"type": "string"}},
    },
}
