"""Through a real uvicorn on a free port: the default realtime session, a scripted manual
session over HTTP, the WebSocket state stream and the viewer relay."""

from __future__ import annotations

import json
import threading
import time
from importlib.resources import files
from typing import Any

import httpx
import msgpack
import numpy as np
import pytest
import viser
import zstandard
from viser_wire import camera_message
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.frames import Close
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from telesar.api.schemas import SessionState

PROTOCOL = Subprotocol(f"viser-v{viser.__version__}")
Live = tuple[Any, Any]  # (LiveServer, FakeHub) of conftest


def test_default_session_exists_and_runs_in_real_time(live: Live, http: httpx.Client) -> None:
    sessions = http.get("/api/sessions").json()
    default = next(s for s in sessions if s["default"])
    assert default["id"] == "default" and default["clock"] == "realtime"
    assert default["viewer_url"] == "/viewer/default/"
    assert "default" in live[1].opened
    s0, w0 = http.get("/api/sessions/default/state").json(), time.perf_counter()
    time.sleep(2.0)
    s1, w1 = http.get("/api/sessions/default/state").json(), time.perf_counter()
    rate = (s1["t"] - s0["t"]) / (w1 - w0)
    stats = s1["runner"]
    # How fast it runs depends on the machine's load (pacing itself is tested on a fake
    # clock in test_api_runner.py): here it advances, is never faster than the wall clock,
    # and reports falling behind when it does.
    assert stats["clock"] == "realtime" and stats["ticks"] > 0 and rate > 0
    assert set(stats["lateness_ms"]) == {"p50", "p99", "max"}
    # Paced: never ahead of the wall clock; a catch-up after a stall (the runner lags at
    # most max_lag = 0.1 s, then drops ticks) is the only way to gain on it.
    assert s1["t"] - s0["t"] <= (w1 - w0) + 0.1 + 0.01, rate
    assert stats["rtf"] is not None and stats["rtf"] < 1.1
    assert rate > 0.85 or stats["overruns"] > 0, (rate, stats)
    SessionState.model_validate(s1)


def test_pause_stops_a_realtime_session(http: httpx.Client) -> None:
    sid = http.post("/api/sessions", json={"scenario": "dual_master"}).json()["id"]
    try:
        time.sleep(0.3)
        t0 = http.post(f"/api/sessions/{sid}/pause").json()["t"]
        time.sleep(0.3)
        assert http.get(f"/api/sessions/{sid}/state").json()["t"] == t0
        http.post(f"/api/sessions/{sid}/resume")
        time.sleep(0.3)
        s = http.get(f"/api/sessions/{sid}/state").json()
        assert s["t"] > t0 + 0.02 and s["paused"] is False
        assert http.post(f"/api/sessions/{sid}/reset").json()["t"] < 0.1
    finally:
        http.delete(f"/api/sessions/{sid}")


def test_scripted_manual_session_over_http(http: httpx.Client) -> None:
    """Create, set law and M/B/K, push a pose, step: the master and then the slave move."""
    r = http.post("/api/sessions", json={"clock": "manual", "environment": {"wall": False}, "seed": 1})
    assert r.status_code == 201
    sid = r.json()["id"]
    try:
        gains = {"M": [4.0] * 3 + [0.05] * 3, "B": [50.0] * 3 + [0.5] * 3, "K": [150.0] * 3 + [1.5] * 3}
        assert (
            http.put(f"/api/sessions/{sid}/control", json={"law": "impedance", "params": gains}).status_code
            == 200
        )
        home = np.array(http.get(f"/api/sessions/{sid}/state").json()["master"]["wrist"]["position"])
        goal = home + np.array([0.0, 0.05, 0.04])
        assert (
            http.put(
                f"/api/sessions/{sid}/operator", json={"position": goal.tolist(), "wxyz": [1, 0, 0, 0]}
            ).status_code
            == 200
        )
        s = http.post(f"/api/sessions/{sid}/step", json={"seconds": 0.1}).json()
        dm = np.linalg.norm(np.array(s["master"]["wrist"]["position"]) - home)
        ds = np.linalg.norm(np.array(s["slave"]["wrist"]["position"]) - home)
        assert dm > 0.003 and ds < dm
        s = http.post(f"/api/sessions/{sid}/step", json={"seconds": 1.5}).json()
        assert np.linalg.norm(np.array(s["slave"]["wrist"]["position"]) - goal) < 0.015
        assert s["params"]["B"] == gains["B"] and s["runner"]["ticks"] == 1600
    finally:
        http.delete(f"/api/sessions/{sid}")


