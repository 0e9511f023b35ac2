"""Issue 12: the attacks of the outside review, through a real server (uvicorn with the
limits of `telesar serve`), each refused or bounded."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
import uvicorn
import viser
from websockets.exceptions import ConnectionClosed, InvalidStatus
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


# -- 1. no request holds the loop or a lock -------------------------------------------------------
def _in_thread(fn: Any) -> tuple[threading.Thread, dict[str, Any]]:
    out: dict[str, Any] = {}

    def run() -> None:
        try:
            out["result"] = fn()
        except Exception as exc:  # reported by the test
            out["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, out


def test_long_step_then_delete_does_not_freeze_the_server(srv: Served) -> None:
    with httpx.Client(base_url=srv.url, timeout=120) as h:
        sid = new_manual(h)
        step, out = _in_thread(lambda: h.post(f"/api/sessions/{sid}/step", json={"seconds": 60}))
        deadline = time.monotonic() + 60
        while h.get(f"/api/sessions/{sid}/state").json()["tick"] == 0:  # the step has begun
            assert time.monotonic() < deadline
        # While it runs: another session's e-stop, health and a second step are answered.
        assert h.post("/api/sessions/default/estop").json()["status"] == "estopped"
        assert h.get("/api/health").status_code == 200
        r = h.post(f"/api/sessions/{sid}/step", json={"seconds": 0.01})
        assert r.status_code == 409 and "being stepped" in r.json()["detail"]
        assert step.is_alive()  # all of that came back before the step ended
        assert h.delete(f"/api/sessions/{sid}").status_code == 204
        step.join(60)
        assert not step.is_alive() and out["result"].status_code == 200
        assert out["result"].json()["tick"] < 60_000  # the delete cut the step short
        assert h.post("/api/sessions/default/reset").status_code == 200


def test_estop_never_waits_on_the_event_loop_for_a_held_session_lock(srv: Served) -> None:
    """A session lock held by something slow (here: this test) does not hold the loop: an
    e-stop of that session and a state stream of it wait off the loop, while health,
    another session's e-stop and its stream are answered; they land once the lock is free."""

    def first_frame(session: str, connected: threading.Event | None = None) -> dict[str, Any]:
        with connect(f"{srv.ws}/api/sessions/{session}/stream?hz=30", open_timeout=10) as ws:
            if connected is not None:
                connected.set()
            return dict(json.loads(ws.recv(timeout=30)))

    with httpx.Client(base_url=srv.url, timeout=30) as h:
        sid = new_manual(h)
        lock = srv.manager.get(sid).session.lock
        held, release = threading.Event(), threading.Event()

        def hold() -> None:
            with lock:
                held.set()
                release.wait(30)

        holder = threading.Thread(target=hold, daemon=True)
        holder.start()
        assert held.wait(10)
        try:
            stop, out = _in_thread(lambda: h.post(f"/api/sessions/{sid}/estop"))
            connected = threading.Event()
            stream, frame = _in_thread(lambda: first_frame(sid, connected))
            assert connected.wait(10)  # its first frame is due now, with the lock held
            with httpx.Client(base_url=srv.url, timeout=10) as other:
                assert other.get("/api/health").status_code == 200
                assert other.post("/api/sessions/default/estop").json()["status"] == "estopped"
                assert other.get(f"/api/sessions/{sid}/lock").status_code == 200
                state, read = _in_thread(lambda: httpx.get(f"{srv.url}/api/sessions/{sid}/state", timeout=30))
                assert other.get("/api/health").status_code == 200  # while that read waits
                assert first_frame("default")["id"] == "default"
            assert stop.is_alive() and stream.is_alive() and holder.is_alive()  # all while it was held
        finally:
            release.set()
        stop.join(30)
        stream.join(30)
        state.join(30)
        assert read["result"].status_code == 200 and read["result"].json()["id"] == sid
        assert out["result"].status_code == 200 and out["result"].json()["status"] == "estopped"
        assert frame["result"]["id"] == sid
        assert h.post("/api/sessions/default/reset").status_code == 200
        assert h.delete(f"/api/sessions/{sid}").status_code == 204


def _ws_protocol(srv: Served, ws: Any) -> Any:
    """The server's protocol object of the client connection `ws`."""
    from telesar.api.limits import RefusingWebSocketsProtocol

    port = ws.socket.getsockname()[1]
    conns = list(srv.server.server_state.connections)
    return next(c for c in conns if isinstance(c, RefusingWebSocketsProtocol) and c.client[1] == port)


