"""The telemetry body's encoder (chunked orjson) writes what the stdlib's JSON of the same
lists writes, and a body is shared only while its window has not moved on."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from telesar.api import telemetry_json
from telesar.api.app import create_app
from telesar.api.jsonutil import array
from telesar.config import Settings


@pytest.mark.parametrize("shape", [(0,), (1,), (5,), (0, 6), (3, 6), (7000, 6), (40_000,), (50, 1)])
def test_encoded_arrays_read_back_as_the_stdlib_writes_them(shape: tuple[int, ...], monkeypatch: Any) -> None:
    monkeypatch.setattr(telemetry_json, "CHUNK_VALUES", 1000)  # many chunks, and a ragged last one
    rng = np.random.default_rng(1)
    a = rng.normal(size=shape) * 10.0 ** rng.integers(-300, 300, size=shape)
    if a.size:
        a.flat[:: max(1, a.size // 7)] = np.nan
        a.flat[1 :: max(1, a.size // 5)] = np.inf
    encoded = telemetry_json.encode_array(a)
    assert json.loads(encoded) == json.loads(json.dumps(array(a)))  # same numbers, NaN/inf as null


def test_body_has_the_head_then_the_data() -> None:
    body = telemetry_json.encode_body({"hz": 10.0, "rows": 2}, {"t": np.array([0.1, 0.2])})
    assert json.loads(body) == {"hz": 10.0, "rows": 2, "data": {"t": [0.1, 0.2]}}


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    with TestClient(create_app(Settings(viewer=False, default_session=False))) as c:
        yield c


def test_body_is_shared_until_the_session_ticks_or_resets(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={"clock": "manual"}).json()["id"]
    client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.2})

    def get(**params: Any) -> bytes:
        r = client.get(f"/api/sessions/{sid}/telemetry", params={"seconds": 0.5, **params})
        assert r.status_code == 200, r.text
        return r.content

    first = get()
    assert get() == first  # not ticked: the same body
    assert json.loads(get(hz=100))["rows"] == 20  # another key: its own body
    client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.1})
    moved = json.loads(get())
    assert moved["rows"] == 300 and moved["data"]["t"][-1] == pytest.approx(0.3)
    client.post(f"/api/sessions/{sid}/reset")
    r = client.put(f"/api/sessions/{sid}/operator", json={"position": [0.35, -0.15, -0.2]})
    assert r.status_code == 200, r.text
    client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.3})  # the same tick as before the reset
    after = json.loads(get())
    assert after["rows"] == 300 and after["data"]["t"][-1] == pytest.approx(0.3)
    assert after["data"]["target"] != moved["data"]["target"]  # a new run: not the old body
    client.delete(f"/api/sessions/{sid}")
