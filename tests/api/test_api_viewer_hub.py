"""The relay in front of the real viewer hub (telesar.viz.hub): the twin's scene reaches a
websocket client through the public port, and the client's messages reach viser."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import httpx
import msgpack
import pytest
import viser
import zstandard
from viser_wire import camera_message
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from telesar.api.app import create_app
from telesar.config import Settings

hub_module = pytest.importorskip("telesar.viz.hub")


def _messages(frame: bytes) -> list[dict[str, Any]]:
    raw, comp = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
    body = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + comp], max_output_size=raw)
    return list(msgpack.unpackb(body)["messages"])


@pytest.fixture(scope="module")
def real(start_server: Callable[[Any], Any]) -> tuple[Any, Any]:
    """A real server with the real hub (the app's default hub factory)."""
    app = create_app(Settings(viewer=True, default_session=True))
    server = start_server(app)
    hub = server.server.config.app.state.manager.hub
    assert isinstance(hub, hub_module.ViewerHub)
    return server, hub


def test_real_viewer_through_the_relay(real: tuple[Any, Any]) -> None:
    server, hub = real
    assert hub.port_of("default") is not None
    page = f"{server.url}/viewer/default/"
    assert "<html" in httpx.get(page, timeout=30).text.lower()
    names: set[str] = set()
    with connect(
        f"{server.ws_url}/viewer/default",
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        open_timeout=10,
        max_size=None,
    ) as ws:
        camera = camera_message((2.0, 0.0, 1.0))
        ws.send(msgpack.packb(camera.as_serializable_dict()))
        frames = 0
        deadline = time.perf_counter() + 10
        while time.perf_counter() < deadline and (frames < 5 or len(names) < 5):
            frame = ws.recv(timeout=10)
            assert isinstance(frame, bytes)
            frames += 1
            names.update(str(m.get("name")) for m in _messages(frame) if m.get("name"))
    assert frames >= 5  # the twin keeps sending pose updates
    assert len(names) >= 5  # scene nodes of the arms
