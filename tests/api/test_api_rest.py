"""REST contract through the in-process TestClient: sessions, control, operator,
environment, stepping, state, telemetry, laws, experiments and the error mapping."""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from telesar.api.app import create_app
from telesar.api.schemas import SessionState
from telesar.config import Settings
from telesar.control import registry

GAINS = {
    "M": [3.0, 3.0, 3.0, 0.05, 0.05, 0.05],
    "B": [60.0, 60.0, 60.0, 0.5, 0.5, 0.5],
    "K": [200.0, 200.0, 200.0, 2.0, 2.0, 2.0],
}


def manual(client: TestClient, **body: Any) -> str:
    r = client.post("/api/sessions", json={"clock": "manual", **body})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


#: Keys whose value may be null in a healthy state.
NULLABLE = {
    "fault",
    "theta3",
    "q",
    "rtf",
    "behind_ms",
    "lateness_ms",
    "tick_ms",
    "error",
    "driver",
    "recording",
    # explanations: the fields that do not apply to an item's kind (a status has no joint)
    "side",
    "joint",
    "end",
    "value",
    "limit",
    "unit",
    "worker",  # the runner's, for realtime sessions of a pool only
    "priority",
    "late_ticks",
}


def finite(obj: Any) -> bool:
    """No NaN, infinity or null number anywhere in a JSON value (NULLABLE keys aside)."""
    if obj is None:
        return False
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all((v is None and k in NULLABLE) or finite(v) for k, v in obj.items())
    if isinstance(obj, list):
        return all(finite(x) for x in obj)
    return True


def comparable(state: dict[str, Any]) -> dict[str, Any]:
    """The state without the runner's timing figures."""
    return {k: v for k, v in state.items() if k != "runner"}


# -- basics --------------------------------------------------------------------------------------
def test_health_and_docs(client: TestClient) -> None:
    h = client.get("/api/health").json()
    assert h["status"] == "ok" and h["sessions"] == 0 and h["viewer"] is False
    assert client.get("/docs").status_code == 200
    spec = client.get("/openapi.json").json()
    for path in (
        "/api/sessions",
        "/api/sessions/{session_id}/state",
        "/api/laws",
        "/api/sessions/{session_id}/telemetry",
        "/api/experiments/{name}",
    ):
        assert path in spec["paths"]
    props = spec["components"]["schemas"]["Forces"]["properties"]
    assert "operator's hand on the master grip" in props["operator"]["description"]
    assert "slave applies to the environment" in props["environment"]["description"]
    assert "F_o = F_e" in props["environment"]["description"]


def test_laws_describe_the_registry(client: TestClient) -> None:
    laws = client.get("/api/laws").json()
    assert [law["name"] for law in laws] == registry.names()
    imp = next(law for law in laws if law["name"] == "impedance")
    m = next(p for p in imp["params"] if p["name"] == "M")
    assert m["size"] == 6 and m["unit"] == "kg" and m["default"][0] == 6.0 and m["max"] > m["min"]
    assert client.get("/api/laws/symmetric").json()["name"] == "symmetric"
    r = client.get("/api/laws/nope")
    assert r.status_code == 422 and "impedance" in r.text


def test_session_lifecycle(client: TestClient) -> None:
    r = client.post("/api/sessions", json={"clock": "manual", "scenario": "dual_master", "axes": "yaw"})
    assert r.status_code == 201
    info = r.json()
    sid = info["id"]
    assert info["viewer_url"] == f"/viewer/{sid}/" and info["clock"] == "manual"
    assert sid in [s["id"] for s in client.get("/api/sessions").json()]
    assert client.get(f"/api/sessions/{sid}").json()["scenario"] == "dual_master"
    state = client.get(f"/api/sessions/{sid}/state").json()
    SessionState.model_validate(state)
    assert state["t"] == 0.0 and len(state["master"]["q"]) == 1 and len(state["tracking_error"]) == 1
    assert client.delete(f"/api/sessions/{sid}").status_code == 204
    assert client.get(f"/api/sessions/{sid}").status_code == 404
    assert client.delete(f"/api/sessions/{sid}").status_code == 404


