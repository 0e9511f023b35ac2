"""The 3D viewer's researcher panels, in one place: why the slave does not follow (with
the joint highlighted, `explain_view`), what the pacing figures mean (`pacing_help`) and,
once the server attaches them, the recordings (`recordings_panel`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from telesar.viz.explain_view import ExplainView
from telesar.viz.pacing_help import add_pacing_help
from telesar.viz.recordings_panel import Actions, Recordings, RecordingsPanel

if TYPE_CHECKING:
    from telesar.sim.session import Session
    from telesar.sim.snapshot import Snapshot
    from telesar.viz.scene import WorldView


class Insight:
    """The panels of one viewer; `update` runs in its frame thread."""

    def __init__(
        self, server: viser.ViserServer, session: Session, views: dict[str, WorldView], actions: Actions
    ) -> None:
        self.server, self.actions = server, actions
        self.explain = ExplainView(server, session, views)
        self.pacing_help = add_pacing_help(server)
        self.recordings: RecordingsPanel | None = None

    def attach_recordings(self, provider: Recordings) -> None:
        """Add the Recordings folder (the server's recordings, `provider`)."""
        self.recordings = RecordingsPanel(self.server, provider, self.actions)
        self.actions.submit(self.recordings.refresh)

    def update(self, snap: Snapshot) -> None:
        """Refresh from a frame's snapshot (inside the frame's `server.atomic()`)."""
        self.explain.update(snap)
        if self.recordings is not None:
            self.recordings.maybe_refresh()
