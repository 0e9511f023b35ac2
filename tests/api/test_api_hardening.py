"""Issue 12: the attacks of the outside review, through a real server (uvicorn with the
limits of `telesar serve`), each refused or bounded."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
import uvicorn
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from telesar.api.app import create_app
from telesar.api.limits import uvicorn_options
from telesar.config import Settings

PROTOCOL = Subprotocol(f"viser-v{viser.__version__}")
GOAL = {"position": [0.3, -0.05, -0.26]}


class Served:
    """An app under uvicorn with `uvicorn_options(settings)`, in a thread."""

    def __init__(self, settings: Settings, hub: Any = None) -> None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = int(s.getsockname()[1])
        self.url, self.ws = f"http://127.0.0.1:{self.port}", f"ws://127.0.0.1:{self.port}"
        self.hub = hub
        self.app = create_app(settings, hub_factory=(lambda: hub) if hub is not None else None)
        opts = uvicorn_options(settings)
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning", **opts)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> Served:
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self.server.started:
            assert time.monotonic() < deadline and self.thread.is_alive(), "uvicorn did not start"
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.server.should_exit = True
        self.thread.join(20)

    @property
    def manager(self) -> Any:
        return self.app.state.manager


@pytest.fixture(scope="module")
def srv(hub_class: Any) -> Iterator[Served]:
    """Default session (realtime), stand-in viewer hub, low limits that the tests reach."""
    settings = Settings(viewer=True, default_session=True, header_timeout_s=1.0, max_connections=64)
    with Served(settings, hub_class()) as s:
        yield s


def ws_status(url: str, **kwargs: Any) -> int:
    with pytest.raises(InvalidStatus) as exc:
        connect(url, open_timeout=10, **kwargs)
    return int(exc.value.response.status_code)


def new_manual(h: httpx.Client) -> str:
    r = h.post("/api/sessions", json={"clock": "manual"})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


# -- 2. no second way in ------------------------------------------------------------------------
def test_viser_port_refuses_everyone_but_the_relay(srv: Served) -> None:
    port = srv.hub.port_of("default")
    # A local process that finds the port: WebSocket and HTTP refused before viser sees them.
    assert ws_status(f"ws://127.0.0.1:{port}", subprotocols=[PROTOCOL]) == 403
    assert (
        ws_status(
            f"ws://127.0.0.1:{port}", subprotocols=[PROTOCOL], additional_headers={"X-Telesar-Relay": "guess"}
        )
        == 403
    )
    assert httpx.get(f"http://127.0.0.1:{port}/", timeout=10).status_code == 403
    # Through the public port the viewer works (the relay presents the secret).
    with connect(f"{srv.ws}/viewer/default", subprotocols=[PROTOCOL], open_timeout=10) as ws:
        assert isinstance(ws.recv(timeout=10), bytes)


# -- 3. browsers kept out without a token (the Chromium cases: tests/browser) ----------------
def test_host_and_origin_checked_without_a_token(srv: Served) -> None:
    with httpx.Client(base_url=srv.url, timeout=30) as h:
        n = len(h.get("/api/sessions").json())
        rebound = {"Host": f"attacker.example:{srv.port}"}
        assert h.get("/api/sessions", headers=rebound).status_code == 421
        assert h.post("/api/sessions", headers=rebound).status_code == 421
        evil = {"Origin": "http://evil.example"}
        for method, path in (("POST", "/api/sessions"), ("POST", "/api/sessions/default/pause")):
            r = h.request(method, path, headers=evil)
            assert r.status_code == 403 and "origin" in r.json()["detail"], r.text
        assert (
            h.post("/api/sessions", headers={"Origin": srv.url}, json={"clock": "manual"}).status_code == 201
        )
        assert len(h.get("/api/sessions").json()) == n + 1
        assert h.get("/api/sessions/default/state").json()["paused"] is False
    assert (
        ws_status(
            f"{srv.ws}/api/sessions/default/stream", additional_headers={"Origin": "http://evil.example"}
        )
        == 403
    )


# -- 9. small leaks -------------------------------------------------------------------------------
def test_unrelated_cookie_does_not_hide_the_token_cookie(hub_class: Any) -> None:
    token = "cookie-t0ken"
    with Served(Settings(viewer=False, default_session=True, token=token)) as s:
        for other in ('a="x y"', 'prefs={"theme":"dark"}', "junk", 'q="unterminated', "x=1, y=2"):
            cookie = f"{other}; telesar_token={token}; last=1"
            r = httpx.get(f"{s.url}/api/sessions/default/state", headers={"Cookie": cookie}, timeout=30)
            assert r.status_code == 200, (other, r.text)
        r = httpx.get(
            f"{s.url}/api/sessions/default/state", headers={"Cookie": "telesar_token=no"}, timeout=30
        )
        assert r.status_code == 401


def test_token_not_in_the_access_log_filter() -> None:
    """The filter itself (the real server's access log: test_sigterm_stops_within_5_s)."""
    import logging

    from telesar.api.limits import RedactTokens

    args = ("127.0.0.1:5", "GET", "/viewer/default/?token=s3cret&x=1", "1.1", 200)
    record = logging.LogRecord("uvicorn.access", 20, __file__, 1, '%s - "%s %s HTTP/%s" %d', args, None)
    RedactTokens().filter(record)
    assert "s3cret" not in record.getMessage() and "token=[redacted]&x=1" in record.getMessage()