def test_empty_create_body_makes_a_default_realtime_session(client: TestClient) -> None:
    r = client.post("/api/sessions")
    assert r.status_code == 201 and r.json()["clock"] == "realtime" and r.json()["law"] == "impedance"
    sid = r.json()["id"]
    assert client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.1}).status_code == 409
    client.delete(f"/api/sessions/{sid}")


# -- the twin moves ------------------------------------------------------------------------------
def test_master_then_slave_follow_the_operator(client: TestClient) -> None:
    sid = manual(client, law="impedance", environment={"wall": False})
    r = client.put(f"/api/sessions/{sid}/control", json={"law": "impedance", "params": GAINS})
    assert r.status_code == 200 and r.json()["params"]["K"] == GAINS["K"]
    s0 = client.get(f"/api/sessions/{sid}/state").json()
    assert s0["environment"]["wall"] is False
    home = np.array(s0["master"]["wrist"]["position"])
    goal = home + np.array([0.06, 0.0, 0.03])
    r = client.put(f"/api/sessions/{sid}/operator", json={"position": goal.tolist()})
    assert r.status_code == 200 and np.allclose(r.json()["position"], goal)

    s1 = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.1}).json()
    assert s1["t"] == pytest.approx(0.1)
    m1 = np.linalg.norm(np.array(s1["master"]["wrist"]["position"]) - home)
    sl1 = np.linalg.norm(np.array(s1["slave"]["wrist"]["position"]) - home)
    assert m1 > 0.005  # the hand drags the master toward the goal ...
    assert 0.0 < sl1 < m1  # ... and the slave follows behind it

    s2 = client.post(f"/api/sessions/{sid}/step", json={"seconds": 1.5}).json()
    assert s2["status"] in ("running", "aligning") and finite(s2)
    assert np.linalg.norm(np.array(s2["master"]["wrist"]["position"]) - goal) < 0.015
    assert np.linalg.norm(np.array(s2["slave"]["wrist"]["position"]) - goal) < 0.015
    assert s2["law"] == "impedance" and s2["params"]["K"] == GAINS["K"]
    client.delete(f"/api/sessions/{sid}")


def test_switching_laws_mid_run_gives_no_nan(client: TestClient) -> None:
    sid = manual(client)
    home = np.array(client.get(f"/api/sessions/{sid}/state").json()["master"]["wrist"]["position"])
    laws = ["symmetric", "force_feedback", "impedance", "force_feedback", "symmetric", "impedance"]
    for i, law in enumerate(laws):
        offset = 0.03 * np.array([np.cos(i), np.sin(i), 0.5])
        assert (
            client.put(
                f"/api/sessions/{sid}/operator", json={"position": (home + offset).tolist()}
            ).status_code
            == 200
        )
        assert client.put(f"/api/sessions/{sid}/control", json={"law": law}).status_code == 200
        assert client.get(f"/api/sessions/{sid}/control").json()["law"] == law
        state = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.15}).json()
        assert state["law"] == law and state["status"] in ("running", "aligning"), state["fault"]
        assert finite(state)
    tl = client.get(
        f"/api/sessions/{sid}/telemetry", params={"seconds": 0.9, "fields": "F_o,F_e,tau_m,tau_s,x_s"}
    )
    assert all(finite(v) for v in tl.json()["data"].values())
    client.delete(f"/api/sessions/{sid}")


