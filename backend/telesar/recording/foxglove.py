"""Foxglove channels of a recording: what Foxglove's 3D and Plot panels show unconfigured.

Uses the message types (and their published protobuf schemas) of the `foxglove-sdk`:
- `/tf` (`foxglove.FrameTransforms`): one transform per MuJoCo body, parent `world`, at the
  recorded state rate. Frames are `<site>/<body>`; the operator site stands at the origin,
  the remote site 1.2 m to its right (-y), as in the 3D viewer. Body poses are MuJoCo's
  xpos [m] and xquat in the site's world frame.
- `/scene` (`foxglove.SceneUpdate`, at the start and after each environment change, which
  replaces the entities by id): every visible geom of the MJCF as a
  primitive on its body's frame (capsules as a cylinder and two spheres; planes as a thin
  floor tile), so the 3D panel draws both arms moving.
- `/joints/master`, `/joints/slave` (`foxglove.JointStates`): q [rad], qd [rad/s] and the
  applied torque [N m] as `effort`, by joint name.
- `/telesar/forces` (JSON): F_o and F_e as named scalars (fx, fy, fz [N], tx, ty, tz [N m];
  frames and signs as in `telesar.sim.session`), which the Plot panel reads by path,
  e.g. `/telesar/forces.F_e.fx`.
Every message carries the recording's timestamp (wall clock at the start + sim time since).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import foxglove.messages as fm
import mujoco
import numpy as np

if TYPE_CHECKING:
    from telesar.sim.rig import Rig
    from telesar.sim.world import World

Array = np.ndarray
_G = mujoco.mjtGeom
_OBJ_BODY = mujoco.mjtObj.mjOBJ_BODY

#: Where each site stands in Foxglove's `world` frame [m] (the 3D viewer's layout).
SITE_OFFSETS = {"operator": (0.0, 0.0, 0.0), "remote": (0.0, -1.2, 0.0), "dual": (0.0, 0.0, 0.0)}
#: Side [m] of the floor tile drawn for an infinite plane.
PLANE_EXTENT = 2.4
#: Quaternion components below this magnitude are written as 0 (no -2.7e-48 noise).
TINY = 1e-12

WRENCH_AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
FORCES_SCHEMA: dict[str, Any] = {
    "title": "telesar.Forces",
    "description": "F_o (operator on the master grip, operator shoulder frame) and F_e (slave on its "
    "environment, slave shoulder frame): force [N], torque [N m]; t is sim time [s].",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "tick": {"type": "integer"},
        **{
            k: {"type": "object", "properties": {a: {"type": "number"} for a in WRENCH_AXES}}
            for k in ("F_o", "F_e")
        },
    },
}


def site_of(world: World) -> str:
    """The frame prefix of a world: operator, remote or dual."""
    if "remote" in world.scene:
        return "remote"
    if "dual" in world.scene:
        return "dual"
    return "operator"


def _clean(x: float) -> float:
    return 0.0 if abs(x) < TINY else float(x)


def timestamp(t_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def body_frame(model: mujoco.MjModel, site: str, body: int) -> str:
    if body == 0:
        return site
    return f"{site}/{mujoco.mj_id2name(model, _OBJ_BODY, body) or f'body{body}'}"


def frame_ids(rig: Rig) -> list[list[str]]:
    """Per world, the frame id of each body (static: compute once per recording)."""
    return [[body_frame(w.model, site_of(w), b) for b in range(w.model.nbody)] for w in rig.worlds]


def transforms(
    rig: Rig,
    t_ns: int,
    frames: list[list[str]] | None = None,
    bodies: tuple[tuple[Array, Array], ...] | None = None,
) -> bytes:
    """`/tf`: every body's pose, and each site's root, as one FrameTransforms message
    (`frames`: `frame_ids(rig)`, computed here if not given; `bodies`: per world the
    (xpos, xquat) copied at the recorded tick, else the worlds' poses now)."""
    ts = timestamp(t_ns)
    out: list[fm.FrameTransform] = []
    poses = bodies or tuple((w.data.xpos, w.data.xquat) for w in rig.worlds)
    for w, frames_w, (pos_w, quat_w) in zip(rig.worlds, frames or frame_ids(rig), poses, strict=True):
        site = site_of(w)
        ox, oy, oz = SITE_OFFSETS[site]
        out.append(
            fm.FrameTransform(
                timestamp=ts,
                parent_frame_id="world",
                child_frame_id=site,
                translation=fm.Vector3(x=ox, y=oy, z=oz),
                rotation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            )
        )
        xpos, xquat = pos_w.tolist(), quat_w.tolist()
        for b in range(1, w.model.nbody):
            (px, py, pz), (qw, qx, qy, qz) = xpos[b], xquat[b]
            out.append(
                fm.FrameTransform(
                    timestamp=ts,
                    parent_frame_id=site,
                    child_frame_id=frames_w[b],
                    translation=fm.Vector3(x=_clean(px), y=_clean(py), z=_clean(pz)),
                    rotation=fm.Quaternion(x=_clean(qx), y=_clean(qy), z=_clean(qz), w=_clean(qw)),
                )
            )
    return bytes(fm.FrameTransforms(transforms=out).encode())


def _pose(pos: Array, quat: Array) -> fm.Pose:
    return fm.Pose(
        position=fm.Vector3(x=_clean(pos[0]), y=_clean(pos[1]), z=_clean(pos[2])),
        orientation=fm.Quaternion(x=_clean(quat[1]), y=_clean(quat[2]), z=_clean(quat[3]), w=_clean(quat[0])),
    )


def _geom_primitives(m: mujoco.MjModel, g: int, prims: dict[str, list[Any]], rgba: Array) -> None:
    gtype, size = int(m.geom_type[g]), m.geom_size[g]
    r, gr, b, a = (float(c) for c in rgba[g])
    if a < 1e-3:
        return  # removed (the wall, weight or partner when off)
    color = fm.Color(r=r, g=gr, b=b, a=a)
    pos, quat = m.geom_pos[g], m.geom_quat[g]
    pose = _pose(pos, quat)
    if gtype == _G.mjGEOM_SPHERE:
        d = 2 * float(size[0])
        prims["spheres"].append(fm.SpherePrimitive(pose=pose, size=fm.Vector3(x=d, y=d, z=d), color=color))
    elif gtype == _G.mjGEOM_ELLIPSOID:
        sx, sy, sz = (2 * float(s) for s in size)
        prims["spheres"].append(fm.SpherePrimitive(pose=pose, size=fm.Vector3(x=sx, y=sy, z=sz), color=color))
    elif gtype in (_G.mjGEOM_CYLINDER, _G.mjGEOM_CAPSULE):
        d, h = 2 * float(size[0]), 2 * float(size[1])
        prims["cylinders"].append(
            fm.CylinderPrimitive(
                pose=pose, size=fm.Vector3(x=d, y=d, z=h), bottom_scale=1.0, top_scale=1.0, color=color
            )
        )
        if gtype == _G.mjGEOM_CAPSULE:  # two end caps along the local z axis
            w, x, y, z = (float(c) for c in quat)
            axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
            for sign in (-1.0, 1.0):
                prims["spheres"].append(
                    fm.SpherePrimitive(
                        pose=_pose(pos + sign * 0.5 * h * axis, quat),
                        size=fm.Vector3(x=d, y=d, z=d),
                        color=color,
                    )
                )
    elif gtype == _G.mjGEOM_BOX:
        sx, sy, sz = (2 * float(s) for s in size)
        prims["cubes"].append(fm.CubePrimitive(pose=pose, size=fm.Vector3(x=sx, y=sy, z=sz), color=color))
    elif gtype == _G.mjGEOM_PLANE:
        prims["cubes"].append(
            fm.CubePrimitive(pose=pose, size=fm.Vector3(x=PLANE_EXTENT, y=PLANE_EXTENT, z=0.001), color=color)
        )


def geom_colors(rig: Rig) -> list[Array]:
    """Per world, a copy of the geoms' rgba: what an environment change alters of the
    scene (the rest of the geometry is fixed), captured when it happens."""
    return [w.model.geom_rgba.copy() for w in rig.worlds]


def scene(rig: Rig, t_ns: int, colors: list[Array] | None = None) -> bytes:
    """`/scene`: one entity per body with its geoms, on the body's frame (`colors`:
    `geom_colors` as captured at the recorded tick; the models' now if None)."""
    ts = timestamp(t_ns)
    entities: list[fm.SceneEntity] = []
    for i, w in enumerate(rig.worlds):
        m, site = w.model, site_of(w)
        rgba = m.geom_rgba if colors is None else colors[i]
        by_body: dict[int, dict[str, list[Any]]] = {}
        for g in range(m.ngeom):
            prims = by_body.setdefault(int(m.geom_bodyid[g]), {"spheres": [], "cylinders": [], "cubes": []})
            _geom_primitives(m, g, prims, rgba)
        for body, prims in sorted(by_body.items()):
            # A body whose geoms are all hidden still gets its (empty) entity: it replaces
            # the one an earlier /scene drew (the wall taken away).
            frame = body_frame(m, site, body)
            entities.append(
                fm.SceneEntity(
                    timestamp=ts,
                    frame_id=frame,
                    id=frame,
                    frame_locked=True,
                    spheres=prims["spheres"],
                    cylinders=prims["cylinders"],
                    cubes=prims["cubes"],
                )
            )
    return bytes(fm.SceneUpdate(entities=entities).encode())


def joint_states(names: list[str], q: list[float], qd: list[float], tau: list[float], t_ns: int) -> bytes:
    """`/joints/<arm>`: position [rad], velocity [rad/s], effort = applied torque [N m]."""
    joints = [
        fm.JointState(name=n, position=float(a), velocity=float(b), effort=float(c))
        for n, a, b, c in zip(names, q, qd, tau, strict=True)
    ]
    return bytes(fm.JointStates(timestamp=timestamp(t_ns), joints=joints).encode())


def forces(state: dict[str, Any]) -> dict[str, Any]:
    """`/telesar/forces`: F_o and F_e by axis name (JSON)."""
    out: dict[str, Any] = {"t": state["t"], "tick": state["tick"]}
    for key in ("F_o", "F_e"):
        values = state.get(key) or [float("nan")] * 6
        out[key] = {a: float(v) for a, v in zip(WRENCH_AXES, values, strict=True)}
    return out


#: Protobuf channels: topic -> the foxglove message class whose schema it uses.
PROTOBUF_TOPICS: dict[str, Any] = {
    "/tf": fm.FrameTransforms,
    "/scene": fm.SceneUpdate,
    "/joints/master": fm.JointStates,
    "/joints/slave": fm.JointStates,
}
