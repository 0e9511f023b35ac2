"""The control lock (one driver per session), the e-stop latch, and the status contract."""

from __future__ import annotations

import json
import time
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from telesar.api.app import create_app
from telesar.config import Settings

GOAL = {"position": [0.3, -0.05, -0.26]}


def manual(c: Any) -> str:
    r = c.post("/api/sessions", json={"clock": "manual"})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def as_(name: str) -> dict[str, str]:
    return {"X-Telesar-Client": name}


def test_second_driver_gets_409_naming_the_holder(client: TestClient) -> None:
    sid = manual(client)
    base = f"/api/sessions/{sid}"
    assert client.get(f"{base}/lock").json()["holder"] is None
    assert client.put(f"{base}/operator", json=GOAL).status_code == 200  # nobody holds it: open
    r = client.post(f"{base}/lock", json={"client": "alice"})
    assert r.status_code == 200, r.text
    grant = r.json()
    assert grant["holder"] == "alice" and grant["kind"] == "rest" and grant["lease"]
    assert grant["expires_in"] == pytest.approx(10.0)  # operator_timeout 1 s x lease_factor 10
    state = client.get(f"{base}/state").json()
    assert state["driver"] == "alice" and state["operator"]["state"] == "active"

    r = client.post(f"{base}/lock", json={"client": "bob"})
    assert r.status_code == 409 and r.json()["holder"] == "alice" and "alice" in r.json()["detail"]
    for method, suffix, body in (
        ("PUT", "/operator", GOAL),
        ("PUT", "/control", {"law": "symmetric"}),
        ("PUT", "/environment", {"wall": False}),
        ("POST", "/step", {"seconds": 0.01}),
        ("POST", "/pause", None),
        ("POST", "/resume", None),
        ("POST", "/reset", None),
    ):
        for headers in ({}, as_("bob"), {"X-Telesar-Lease": "forged"}):
            r = client.request(method, f"{base}{suffix}", json=body, headers=headers)
            assert r.status_code == 409, (method, suffix, headers, r.text)
            assert r.json()["holder"] == "alice"
    assert client.get(f"{base}/control").json()["law"] == "impedance"  # nothing changed
    # The holder writes with its lease (its name is no credential); watchers still read;
    # anyone may e-stop.
    lease = {"X-Telesar-Lease": grant["lease"]}
    r = client.put(f"{base}/operator", json=GOAL, headers=as_("alice"))
    assert r.status_code == 409 and "lease" not in r.json()
    assert client.put(f"{base}/operator", json=GOAL, headers=lease).status_code == 200
    assert client.post(f"{base}/step", json={"seconds": 0.01}, headers=lease).status_code == 200
    assert client.get(f"{base}/state", headers=as_("bob")).status_code == 200
    assert client.post(f"{base}/estop", headers=as_("bob")).json()["status"] == "estopped"
    assert client.post(f"{base}/reset", headers=as_("bob")).status_code == 409  # only the driver resets
    assert client.post(f"{base}/reset", headers=lease).json()["status"] != "estopped"
    # Renewing needs the lease and keeps it (the name alone gets a 409 without the lease).
    r = client.post(f"{base}/lock", json={"client": "alice"})
    assert r.status_code == 409 and "lease" not in r.json()
    assert (
        client.post(f"{base}/lock", json={"client": "alice"}, headers=lease).json()["lease"] == grant["lease"]
    )
    # Releasing needs the holder's lease.
    assert client.delete(f"{base}/lock", headers=as_("alice")).status_code == 409
    r = client.delete(f"{base}/lock", headers=as_("bob"))
    assert r.status_code == 409 and r.json()["holder"] == "alice"
    assert client.delete(f"{base}/lock", headers=lease).status_code == 204
    state = client.post(f"{base}/step", json={"seconds": 0.01}).json()
    assert state["driver"] is None and state["operator"]["state"] == "frozen"  # released: it holds
    assert client.delete(f"{base}/lock").status_code == 204  # idempotent
    client.delete(base)


