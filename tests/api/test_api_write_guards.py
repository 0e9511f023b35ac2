"""Issue 12: deleting a session and starting or stopping its recording are writes, guarded
by the control lock like every other (REST and the 3D viewer's Recordings folder), through
a real server. Nobody holding the lock: allowed, as for the other writes."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest

from telesar.api.app import create_app
from telesar.config import Settings


@pytest.fixture(scope="module")
def url(start_server: Callable[[Any], Any]) -> str:
    return str(start_server(create_app(Settings(viewer=False, default_session=False))).url)


@pytest.fixture()
def h(url: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=url, timeout=60) as c:
        yield c


def _manual(h: httpx.Client) -> str:
    r = h.post("/api/sessions", json={"clock": "manual"})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def _lock_conflict(r: httpx.Response, holder: str) -> None:
    """The documented 409 `LockConflict` body naming the holder."""
    assert r.status_code == 409, r.text
    body = r.json()
    assert set(body) == {"detail", "holder"} and body["holder"] == holder, body
    assert holder in body["detail"] and "takeover" in body["detail"]


def test_recording_start_stop_and_delete_need_the_lock(h: httpx.Client) -> None:
    sid = _manual(h)
    base = f"/api/sessions/{sid}"
    lease = h.post(f"{base}/lock", json={"client": "alice"}).json()["lease"]
    alice = {"X-Telesar-Lease": lease}
    # Someone else (no lease, the holder's name, a wrong lease): refused, nothing happens.
    for others in ({}, {"X-Telesar-Client": "alice"}, {"X-Telesar-Lease": "guess"}):
        _lock_conflict(h.post(f"{base}/recording", json={"action": "start"}, headers=others), "alice")
        _lock_conflict(h.delete(base, headers=others), "alice")
    assert h.get(f"{base}/state").json()["recording"] is None
    assert sid in {s["id"] for s in h.get("/api/sessions").json()}
    # The holder may.
    rec = h.post(f"{base}/recording", json={"action": "start"}, headers=alice)
    assert rec.status_code == 200, rec.text
    h.post(f"{base}/step", json={"seconds": 0.05}, headers=alice)
    _lock_conflict(h.post(f"{base}/recording", json={"action": "stop"}), "alice")
    assert h.get(f"{base}/state").json()["recording"] == rec.json()["id"]
    stopped = h.post(f"{base}/recording", json={"action": "stop"}, headers=alice)
    assert stopped.status_code == 200 and stopped.json()["state"] == "complete", stopped.text
    # A state conflict keeps its own (holder-less) body.
    again = h.post(f"{base}/recording", json={"action": "stop"}, headers=alice)
    assert again.status_code == 409 and again.json().get("holder") is None, again.text
    assert h.delete(base, headers=alice).status_code == 204
    assert sid not in {s["id"] for s in h.get("/api/sessions").json()}


def test_without_a_lock_holder_anyone_may(h: httpx.Client) -> None:
    sid = _manual(h)
    base = f"/api/sessions/{sid}"
    assert h.get(f"{base}/lock").json()["holder"] is None
    assert h.post(f"{base}/recording", json={"action": "start"}).status_code == 200
    assert h.post(f"{base}/recording", json={"action": "stop"}).status_code == 200
    assert h.delete(base).status_code == 204


def test_the_contract_documents_the_lock_conflict() -> None:
    spec = create_app(Settings(viewer=False, default_session=False)).openapi()
    for path, method in (
        ("/api/sessions/{session_id}", "delete"),
        ("/api/sessions/{session_id}/recording", "post"),
    ):
        ref = spec["paths"][path][method]["responses"]["409"]["content"]["application/json"]["schema"]
        assert ref["$ref"].endswith("/LockConflict"), (path, ref)


# -- the 3D viewer's Recordings folder ---------------------------------------------------------
@pytest.fixture(scope="module")
def viewer_url(start_server: Callable[[Any], Any]) -> str:
    """The real viewer hub (viser GUI through the relay)."""
    from telesar.viz.hub import ViewerHub

    hub = ViewerHub()
    app = create_app(Settings(viewer=True, default_session=False), hub_factory=lambda: hub)
    return str(start_server(app).url)


def _until(fn: Callable[[], Any], what: str, timeout: float = 30.0) -> Any:
    deadline = time.monotonic() + timeout
    while not (value := fn()):
        assert time.monotonic() < deadline, what
        time.sleep(0.05)
    return value


def test_viewer_recordings_folder_obeys_the_lock(viewer_url: str) -> None:
    from viser_wire import ViserClient

    ws = viewer_url.replace("http://", "ws://")
    with httpx.Client(base_url=viewer_url, timeout=60) as h:
        sid = _manual(h)
        base = f"/api/sessions/{sid}"
        lease = h.post(f"{base}/lock", json={"client": "alice"}).json()["lease"]
        alice = {"X-Telesar-Lease": lease}
        state = lambda: h.get(f"{base}/state").json()  # noqa: E731
        with ViserClient(f"{ws}/viewer/{sid}") as c:
            c.wait_for(
                lambda c: c.gui_by_label("Start recording") and c.gui_by_label("Take control"), timeout=30
            )
            # alice holds the lock: the viewer's Start recording is refused, with a notification.
            n = len(c.notifications)
            c.click("Start recording")
            c.wait_for(lambda c: len(c.notifications) > n, timeout=20)
            assert "rejected" in str(c.notifications[-1]) and "alice" in str(c.notifications[-1])
            assert state()["recording"] is None
            # alice starts one; the viewer may not stop it.
            rec = h.post(f"{base}/recording", json={"action": "start"}, headers=alice).json()
            n = len(c.notifications)
            c.click("Stop recording")
            c.wait_for(lambda c: len(c.notifications) > n, timeout=20)
            assert state()["recording"] == rec["id"]
            assert h.delete(f"{base}/lock", headers=alice).status_code == 204
            # The viewer takes the lock: REST without its lease is refused; its own button works.
            c.click("Take control")
            _until(
                lambda: (h.get(f"{base}/lock").json()["holder"] or "").startswith("viewer-"), "viewer lock"
            )
            holder = h.get(f"{base}/lock").json()["holder"]
            _lock_conflict(h.post(f"{base}/recording", json={"action": "stop"}), holder)
            _lock_conflict(h.delete(base), holder)
            c.click("Stop recording")
            _until(lambda: state()["recording"] is None, "the viewer's stop")
        _until(lambda: h.get(f"{base}/lock").json()["holder"] is None, "lock released on disconnect")
        done = next(r for r in h.get("/api/recordings").json() if r["id"] == rec["id"])
        assert done["state"] == "complete"
        assert h.delete(base).status_code == 204
