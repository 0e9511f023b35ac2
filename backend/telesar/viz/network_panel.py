"""The 3D console's "Network" folder: delay, jitter, loss and send rate (both directions),
the passivity tool, and what the network does (delay applied, packets lost, energy).

Inputs forward to the session's validated `set_network` / `set_passivity`; a value set from
the server fires the callback with client=None, which is ignored (see telesar.viz.gui)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from telesar.control.passivity import TOOLS
from telesar.errors import TelesarError
from telesar.sim.session import Session, Snapshot
from telesar.viz.state import require_undriven

#: Slider ranges: (min, max, step) per setting.
SLIDERS = {
    "delay_ms": (0.0, 500.0, 1.0),
    "jitter_ms": (0.0, 50.0, 0.5),
    "loss": (0.0, 1.0, 0.01),
    "rate_hz": (10.0, 1000.0, 10.0),
}


class NetworkPanel:
    """Sliders for the network (both directions at once), the passivity tool, a readout."""

    def __init__(self, server: viser.ViserServer, session: Session, rejected: Callable[..., None]) -> None:
        self.session = session
        self.rejected = rejected
        gui = server.gui
        net = session.channel.network.to_slave
        with gui.add_folder("Network", order=5, expand_by_default=False):
            self.sliders = {
                name: gui.add_slider(
                    name,
                    lo,
                    hi,
                    step,
                    float(getattr(net, name)),
                    hint="both directions (REST: per direction)",
                )
                for name, (lo, hi, step) in SLIDERS.items()
            }
            self.tool = gui.add_dropdown(
                "passivity",
                list(TOOLS),
                initial_value=session.passivity.settings.tool,
                hint="tdpa, wave (P-F)",
            )
            self.readout = gui.add_markdown("")
        for name, handle in self.sliders.items():
            handle.on_update(self._on_slider(name))
        self.tool.on_update(self._on_tool)
        self._shown = ""

    def _on_slider(self, name: str) -> Callable[[viser.GuiEvent], Any]:
        async def on_update(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            try:
                require_undriven(self.session)
                self.session.set_network({name: float(event.target.value)})
            except (TelesarError, ValueError) as exc:
                self.rejected(event.client, name, exc)

        return on_update

    async def _on_tool(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        try:
            require_undriven(self.session)
            self.session.set_passivity({"tool": self.tool.value})
        except (TelesarError, ValueError) as exc:
            self.rejected(event.client, "passivity", exc)

    def show(self, snap: Snapshot) -> None:
        """The readout: delay applied and packets lost per direction, energy generated."""
        net, pas = snap.network or {}, snap.passivity or {}
        if not net:
            return
        s, m = net["to_slave"], net["to_master"]
        text = (
            f"delay applied: to slave {s['delay_ms']:.0f} ms, to master {m['delay_ms']:.0f} ms  \n"
            f"lost: {s['lost']} / {s['sent']} to slave, {m['lost']} / {m['sent']} to master  \n"
            f"network generated {pas.get('energy_generated_J', 0.0):.3g} J ({pas.get('tool', 'none')})"
        )
        if text != self._shown:  # a markdown update is a message to every client
            self.readout.content = self._shown = text
