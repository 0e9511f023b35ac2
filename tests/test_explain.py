"""Explanations of why the slave does not follow (`telesar.sim.explain`), in the state."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
from fastapi.testclient import TestClient

from telesar.api.app import create_app
from telesar.arms.rotation import mat_to_quat
from telesar.config import Settings
from telesar.sim.explain import explain
from telesar.sim.session import Session, SessionConfig


def test_nothing_to_explain_at_rest() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    s.step(4000)  # past the alignment
    assert explain(s, s.snapshot()) == []


def test_joint_driven_to_its_stop_is_explained_in_the_state() -> None:
    """Turning the hand 1.4 rad about y asks the slave's wrist J6 beyond its -35 deg stop."""
    with TestClient(create_app(Settings(viewer=False, default_session=False))) as c:
        sid = c.post("/api/sessions", json={"clock": "manual", "scenario": "telesar"}).json()["id"]
        c.post(f"/api/sessions/{sid}/step", json={"seconds": 0.5})
        goal = c.get(f"/api/sessions/{sid}/state").json()["operator"]["goal"]
        R = pin.exp3(np.array([0.0, 1.4, 0.0])) @ pin.Quaternion(*goal["wxyz"][1:], goal["wxyz"][0]).matrix()
        r = c.put(
            f"/api/sessions/{sid}/operator",
            json={"position": goal["position"], "wxyz": mat_to_quat(R).tolist()},
        )
        assert r.status_code == 200, r.text
        c.post(f"/api/sessions/{sid}/step", json={"seconds": 3.0})
        state = c.get(f"/api/sessions/{sid}/state").json()
        # The stream's frames (built as the stream sends them) say it too.
        from telesar.api.routes.stream import _frame

        frame = json.loads(_frame(c.app.state.manager.get(sid)))  # type: ignore[attr-defined]
        assert frame["explanations"] == state["explanations"]
    limits = [e for e in state["explanations"] if e["kind"] == "joint_limit"]
    assert limits, state["explanations"]
    j6 = next(e for e in limits if e["side"] == "slave" and e["joint"] == "J6")
    assert j6["end"] == "lower" and j6["limit"] == np.radians(-35.0) and j6["unit"] == "rad"
    assert j6["value"] <= np.radians(-29.0) and state["status"] == "running"
    assert "slave J6 is at its lower limit" in j6["message"]


def test_wall_and_status_are_explained() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    s.step(200)
    s.set_environment(wall=True, wall_x=0.3)  # in front of the hand
    goal = s.snapshot().goal_position
    s.set_operator_goal(goal + [0.12, 0.0, 0.0], [1, 0, 0, 0], s.operator.swivel)
    s.step(3000)
    kinds = {e["kind"] for e in explain(s, s.snapshot())}
    assert "wall" in kinds
    s.estop("test")
    assert explain(s, s.snapshot())[0]["message"].startswith("e-stopped")