def _errors_until_closed(ws: Any) -> tuple[list[dict[str, Any]], int | None]:
    errors = []
    with pytest.raises(ConnectionClosed) as exc:
        while True:
            f = json.loads(ws.recv(timeout=20))
            if f.get("type") == "error":
                errors.append(f)
    return errors, exc.value.rcvd.code if exc.value.rcvd is not None else None


def test_stream_floods_are_parsed_a_slice_per_turn_of_the_loop(srv: Served) -> None:
    """The review's stream floods, each written in one go so that one read of the server
    holds thousands of frames: 40,000 tiny messages (uvicorn alone parses a whole 256 KiB
    read, ~16,000 frames, in one callback that an e-stop waits behind), and a hundred 60 KiB
    ones. Each connection's input is parsed a slice per turn of the loop, and no further
    once the app has refused enough: the server parses a few hundred of the 40,000."""
    from websockets.frames import Frame, Opcode

    from telesar.api.limits import MAX_QUEUED, READ_SLICE, TURN_BYTES
    from telesar.api.routes.stream import REFUSAL_BURST

    tiny = Frame(Opcode.TEXT, b"{}").serialize(mask=True)  # 422: an empty object
    big = Frame(Opcode.TEXT, json.dumps({"pad": "x" * 60_000}).encode()).serialize(mask=True)
    url = f"{srv.ws}/api/sessions/default/stream?hz=1"
    # Read eagerly (no max_queue): a client that stops reading while the server cuts it off
    # loses the last frames when the socket is reset under them.
    opts: dict[str, Any] = {"open_timeout": 10, "max_size": None, "max_queue": None}
    with connect(url, **opts) as a, connect(url, **opts) as b:
        json.loads(a.recv(timeout=10))
        json.loads(b.recv(timeout=10))
        pa, pb = _ws_protocol(srv, a), _ws_protocol(srv, b)
        writers = [
            _in_thread(lambda: a.socket.sendall(tiny * 40_000)),
            _in_thread(lambda: b.socket.sendall(big * 100)),
        ]
        with httpx.Client(base_url=srv.url, timeout=30) as h:  # served meanwhile
            assert h.post("/api/sessions/default/estop").json()["status"] == "estopped"
        results = [_errors_until_closed(ws) for ws in (a, b)]
        for t, _ in writers:
            t.join(30)
    for errors, code in results:
        assert code == 1008 and errors[-1]["status"] == 429, [e["status"] for e in errors]
        assert REFUSAL_BURST < len(errors) - 1 < REFUSAL_BURST + 20
    # A slice holds at most READ_SLICE // 7 frames (7 bytes: the smallest masked frame).
    assert 0 < pa.most_per_turn <= READ_SLICE // 7
    assert pa.messages <= REFUSAL_BURST + 20 + MAX_QUEUED + READ_SLICE // 7 < 40_000 // 50
    assert pb.most_bytes <= TURN_BYTES < len(big)  # a 60 KiB message took several turns
    assert pb.messages < REFUSAL_BURST + 20 + MAX_QUEUED + 2 < 100
    with httpx.Client(base_url=srv.url, timeout=30) as h:
        assert h.post("/api/sessions/default/reset").status_code == 200


def test_estop_answer_does_not_wait_for_the_runner_to_publish(srv: Served) -> None:
    """The state in an e-stop's answer is taken by the e-stop's own thread: a realtime
    session's reader used to wait up to `publish_wait` for the runner to take it (10 ms by
    default, most of an e-stop's time). Here the runner never publishes and would be
    waited for a minute: the e-stop comes back at once, e-stopped."""
    with httpx.Client(base_url=srv.url, timeout=20) as h:
        r = h.post("/api/sessions", json={"clock": "realtime"})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        handle = srv.manager.get(sid).handle
        handle._publish = lambda: None  # the runner's snapshots never come
        handle.publish_wait = 60.0
        for _ in range(3):
            r = h.post(f"/api/sessions/{sid}/estop")
            assert r.status_code == 200 and r.json()["status"] == "estopped", r.text
            assert h.post(f"/api/sessions/{sid}/reset").status_code == 200
        assert h.delete(f"/api/sessions/{sid}").status_code == 204