def test_control_merges_and_switching_law_takes_its_defaults(client: TestClient) -> None:
    sid = manual(client)
    client.get(f"/api/sessions/{sid}/state")  # a snapshot that must not be served stale below
    client.put(f"/api/sessions/{sid}/control", json={"params": {"K": GAINS["K"]}})
    client.put(f"/api/sessions/{sid}/control", json={"params": {"B": GAINS["B"]}})  # no tick between
    c = client.get(f"/api/sessions/{sid}/control").json()
    assert c["params"]["K"] == GAINS["K"] and c["params"]["B"] == GAINS["B"]
    state = client.get(f"/api/sessions/{sid}/state").json()
    assert state["params"]["K"] == GAINS["K"] and state["params"]["B"] == GAINS["B"]
    assert state["params"]["M"] == [6.0, 6.0, 6.0, 0.06, 0.06, 0.06]  # untouched: kept
    # A law, then a parameter of the new law, with no tick between.
    assert client.put(f"/api/sessions/{sid}/control", json={"law": "symmetric"}).status_code == 200
    r = client.put(f"/api/sessions/{sid}/control", json={"params": {"Kp": [50.0] * 3 + [0.5] * 3}})
    assert r.status_code == 200, r.text
    state = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.01}).json()
    assert state["law"] == "symmetric" and state["params"]["Kp"][0] == 50.0
    assert state["params"]["Kv"] == [19.6] * 3 + [0.196] * 3  # the new law's default
    client.delete(f"/api/sessions/{sid}")


def test_pause_resume_reset(client: TestClient) -> None:
    sid = manual(client)
    client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.05})
    paused = client.post(f"/api/sessions/{sid}/pause").json()
    assert paused["paused"] is True and paused["status"] == "paused"
    r = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.05})
    assert r.status_code == 409 and "paused" in r.json()["detail"]
    assert client.post(f"/api/sessions/{sid}/resume").json()["paused"] is False
    assert client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.05}).json()["t"] == pytest.approx(0.1)
    client.put(f"/api/sessions/{sid}/control", json={"params": {"K": GAINS["K"]}})
    assert client.post(f"/api/sessions/{sid}/estop").json()["status"] == "estopped"
    s = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.05}).json()
    assert s["status"] == "estopped" and finite(s)  # latched, damping only
    s = client.post(f"/api/sessions/{sid}/reset").json()
    assert s["t"] == 0.0 and s["tick"] == 0 and s["status"] in ("running", "aligning")
    assert s["total_ticks"] == 150  # counts on across resets
    s = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.01}).json()
    assert s["params"]["K"] == GAINS["K"]  # kept across the reset
    client.delete(f"/api/sessions/{sid}")


def test_environment(client: TestClient) -> None:
    sid = manual(client, environment={"wall_x": 0.6, "forearm_weight": True})
    env = client.get(f"/api/sessions/{sid}/environment").json()
    assert env == {"wall": True, "wall_x": 0.6, "forearm_weight": True, "partner": False}
    assert (
        client.put(f"/api/sessions/{sid}/environment", json={"partner": True, "wall": False}).status_code
        == 200
    )
    state = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.01}).json()
    assert state["environment"] == {"wall": False, "wall_x": 0.6, "forearm_weight": True, "partner": True}
    client.delete(f"/api/sessions/{sid}")
    dual = manual(client, scenario="dual_master")
    r = client.put(f"/api/sessions/{dual}/environment", json={"partner": True})
    assert r.status_code == 422 and "partner" in r.text
    r = client.post("/api/sessions", json={"scenario": "dual_master", "environment": {"partner": True}})
    assert r.status_code == 422 and "partner" in r.text
    client.delete(f"/api/sessions/{dual}")


def test_telemetry_window(client: TestClient) -> None:
    sid = manual(client, scenario="dual_master")
    client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.5})
    tl = client.get(f"/api/sessions/{sid}/telemetry", params={"seconds": 0.2}).json()
    assert tl["hz"] == 1000.0 and tl["rows"] == 200 and len(tl["data"]["t"]) == 200
    assert tl["data"]["t"][-1] == pytest.approx(0.5) and len(tl["data"]["F_o"][0]) == tl["fields"]["F_o"] == 6
    assert tl["data"]["theta3"] == [None] * 200  # NaN (no swivel IK in dual_master) -> null
    tl = client.get(
        f"/api/sessions/{sid}/telemetry", params={"seconds": 0.5, "hz": 50, "fields": "t,F_e"}
    ).json()
    assert set(tl["data"]) == {"t", "F_e"} and tl["hz"] == 50.0 and tl["rows"] == 25
    assert np.allclose(np.diff(tl["data"]["t"]), 0.02) and tl["data"]["t"][-1] == pytest.approx(0.5)
    # Asking for more than exists returns what exists.
    assert client.get(f"/api/sessions/{sid}/telemetry", params={"seconds": 5}).json()["rows"] == 500
    for params in (
        {"seconds": 11},
        {"seconds": 0},
        {"seconds": "nan"},
        {"hz": 0},
        {"hz": 1e-310},
        {"hz": 0.05},
        {"hz": 2000},
        {"fields": "t,nope"},
        {"seconds": "inf"},
    ):
        r = client.get(f"/api/sessions/{sid}/telemetry", params=params)
        assert r.status_code == 422, (params, r.text)
    client.delete(f"/api/sessions/{sid}")