# -- the state stream ------------------------------------------------------------------------------
def _count_frames(url: str, seconds: float, out: dict[str, Any]) -> None:
    frames = []
    with connect(url, open_timeout=10) as ws:
        first = json.loads(ws.recv(timeout=10))
        end = time.perf_counter() + seconds
        while (left := end - time.perf_counter()) > 0:
            try:
                frames.append(json.loads(ws.recv(timeout=left)))
            except TimeoutError:
                break
    out["first"], out["frames"] = first, frames


def test_stream_delivers_frames_at_the_asked_rate(live: Live) -> None:
    """Two streams of one session at 10 and 30 Hz: their frames are spaced 3:1 in the
    session's time. (Their pacing against the loop's clock is tested in virtual time in
    test_stream_pacing; counted on this process's clock, a stalled reader read frames
    queued before its count began, and a session below real time spaced them closer.)"""
    server = live[0]
    results: dict[float, dict[str, Any]] = {10.0: {}, 30.0: {}}
    threads = [
        threading.Thread(
            target=_count_frames, args=(f"{server.ws_url}/api/sessions/default/stream?hz={hz}", 2.0, out)
        )
        for hz, out in results.items()
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    spacing = {}
    for hz, out in results.items():
        SessionState.model_validate(out["first"])
        ts = [f["t"] for f in out["frames"]]
        assert len(ts) >= 5, (hz, len(ts))
        assert ts == sorted(ts) and ts[-1] > ts[0]  # a realtime session: time moves on
        spacing[hz] = float(np.median(np.diff(ts)))  # [s] of session time between frames
    assert 2.0 <= spacing[10.0] / spacing[30.0] <= 4.5, spacing  # 10 vs 30 Hz stays distinct


def closed_with(url: str, **kwargs: Any) -> Close:
    """Connect, read until the server closes, and return its close frame."""
    with pytest.raises(ConnectionClosed) as exc, connect(url, open_timeout=10, **kwargs) as ws:
        while True:
            ws.recv(timeout=10)
    assert exc.value.rcvd is not None, exc.value
    return exc.value.rcvd


def test_stream_rate_change_operator_and_errors(live: Live, http: httpx.Client) -> None:
    base = live[0].ws_url
    assert closed_with(f"{base}/api/sessions/nope/stream").code == 4404
    for bad in ("0", "61", "nan", "fast"):
        close = closed_with(f"{base}/api/sessions/default/stream?hz={bad}")
        assert close.code == 1008 and "hz" in close.reason

    sid = http.post("/api/sessions", json={"clock": "manual"}).json()["id"]
    with connect(f"{base}/api/sessions/{sid}/stream") as ws:  # a driver that leaves
        json.loads(ws.recv(timeout=5))
        ws.send(json.dumps({"operator": {"position": [0.3, -0.05, -0.26]}}))
        json.loads(ws.recv(timeout=5))
    deadline = time.perf_counter() + 5
    while http.get(f"/api/sessions/{sid}/state").json()["driver"] is not None:
        assert time.perf_counter() < deadline, "the driver was not detached"
        time.sleep(0.05)
    state = http.post(f"/api/sessions/{sid}/step", json={"seconds": 0.01}).json()
    assert state["operator"]["state"] == "frozen"  # it left: the master holds at once
    with connect(f"{base}/api/sessions/{sid}/stream?hz=5") as ws:
        json.loads(ws.recv(timeout=5))
        ws.send(json.dumps({"hz": 50}))
        t0 = time.perf_counter()
        for _ in range(10):
            frame = json.loads(ws.recv(timeout=5))
        assert time.perf_counter() - t0 < 1.0  # 10 frames at 50 Hz, not 5 Hz
        ws.send('{"hz": NaN}')
        ws.send(json.dumps({"operator": {"position": [0.3, -0.05, -0.25]}}))
        ws.send(json.dumps({"operator": {"position": [9, 0, 0]}}))
        errors: list[Any] = []
        deadline = time.perf_counter() + 5
        while len(errors) < 2 and time.perf_counter() < deadline:
            frame = json.loads(ws.recv(timeout=5))
            if frame.get("type") == "error":
                errors.append(frame["detail"])
        assert len(errors) == 2 and "NaN" in str(errors[0]) and "position" in str(errors[1])
        assert frame.get("type") == "error" or "t" in frame
        state = http.get(f"/api/sessions/{sid}/state").json()
        assert state["operator"]["goal"]["position"] == [0.3, -0.05, -0.25]
        assert state["driver"] is not None  # the streaming client drives now
        # Deleting is a write: refused while the stream holds the lock, allowed once released.
        assert http.delete(f"/api/sessions/{sid}").status_code == 409
        ws.send(json.dumps({"release": True}))
        deadline = time.perf_counter() + 5
        while http.get(f"/api/sessions/{sid}/lock").json()["holder"] is not None:
            assert time.perf_counter() < deadline, "the stream did not release the lock"
            time.sleep(0.02)
        assert http.delete(f"/api/sessions/{sid}").status_code == 204
        with pytest.raises(ConnectionClosed) as exc:
            while True:
                ws.recv(timeout=5)
        assert exc.value.rcvd is not None and exc.value.rcvd.code == 4410


# -- the viewer relay -------------------------------------------------------------------------------
def _decode_viser_frame(data: bytes) -> Any:
    """A viser server frame: 8-byte raw length, 8-byte compressed length, zstd msgpack."""
    raw_len = int.from_bytes(data[:8], "little")
    comp_len = int.from_bytes(data[8:16], "little")
    payload = zstandard.ZstdDecompressor().decompress(data[16 : 16 + comp_len], max_output_size=raw_len)
    return msgpack.unpackb(payload)


def test_viewer_page_is_the_viser_client(http: httpx.Client) -> None:
    r = http.get("/viewer/default/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert r.content == (files("viser") / "client" / "build" / "index.html").read_bytes()
    assert http.get("/viewer/default", follow_redirects=False).status_code in (307, 308)
    assert http.get("/viewer/nope/").status_code == 404


def test_viewer_websocket_is_relayed_both_ways(live: Live) -> None:
    server, hub = live
    viser_server = hub.servers["default"]
    for path in ("/viewer/default", "/viewer/default/"):
        with connect(f"{server.ws_url}{path}", subprotocols=[PROTOCOL], open_timeout=10) as ws:
            assert ws.subprotocol == PROTOCOL
            frame = ws.recv(timeout=10)
            assert isinstance(frame, bytes)
            messages = _decode_viser_frame(frame)["messages"]
            assert "/fake_hub" in [m.get("name") for m in messages]  # the hub's scene came through
            # Client -> server: a camera message makes the connection a viser client.
            camera = camera_message((1.0, 1.0, 1.0))
            ws.send(msgpack.packb(camera.as_serializable_dict()))
            deadline = time.perf_counter() + 10
            while not viser_server.get_clients() and time.perf_counter() < deadline:
                time.sleep(0.05)
            assert viser_server.get_clients()
        deadline = time.perf_counter() + 10
        while viser_server.get_clients() and time.perf_counter() < deadline:
            time.sleep(0.05)
        assert not viser_server.get_clients()  # the relay closed the upstream side too


def test_viewer_version_mismatch_and_unknown_session(live: Live) -> None:
    base = live[0].ws_url
    close = closed_with(f"{base}/viewer/default", subprotocols=["viser-v0.0.1"])
    assert close.code == 1002 and "mismatch" in close.reason.lower()  # viser's own answer
    with pytest.raises(InvalidStatus):
        connect(f"{base}/viewer/nope", subprotocols=[PROTOCOL], open_timeout=10)


def test_viewer_follows_session_lifecycle(live: Live, http: httpx.Client) -> None:
    hub = live[1]
    sid = http.post("/api/sessions", json={"clock": "manual"}).json()["id"]
    assert sid in hub.opened and hub.port_of(sid) is not None
    controls = hub.controls[sid]
    assert controls.paused is False and controls.stats()["clock"] == "manual"
    controls.pause()
    assert http.get(f"/api/sessions/{sid}/state").json()["paused"] is True
    controls.resume()
    http.delete(f"/api/sessions/{sid}")
    assert sid in hub.closed and hub.port_of(sid) is None


def test_shutdown_stops_every_viewer(fake_hub: Any) -> None:
    from fastapi.testclient import TestClient

    from telesar.api.app import create_app
    from telesar.config import Settings

    hub = fake_hub
    app = create_app(Settings(viewer=True, default_session=True), hub_factory=lambda: hub)
    with TestClient(app) as c:
        assert c.get("/api/health").json()["viewer"] is True and hub.opened == ["default"]
        runner = app.state.manager.shared
        assert runner.alive()
    assert hub.stopped == 1 and hub.closed == ["default"] and not hub.servers
    assert not runner.alive()


def test_console_page_is_served(http: httpx.Client) -> None:
    from telesar.api.app import STATIC_DIR

    r = http.get("/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    if (STATIC_DIR / "index.html").is_file():
        assert r.text == (STATIC_DIR / "index.html").read_text()
    assert http.get("/api/nothing-here").status_code == 404
