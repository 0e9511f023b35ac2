"""The operator's hand goal as a transform-control gizmo, and the elbow swivel as a slider.

The browser reports a drag at most every 50 ms (~20 Hz); each report only calls
`Session.set_operator_goal`, which smooths the goal into the 1 kHz loop. Goals set
elsewhere (REST, another viewer's script) move the gizmo, except while someone drags it.
Poses are in the operator's shoulder frame (the operator site's root): position [m],
orientation (w, x, y, z); the swivel slider is in degrees, the session's swivel in radians.

A gizmo dragged beyond the operator's reach is clamped onto the reachable sphere
(|p| <= REACH) rather than refused, and the gizmo snaps back onto it when the drag ends; a
goal refused for another reason notifies a client once per drag, not once per update.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import viser

from telesar.errors import TelesarError
from telesar.sim.session import Session
from telesar.sim.snapshot import Snapshot
from telesar.viz.gui import set_value

Array = np.ndarray


class TargetActions(Protocol):
    def rejected(self, client: viser.ClientHandle | None, what: str, exc: Exception) -> None: ...
    def goal_sent(self, tick: int) -> None: ...
    def may_drive(self, client: viser.ClientHandle | None) -> None: ...


def clamp_to_reach(p: Array, reach: float | None = None) -> tuple[Array, bool]:
    """`p` [m] moved onto the sphere of radius `reach` (default the operator's REACH) if
    it lies beyond; and whether it did."""
    from telesar.sim.inputs import REACH

    limit = (REACH if reach is None else reach) * (1.0 - 1e-9)
    p = np.asarray(p, dtype=float)
    if not np.all(np.isfinite(p)):
        return p, False  # refused by the session with a clear message
    scale = float(np.abs(p).max())
    if scale <= limit / math.sqrt(3.0):
        return p, False
    n = float(np.linalg.norm(p / scale)) * scale  # overflow-safe norm
    if n <= limit:
        return p, False
    return p * (limit / n), True


class HandTarget:
    """Gizmo + swivel slider of one session."""

    def __init__(
        self, server: viser.ViserServer, root: str, session: Session, actions: TargetActions, has_swivel: bool
    ) -> None:
        self.session = session
        self.actions = actions
        snap = session.snapshot()
        self.gizmo = server.scene.add_transform_controls(
            f"{root}/hand_target",
            scale=0.15,
            line_width=2.0,
            depth_test=False,
            position=snap.target_position,
            wxyz=snap.target_wxyz,
        )
        with server.gui.add_folder("Operator", order=1):
            self.swivel = server.gui.add_slider(
                "elbow swivel [deg]",
                -180.0,
                180.0,
                0.5,
                round(math.degrees(snap.swivel), 1),
                disabled=not has_swivel,
                hint="swivel of the operator's elbow about the shoulder-wrist line (telesar scenario)",
            )
        self.gizmo.on_update(self._on_gizmo)
        self.swivel.on_update(self._on_swivel)
        self._swivel_rad = float(snap.swivel)
        self._lock = threading.Lock()
        self._dragging: set[int] = set()
        self._own = threading.local()
        self._incoming: tuple[Array, Array, float] | None = None
        self._accepted = (snap.target_position.copy(), snap.target_wxyz.copy(), float(snap.swivel))
        self._notified: set[int] = set()  # clients told of a refusal during their drag
        self.clamped = False  # the last goal was clamped onto the reachable sphere

    @property
    def dragging(self) -> bool:
        with self._lock:
            return bool(self._dragging)

    # -- callbacks (viser's event loop) ---------------------------------------------------------
    async def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        with self._lock:
            cid = -1 if event.client_id is None else int(event.client_id)
            if event.phase == "start":
                self._dragging.add(cid)
                self._notified.discard(cid)
            elif event.phase == "end":
                self._dragging.discard(cid)
        if event.phase != "start":
            self._send(event.client, self.gizmo.position.copy(), self.gizmo.wxyz.copy(), self._swivel_rad)

    async def _on_swivel(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        self._send(
            event.client,
            self.gizmo.position.copy(),
            self.gizmo.wxyz.copy(),
            math.radians(float(self.swivel.value)),
        )

    def _send(self, client: viser.ClientHandle | None, p: Array, wxyz: Array, swivel: float) -> None:
        with self._lock:
            last = self._accepted
        if np.array_equal(p, last[0]) and np.array_equal(wxyz, last[1]) and swivel == last[2]:
            return
        p, clamped = clamp_to_reach(p)
        self._own.active = True
        try:
            self.actions.may_drive(client)
            self.session.set_operator_goal(p, wxyz, swivel)
        except (TelesarError, ValueError) as exc:
            cid = -1 if client is None else int(client.client_id)
            with self._lock:
                first = cid not in self._notified
                if self._dragging:
                    self._notified.add(cid)
            # The status line always says it; a notification once per drag.
            self.actions.rejected(client if first else None, "hand target", exc)
            with self._lock:
                self._incoming = self._accepted  # put the gizmo back
            return
        finally:
            self._own.active = False
        tick = self.session.tick
        with self._lock:
            self._accepted = (p, wxyz, swivel)
            self._swivel_rad = swivel
            self.clamped = clamped
            if clamped:
                self._incoming = self._accepted  # onto the sphere once the drag ends
        self.actions.goal_sent(tick)

    # -- session events (any thread) ---------------------------------------------------------
    def on_operator_event(self, data: Mapping[str, Any]) -> None:
        """A goal set through the session (REST or a script); ours are skipped."""
        if getattr(self._own, "active", False):
            return
        goal = (np.asarray(data["position"], float), np.asarray(data["wxyz"], float), float(data["swivel"]))
        with self._lock:
            self._accepted = self._incoming = goal
            self._swivel_rad = goal[2]

    def sync_to(self, snap: Snapshot) -> None:
        """After a reset: the goal is the snapshot's target."""
        goal = (snap.target_position.copy(), snap.target_wxyz.copy(), float(snap.swivel))
        with self._lock:
            self._accepted = self._incoming = goal
            self._swivel_rad = goal[2]

    # -- frame thread -----------------------------------------------------------------------
    def push(self) -> None:
        """Move the gizmo and slider to a goal that came from elsewhere (not while dragged)."""
        with self._lock:
            if self._incoming is None or self._dragging:
                return
            p, wxyz, swivel = self._incoming
            self._incoming = None
        self.gizmo.position = p
        self.gizmo.wxyz = wxyz
        set_value(self.swivel, round(math.degrees(swivel), 1))