# -- bad requests change nothing ------------------------------------------------------------------
BAD: list[tuple[str, str, Any, str]] = [
    # (method, route suffix, JSON body or raw bytes, text the error must contain)
    ("PUT", "control", b'{"params": {"K": [NaN, 1, 1, 1, 1, 1]}}', "NaN"),
    ("PUT", "control", b'{"params": {"K": [Infinity, 1, 1, 1, 1, 1]}}', "Infinity"),
    ("PUT", "control", b'{"params": {"K": -Infinity}}', "Infinity"),
    ("PUT", "control", {"params": {"K": [1, 2, 3]}}, "K"),
    ("PUT", "control", {"params": {"K": 5}}, "K"),
    ("PUT", "control", {"params": {"K": [1e9, 1, 1, 1, 1, 1]}}, "K[0]"),
    ("PUT", "control", {"params": {"M": [0, 1, 1, 0.1, 0.1, 0.1]}}, "M[0]"),
    ("PUT", "control", {"params": {"B": [-1, 1, 1, 0.1, 0.1, 0.1]}}, "B[0]"),
    ("PUT", "control", {"params": {"Q": [1] * 6}}, "Q"),
    ("PUT", "control", {"params": {"K": ["a"] * 6}}, "K"),
    ("PUT", "control", {"law": "nope"}, "impedance"),
    ("PUT", "control", {"law": "symmetric", "params": {"M": [6] * 6}}, "M"),
    ("PUT", "control", {"law": 3}, "law"),
    ("PUT", "control", {"gain": 3}, "gain"),
    ("PUT", "control", b'{"law": "impedance"', "JSON"),
    ("PUT", "control", b"[1, 2", "JSON"),
    ("PUT", "control", b"\xff\xfe", "JSON"),
    ("PUT", "operator", {"position": [0.3, 0.0]}, "position"),
    ("PUT", "operator", {"position": [0.3, 0.0, 0.1, 0.2]}, "position"),
    ("PUT", "operator", {"position": [3.0, 0.0, 0.0]}, "position"),
    ("PUT", "operator", b'{"position": [0.3, NaN, 0.0]}', "NaN"),
    ("PUT", "operator", {"position": [0.3, 0.0, 0.0], "wxyz": [0, 0, 0, 0]}, "wxyz"),
    ("PUT", "operator", {"position": [0.3, 0.0, 0.0], "wxyz": [1, 0, 0]}, "wxyz"),
    ("PUT", "operator", {"position": [0.3, 0.0, 0.0], "wxyz": [1e308, 1e308, 0, 0]}, "wxyz"),
    ("PUT", "operator", {"position": [1e308, 1e308, 0.0]}, "position"),
    ("PUT", "operator", {"position": [0.8, 0.8, 0.0]}, "position"),
    ("PUT", "operator", {"position": [0.3, 0.0, 0.0], "swivel": 4.0}, "swivel"),
    ("PUT", "operator", {"position": "0.3, 0, 0"}, "position"),
    ("PUT", "operator", {"position": [True, 0.0, 0.0]}, "position"),
    ("PUT", "operator", {}, "position"),
    ("PUT", "environment", {"wall_x": 5.0}, "wall_x"),
    ("PUT", "environment", {"wall_x": "near"}, "wall_x"),
    ("PUT", "environment", b'{"wall_x": NaN}', "NaN"),
    ("PUT", "environment", {"ceiling": True}, "ceiling"),
    ("POST", "step", {"seconds": 0}, "seconds"),
    ("POST", "step", {"seconds": -1}, "seconds"),
    ("POST", "step", {"seconds": 61}, "seconds"),
    ("POST", "step", b'{"seconds": Infinity}', "Infinity"),
    ("POST", "step", {"seconds": "1"}, "seconds"),
    ("POST", "step", {}, "seconds"),
]