def test_takeover(client: TestClient) -> None:
    sid = manual(client)
    base = f"/api/sessions/{sid}"
    first = client.post(f"{base}/lock", json={"client": "alice"}).json()
    r = client.post(f"{base}/lock", json={"client": "bob", "takeover": True})
    assert r.status_code == 200 and r.json()["holder"] == "bob" and r.json()["lease"] != first["lease"]
    bob = {"X-Telesar-Lease": r.json()["lease"]}
    assert client.get(f"{base}/state").json()["driver"] == "bob"
    r = client.put(f"{base}/operator", json=GOAL, headers={"X-Telesar-Lease": first["lease"]})
    assert r.status_code == 409 and r.json()["holder"] == "bob"  # alice's lease is void
    assert client.put(f"{base}/operator", json=GOAL, headers=as_("bob")).status_code == 409
    assert client.put(f"{base}/operator", json=GOAL, headers=bob).status_code == 200
    client.delete(base)


@pytest.mark.parametrize(
    "body",
    [{}, {"client": ""}, {"client": "x" * 65}, {"client": "a\nb"}, {"client": 5}, {"client": "a", "x": 1}],
)
def test_bad_lock_requests_are_422(client: TestClient, body: Any) -> None:
    sid = manual(client)
    r = client.post(f"/api/sessions/{sid}/lock", json=body)
    assert r.status_code == 422, r.text
    assert client.get(f"/api/sessions/{sid}/lock").json()["holder"] is None
    client.delete(f"/api/sessions/{sid}")


def test_rest_lease_expires_without_writes() -> None:
    app = create_app(Settings(viewer=False, default_session=False, lease_factor=0.3))  # 0.3 s
    with TestClient(app) as c:
        sid = manual(c)
        base = f"/api/sessions/{sid}"
        alice = {"X-Telesar-Lease": c.post(f"{base}/lock", json={"client": "alice"}).json()["lease"]}
        for _ in range(4):  # writing keeps it
            time.sleep(0.15)
            assert c.put(f"{base}/operator", json=GOAL, headers=alice).status_code == 200
        assert c.put(f"{base}/operator", json=GOAL, headers=as_("bob")).status_code == 409
        deadline = time.monotonic() + 5
        while c.get(f"{base}/state").json()["driver"] is not None:  # the sweeper drops it
            assert time.monotonic() < deadline, "the idle lease did not expire"
            time.sleep(0.05)
        assert c.get(f"{base}/lock").json()["holder"] is None
        assert c.put(f"{base}/operator", json=GOAL, headers=as_("bob")).status_code == 200


