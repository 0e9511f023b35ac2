"""MJCF worlds drawn in viser: one frame per body, one mesh per geom.

Each MuJoCo world goes under a root frame (`/operator`, `/remote` or `/dual`) that may be
offset [m] so that the operator site and the remote site stand side by side. Body frames
are flat children of the root (`/<root>/<body>`) and take the body's world pose
(xpos, xquat) from a `Snapshot`; each geom is a child of its body's frame
(`/<root>/<body>/<geom>`) with its static local pose. Geoms of the world body hang on the
root. viser has no capsule primitive, so every solid geom is a trimesh mesh; planes are
grids. A geom whose rgba alpha is 0 (the removed wall, weight or partner) is hidden.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
import viser
import viser._messages as vm

from telesar.viz import wire

Array = np.ndarray

#: Pose change [m] or quaternion-component change below which a body is not re-sent:
#: 10 um (and ~1e-3 deg), a hundredth of a pixel at a viewer's distance. (1e-7 re-sent
#: the bodies of a resting arm for its sub-micrometre creep: a fifth of a frame's cost.)
POSE_TOLERANCE = 1e-5
#: The same for a drag's response frame: the slave's first motion after a goal step is
#: well below POSE_TOLERANCE for tens of ms (0.3 um 3 ms after a 2 cm step under the
#: paper's impedance), and that frame is there to show that it moved at all.
RESPONSE_TOLERANCE = 1e-7
#: Side [m] of the grid drawn for an infinite plane (MJCF size 0).
PLANE_EXTENT = 2.4
#: Alpha below which a geom counts as removed.
HIDDEN_ALPHA = 1e-3

_G = mujoco.mjtGeom


def geom_mesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    """The surface of geom `g` in its own frame [m], or None for planes and unknown types.

    MuJoCo conventions: capsule and cylinder along local z with size (radius, half-length),
    box size = half-extents, ellipsoid size = semi-axes.
    """
    gtype, size = int(model.geom_type[g]), model.geom_size[g]
    if gtype == _G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=float(size[0]))
    if gtype == _G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2.0 * float(size[1]), radius=float(size[0]), count=[16, 16])
    if gtype == _G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=float(size[0]), height=2.0 * float(size[1]), sections=24)
    if gtype == _G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size)
    if gtype == _G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
        return mesh
    if gtype == _G.mjGEOM_MESH and model.geom_dataid[g] >= 0:
        m = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        return trimesh.Trimesh(
            model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy(), process=False
        )
    return None


def geom_rgba(model: mujoco.MjModel, g: int) -> Array:
    """The geom's colour (r, g, b, a in 0..1): its own rgba, or its material's when it
    has a material and the default rgba."""
    rgba = model.geom_rgba[g].copy()
    mat = int(model.geom_matid[g])
    if mat >= 0 and np.allclose(rgba, [0.5, 0.5, 0.5, 1.0]):
        rgba = model.mat_rgba[mat].copy()
    return rgba


def _name(model: mujoco.MjModel, kind: mujoco.mjtObj, i: int, fallback: str) -> str:
    return mujoco.mj_id2name(model, kind, i) or f"{fallback}{i}"


def _rgb(rgba: Array) -> tuple[int, int, int]:
    r, g, b = (round(255 * float(np.clip(c, 0.0, 1.0))) for c in rgba[:3])
    return r, g, b


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product of (w, x, y, z) quaternions, broadcast over leading axes."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_rotate(q: Array, v: Array) -> Array:
    """Rotate vector(s) v by unit quaternion(s) q (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


class PoseSender:
    """Per-frame pose updates of scene nodes, cheaper than the handles' setters.

    The setters cast, compare with `np.allclose` (dropping changes under ~1e-5 relative) and
    queue a message, ~3x the cost of the message alone; at ~40 poses per frame that is most
    of a frame. With viser 1.1.1's `SceneApi._queue_scene_message` this queues the same
    `SetPositionMessage` / `SetOrientationMessage` the setters would (owner-stamped, so the
    persistent buffer and late joiners see the same state) and keeps the handle's pose in
    step; without it, it falls back to the public setters. Callers filter unchanged poses.

    One sender per server (`of`); inside `batch()` (the frame thread's frame) the messages
    are collected and queued together at its end (`telesar.viz.wire.push_scene_updates`).
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self._scene = server.scene
        self._queue = getattr(server.scene, "_queue_scene_message", None)
        self._pending: list[vm.Message] | None = None

    @classmethod
    def of(cls, server: viser.ViserServer) -> PoseSender:
        """The server's sender (made on first use)."""
        sender = getattr(server, "_telesar_poses", None)
        if sender is None:
            sender = cls(server)
            server._telesar_poses = sender
        return sender

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Collect the poses sent inside and queue them at once at the end (one thread:
        the frame thread; a nested batch joins the outer one)."""
        if self._pending is not None or self._queue is None:
            yield
            return
        self._pending = []
        try:
            yield
        finally:
            pending, self._pending = self._pending, None
            if pending:
                wire.push_scene_updates(self._scene, pending)

    def _put(self, message: vm.Message) -> None:
        if self._pending is not None:
            self._pending.append(message)
        else:
            assert self._queue is not None
            self._queue(message)

    def send(
        self,
        handle: viser.SceneNodeHandle,
        position: Sequence[float] | Array | None = None,
        wxyz: Sequence[float] | Array | None = None,
    ) -> None:
        """Set a node's position [m] and/or orientation (w, x, y, z) in its parent frame."""
        impl = getattr(handle, "_impl", None)
        if self._queue is None or impl is None:
            if position is not None:
                handle.position = np.asarray(position, dtype=float)
            if wxyz is not None:
                handle.wxyz = np.asarray(wxyz, dtype=float)
            return
        if position is not None:
            p = (float(position[0]), float(position[1]), float(position[2]))
            impl.position[:] = p
            self._put(vm.SetPositionMessage(impl.name, p))
        if wxyz is not None:
            q = (float(wxyz[0]), float(wxyz[1]), float(wxyz[2]), float(wxyz[3]))
            impl.wxyz[:] = q
            self._put(vm.SetOrientationMessage(impl.name, q))


@dataclass
class _GeomNode:
    geom: int
    handle: viser.SceneNodeHandle
    alpha: float  # the alpha last shown


class WorldView:
    """One MuJoCo world in the scene under `root`, offset by `offset` [m].

    `model` is read only at build time (geometry is static); poses and alphas are passed in.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        root: str,
        offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
        label: str | None = None,
        key: str = "",
    ) -> None:
        self.server = server
        self.key = key  # the world's key in Snapshot.bodies
        self.model = model
        self.root = root
        self.offset = np.asarray(offset, dtype=float)
        scene = server.scene
        scene.add_frame(root, show_axes=False, position=self.offset)
        if label:
            scene.add_label(f"{root}/label", label, position=(0.0, 0.0, 0.55), anchor="bottom-center")
        self.body_names = [_name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body") for b in range(model.nbody)]
        self.frames: dict[int, viser.FrameHandle] = {}
        for b in range(1, model.nbody):
            self.frames[b] = scene.add_frame(f"{root}/{self.body_names[b]}", show_axes=False)
        self.geoms: list[_GeomNode] = []
        for g in range(model.ngeom):
            node = self._add_geom(g)
            if node is not None:
                self.geoms.append(node)
        self.poses = PoseSender.of(server)
        self._pose = np.full((model.nbody, 7), np.nan)  # (xpos, xquat) of each body as sent
        self._shown = np.ones(model.nbody, dtype=bool)  # bodies with a visible geom

    def node_name(self, body: int) -> str:
        """Scene name of body `body`'s frame (the root for the world body)."""
        return self.root if body == 0 else f"{self.root}/{self.body_names[body]}"

    def _add_geom(self, g: int) -> _GeomNode | None:
        m = self.model
        body = int(m.geom_bodyid[g])
        name = f"{self.node_name(body)}/{_name(m, mujoco.mjtObj.mjOBJ_GEOM, g, 'geom')}"
        rgba = geom_rgba(m, g)
        alpha = float(rgba[3])
        pose = {
            "position": m.geom_pos[g].copy(),
            "wxyz": m.geom_quat[g].copy(),
            "visible": alpha > HIDDEN_ALPHA,
        }
        scene = self.server.scene
        if int(m.geom_type[g]) == _G.mjGEOM_PLANE:
            sx, sy = (float(s) for s in m.geom_size[g][:2])
            handle: viser.SceneNodeHandle = scene.add_grid(
                name,
                width=2 * sx if sx > 0 else PLANE_EXTENT,
                height=2 * sy if sy > 0 else PLANE_EXTENT,
                cell_size=0.1,
                section_size=0.5,
                plane_color=_rgb(rgba),
                plane_opacity=0.25,
                **pose,
            )
            return _GeomNode(g, handle, alpha)
        mesh = geom_mesh(m, g)
        if mesh is None:
            return None
        handle = scene.add_mesh_simple(
            name,
            np.asarray(mesh.vertices, dtype=np.float32),
            np.asarray(mesh.faces, dtype=np.uint32),
            color=_rgb(rgba),
            opacity=None if alpha >= 1.0 else max(alpha, HIDDEN_ALPHA),
            **pose,
        )
        return _GeomNode(g, handle, alpha)

    def set_poses(self, xpos: Array, xquat: Array, tolerance: float = POSE_TOLERANCE) -> int:
        """Move the body frames to the world poses (nbody x 3 [m], nbody x 4 wxyz) of a
        snapshot; only bodies that moved by more than `tolerance` since they were last sent
        are sent. Returns how many were sent."""
        pose = np.concatenate((xpos, xquat), axis=1)
        # A body moved if any component changed by more than the tolerance; a NaN (never
        # sent, or to be re-sent) compares False, so it counts as moved.
        moved = ~(np.abs(pose - self._pose) <= tolerance).all(axis=1)
        moved &= self._shown
        moved[0] = False
        idx = np.flatnonzero(moved)
        if not len(idx):
            return 0
        sent = pose[idx]
        self._pose[idx] = sent
        send, frames = self.poses.send, self.frames
        for b, row in zip(idx.tolist(), sent.tolist(), strict=True):
            send(frames[b], row[:3], row[3:])
        return len(idx)

    def refresh_alpha(self, alpha: Array) -> None:
        """Show or hide geoms by rgba alpha (ngeom,): 0 hides (a removed wall, weight or
        partner), otherwise the geom is shown with that opacity. Bodies with nothing visible
        are not moved until something on them shows."""
        shown = np.zeros(self.model.nbody, dtype=bool)
        for node in self.geoms:
            if float(alpha[node.geom]) > HIDDEN_ALPHA:
                shown[int(self.model.geom_bodyid[node.geom])] = True
        self._pose[shown & ~self._shown] = np.nan  # re-send their poses
        self._shown = shown
        for node in self.geoms:
            a = float(alpha[node.geom])
            if a == node.alpha:
                continue
            node.handle.visible = a > HIDDEN_ALPHA
            if isinstance(node.handle, viser.MeshHandle) and a > HIDDEN_ALPHA:
                node.handle.opacity = None if a >= 1.0 else a
            node.alpha = a

    def site_pose(self, site: int, xpos: Array, xquat: Array) -> tuple[Array, Array]:
        """World position [m] and orientation (wxyz) of a site from body poses."""
        return site_pose(self.model, site, xpos, xquat)


def site_pose(model: mujoco.MjModel, site: int, xpos: Array, xquat: Array) -> tuple[Array, Array]:
    """World position [m] and orientation (wxyz) of a site, from the bodies' world poses
    (nbody x 3 [m], nbody x 4 wxyz) and the site's static placement in its body."""
    b = int(model.site_bodyid[site])
    p, q = np.empty(3), np.empty(4)
    mujoco.mju_rotVecQuat(p, model.site_pos[site], xquat[b])
    mujoco.mju_mulQuat(q, xquat[b], model.site_quat[site])
    return p + xpos[b], q
