"""Access: the token (REST writes and reads, the stream, the viewer page and its relayed
websocket), CORS closed by default, request-size and rate limits."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
import viser
from fastapi.testclient import TestClient
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from telesar.api.app import create_app
from telesar.config import Settings

TOKEN = "t0ken-for-tests"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
PROTOCOL = Subprotocol(f"viser-v{viser.__version__}")


def manual(c: Any, headers: dict[str, str] | None = None) -> str:
    r = c.post("/api/sessions", json={"clock": "manual"}, headers=headers or {})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


@pytest.fixture(scope="module")
def locked() -> Iterator[TestClient]:
    """A token, reads closed (the default)."""
    with TestClient(create_app(Settings(viewer=False, default_session=False, token=TOKEN))) as c:
        yield c


#: (method, path suffix after /api/sessions/{id}, body) of every state-changing call.
WRITES: list[tuple[str, str, Any]] = [
    ("PUT", "/control", {"law": "impedance"}),
    ("PUT", "/operator", {"position": [0.3, -0.05, -0.26]}),
    ("PUT", "/environment", {"wall": True}),
    ("POST", "/step", {"seconds": 0.01}),
    ("POST", "/pause", None),
    ("POST", "/resume", None),
    ("POST", "/reset", None),
    ("POST", "/estop", None),
    ("POST", "/lock", {"client": "x"}),
    ("DELETE", "/lock", None),
    ("POST", "/recording", {"action": "start"}),
    ("DELETE", "", None),
]


def test_token_refuses_writes_without_it(locked: TestClient) -> None:
    sid = manual(locked, AUTH)
    before = locked.get(f"/api/sessions/{sid}/state", headers=AUTH).json()
    assert locked.post("/api/sessions", json={"clock": "manual"}).status_code == 401
    for method, suffix, body in WRITES:
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN}):
            r = locked.request(method, f"/api/sessions/{sid}{suffix}", json=body, headers=headers)
            assert r.status_code == 401, (method, suffix, headers, r.text)
            assert "token" in r.json()["detail"] and r.headers["www-authenticate"].startswith("Bearer")
    # A query token is for WebSockets and pages, not for REST calls (URLs get logged).
    r = locked.put(f"/api/sessions/{sid}/control?token={TOKEN}", json={"law": "symmetric"})
    assert r.status_code == 401
    after = locked.get(f"/api/sessions/{sid}/state", headers=AUTH).json()
    assert after["law"] == before["law"] and after["status"] == before["status"]
    assert after["recording"] is None and after["driver"] is None


def test_token_accepts_every_write_with_it(locked: TestClient) -> None:
    sid = manual(locked, AUTH)
    me = dict(AUTH)
    for method, suffix, body in WRITES:
        r = locked.request(method, f"/api/sessions/{sid}{suffix}", json=body, headers=me)
        assert r.status_code in (200, 204), (method, suffix, r.text)
        if suffix == "/lock" and method == "POST":  # the lock holder's writes carry its lease
            me["X-Telesar-Lease"] = r.json()["lease"]
    assert locked.get(f"/api/sessions/{sid}", headers=AUTH).status_code == 404  # deleted last


def test_reads_need_the_token_unless_opened() -> None:
    for open_reads in (False, True):
        settings = Settings(viewer=False, default_session=False, token=TOKEN, open_reads=open_reads)
        with TestClient(create_app(settings)) as c:
            sid = manual(c, AUTH)
            for path in (
                "/api/sessions",
                f"/api/sessions/{sid}",
                f"/api/sessions/{sid}/state",
                f"/api/sessions/{sid}/lock",
                "/api/laws",
                "/api/recordings",
            ):
                assert c.get(path, headers=AUTH).status_code == 200, path
                assert c.get(path).status_code == (200 if open_reads else 401), (open_reads, path)
            assert c.get("/api/health").status_code == 200  # liveness stays open
            assert c.get("/openapi.json").status_code == 200
            # Writes need the token whatever the reads do.
            assert c.post(f"/api/sessions/{sid}/estop").status_code == 401


def test_without_a_token_everything_is_open(client: TestClient) -> None:
    sid = manual(client)
    assert client.get(f"/api/sessions/{sid}/state").status_code == 200
    assert client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.01}).status_code == 200
    client.delete(f"/api/sessions/{sid}")


def test_cors_is_closed_by_default_and_opens_per_setting(client: TestClient) -> None:
    origin = {"Origin": "http://evil.example"}
    r = client.get("/api/health", headers=origin)
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    pre = {**origin, "Access-Control-Request-Method": "PUT"}
    r = client.options("/api/sessions", headers=pre)
    assert "access-control-allow-origin" not in r.headers
    settings = Settings(viewer=False, default_session=False, cors_origins="http://ok.example")
    with TestClient(create_app(settings)) as c:
        r = c.get("/api/health", headers={"Origin": "http://ok.example"})
        assert r.headers["access-control-allow-origin"] == "http://ok.example"
        assert "access-control-allow-origin" not in c.get("/api/health", headers=origin).headers


def test_oversized_bodies_get_413(client: TestClient) -> None:
    sid = manual(client)
    before = client.get(f"/api/sessions/{sid}/state").json()
    big = b'{"position": [0.3, 0, 0], "pad": "' + b"x" * 70_000 + b'"}'
    r = client.put(f"/api/sessions/{sid}/operator", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "65536 bytes" in r.json()["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted as it arrives
        for _ in range(20):
            yield b" " * 8192

    r = client.put(
        f"/api/sessions/{sid}/control", content=chunks(), headers={"content-type": "application/json"}
    )
    assert r.status_code == 413
    assert (
        client.post("/api/sessions", content=big, headers={"content-type": "application/json"}).status_code
        == 413
    )
    after = client.get(f"/api/sessions/{sid}/state").json()
    assert after["tick"] == before["tick"] and after["operator"]["goal"] == before["operator"]["goal"]
    client.delete(f"/api/sessions/{sid}")


def test_rate_limit_on_writes_429_with_retry_after() -> None:
    settings = Settings(viewer=False, default_session=False, rate_limit=2, rate_burst=10)
    with TestClient(create_app(settings)) as c:
        sid = manual(c)
        url = f"/api/sessions/{sid}/operator"
        codes = [c.put(url, json={"position": [0.3, -0.05, -0.26]}).status_code for _ in range(30)]
        assert codes[:9] == [200] * 9 and 429 in codes  # the burst, then refused
        r = c.put(url, json={"position": [0.3, -0.05, -0.26]})
        assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
        assert "per client" in r.json()["detail"]
        # The key is the peer address: a header the client sets buys no fresh allowance,
        # another address has its own bucket; reads (their own limit) and e-stops pass.
        chosen = {"X-Telesar-Client": "script-2", "X-Forwarded-For": "10.9.9.9"}
        assert c.put(url, json={"position": [0.3, -0.05, -0.26]}, headers=chosen).status_code == 429
        other = TestClient(c.app, client=("10.0.0.2", 5000))  # the same app, another address
        assert other.put(url, json={"position": [0.3, -0.05, -0.26]}).status_code == 200
        assert all(c.get(f"/api/sessions/{sid}/state").status_code == 200 for _ in range(30))
        assert all(c.post(f"/api/sessions/{sid}/estop").status_code == 200 for _ in range(30))
        time.sleep(0.6)  # 2/s: the bucket refills
        assert c.put(url, json={"position": [0.3, -0.05, -0.26]}).status_code == 200


def test_default_limits_carry_a_20hz_gizmo_and_a_100hz_script() -> None:
    """A viewer-like client at 20 Hz and a script at 100 Hz for 1 s: never 429."""
    with TestClient(create_app(Settings(viewer=False, default_session=False))) as c:
        sid = manual(c)
        url = f"/api/sessions/{sid}/operator"
        body = {"position": [0.3, -0.05, -0.26]}
        codes = []
        for i in range(100):
            codes.append(c.put(url, json=body, headers={"X-Telesar-Client": "script"}).status_code)
            if i % 5 == 0:
                codes.append(c.put(url, json=body, headers={"X-Telesar-Client": "gizmo"}).status_code)
            time.sleep(0.01)
        assert set(codes) == {200}


# -- the stream and the viewer relay through a real server ------------------------------------
@pytest.fixture(scope="module")
def secured(start_server: Callable[[Any], Any], hub_class: Any) -> Any:
    hub = hub_class()
    app = create_app(Settings(viewer=True, default_session=True, token=TOKEN), hub_factory=lambda: hub)
    return start_server(app)


def _status(url: str, **kwargs: Any) -> int:
    with pytest.raises(InvalidStatus) as exc:
        connect(url, open_timeout=10, **kwargs)
    return int(exc.value.response.status_code)


def test_stream_needs_the_token(secured: Any) -> None:
    url = f"{secured.ws_url}/api/sessions/default/stream"
    assert _status(url) == 401
    assert _status(f"{url}?token=nope") == 401
    with connect(f"{url}?token={TOKEN}", open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=10))["id"] == "default"
    with connect(url, additional_headers=AUTH, open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=10))["id"] == "default"


def test_viewer_page_and_relay_need_the_token(secured: Any) -> None:
    base = secured.url
    with httpx.Client(base_url=base, timeout=30) as h:
        assert h.get("/viewer/default/").status_code == 401
        assert h.get("/viewer/default/?token=nope").status_code == 401
        page = h.get(f"/viewer/default/?token={TOKEN}")
        assert page.status_code == 200 and "<html" in page.text.lower()
        cookie = page.headers["set-cookie"]
        assert "telesar_token=" in cookie and "HttpOnly" in cookie and "SameSite=Strict" in cookie
        # The page's client connects to the page URL without its query string: the cookie.
        assert h.cookies.get("telesar_token") is not None
        assert h.get("/viewer/default/").status_code == 200  # the cookie alone opens the page
    ws_url = f"{secured.ws_url}/viewer/default"
    assert _status(ws_url, subprotocols=[PROTOCOL]) == 401
    jar = {"Cookie": cookie.split(";")[0]}
    with connect(ws_url, subprotocols=[PROTOCOL], additional_headers=jar, open_timeout=10) as ws:
        assert isinstance(ws.recv(timeout=10), bytes)  # viser's scene came through the relay
    with connect(f"{ws_url}?token={TOKEN}", subprotocols=[PROTOCOL], open_timeout=10) as ws:
        assert isinstance(ws.recv(timeout=10), bytes)
    # A cookie sent by another site's page (cross-site WebSocket) is refused.
    foreign = {**jar, "Origin": "http://evil.example"}
    assert _status(ws_url, subprotocols=[PROTOCOL], additional_headers=foreign) == 403  # telesar.api.origin
    same = {**jar, "Origin": secured.url}
    with connect(ws_url, subprotocols=[PROTOCOL], additional_headers=same, open_timeout=10) as ws:
        assert isinstance(ws.recv(timeout=10), bytes)


def test_cookie_writes_must_come_from_the_same_origin(secured: Any) -> None:
    with httpx.Client(base_url=secured.url, timeout=30) as h:
        h.get(f"/?token={TOKEN}")  # the console page sets the cookie as well
        assert h.cookies.get("telesar_token") is not None
        assert h.get("/api/sessions/default/state").status_code == 200
        r = h.post("/api/sessions/default/pause", headers={"Origin": "http://evil.example"})
        assert r.status_code == 403  # refused before the token is looked at (telesar.api.origin)
        r = h.post("/api/sessions/default/pause", headers={"Origin": secured.url})
        assert r.status_code == 200
        assert h.post("/api/sessions/default/resume").status_code == 200
