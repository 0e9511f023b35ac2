"""The robot-head API through a real server: PUT/GET .../head, the eye images, the scene
description and the stream's head messages (issue 9)."""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from PIL import Image
from websockets.sync.client import connect

from telesar.api.app import create_app
from telesar.config import Settings


@pytest.fixture(scope="module")
def server(start_server):
    app = create_app(Settings(viewer=False, default_session=False))
    return start_server(app)


@pytest.fixture()
def http(server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=120) as c:
        yield c


def _manual(http: httpx.Client) -> str:
    r = http.post("/api/sessions", json={"clock": "manual"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_put_head_moves_the_head_and_state_carries_it(http: httpx.Client) -> None:
    sid = _manual(http)
    r = http.put(f"/api/sessions/{sid}/head", json={"yaw": 0.4, "pitch": 0.2, "seq": 7})
    assert r.status_code == 200, r.text
    assert r.json()["target"] == pytest.approx([0.4, 0.2])
    http.post(f"/api/sessions/{sid}/step", json={"seconds": 0.8})
    state = http.get(f"/api/sessions/{sid}/state").json()
    head = state["head"]
    assert head["q"] == pytest.approx([0.4, 0.2], abs=1e-3)
    assert head["seq"] == 7 and head["error_deg"] < 0.1
    assert len(head["left"]["position"]) == 3 and len(head["right"]["wxyz"]) == 4
    # A quaternion input: 90 deg of yaw is clamped to the 77 deg usable range.
    q = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    r = http.put(f"/api/sessions/{sid}/head", json={"wxyz": q})
    assert r.json()["target"][0] == pytest.approx(math.radians(77.0)) and r.json()["clamped"]


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"yaw": 4.0, "pitch": 0.0}, "yaw"),
        ({"yaw": 0.0, "pitch": -2.0}, "pitch"),
        ({"baseline": 0.09}, "baseline"),
        ({"wxyz": [1, 0, 0]}, "wxyz"),
        ({"wxyz": [0, 0, 0, 0]}, "wxyz"),
        ({"yaw": 0.1}, "yaw"),
        ({"roll": 0.1}, "roll"),
    ],
)
def test_bad_head_input_is_422_naming_the_field(http: httpx.Client, body, field) -> None:
    sid = _manual(http)
    r = http.put(f"/api/sessions/{sid}/head", json=body)
    assert r.status_code == 422, r.text
    assert field in json.dumps(r.json()["detail"])


def test_head_is_refused_under_estop_and_dual_master_has_none(http: httpx.Client) -> None:
    sid = _manual(http)
    http.post(f"/api/sessions/{sid}/estop")
    r = http.put(f"/api/sessions/{sid}/head", json={"yaw": 0.1, "pitch": 0.0})
    assert r.status_code == 409 and "e-stop" in r.json()["detail"]
    dual = http.post("/api/sessions", json={"scenario": "dual_master", "clock": "manual"}).json()["id"]
    assert http.get(f"/api/sessions/{dual}/head").status_code == 409
    assert http.get(f"/api/sessions/{dual}/state").json()["head"] is None


def test_eyes_are_rendered_on_the_server(http: httpx.Client) -> None:
    sid = _manual(http)
    http.put(f"/api/sessions/{sid}/head", json={"yaw": -0.6, "pitch": 0.9})  # at the hand
    http.post(f"/api/sessions/{sid}/step", json={"seconds": 1.0})
    r = http.get(
        f"/api/sessions/{sid}/eyes", params={"eye": "both", "width": 160, "height": 120, "format": "png"}
    )
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png" and r.headers["x-telesar-gl"] in ("egl", "osmesa")
    img = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))
    assert img.shape == (120, 320, 3)
    left, right = img[:, :160].astype(int), img[:, 160:].astype(int)
    assert left.std() > 5 and right.std() > 5  # not blank
    assert np.abs(left - right).mean() > 1  # two viewpoints
    r = http.get(f"/api/sessions/{sid}/eyes", params={"eye": "left", "format": "jpeg"})
    assert r.headers["content-type"] == "image/jpeg"
    assert Image.open(io.BytesIO(r.content)).size == (320, 240)
    for params, field in (
        ({"eye": "middle"}, "eye"),
        ({"width": 5000}, "width"),
        ({"format": "gif"}, "format"),
    ):
        bad = http.get(f"/api/sessions/{sid}/eyes", params=params)
        assert bad.status_code == 422 and field in json.dumps(bad.json()["detail"])


