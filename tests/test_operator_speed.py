"""A large operator jump can be given a speed: `max_speed` or `ramp_time` on a goal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from telesar.api.app import create_app
from telesar.config import Settings
from telesar.engine import available as engine_available
from telesar.errors import ParameterError
from telesar.recording.queued import start_recording
from telesar.recording.replay import replay
from telesar.sim.session import Session, SessionConfig

JUMP = np.array([0.18, 0.0, 0.0])  # [m], as in the issue: F_e peaks of 156-325 N at the wall


ENGINES = [
    "python",
    pytest.param("compiled", marks=pytest.mark.skipif(not engine_available(), reason="no C engine")),
]


def _jump(engine: str = "python", **speed: float) -> tuple[float, float, Session]:
    """Peak target speed [m/s] and peak |F_o| [N] of an 18 cm goal jump."""
    s = Session(SessionConfig(scenario="telesar", engine=engine))
    s.step(3000)
    s.set_operator_goal(s.operator.goal_p + JUMP, [1, 0, 0, 0], s.operator.swivel, **speed)
    v_peak = 0.0
    for _ in range(150):
        s.step(20)
        v_peak = max(v_peak, float(np.linalg.norm(s.operator.v)))
    fo = np.linalg.norm(s.telemetry.window(3000)["F_o"][:, :3], axis=1)
    assert np.allclose(s.operator.p, s.operator.goal_p, atol=2e-3)  # it gets there
    return v_peak, float(fo.max()), s


@pytest.mark.parametrize("engine", ENGINES)
def test_ramp_time_and_max_speed_slow_the_hand(engine: str) -> None:
    v_default, f_default, _ = _jump(engine)
    v_ramp, f_ramp, _ = _jump(engine, ramp_time=1.0)
    v_cap, _, _ = _jump(engine, max_speed=0.1)
    assert v_ramp <= 0.18 / 1.0 + 1e-9 < v_default
    assert v_cap <= 0.1 + 1e-9
    assert f_ramp < 0.6 * f_default, (f_ramp, f_default)


def test_speed_arguments_are_checked() -> None:
    s = Session(SessionConfig(scenario="dual_master", engine="python"))
    goal = s.operator.goal_p
    with pytest.raises(ParameterError, match="max_speed"):
        s.set_operator_goal(goal, [1, 0, 0, 0], 0.0, max_speed=2.0)
    with pytest.raises(ParameterError, match="ramp_time"):
        s.set_operator_goal(goal, [1, 0, 0, 0], 0.0, ramp_time=0.0)
    with pytest.raises(ParameterError, match="one of max_speed or ramp_time"):
        s.set_operator_goal(goal, [1, 0, 0, 0], 0.0, max_speed=0.1, ramp_time=1.0)
    with TestClient(
        create_app(Settings(viewer=False, default_session=False, allowed_hosts="testserver"))
    ) as c:
        sid = c.post("/api/sessions", json={"clock": "manual", "engine": "python"}).json()["id"]
        for body, field in (({"max_speed": 3}, "max_speed"), ({"ramp_time": -1}, "ramp_time")):
            r = c.put(f"/api/sessions/{sid}/operator", json={"position": [0.3, 0, -0.2], **body})
            assert r.status_code == 422 and field in r.text
        r = c.put(f"/api/sessions/{sid}/operator", json={"position": [0.3, 0, -0.2], "ramp_time": 2.0})
        assert r.status_code == 200, r.text


@pytest.mark.parametrize("engine", ENGINES)
def test_a_ramped_goal_replays_exactly(tmp_path: Path, engine: str) -> None:
    s = Session(SessionConfig(scenario="telesar", engine=engine))
    s.step(500)
    rec = start_recording(s, str(tmp_path / "ramp.mcap"))
    s.set_operator_goal(s.operator.goal_p + JUMP / 2, [1, 0, 0, 0], s.operator.swivel, ramp_time=0.5)
    s.step(800)
    s.stop_recording()
    assert replay(rec.path).max_deviation == 0.0


@pytest.mark.skipif(not engine_available(), reason="the compiled engine is not built here")
def test_compiled_engine_ticks_a_slow_goal_in_c_as_python_does() -> None:
    """The C hand target takes the goal's speed cap: a ramped goal runs compiled (no
    hand-over to the Python tick) and the target moves as the Python engine's does."""
    runs = []
    for engine in ("compiled", "python"):
        s = Session(SessionConfig(scenario="dual_master", engine=engine))
        s.set_operator_goal(s.operator.goal_p + JUMP / 2, [1, 0, 0, 0], 0.0, ramp_time=1.0)
        if engine == "compiled":
            assert s._engine.supported() is None  # type: ignore[union-attr]
        s.step(600)
        runs.append(s)
    com, ref = runs
    assert ref.operator.max_speed == pytest.approx(0.09, rel=1e-6)  # 0.09 m in 1 s
    np.testing.assert_allclose(com.operator.p, ref.operator.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(com.tau_m, ref.tau_m, rtol=1e-6, atol=1e-9)
