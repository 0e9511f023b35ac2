"""Fixtures of the API tests: an in-process TestClient and a real uvicorn server on a free
port, both with a stand-in viewer hub that runs one real (empty) viser server per session."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient

from telesar.api.app import create_app
from telesar.config import Settings


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class FakeHub:
    """The `ViewerHub` interface, with an empty viser server per session on 127.0.0.1."""

    def __init__(self) -> None:
        self.servers: dict[str, Any] = {}
        self.controls: dict[str, Any] = {}
        self.opened: list[str] = []
        self.closed: list[str] = []
        self.stopped = 0

    def open(self, session_id: str, session: Any, controls: Any) -> int:
        import viser

        from telesar.viz import guard

        guard.install()  # as the real hub: reachable through the relay only
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        guard.register(server.get_port())
        server.scene.add_frame("/fake_hub")
        self.servers[session_id] = server
        self.controls[session_id] = controls
        self.opened.append(session_id)
        return int(server.get_port())

    def close(self, session_id: str) -> None:
        server = self.servers.pop(session_id, None)
        self.controls.pop(session_id, None)  # it holds the session: keep nothing of a closed one
        if server is not None:
            server.stop()
        self.closed.append(session_id)

    def port_of(self, session_id: str) -> int | None:
        server = self.servers.get(session_id)
        return None if server is None else int(server.get_port())

    def relay_secret(self, session_id: str) -> str | None:
        from telesar.viz import guard

        port = self.port_of(session_id)
        return None if port is None else guard.secret_of(port)

    def stop_all(self) -> None:
        self.stopped += 1
        for sid in list(self.servers):
            self.close(sid)


class LiveServer:
    """uvicorn serving an app in a thread on 127.0.0.1:<free port>."""

    def __init__(self, app: Any) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.ws_url = f"ws://127.0.0.1:{self.port}"
        config = uvicorn.Config(
            app, host="127.0.0.1", port=self.port, log_level="warning", ws_per_message_deflate=False
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn-test", daemon=True)

    def start(self) -> LiveServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(15)


@pytest.fixture(scope="session")
def hub_class() -> type[FakeHub]:
    """The stand-in hub class (for module-scoped servers)."""
    return FakeHub


@pytest.fixture()
def fake_hub() -> FakeHub:
    """A fresh stand-in hub."""
    return FakeHub()


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    """In-process client: no default session, no viewer."""
    app = create_app(Settings(viewer=False, default_session=False))
    with TestClient(app) as c:
        yield c


@pytest.fixture(scope="module")
def start_server() -> Iterator[Callable[[Any], LiveServer]]:
    """Start `app` under uvicorn on a free port; stopped when the module is done."""
    servers: list[LiveServer] = []

    def start(app: Any) -> LiveServer:
        servers.append(LiveServer(app).start())
        return servers[-1]

    yield start
    for server in servers:
        server.stop()


@pytest.fixture(scope="module")
def live(start_server: Callable[[Any], LiveServer]) -> tuple[LiveServer, FakeHub]:
    """A real server with the default (realtime) session and the stand-in hub."""
    hub = FakeHub()
    app = create_app(Settings(viewer=True, default_session=True), hub_factory=lambda: hub)
    return start_server(app), hub


@pytest.fixture()
def http(live: tuple[LiveServer, FakeHub]) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=live[0].url, timeout=60) as c:
        yield c
