"""The 3D viewer's "why the slave does not follow" (`telesar.sim.explain`).

A GUI folder lists the explanations in words; a joint at its limit or at its torque limit is
highlighted in the scene by tinting the link it moves (limit: red, saturation: amber). The
list and the tints are refreshed at most REFRESH_HZ, and only sent when they change.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import viser

from telesar.sim.explain import explain

if TYPE_CHECKING:
    from telesar.sim.rig import Side
    from telesar.sim.session import Session
    from telesar.sim.snapshot import Snapshot
    from telesar.viz.scene import WorldView

REFRESH_HZ = 5.0
LIMIT_COLOR = (230, 40, 40)
SATURATION_COLOR = (240, 160, 0)
NOTHING = "Nothing holds the slave back: it follows the master."


class ExplainView:
    """Explanations in the GUI and joint highlights in the scene of one session."""

    def __init__(self, server: viser.ViserServer, session: Session, views: dict[str, WorldView]) -> None:
        """`views`: the world view of each side ("master", "slave")."""
        self.session = session
        with server.gui.add_folder("Why the slave does not follow", expand_by_default=True):
            self.text = server.gui.add_markdown(NOTHING)
        rig = session.rig
        self._links: dict[tuple[str, str], list[Any]] = {}  # (side, joint) -> mesh handles
        self._colors: dict[int, tuple[int, int, int]] = {}  # id(handle) -> its own colour
        for name, side in (("master", rig.master), ("slave", rig.slave)):
            self._index_links(name, side, views[name])
        self._lit: dict[tuple[str, str], tuple[int, int, int]] = {}
        self._shown = NOTHING
        self._next = 0.0
        self.items: list[dict[str, Any]] = []

    def _index_links(self, name: str, side: Side, view: WorldView) -> None:
        """The meshes of the body each joint moves (joint names without `_joint`)."""
        m = view.model
        by_body: dict[int, list[Any]] = {}
        for node in view.geoms:
            if isinstance(node.handle, viser.MeshHandle):
                by_body.setdefault(int(m.geom_bodyid[node.geom]), []).append(node.handle)
                self._colors[id(node.handle)] = tuple(int(c) for c in node.handle.color)  # type: ignore[assignment]
        for joint, jid in zip(side.model.joint_names, side.binding.joint_ids.tolist(), strict=True):
            body = int(m.jnt_bodyid[int(jid)])
            self._links[(name, joint.removesuffix("_joint"))] = by_body.get(body, [])

    def update(self, snap: Snapshot, force: bool = False) -> None:
        """Refresh from a snapshot (call inside the frame's `server.atomic()`)."""
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + 1.0 / REFRESH_HZ
        self.items = explain(self.session, snap)
        text = "\n".join(f"- {e['message']}" for e in self.items) if self.items else NOTHING
        if text != self._shown:
            self.text.content = text
            self._shown = text
        want: dict[tuple[str, str], tuple[int, int, int]] = {}
        for e in self.items:
            key = (str(e.get("side")), str(e.get("joint")))
            if e["kind"] == "joint_limit":
                want[key] = LIMIT_COLOR
            elif e["kind"] == "torque_saturation":
                want.setdefault(key, SATURATION_COLOR)
        for key in set(self._lit) | set(want):
            color = want.get(key)
            if self._lit.get(key) == color:
                continue
            for handle in self._links.get(key, []):
                handle.color = color if color is not None else self._colors[id(handle)]
            if color is None:
                self._lit.pop(key, None)
            else:
                self._lit[key] = color

    @property
    def highlighted(self) -> dict[tuple[str, str], tuple[int, int, int]]:
        """(side, joint) -> tint of the joints highlighted now."""
        return dict(self._lit)
