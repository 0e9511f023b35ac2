"""The network and passivity routes, the state's network block, the energy telemetry and
the stream's network message."""

from __future__ import annotations

from typing import Any

from fastapi.testclient import TestClient

from telesar.api.schemas import SessionState


def _manual(client: TestClient, **body: Any) -> str:
    r = client.post(
        "/api/sessions", json={"clock": "manual", "scenario": "dual_master", "axes": "yaw", **body}
    )
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def test_network_settings_and_what_they_do(client: TestClient) -> None:
    sid = _manual(client)
    base = f"/api/sessions/{sid}"
    got = client.get(f"{base}/network").json()
    assert got["settings"]["to_slave"]["delay_ms"] == 0.0 and got["to_slave"]["lost"] == 0
    r = client.put(f"{base}/network", json={"delay_ms": 30, "loss": 0.2, "to_master": {"delay_ms": 10}})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["settings"]["to_slave"]["delay_ms"] == 30 and body["settings"]["to_master"]["delay_ms"] == 10
    assert body["settings"]["to_master"]["loss"] == 0.2
    assert client.post(f"{base}/step", json={"seconds": 0.5}).status_code == 200
    state = client.get(f"{base}/state").json()
    SessionState.model_validate(state)
    net = state["network"]
    assert net["to_slave"]["delay_ms"] >= 30 and net["to_master"]["delay_ms"] >= 10
    assert 0.1 < net["to_slave"]["loss_rate"] < 0.3 and net["to_slave"]["sent"] == 500
    tel = client.get(
        f"{base}/telemetry", params={"seconds": 0.1, "fields": "delay_to_slave_ms,lost_to_slave"}
    )
    assert tel.status_code == 200 and min(tel.json()["data"]["delay_to_slave_ms"]) >= 30
    client.delete(base)


def test_network_errors_name_the_field_and_range(client: TestClient) -> None:
    sid = _manual(client)
    base = f"/api/sessions/{sid}/network"
    for body, field in (
        ({"loss": 1.5}, "loss"),
        ({"to_slave": {"jitter_ms": -1}}, "to_slave.jitter_ms"),
        ({"rate_hz": 5000}, "rate_hz"),
        ({"burst_exit": 0}, "burst_exit"),
    ):
        r = client.put(base, json=body)
        assert r.status_code == 422, (body, r.text)
        assert field in r.text and ("<=" in r.text or "<" in r.text), r.text
    r = client.put(base, json={"delay": 3})
    assert r.status_code == 422 and "delay" in r.text
    assert client.get(base).json()["settings"]["to_slave"]["loss"] == 0.0  # nothing changed
    client.delete(f"/api/sessions/{sid}")


def test_passivity_tool_and_meters(client: TestClient) -> None:
    sid = _manual(client, law="symmetric")
    base = f"/api/sessions/{sid}"
    assert client.put(f"{base}/passivity", json={"tool": "wave"}).status_code == 422  # needs P-F
    r = client.put(f"{base}/passivity", json={"tool": "tdpa"})
    assert r.status_code == 200 and r.json()["tool"] == "tdpa"
    client.put(f"{base}/network", json={"delay_ms": 50})
    client.put(f"{base}/operator", json={"position": [0.35, -0.15, -0.05]})
    client.post(f"{base}/step", json={"seconds": 1.0})
    meters = client.get(f"{base}/passivity").json()
    assert meters["observer_master_J"] >= -1e-9 and meters["observer_slave_J"] >= -1e-9
    assert meters["energy_generated_J"] <= 1e-9
    client.delete(base)


def test_stream_network_message(live: Any, http: Any) -> None:
    """Through a real server: a {"network": ...} message sets the network (the state frames
    carry it); a bad one gets a 422 error frame naming the field."""
    import json

    from websockets.sync.client import connect

    server = live[0]
    sid = http.post(
        "/api/sessions", json={"clock": "manual", "scenario": "dual_master", "axes": "yaw"}
    ).json()["id"]
    with connect(f"{server.ws_url}/api/sessions/{sid}/stream", open_timeout=10) as ws:
        first = json.loads(ws.recv(timeout=10))
        assert first["network"]["settings"]["to_slave"]["delay_ms"] == 0.0
        ws.send(json.dumps({"network": {"delay_ms": 40}}))
        ws.send(json.dumps({"network": {"loss": 7}}))
        error = None
        for _ in range(100):
            msg = json.loads(ws.recv(timeout=10))
            if msg.get("type") == "error":
                error = msg
                break
        assert error is not None and error["status"] == 422 and "loss" in str(error["detail"])
    got = http.get(f"/api/sessions/{sid}/network").json()
    assert got["settings"]["to_slave"]["delay_ms"] == 40.0 and got["settings"]["to_slave"]["loss"] == 0.0
    http.delete(f"/api/sessions/{sid}")
