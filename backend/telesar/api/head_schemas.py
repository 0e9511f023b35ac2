"""Bodies of the robot-head API (issue 9) and their JSON form: the head input, the head
state (joint angles, target, eye poses) and the remote scene's description for browsers.

Frames: the slave's shoulder frame (x forward, y left, z up [m]), which is the remote
scene's world frame. Angles [rad]; pan = yaw (positive left), tilt = pitch (positive down).
Eye poses are the MuJoCo cameras: each looks along its own -z with +y up (as OpenGL and
three.js cameras do), orientation (w, x, y, z).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from telesar.api.jsonutil import dumps
from telesar.sim.head import BASELINE_MAX, BASELINE_MIN, HeadSnapshot

if TYPE_CHECKING:
    from telesar.api.manager import ManagedSession

_PI = math.pi


class HeadUpdate(BaseModel):
    """The operator's head orientation (the HMD): `wxyz`, or `yaw` and `pitch`; and/or the
    baseline. Roll is not actuated (dropped)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    wxyz: list[Annotated[float, Field(ge=-2.0, le=2.0)]] | None = Field(
        default=None,
        min_length=4,
        max_length=4,
        description="head orientation (w, x, y, z) in the slave's shoulder frame, identity = "
        "looking ahead, level; 0.5 < |wxyz| < 2, normalised by the server",
    )
    yaw: float | None = Field(default=None, ge=-_PI, le=_PI, description="[rad], positive left, -pi..pi")
    pitch: float | None = Field(
        default=None, ge=-_PI / 2, le=_PI / 2, description="[rad], positive down, -pi/2..pi/2"
    )
    baseline: float | None = Field(
        default=None,
        ge=BASELINE_MIN,
        le=BASELINE_MAX,
        description=f"camera baseline (the screw) [m], {BASELINE_MIN}..{BASELINE_MAX}",
    )
    seq: int | None = Field(
        default=None, ge=0, le=2**53 - 1, description="client sequence number, echoed in head.seq"
    )


class EyeState(BaseModel):
    position: list[float] = Field(description="optical centre [m], slave shoulder frame")
    wxyz: list[float] = Field(description="camera orientation (looks along its -z, +y up)")


class HeadState(BaseModel):
    """The robot head after a tick."""

    q: list[float] = Field(description="pan, tilt [rad]")
    qd: list[float] = Field(description="pan, tilt rates [rad/s]")
    target: list[float] = Field(description="the operator's input clamped to the usable range [rad]")
    setpoint: list[float] = Field(description="the controller's speed-limited set-point [rad]")
    tau: list[float] = Field(description="motor torques [N m]")
    error_deg: float = Field(description="tracking error |target - q| [deg]")
    clamped: bool = Field(description="the input was beyond the head's range")
    holding: bool = Field(description="e-stop / fault brake: the head holds still")
    baseline: float = Field(description="camera baseline [m]")
    fovy: float = Field(description="vertical field of view of each eye [deg]")
    seq: int = Field(description="sequence number of the last applied input")
    left: EyeState
    right: EyeState


def head_dict(h: HeadSnapshot | None) -> dict[str, Any] | None:
    """The JSON form of a head snapshot (`HeadState`)."""
    if h is None:
        return None
    # Python floats: the same arithmetic as numpy's degrees and hypot, without their dispatch.
    (t0, t1), (q0, q1) = h.target.tolist(), h.q.tolist()
    error_deg = math.hypot(math.degrees(abs(t0 - q0)), math.degrees(abs(t1 - q1)))
    return {
        "q": h.q.tolist(),
        "qd": h.qd.tolist(),
        "target": h.target.tolist(),
        "setpoint": h.setpoint.tolist(),
        "tau": h.tau.tolist(),
        "error_deg": error_deg,
        "clamped": h.clamped,
        "holding": h.holding,
        "baseline": h.baseline,
        "fovy": h.fovy,
        "seq": h.seq,
        "left": {"position": h.left.position.tolist(), "wxyz": h.left.wxyz.tolist()},
        "right": {"position": h.right.position.tolist(), "wxyz": h.right.wxyz.tolist()},
    }


_TYPES = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
}


def scene_dict(model: mujoco.MjModel, rgba: np.ndarray) -> dict[str, Any]:
    """The remote scene for a browser renderer: bodies by index, and per geom its body,
    MuJoCo type, size (MuJoCo's: radius / half-length / half-extents [m]), pose in its body
    (position [m], wxyz) and rgba (alpha 0: hidden). Capsules and cylinders lie along their
    local z. Body poses then come with the stream's head frames (`bodies`)."""
    geoms = []
    for g in range(model.ngeom):
        kind = _TYPES.get(int(model.geom_type[g]))
        if kind is None:
            continue
        color = rgba[g].copy()
        mat = int(model.geom_matid[g])
        if mat >= 0 and np.allclose(color, [0.5, 0.5, 0.5, 1.0]):
            color = model.mat_rgba[mat].copy()
        geoms.append(
            {
                "name": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}",
                "body": int(model.geom_bodyid[g]),
                "type": kind,
                "size": [round(float(v), 6) for v in model.geom_size[g]],
                "position": [round(float(v), 6) for v in model.geom_pos[g]],
                "wxyz": [round(float(v), 7) for v in model.geom_quat[g]],
                "rgba": [round(float(v), 4) for v in color],
            }
        )
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(model.nbody)]
    return {"frame": "slave shoulder frame: x forward, y left, z up [m]", "bodies": bodies, "geoms": geoms}


def head_frame(entry: ManagedSession) -> str | None:
    """The stream's `head` message: the head state and the remote bodies' poses (world
    frame; xpos [m] and xquat (w, x, y, z) per body index of GET .../scene), or None."""
    snap = entry.snapshot()
    h = head_dict(snap.head)
    if h is None:
        return None
    xpos, xquat = snap.bodies[entry.session.rig.remote.scene]
    return dumps(
        {
            "type": "head",
            "t": snap.t,
            "tick": snap.tick,
            "status": snap.status,
            "head": h,
            "bodies": {"xpos": xpos.round(6).tolist(), "xquat": xquat.round(7).tolist()},
        }
    )