@pytest.fixture(scope="module")
def victim(client: TestClient) -> str:
    sid = manual(client)
    client.put(f"/api/sessions/{sid}/operator", json={"position": [0.3, -0.05, -0.28]})
    client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.05})
    return sid


def _send(client: TestClient, method: str, url: str, body: Any) -> Any:
    if isinstance(body, bytes):
        return client.request(method, url, content=body, headers={"content-type": "application/json"})
    return client.request(method, url, json=body)


@pytest.mark.parametrize(
    ("method", "route", "body", "needle"), BAD, ids=[f"{m}-{r}-{i}" for i, (m, r, _, _) in enumerate(BAD)]
)
def test_bad_input_is_422_and_changes_nothing(
    client: TestClient, victim: str, method: str, route: str, body: Any, needle: str
) -> None:
    base = f"/api/sessions/{victim}"
    before = (client.get(f"{base}/state").json(), client.get(f"{base}/control").json())
    r = _send(client, method, f"{base}/{route}", body)
    assert r.status_code == 422, r.text
    assert needle in r.text
    assert "Traceback" not in r.text
    detail = r.json()["detail"]
    assert isinstance(detail, list) and detail and all("msg" in d and "loc" in d for d in detail)
    # Nothing changed (test_a_failed_request_leaves_the_next_tick_unchanged steps as well).
    after = (client.get(f"{base}/state").json(), client.get(f"{base}/control").json())
    assert comparable(after[0]) == comparable(before[0]) and after[1] == before[1]


def test_a_failed_request_leaves_the_next_tick_unchanged(client: TestClient) -> None:
    """Two identical sessions; one gets every bad request. After stepping both, they agree."""
    a, b = manual(client, seed=3), manual(client, seed=3)
    for method, route, body, _ in BAD:
        _send(client, method, f"/api/sessions/{a}/{route}", body)
    for sid in (a, b):
        client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.05})
    sa, sb = (comparable(client.get(f"/api/sessions/{s}/state").json()) for s in (a, b))
    sa.pop("id"), sb.pop("id")
    assert sa == sb
    client.delete(f"/api/sessions/{a}"), client.delete(f"/api/sessions/{b}")


CREATE_BAD: list[tuple[Any, str]] = [
    ({"scenario": "mars"}, "scenario"),
    ({"law": "nope"}, "force_feedback"),
    ({"params": {"K": [1, 2]}}, "K"),
    ({"params": {"K": [20000] * 6}}, "K[0]"),
    (b'{"params": {"M": [NaN, 6, 6, 0.06, 0.06, 0.06]}}', "NaN"),
    ({"clock": "sundial"}, "clock"),
    ({"axes": "roll"}, "axes"),
    ({"scenario": "telesar", "axes": "yaw"}, "axes"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"environment": {"wall_x": 0.1}}, "wall_x"),
    ({"wall": False}, "wall"),
    (b"{", "JSON"),
    (b"null", "body"),
]


@pytest.mark.parametrize(("body", "needle"), CREATE_BAD)
def test_bad_create_is_422_and_creates_nothing(client: TestClient, body: Any, needle: str) -> None:
    before = client.get("/api/sessions").json()
    r = _send(client, "POST", "/api/sessions", body)
    if body == b"null":  # JSON null is "no body": the defaults
        assert r.status_code == 201
        client.delete(f"/api/sessions/{r.json()['id']}")
        return
    assert r.status_code == 422, r.text
    assert needle in r.text
    assert client.get("/api/sessions").json() == before


