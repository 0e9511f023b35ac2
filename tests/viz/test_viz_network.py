"""The viewer's Network folder over viser's wire protocol: sliders and the passivity
dropdown reach the session; the readout shows the delay applied."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from conftest import Twin


def test_network_folder_reaches_the_session(twin: Twin) -> None:
    c = twin.client()
    c.set_gui("delay_ms", 30.0)
    twin.events.wait("network")
    assert twin.session.channel.network.to_slave.delay_ms == 30.0
    assert twin.session.channel.network.to_master.delay_ms == 30.0
    c.set_gui("loss", 0.2)
    twin.events.wait("network", 2)
    assert twin.session.channel.network.to_master.loss == 0.2
    c.set_gui("passivity", "tdpa")
    twin.events.wait("passivity")
    assert twin.session.passivity.settings.tool == "tdpa"
    twin.session.step(100)
    c.wait_for(
        lambda c: any(
            g.type == "GuiMarkdownMessage" and "delay applied: to slave 30 ms" in g.props.get("_markdown", "")
            for g in c.gui.values()
        )
    )