def test_scene_describes_the_remote_geoms(http: httpx.Client) -> None:
    sid = _manual(http)
    scene = http.get(f"/api/sessions/{sid}/scene").json()
    names = {g["name"] for g in scene["geoms"]}
    assert {"head_shell", "head_lens_left", "slave_palm", "wall", "floor"} <= names
    assert "head_tilt" in scene["bodies"]
    shell = next(g for g in scene["geoms"] if g["name"] == "head_shell")
    assert shell["type"] == "box" and shell["size"] == pytest.approx([0.06, 0.09, 0.05])


def test_stream_with_head_1_sends_state_and_head_frames(server, http: httpx.Client) -> None:
    sid = _manual(http)
    with connect(f"{server.ws_url}/api/sessions/{sid}/stream?hz=20&head=1") as ws:
        kinds = [json.loads(ws.recv(timeout=10)).get("type", "state") for _ in range(4)]
    assert kinds.count("head") == 2 and kinds.count("state") == 2


def test_stream_head_messages_and_head_input(server, http: httpx.Client) -> None:
    sid = http.post("/api/sessions", json={}).json()["id"]  # realtime
    with connect(f"{server.ws_url}/api/sessions/{sid}/stream?hz=30&head=only") as ws:
        first = json.loads(ws.recv(timeout=10))
        assert first["type"] == "head" and len(first["bodies"]["xpos"]) == len(
            http.get(f"/api/sessions/{sid}/scene").json()["bodies"]
        )
        ws.send(json.dumps({"head": {"yaw": 0.3, "pitch": 0.1, "seq": 42}}))
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            msg = json.loads(ws.recv(timeout=10))
            if (
                msg.get("type") == "head"
                and msg["head"]["seq"] == 42
                and abs(msg["head"]["q"][0] - 0.3) < 1e-3
            ):
                break
        else:
            pytest.fail("the head did not reach the streamed input")
        ws.send(json.dumps({"head": {"yaw": 9}}))
        while True:
            msg = json.loads(ws.recv(timeout=10))
            if msg.get("type") == "error":
                assert msg["status"] == 422 and "head" in json.dumps(msg["detail"])
                break


def test_recording_includes_eye_images_at_the_chosen_rate(http: httpx.Client) -> None:
    import base64

    from mcap.reader import make_reader

    sid = http.post("/api/sessions", json={}).json()["id"]
    base = f"/api/sessions/{sid}"
    bad = http.post(f"{base}/recording", json={"action": "start", "eyes_hz": 50})
    assert bad.status_code == 422 and "eyes_hz" in json.dumps(bad.json()["detail"])
    r = http.post(
        f"{base}/recording", json={"action": "start", "eyes_hz": 4, "eyes_width": 64, "eyes_height": 48}
    )
    assert r.status_code == 200, r.text
    rid = r.json()["id"]

    def eye_ticks() -> dict[str, list[int]]:
        from mcap.exceptions import EndOfFile
        from mcap.stream_reader import StreamReader

        data = http.get(f"/api/recordings/{rid}").content
        ticks: dict[str, list[int]] = {"/telesar/eyes/left": [], "/telesar/eyes/right": []}
        channels: dict[int, str] = {}
        try:  # a recording in progress ends mid-chunk
            for record in StreamReader(io.BytesIO(data), skip_magic=False).records:
                kind = type(record).__name__
                if kind == "Channel":
                    channels[record.id] = record.topic
                elif kind == "Message" and channels.get(record.channel_id) in ticks:
                    payload = json.loads(record.data)
                    img = Image.open(io.BytesIO(base64.b64decode(payload["data"])))
                    assert img.size == (64, 48) and payload["format"] == "jpeg"
                    ticks[channels[record.channel_id]].append(payload["tick"])
        except EndOfFile:
            pass
        return ticks

    # Rendering takes what it takes on a loaded machine: wait for two pairs (at most 90 s).
    deadline = time.monotonic() + 90
    while len(eye_ticks()["/telesar/eyes/right"]) < 2 and time.monotonic() < deadline:
        time.sleep(0.5)
    assert http.post(f"{base}/recording", json={"action": "stop"}).status_code == 200
    data = http.get(f"/api/recordings/{rid}").content
    ticks = {"/telesar/eyes/left": [], "/telesar/eyes/right": []}
    for _, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        if channel.topic in ticks:
            ticks[channel.topic].append(json.loads(message.data)["tick"])
    assert len(ticks["/telesar/eyes/left"]) >= 2
    assert ticks["/telesar/eyes/left"] == ticks["/telesar/eyes/right"]
    dual = http.post("/api/sessions", json={"scenario": "dual_master", "clock": "manual"}).json()["id"]
    r = http.post(f"/api/sessions/{dual}/recording", json={"action": "start", "eyes_hz": 1})
    assert r.status_code == 409 and "no robot head" in r.json()["detail"]
