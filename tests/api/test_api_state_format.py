"""Small things of the state's format: quaternions without -2.7e-48-style noise."""

from __future__ import annotations

from fastapi.testclient import TestClient

from telesar.api.app import create_app
from telesar.api.state import TINY, quat
from telesar.config import Settings


def test_tiny_quaternion_components_are_zero() -> None:
    assert quat([1.0, -2.7e-48, 1e-9, 3e-13]) == [1.0, 0.0, 1e-9, 0.0]


def test_state_quaternions_have_no_tiny_values() -> None:
    with TestClient(create_app(Settings(viewer=False, default_session=False))) as c:
        sid = c.post("/api/sessions", json={"clock": "manual"}).json()["id"]
        c.post(f"/api/sessions/{sid}/step", json={"seconds": 0.2})
        st = c.get(f"/api/sessions/{sid}/state").json()
    for q in (
        st["master"]["wrist"]["wxyz"],
        st["slave"]["wrist"]["wxyz"],
        st["operator"]["wxyz"],
        st["operator"]["goal"]["wxyz"],
    ):
        assert all(x == 0.0 or abs(x) >= TINY for x in q), q