# -- through a real server: the stream takes the lock -------------------------------------------
def _until_error(ws: Any, timeout: float = 5.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = json.loads(ws.recv(timeout=timeout))
        if frame.get("type") == "error":
            return dict(frame)
    raise AssertionError("no error frame")


def test_stream_takes_the_lock_and_releases_it_on_disconnect(live: Any, http: httpx.Client) -> None:
    base_ws = live[0].ws_url
    sid = http.post("/api/sessions", json={"clock": "manual"}).json()["id"]
    url = f"{base_ws}/api/sessions/{sid}/stream?hz=20"
    try:
        with connect(f"{url}&client=gizmo", open_timeout=10) as driver:
            json.loads(driver.recv(timeout=5))
            driver.send(json.dumps({"operator": GOAL}))
            deadline = time.monotonic() + 5
            while http.get(f"/api/sessions/{sid}/lock").json()["holder"] != "gizmo":
                assert time.monotonic() < deadline
                time.sleep(0.02)
            lock = http.get(f"/api/sessions/{sid}/lock").json()
            assert lock["kind"] == "stream" and lock["expires_in"] is None
            assert http.get(f"/api/sessions/{sid}/state").json()["driver"] == "gizmo"
            # REST writes and a second stream driver are refused, naming the holder.
            r = http.put(f"/api/sessions/{sid}/operator", json=GOAL)
            assert r.status_code == 409 and r.json()["holder"] == "gizmo"
            with connect(f"{url}&client=other", open_timeout=10) as watcher:
                json.loads(watcher.recv(timeout=5))  # watching is fine
                watcher.send(json.dumps({"operator": {"position": [0.3, -0.04, -0.26]}}))
                err = _until_error(watcher)
                assert err["status"] == 409 and err["holder"] == "gizmo" and "gizmo" in err["detail"]
            goal = http.get(f"/api/sessions/{sid}/state").json()["operator"]["goal"]["position"]
            assert goal == GOAL["position"]  # the refused goal changed nothing
        # The driver disconnected: the lock is released and the master holds.
        deadline = time.monotonic() + 5
        while http.get(f"/api/sessions/{sid}/state").json()["driver"] is not None:
            assert time.monotonic() < deadline, "the lock was not released on disconnect"
            time.sleep(0.02)
        state = http.post(f"/api/sessions/{sid}/step", json={"seconds": 0.01}).json()
        assert state["operator"]["state"] == "frozen"
        assert http.get(f"/api/sessions/{sid}/lock").json()["holder"] is None
    finally:
        http.delete(f"/api/sessions/{sid}")


def test_stream_takeover_and_release(live: Any, http: httpx.Client) -> None:
    base_ws = live[0].ws_url
    sid = http.post("/api/sessions", json={"clock": "manual"}).json()["id"]
    try:
        assert http.post(f"/api/sessions/{sid}/lock", json={"client": "script"}).status_code == 200
        with connect(f"{base_ws}/api/sessions/{sid}/stream?client=gizmo", open_timeout=10) as ws:
            json.loads(ws.recv(timeout=5))
            ws.send(json.dumps({"operator": GOAL}))
            assert _until_error(ws)["holder"] == "script"
            ws.send(json.dumps({"operator": GOAL, "takeover": True}))
            deadline = time.monotonic() + 5
            while http.get(f"/api/sessions/{sid}/lock").json()["holder"] != "gizmo":
                assert time.monotonic() < deadline
                time.sleep(0.02)
            r = http.put(f"/api/sessions/{sid}/operator", json=GOAL, headers=as_("script"))
            assert r.status_code == 409  # the script lost it
            ws.send(json.dumps({"release": True}))
            deadline = time.monotonic() + 5
            while http.get(f"/api/sessions/{sid}/lock").json()["holder"] is not None:
                assert time.monotonic() < deadline
                time.sleep(0.02)
        assert http.put(f"/api/sessions/{sid}/operator", json=GOAL).status_code == 200
    finally:
        http.delete(f"/api/sessions/{sid}")


# -- e-stop and status --------------------------------------------------------------------------
def test_estop_latches_through_rest_and_reset_clears_it(live: Any, http: httpx.Client) -> None:
    sid = http.post("/api/sessions", json={}).json()["id"]  # realtime
    try:
        time.sleep(0.2)
        s = http.post(f"/api/sessions/{sid}/estop").json()
        assert s["status"] == "estopped" and s["fault"] is None
        t0 = s["t"]
        time.sleep(0.3)
        s = http.get(f"/api/sessions/{sid}/state").json()
        assert s["status"] == "estopped" and s["t"] > t0  # latched while time runs on
        assert http.post(f"/api/sessions/{sid}/estop").json()["status"] == "estopped"  # idempotent
        s = http.post(f"/api/sessions/{sid}/reset").json()
        assert s["status"] in ("running", "aligning") and s["fault"] is None
        # The viewer's e-stop button calls Session.estop: the state shows it at once.
        entry = live[0].server.config.app.state.manager.get(sid)
        entry.session.estop("viewer")
        assert http.get(f"/api/sessions/{sid}/state").json()["status"] == "estopped"
        assert http.get(f"/api/sessions/{sid}").json()["status"] == "estopped"
        http.post(f"/api/sessions/{sid}/pause")
        assert http.get(f"/api/sessions/{sid}/state").json()["status"] == "estopped"  # most severe
        http.post(f"/api/sessions/{sid}/reset")
        assert http.get(f"/api/sessions/{sid}/state").json()["status"] == "paused"
        http.post(f"/api/sessions/{sid}/resume")
    finally:
        http.delete(f"/api/sessions/{sid}")


def test_fault_is_reported_with_its_reason(client: TestClient) -> None:
    sid = manual(client)
    entry = client.app.state.manager.get(sid)  # type: ignore[attr-defined]
    with entry.session.lock:
        entry.session._trip("test: watchdog tripped")
    entry.handle.invalidate()
    s = client.get(f"/api/sessions/{sid}/state").json()
    assert s["status"] == "faulted" and s["fault"] == "test: watchdog tripped"
    s = client.post(f"/api/sessions/{sid}/reset").json()
    assert s["status"] in ("running", "aligning") and s["fault"] is None
    client.delete(f"/api/sessions/{sid}")
