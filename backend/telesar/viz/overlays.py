"""What the scene shows beyond the MJCF: force arrows, the operator's ghost arm, the
smoothed hand target.

- Force arrows: F_o at the master's grip and F_e at the slave's wrist, `FORCE_SCALE` m per N.
- Ghost: the operator's upper arm and forearm from the swivel-angle IK (`Snapshot.operator_q`
  through `kinematics.swivel.forward`), drawn translucent from the operator's shoulder (the
  operator site's origin). Only the `telesar` scenario has it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import trimesh
import viser

from telesar.kinematics import swivel as swivel_ik
from telesar.viz.scene import PoseSender

Array = np.ndarray

#: Arrow length per force [m/N].
FORCE_SCALE = 0.01
#: Forces below this [N] are not drawn (an arrow head would dwarf them).
MIN_FORCE = 0.3
#: Arrow end-point change [m] below which the arrow is not re-sent (0.02 N at FORCE_SCALE).
ARROW_TOLERANCE = 2e-4
F_O_COLOR = (255, 140, 0)
F_E_COLOR = (220, 40, 160)
GHOST_COLOR = (235, 190, 150)
GHOST_OPACITY = 0.35
#: Joint change [rad] below which the ghost is not re-posed.
GHOST_TOLERANCE = 1e-5


def align_z(d: Array) -> Array:
    """Unit quaternion (w, x, y, z) of the shortest rotation taking +z to direction d."""
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    d = d / n
    w = 1.0 + d[2]
    if w < 1e-9:  # d = -z: half turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([w, -d[1], d[0], 0.0])  # (1 + z.d, z x d)
    return q / np.linalg.norm(q)


class ForceArrow:
    """One force arrow at a point: `update(point, force)` in the parent's frame [m], [N]."""

    def __init__(self, server: viser.ViserServer, name: str, color: tuple[int, int, int]) -> None:
        self._last: Array | None = None
        self._visible = False  # what was sent: a visibility set is a message per frame otherwise
        self.handle = server.scene.add_arrows(
            name,
            np.zeros((1, 2, 3), dtype=np.float32),
            color,
            shaft_radius=0.006,
            head_radius=0.016,
            head_length=0.03,
            visible=False,
        )

    def update(self, point: Array | Callable[[], Array], force: Array) -> None:
        """`point` may be a function giving it: called only when the arrow is drawn."""
        fx, fy, fz = (float(v) for v in force[:3])
        norm = math.hypot(fx, fy, fz)
        if not math.isfinite(norm) or norm < MIN_FORCE:
            self._show(False)
            return
        f = np.array([fx, fy, fz])
        p = point() if callable(point) else point
        pts = np.stack([p, p + FORCE_SCALE * f]).astype(np.float32)[None]
        if self._last is None or np.abs(pts - self._last).max() > ARROW_TOLERANCE:
            self.handle.points = pts
            self._last = pts
        self._show(True)

    def _show(self, visible: bool) -> None:
        if visible != self._visible:
            self.handle.visible = self._visible = visible


class Ghost:
    """The operator's arm (shoulder at the parent's origin) from the swivel IK."""

    def __init__(self, server: viser.ViserServer, root: str) -> None:
        self.poses = PoseSender.of(server)
        self._q: Array | None = None
        g = swivel_ik.ArmGeometry.from_mjcf()
        r = 0.04
        scene = server.scene
        self.upper = _translucent(
            server, f"{root}/ghost/upper_arm", trimesh.creation.capsule(height=g.L1, radius=r)
        )
        self.fore = _translucent(
            server, f"{root}/ghost/forearm", trimesh.creation.capsule(height=g.L2, radius=0.8 * r)
        )
        self.hand = scene.add_icosphere(
            f"{root}/ghost/hand", radius=0.045, color=GHOST_COLOR, opacity=GHOST_OPACITY, visible=False
        )

    def update(self, q: Array | None) -> None:
        """Pose the ghost from the operator's 7 joint angles [rad] (None: hide it)."""
        parts = (self.upper, self.fore, self.hand)
        if q is None or not np.all(np.isfinite(q)):
            for h in parts:
                h.visible = False
            self._q = None
            return
        if self._q is not None and np.abs(q - self._q).max() < GHOST_TOLERANCE:
            return
        self._q = q.copy()
        P, _, E = swivel_ik.forward(q)
        S = np.zeros(3)
        for h, a, b in ((self.upper, S, E), (self.fore, E, P)):
            self.poses.send(h, 0.5 * (a + b), align_z(b - a))
        self.poses.send(self.hand, P)
        for h in parts:
            h.visible = True


def _translucent(server: viser.ViserServer, name: str, mesh: trimesh.Trimesh) -> viser.MeshHandle:
    return server.scene.add_mesh_simple(
        name,
        np.asarray(mesh.vertices, dtype=np.float32),
        np.asarray(mesh.faces, dtype=np.uint32),
        color=GHOST_COLOR,
        opacity=GHOST_OPACITY,
        visible=False,
    )
