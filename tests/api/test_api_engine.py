"""The tick's engine through the API: chosen at creation, shown in the state and info,
recorded in the session's configuration; a bad name is a 422 naming the field."""

from __future__ import annotations

from fastapi.testclient import TestClient

from telesar.engine import available


def test_engine_is_chosen_and_shown(client: TestClient) -> None:
    default = "compiled" if available() else "python"
    r = client.post("/api/sessions", json={"clock": "manual", "scenario": "dual_master"})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["engine"] == default
    assert client.get(f"/api/sessions/{sid}/state").json()["engine"] == default
    r = client.post("/api/sessions", json={"clock": "manual", "engine": "python"})
    assert r.status_code == 201, r.text
    ref = r.json()["id"]
    assert client.post(f"/api/sessions/{ref}/step", json={"seconds": 0.05}).status_code == 200
    state = client.get(f"/api/sessions/{ref}/state").json()
    assert state["engine"] == "python" and state["tick"] == 50
    r = client.post("/api/sessions", json={"clock": "manual", "engine": "fortran"})
    assert r.status_code == 422 and "engine" in r.text
    for s in (sid, ref):
        client.delete(f"/api/sessions/{s}")