ROUTES = [
    ("GET", "", None),
    ("DELETE", "", None),
    ("GET", "/state", None),
    ("GET", "/control", None),
    ("PUT", "/control", {"law": "impedance"}),
    ("PUT", "/operator", {"position": [0.3, 0, 0]}),
    ("GET", "/environment", None),
    ("PUT", "/environment", {"wall": True}),
    ("POST", "/step", {"seconds": 0.1}),
    ("POST", "/pause", None),
    ("POST", "/resume", None),
    ("POST", "/reset", None),
    ("POST", "/estop", None),
    ("GET", "/telemetry", None),
]


@pytest.mark.parametrize(("method", "suffix", "body"), ROUTES)
def test_unknown_session_is_404(client: TestClient, method: str, suffix: str, body: Any) -> None:
    r = client.request(method, f"/api/sessions/no-such{suffix}", json=body)
    assert r.status_code == 404 and "no-such" in r.json()["detail"]


def test_realtime_step_is_409(client: TestClient) -> None:
    r = client.post("/api/sessions", json={"clock": "realtime"})
    sid = r.json()["id"]
    r = client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.1})
    assert r.status_code == 409 and "realtime" in r.json()["detail"]
    client.delete(f"/api/sessions/{sid}")


def test_too_many_sessions_is_409() -> None:
    app = create_app(Settings(viewer=False, default_session=False, max_sessions=1))
    with TestClient(app) as c:
        assert c.post("/api/sessions", json={"clock": "manual"}).status_code == 201
        r = c.post("/api/sessions", json={"clock": "manual"})
        assert r.status_code == 409 and "too many" in r.json()["detail"]


def test_internal_errors_are_a_bare_500() -> None:
    app = create_app(Settings(viewer=False, default_session=False))
    with TestClient(app, raise_server_exceptions=False) as c:

        def boom() -> None:
            raise RuntimeError("secret internals")

        app.state.manager.list = boom
        r = c.get("/api/sessions")
        assert r.status_code == 500 and r.json() == {"detail": "internal server error"}
        assert "secret" not in r.text and "Traceback" not in r.text


# -- experiments ----------------------------------------------------------------------------------
def test_unknown_experiment_lists_the_valid_names(client: TestClient) -> None:
    from telesar.experiments import registry as experiments

    r = client.post("/api/experiments/E9")
    assert r.status_code == 404
    for name in experiments.names():
        assert name in r.json()["detail"]
    assert client.get("/api/experiments").json() == experiments.names()


def test_experiment_is_a_job_that_can_be_cancelled(client: TestClient) -> None:
    """POST answers 202 at once with a job; GET polls it; DELETE cancels it (its process
    ends). (The real run to the end: test_experiment_E1_matches_cli.)"""
    r = client.post("/api/experiments/E1")
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["status"] in ("queued", "running") and job["result"] is None
    assert r.headers["location"] == job["url"] == f"/api/experiments/jobs/{job['id']}"
    assert client.get(job["url"]).json()["experiment"] == "E1"
    assert any(j["id"] == job["id"] for j in client.get("/api/experiments/jobs").json())
    assert client.delete(job["url"]).status_code == 204
    polled = client.get(job["url"]).json()
    assert polled["status"] == "cancelled" and polled["result"] is None
    assert client.get("/api/experiments/jobs/nope").status_code == 404


@pytest.mark.slow
def test_experiment_E1_matches_cli(client: TestClient) -> None:
    """POST /api/experiments/E1 gives the same JSON as `telesar experiment E1 --json`."""
    import subprocess
    import sys

    cli = subprocess.Popen(
        [sys.executable, "-m", "telesar", "experiment", "E1", "--json"], stdout=subprocess.PIPE, text=True
    )
    r = client.post("/api/experiments/E1")
    out, _ = cli.communicate(timeout=300)
    assert r.status_code == 202 and cli.returncode == 0
    deadline = time.monotonic() + 300
    while (job := client.get(r.json()["url"]).json())["status"] in ("queued", "running"):
        assert time.monotonic() < deadline
        time.sleep(0.5)
    assert job["status"] == "done" and job["result"] == json.loads(out)