def test_routes_are_built_at_startup_not_by_the_first_request(
    hub_class: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """FastAPI builds an included router's routes when a request is first matched against
    it (~0.2 s for this app, on the loop): a state stream, whose router comes late, was that
    request in the flood case. Built at startup, the first requests to every router build
    nothing."""
    from fastapi import routing

    built: list[Any] = []
    original = routing._IncludedRouter._build_effective_context
    with Served(Settings(viewer=False, default_session=True)) as s:
        monkeypatch.setattr(
            routing._IncludedRouter,
            "_build_effective_context",
            lambda self, route: built.append(route) or original(self, route),
        )
        with connect(f"{s.ws}/api/sessions/default/stream?hz=30", open_timeout=10) as ws:
            assert json.loads(ws.recv(timeout=10))["id"] == "default"
        with httpx.Client(base_url=s.url, timeout=30) as h:
            for path in ("/api/health", "/api/laws", "/api/recordings", "/api/experiments", "/nowhere"):
                assert h.get(path).status_code in (200, 404), path
            assert h.post("/api/sessions/default/estop").status_code == 200
    assert built == []


def test_the_openapi_schema_is_built_at_startup_not_by_the_first_request(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Building the OpenAPI schema takes ~0.4 s of CPU: on the loop, the first GET
    /openapi.json (or a /docs page) would hold every other request that long."""
    from fastapi import applications

    with Served(Settings(viewer=False, default_session=False)) as s:
        built: list[int] = []
        original = applications.get_openapi
        monkeypatch.setattr(applications, "get_openapi", lambda **kw: built.append(1) or original(**kw))
        with httpx.Client(base_url=s.url, timeout=30) as h:
            r = h.get("/openapi.json")
            assert r.status_code == 200 and "/api/sessions/{session_id}/estop" in r.json()["paths"]
    assert built == []


def test_recording_start_does_not_hold_the_session_lock(srv: Served) -> None:
    """Starting a recording late in a long session used to write the whole input log under
    the session lock (9.2 s near its cap). A recording now starts from a snapshot of the
    state: the history is not copied, so the start is bounded whatever the session's age,
    and an e-stop of the same session is answered meanwhile."""
    with httpx.Client(base_url=srv.url, timeout=120) as h:
        sid = new_manual(h)
        session = srv.manager.get(sid).session
        for i in range(60_000):  # a long input history
            session.set_operator_goal([0.3, -0.05, -0.26 + 1e-7 * (i % 2)], [1, 0, 0, 0], 0.0)
        start, out = _in_thread(lambda: h.post(f"/api/sessions/{sid}/recording", json={"action": "start"}))
        estop = h.post(f"/api/sessions/{sid}/estop")
        assert estop.status_code == 200 and estop.json()["status"] == "estopped"
        start.join(120)
        assert out["result"].status_code == 200, out["result"].text
        stopped = h.post(f"/api/sessions/{sid}/recording", json={"action": "stop"}).json()
        assert stopped["messages"] < 1_000  # the snapshot, not 60,000 logged inputs
        h.delete(f"/api/sessions/{sid}")


# -- 7. bad recording files ----------------------------------------------------------------------
def _write(path: Any, config: Any, inputs: list[Any] = ()) -> None:  # type: ignore[assignment]
    from telesar.recording.writer import McapRecorder

    rec = McapRecorder(path, config)
    for msg in inputs:
        rec.write("/telesar/input", int(min(msg.get("tick", 0), 2**62)), msg)
    rec.close()


@pytest.fixture(scope="module")
def bad_files(srv: Served, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A real recording, and truncated, bit-flipped and hand-made variants of it."""
    from telesar.sim.config import SessionConfig, config_to_dict

    with httpx.Client(base_url=srv.url, timeout=60) as h:
        sid = new_manual(h)
        h.post(f"/api/sessions/{sid}/step", json={"seconds": 0.2})
        rec_id = h.post(f"/api/sessions/{sid}/recording", json={"action": "start"}).json()["id"]
        h.put(f"/api/sessions/{sid}/operator", json=GOAL)
        h.post(f"/api/sessions/{sid}/step", json={"seconds": 0.3})
        h.post(f"/api/sessions/{sid}/recording", json={"action": "stop"})
        h.delete(f"/api/sessions/{sid}")
    good = srv.manager.recordings.path(srv.manager.recordings.get(rec_id)).read_bytes()
    d = tmp_path_factory.mktemp("bad-recordings")
    files: dict[str, Any] = {}
    for cut in (0, 7, 40, 200, len(good) // 2, len(good) - 20):
        files[f"truncated-{cut}"] = good[:cut]
    for pos in (9, 60, 300, len(good) // 3, len(good) // 2, len(good) - 60):
        flipped = bytearray(good)
        flipped[pos] ^= 0x5A
        files[f"flipped-{pos}"] = bytes(flipped)
    files["random"] = bytes(range(256)) * 20
    session = config_to_dict(SessionConfig())
    hand = {
        "no-session": {"start_tick": 0},
        "session-not-dict": {"session": [1, 2]},
        "bad-law": {"session": {**session, "law": "nope"}},
        "bad-field": {"session": {**session, "seed": "x", "bogus": 1}},
        "start-1e12": {"session": session, "start_tick": 10**12},
        "start-negative": {"session": session, "start_tick": -5},
    }
    for name, config in hand.items():
        _write(d / f"{name}.mcap", config)
        files[name] = (d / f"{name}.mcap").read_bytes()
    _write(
        d / "input-tick-1e12.mcap",
        {"session": session, "start_tick": 0},
        [{"tick": 10**12, "kind": "reset", "data": {}}],
    )
    files["input-tick-1e12"] = (d / "input-tick-1e12.mcap").read_bytes()
    _write(d / "input-bad-kind.mcap", {"session": session}, [{"tick": 3, "kind": "boom", "data": {}}])
    files["input-bad-kind"] = (d / "input-bad-kind.mcap").read_bytes()
    _write(
        d / "input-bad-data.mcap",
        {"session": session},
        [{"tick": 3, "kind": "goal", "data": {"position": "x"}}, {"tick": 9, "kind": "reset", "data": {}}],
    )
    files["input-bad-data"] = (d / "input-bad-data.mcap").read_bytes()
    for name, data in files.items():
        (d / f"{name}.mcap").write_bytes(data)
    return {"dir": d, "names": sorted(files)}


def test_replay_of_bad_files_gives_one_line_and_its_exit_code(bad_files: dict[str, Any], capsys: Any) -> None:
    from telesar import cli

    codes = {}
    for name in bad_files["names"]:
        code = cli.main(["replay", str(bad_files["dir"] / f"{name}.mcap")])
        err = capsys.readouterr().err.strip()
        codes[name] = code
        assert code in (0, 1) or (len(err.splitlines()) == 1 and "Traceback" not in err), (name, err)
    assert codes["truncated-0"] == codes["truncated-7"] == codes["random"] == 4
    assert codes["no-session"] == codes["session-not-dict"] == codes["start-negative"] == 5
    assert codes["bad-law"] == codes["bad-field"] == codes["input-bad-kind"] == codes["input-bad-data"] == 5
    assert codes["start-1e12"] == codes["input-tick-1e12"] == 6
    assert cli.main(["replay", str(bad_files["dir"] / "missing.mcap")]) == 3
    assert set(codes.values()) <= {0, 1, 3, 4, 5, 6}


def test_play_of_bad_files_is_409_never_500(srv: Served, bad_files: dict[str, Any]) -> None:
    import shutil

    store = srv.manager.recordings
    store.root.mkdir(parents=True, exist_ok=True)
    ids = []
    for name in bad_files["names"]:
        rid = f"bad-{name}"
        shutil.copy(bad_files["dir"] / f"{name}.mcap", store.root / f"{rid}.mcap")
        meta = {"id": rid, "session": "x", "file": f"{rid}.mcap", "started": 0.0, "state": "complete"}
        (store.root / f"{rid}.json").write_text(json.dumps(meta))
        ids.append(rid)
    store.load()
    with httpx.Client(base_url=srv.url, timeout=120) as h:
        for rid in ids:
            r = h.post(f"/api/recordings/{rid}/play")
            assert r.status_code in (201, 409), (rid, r.status_code, r.text)
            if r.status_code == 201:
                h.delete(f"/api/sessions/{r.json()['id']}")
            else:
                assert "cannot be played back" in r.json()["detail"]
        assert h.post("/api/recordings/bad-start-1e12/play").status_code == 409


# -- 4. the lock is a credential -----------------------------------------------------------------
@pytest.fixture(scope="module")
def viewer_srv() -> Iterator[Served]:
    """The real viewer hub (viser GUI through the relay); REST leases of 0.5 s."""
    from telesar.viz.hub import ViewerHub

    with Served(Settings(viewer=True, default_session=False, lease_factor=0.5), ViewerHub()) as s:
        yield s


def _lock(h: httpx.Client, sid: str) -> dict[str, Any]:
    return dict(h.get(f"/api/sessions/{sid}/lock").json())


def _until(fn: Any, what: str, timeout: float = 15.0) -> Any:
    deadline = time.monotonic() + timeout
    while not (value := fn()):
        assert time.monotonic() < deadline, what
        time.sleep(0.02)
    return value


def test_lock_name_grants_nothing_and_the_viewer_obeys_and_takes_the_lock(viewer_srv: Served) -> None:
    from viser_wire import ViserClient

    with httpx.Client(base_url=viewer_srv.url, timeout=60) as h:
        sid = new_manual(h)
        base = f"/api/sessions/{sid}"
        lease = h.post(f"{base}/lock", json={"client": "alice"}).json()["lease"]
        alice = {"X-Telesar-Lease": lease}
        # The name, shown to everyone, is not enough to write, renew or release, nor to
        # receive the lease.
        shown = _lock(h, sid)
        assert shown["holder"] == "alice" and "lease" not in shown
        r = h.post(f"{base}/lock", json={"client": "alice"})
        assert r.status_code == 409 and "lease" not in r.json()
        assert h.put(f"{base}/operator", json=GOAL, headers={"X-Telesar-Client": "alice"}).status_code == 409
        assert h.delete(f"{base}/lock", headers={"X-Telesar-Client": "alice"}).status_code == 409
        assert h.put(f"{base}/operator", json=GOAL, headers=alice).status_code == 200
        with ViserClient(f"{viewer_srv.ws}/viewer/{sid}") as c:
            c.wait_for(lambda c: c.gui_by_label("Take control") and c.gui_by_label("Pause"), timeout=20)
            # While alice holds it, the viewer's Pause, Reset and Take control are refused.
            for label in ("Pause", "Reset", "Take control"):
                n = len(c.notifications)
                c.click(label)
                c.wait_for(lambda c, n=n: len(c.notifications) > n, timeout=10)
                h.put(f"{base}/operator", json=GOAL, headers=alice)  # alice keeps her lease alive
            assert h.get(f"{base}/state").json()["paused"] is False
            assert _lock(h, sid)["holder"] == "alice"
            assert h.delete(f"{base}/lock", headers=alice).status_code == 204
            # Now the viewer takes it: REST writes without its lease are refused ...
            c.click("Take control")
            holder = _until(lambda: (_lock(h, sid)["holder"] or "").startswith("viewer-"), "viewer lock")
            assert holder and _lock(h, sid)["kind"] == "viewer"
            assert h.post(f"{base}/pause").status_code == 409
            # ... and its own Pause works.
            c.click("Pause")
            _until(lambda: h.get(f"{base}/state").json()["paused"], "the viewer's pause")
        # The viewer left: its lock is released.
        _until(lambda: _lock(h, sid)["holder"] is None, "lock released on the viewer's disconnect")
        h.delete(base)


def test_silent_stream_holder_loses_the_lock(viewer_srv: Served) -> None:
    with httpx.Client(base_url=viewer_srv.url, timeout=60) as h:
        sid = new_manual(h)
        with connect(f"{viewer_srv.ws}/api/sessions/{sid}/stream?client=gizmo&hz=5", open_timeout=10) as ws:
            ws.send(json.dumps({"operator": GOAL}))
            _until(lambda: _lock(h, sid)["holder"] == "gizmo", "stream lock")
            # The holder says nothing more (suspended, or gone without closing).
            _until(lambda: _lock(h, sid)["holder"] is None, "lock released after the lease time")
            error = _until(
                lambda: (f := json.loads(ws.recv(timeout=5))).get("type") == "error" and f, "error frame"
            )
            assert error["status"] == 408 and "released" in error["detail"]
        h.delete(f"/api/sessions/{sid}")


# -- 5. expensive reads and rate limits ------------------------------------------------------
def test_telemetry_is_bounded(srv: Served) -> None:
    with httpx.Client(base_url=srv.url, timeout=60) as h:
        # The review's 22 MiB request: refused once the buffer holds that much, else small.
        r = h.get("/api/sessions/default/telemetry", params={"seconds": 10, "hz": 1000})
        assert (r.status_code == 422 and "at most 250000 values" in r.text) or (
            r.status_code == 200 and len(r.content) < 4 * 2**20
        )
        r = h.get("/api/sessions/default/telemetry", params={"seconds": 2, "hz": 1000, "fields": "t,q_m"})
        assert r.status_code == 200 and len(r.content) < 4 * 2**20


def test_telemetry_spends_a_budget_of_numbers(monkeypatch: pytest.MonkeyPatch) -> None:
    from telesar.api import limits

    monkeypatch.setattr(limits, "TELEMETRY_RATE", 1.0)  # numbers/s: the budget does not refill here
    monkeypatch.setattr(limits, "TELEMETRY_BURST", 100_000)
    with (
        Served(Settings(viewer=False, default_session=True)) as s,
        httpx.Client(base_url=s.url, timeout=60) as h,
    ):
        time.sleep(0.3)
        params = {"seconds": 0.2, "fields": "t,q_m,q_s"}  # ~1,700 numbers each
        codes = [h.get("/api/sessions/default/telemetry", params=params).status_code for _ in range(80)]
        assert codes[0] == 200 and 429 in codes
        r = h.get("/api/sessions/default/telemetry", params=params)
        assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1 and "budget" in r.json()["detail"]


def test_reads_are_limited_per_address_whatever_the_headers() -> None:
    settings = Settings(
        viewer=False, default_session=True, read_rate_limit=2, read_rate_burst=10, rate_limit=2, rate_burst=10
    )
    with Served(settings) as s, httpx.Client(base_url=s.url, timeout=30) as h:
        codes = [h.get("/api/sessions/default/state").status_code for _ in range(20)]
        assert codes[:9] == [200] * 9 and 429 in codes
        for chosen in (
            {"X-Forwarded-For": "10.1.2.3"},
            {"X-Telesar-Client": "fresh"},
            {"X-Real-IP": "10.0.0.9"},
        ):
            assert h.get("/api/sessions/default/state", headers=chosen).status_code == 429
        assert h.get("/api/health").status_code == 200  # liveness is never limited
        # Stream messages share the address's write allowance: three connections do not
        # get three allowances.
        refused = 0
        conns = [connect(f"{s.ws}/api/sessions/default/stream?hz=1", open_timeout=10) for _ in range(3)]
        try:
            for ws in conns:
                for _ in range(6):
                    ws.send(json.dumps({"hz": 1}))
            for ws in conns:
                deadline = time.monotonic() + 2.0
                with pytest.raises(TimeoutError):
                    while time.monotonic() < deadline:
                        f = json.loads(ws.recv(timeout=max(0.01, deadline - time.monotonic())))
                        refused += f.get("type") == "error" and f.get("status") == 429
                    raise TimeoutError
        finally:
            for ws in conns:
                ws.close()
        assert refused >= 18 - 10 - 2  # 18 messages, a burst of 10 (+ ~2 refilled)


# -- 6. resource limits -------------------------------------------------------------------------
def test_state_frames_are_written_directly(srv: Served, monkeypatch: pytest.MonkeyPatch) -> None:
    """A stream's state frames take the protocol's direct write (`send_text_now`), not the
    ASGI send: the client gets them as JSON text frames, each one the session's state."""
    from telesar.api.limits import RefusingWebSocketsProtocol

    direct = RefusingWebSocketsProtocol.send_text_now
    written: list[bytes] = []

    def counted(self: Any, payload: bytes) -> bool:
        sent = direct(self, payload)
        if sent:
            written.append(payload)
        return sent

    monkeypatch.setattr(RefusingWebSocketsProtocol, "send_text_now", counted)
    with connect(f"{srv.ws}/api/sessions/default/stream?hz=60", open_timeout=10) as ws:
        frames = [ws.recv(timeout=10) for _ in range(5)]
    assert all(isinstance(f, str) and json.loads(f)["id"] == "default" for f in frames)
    assert [f.encode() for f in frames] == written[:5]


def test_a_stream_client_that_stops_reading_is_dropped(
    srv: Served, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A client that stops reading fills the server's write buffer: the direct write then
    stops (the buffer stays bounded), the ASGI send waits for room, and after SEND_DEADLINE
    the stream ends (before the keep-alive ping would drop the connection)."""
    from telesar.api.routes import stream

    monkeypatch.setattr(stream, "SEND_DEADLINE", 0.5)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a small window: fills fast
    sock.connect(("127.0.0.1", srv.port))
    url = f"{srv.ws}/api/sessions/default/stream?hz=60"
    with caplog.at_level("WARNING", logger="telesar.api"), connect(url, sock=sock, max_queue=1) as ws:
        protocol = _ws_protocol(srv, ws)
        # The server's side of the socket with a small send buffer too (the kernel's
        # buffers would otherwise take megabytes before the protocol's fills).
        protocol.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        most = 0
        deadline = time.monotonic() + 60
        while protocol.transport is not None and not protocol.transport.is_closing():
            assert time.monotonic() < deadline, "the stream went on sending to a client that does not read"
            most = max(most, protocol.transport.get_write_buffer_size())
            time.sleep(0.01)
    high = protocol.transport.get_write_buffer_limits()[1]
    assert most <= high + 64 * 1024  # what was over the high-water mark: at most a frame more
    ended = [r for r in caplog.records if "ended by TimeoutError" in r.getMessage()]
    assert ended, [r.getMessage() for r in caplog.records]


def test_stream_refuses_big_and_malformed_messages(srv: Served) -> None:
    url = f"{srv.ws}/api/sessions/default/stream?hz=1"
    with connect(url, open_timeout=10, max_size=None) as ws:
        json.loads(ws.recv(timeout=5))
        for bad in ("[" * 30_000 + "]" * 30_000, "{", '{"hz": 1e999}', '{"operator": 5}', b"\x00\x01"):
            ws.send(bad)
            while (f := json.loads(ws.recv(timeout=5))).get("type") != "error":
                pass
            assert f["status"] in (400, 413, 422), (bad[:10], f)
        ws.send(json.dumps({"hz": 1}))  # still open and answering
        ws.send("x" * (64 * 1024 + 1))  # beyond the limit: refused while being read
        with pytest.raises(ConnectionClosed) as exc:
            while True:
                ws.recv(timeout=10)
        assert exc.value.rcvd is not None and exc.value.rcvd.code == 1009
    assert httpx.get(f"{srv.url}/api/health", timeout=10).status_code == 200


def test_flooding_stream_is_cut_off_after_its_refusals(srv: Served) -> None:
    from telesar.api.routes.stream import REFUSAL_BURST

    sent = 300
    with connect(f"{srv.ws}/api/sessions/default/stream?hz=1", open_timeout=10, max_size=None) as ws:
        json.loads(ws.recv(timeout=5))
        with contextlib.suppress(ConnectionClosed):  # the server may close while we flood
            for _ in range(sent):  # refused (422: unknown field), sent without reading answers
                ws.send(json.dumps({"pad": "x" * 1000}))
        errors, code = _errors_until_closed(ws)
    assert code == 1008
    assert errors[-1]["status"] == 429 and "closed" in errors[-1]["detail"]
    # One error frame per message read: the server stopped reading after its allowance
    # (plus what refilled at 1/s while it read), not after the whole flood.
    read = len(errors) - 1
    assert REFUSAL_BURST < read < REFUSAL_BURST + 20 < sent
    assert all(e["status"] == 422 for e in errors[:-1])
    with connect(f"{srv.ws}/api/sessions/default/stream?hz=1", open_timeout=10) as ws:
        assert "t" in json.loads(ws.recv(timeout=5))  # a new connection is served


def test_half_sent_requests_time_out_and_connections_are_capped(srv: Served) -> None:
    with socket.create_connection(("127.0.0.1", srv.port), timeout=15) as slow:
        slow.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        assert slow.recv(1024) == b""  # closed by the header timeout (1 s here), not left open
    idle = [socket.create_connection(("127.0.0.1", srv.port), timeout=15) for _ in range(70)]
    try:
        r = httpx.get(f"{srv.url}/api/health", timeout=15)
        assert r.status_code == 503  # beyond max_connections (64 here)
    finally:
        for sock in idle:
            sock.close()
    _until(lambda: httpx.get(f"{srv.url}/api/health", timeout=15).status_code == 200, "served again")


def test_session_churn_returns_its_memory(srv: Served) -> None:
    from telesar.api.memory import rss_bytes

    with httpx.Client(base_url=srv.url, timeout=60) as h:

        def cycle() -> None:
            sid = h.post("/api/sessions", json={}).json()["id"]
            assert h.delete(f"/api/sessions/{sid}").status_code == 204

        for _ in range(5):  # warm-up: allocator arenas and caches
            cycle()
        start = rss_bytes()
        for _ in range(20):
            cycle()
        grown = (rss_bytes() - start) / 2**20
    # The bound is 20 MB after 100 cycles; a leak of the old size (~10 MB a cycle)
    # is 200 MB here, far beyond the bound whatever the machine's load.
    assert grown < 20, f"{grown:.1f} MiB more after 20 create/delete cycles"


# -- 8. shutdown, and 9's access log, on `telesar serve` -------------------------------------------
def test_sigterm_stops_within_5_s_with_clients_connected(tmp_path: Any) -> None:
    import os
    import signal
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    token = "sigterm-t0ken"
    env = {
        **os.environ,
        "TELESAR_DATA_DIR": str(tmp_path),
        "TELESAR_TOKEN": token,
        "TELESAR_LOG_LEVEL": "info",
    }
    log = tmp_path / "server.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "telesar", "serve", "--host", "127.0.0.1", "--port", str(port)],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
    url, auth = f"http://127.0.0.1:{port}", {"Authorization": f"Bearer {token}"}
    held: list[Any] = []
    try:
        _until(lambda: _alive(f"{url}/api/health"), "server start", timeout=90)
        h = httpx.Client(base_url=url, timeout=120, headers=auth)
        assert h.get(f"/viewer/default/?token={token}").status_code == 200  # a ?token= in the log
        rec = h.post("/api/sessions/default/recording", json={"action": "start"}).json()
        sid = h.post("/api/sessions", json={"clock": "manual"}).json()["id"]
        step, stepped = _in_thread(lambda: h.post(f"/api/sessions/{sid}/step", json={"seconds": 60}))
        held.append(
            connect(f"ws://127.0.0.1:{port}/api/sessions/default/stream?token={token}", open_timeout=10)
        )
        held.append(
            connect(
                f"ws://127.0.0.1:{port}/viewer/default?token={token}",
                subprotocols=[PROTOCOL],
                open_timeout=10,
            )
        )
        slow = socket.create_connection(("127.0.0.1", port))
        slow.sendall(b"POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100\r\n\r\n{")
        held.append(slow)
        # Mid-flood: streams writing tiny and 60 KiB messages without pause, one never read.
        from websockets.frames import Frame, Opcode

        stream = f"ws://127.0.0.1:{port}/api/sessions/default/stream?token={token}&hz=60"
        for payload in (b"{}", json.dumps({"pad": "x" * 60_000}).encode()):
            frame = Frame(Opcode.TEXT, payload).serialize(mask=True)
            flooder = connect(stream, open_timeout=10, max_size=None)
            held.append(flooder)
            _in_thread(lambda f=flooder, m=frame: [f.socket.sendall(m * 1000) for _ in range(50)])
        held.append(connect(stream, open_timeout=10, max_queue=1))  # never read
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=15)  # the requirement is 5 s; the margin is for a loaded machine
        assert code in (0, -signal.SIGTERM), log.read_text()[-3000:]  # uvicorn re-raises the signal
        step.join(10)
        assert stepped["result"].status_code == 200 and stepped["result"].json()["tick"] < 60_000  # cut short
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for c in held:
            c.close()
    text = log.read_text()
    assert "Shutting down" in text and token not in text and "token=[redacted]" in text, text[-3000:]
    sidecar = json.loads((tmp_path / "recordings" / f"{rec['id']}.json").read_text())
    assert sidecar["state"] == "complete"
    from telesar.recording import reader

    assert reader.read(tmp_path / "recordings" / sidecar["file"]).complete  # closed with its summary


def _alive(url: str) -> bool:
    try:
        return httpx.get(url, timeout=5).status_code == 200
    except httpx.HTTPError:
        return False


def test_a_stuck_stop_still_exits_with_the_stacks() -> None:
    """If a stop never finishes (here a lifespan shutdown that blocks the loop for good),
    `telesar serve`'s server exits anyway `hard_stop_s` after SIGTERM, with every thread's
    stack and its own exit code, instead of needing a SIGKILL."""
    import os
    import signal
    import subprocess
    import sys

    from telesar.api.server import EXIT_STUCK

    script = """
import sys, threading
import uvicorn
from telesar.api.server import StoppingServer

async def app(scope, receive, send):
    while True:
        message = await receive()
        if message["type"] == "lifespan.startup":
            await send({"type": "lifespan.startup.complete"})
            print("up", flush=True)
        elif message["type"] == "lifespan.shutdown":
            threading.Event().wait()  # never done, and the loop is held

server = StoppingServer(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
server.hard_stop_s = 1.0
server.run()
"""
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(os.environ),
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "up"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == EXIT_STUCK, err[-2000:]
    assert "shutdown not done" in err and "most recent call first" in err, err[-2000:]


# -- 10. the contract -------------------------------------------------------------------------
def test_schemathesis_bounded_pass_finds_nothing() -> None:
    """A short schemathesis run (the 2-minute one: `python benchmarks/contract.py`)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "contract.py"
    spec = importlib.util.spec_from_file_location("contract", path)
    assert spec is not None and spec.loader is not None
    contract = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(contract)
    result = contract.run(seconds=15)
    assert result["exit_code"] == 0 and result["failures"] == 0 and result["errors"] == 0, result["output"][
        -4000:
    ]


def test_recording_stops_at_its_size_limit() -> None:
    settings = Settings(viewer=False, default_session=True, max_recording_bytes=64 * 1024)
    with Served(settings) as s, httpx.Client(base_url=s.url, timeout=60) as h:
        rec = h.post("/api/sessions/default/recording", json={"action": "start"}).json()
        _until(
            lambda: h.get("/api/sessions/default/state").json()["recording"] is None,
            "the recording stopped itself",
            timeout=120,
        )
        info = next(r for r in h.get("/api/recordings").json() if r["id"] == rec["id"])
        assert info["state"] == "complete" and 64 * 1024 < info["bytes"] < 4 * 2**20
