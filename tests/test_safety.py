"""The safety layer and the watchdogs: every one trips on a provoked fault, and the arms
end at rest with a finite state."""

from __future__ import annotations

import numpy as np
import pytest

from telesar.errors import ParameterError
from telesar.sim import safety as safety_mod
from telesar.sim.config import Environment, SessionConfig
from telesar.sim.inputs import REACH
from telesar.sim.operator import MAX_TARGET_SPEED
from telesar.sim.session import Session


def _at_rest(s: Session, ticks: int = 3000, speed: float = 0.05) -> None:
    s.step(ticks)
    snap = s.snapshot()
    for arm in (snap.master, snap.slave):
        assert np.all(np.isfinite(arm.q)) and np.all(np.isfinite(arm.qd)) and np.all(np.isfinite(arm.tau))
        assert np.max(np.abs(arm.qd)) < speed


def test_virtual_wall_pushes_back_before_the_hard_stop() -> None:
    s = Session(SessionConfig(scenario="telesar", environment=Environment(wall=False)))
    layer = s.safety[1]
    q = s.rig.slave.home_q.copy()
    q[1] = np.radians(1.0)  # J2 one degree above its 0 deg stop, inside the 5 deg wall
    out = layer.shape(q, np.zeros(7), np.zeros(7))
    assert out[1] > 0.5 * s.rig.slave.model.tau_max[1]  # pushes up, away from the stop
    q[1] = np.radians(20.0)
    assert layer.shape(q, np.zeros(7), np.zeros(7))[1] == 0.0  # free inside the range


def test_speed_limit_brakes_overspeed() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    layer = s.safety[1]
    limit = layer.limits.speed
    assert 1.5 < limit[0] < 4.0  # shoulder: 1.2 m/s at the fingertip's ~0.5 m lever
    qd = np.zeros(7)
    qd[0] = limit[0] + 1.0
    out = layer.shape(s.rig.slave.home_q, qd, np.zeros(7))
    assert out[0] < -0.1 * s.rig.slave.model.tau_max[0]
    qd[0] = 0.5 * limit[0]
    assert layer.shape(s.rig.slave.home_q, qd, np.zeros(7))[0] == 0.0


def test_torques_never_exceed_the_tables() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    layer = s.safety[1]
    out = layer.shape(s.rig.slave.home_q, np.zeros(7), np.full(7, 1e6))
    np.testing.assert_allclose(out, [91.6, 91.6, 38.0, 38.0, 5.56, 5.56, 5.56])


def test_goal_beyond_reach_is_refused() -> None:
    s = Session()
    with pytest.raises(ParameterError, match=f"<= {REACH} m"):
        s.set_operator_goal([0.49, -0.05, -0.295], [1, 0, 0, 0], 0.0)


def test_target_jumps_are_capped_and_a_far_goal_does_not_fault() -> None:
    """A 25 cm goal jump, as a gizmo can make: the target moves at most MAX_TARGET_SPEED and
    the arms follow without a fault (this used to whip the master's elbow)."""
    s = Session(SessionConfig(scenario="telesar", environment=Environment(wall=False)))
    p0 = s.snapshot().target_position
    goal = p0 + np.array([0.2, 0.0, 0.1])
    goal *= min(1.0, (REACH - 0.005) / np.linalg.norm(goal))
    s.set_operator_goal(goal, [1, 0, 0, 0], s.operator.swivel)
    s.step(3000)
    target = s.telemetry.window()["target"][:, :3]
    steps = np.linalg.norm(np.diff(target, axis=0), axis=1)
    assert steps.max() <= MAX_TARGET_SPEED * 0.001 + 1e-12
    assert s.status in ("running", "aligning"), s.fault
    assert np.linalg.norm(s.snapshot().master.position - goal) < 0.03


def test_estop_latches_until_reset() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    s.set_operator_goal(s.snapshot().target_position + [0.05, 0, 0.05], [1, 0, 0, 0], s.operator.swivel)
    s.step(300)
    s.estop("test")
    assert s.status == "estopped"
    s.set_operator_goal(s.snapshot().target_position + [0.0, 0.05, 0.0], [1, 0, 0, 0], s.operator.swivel)
    s.set_control("symmetric")
    _at_rest(s)
    assert s.status == "estopped"  # inputs do not clear it
    s.reset()
    assert s.status == "running"


def test_saturation_watchdog_trips(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(safety_mod, "SATURATION_TIME", 0.2)
    s = Session(SessionConfig(scenario="dual_master", environment=Environment(wall=False)))
    s.step(10)
    ctl = s.controllers[1]
    monkeypatch.setattr(ctl, "torque", lambda m, r: np.array([500.0, 0, 0, 0, 0, 0]))
    s.step(400)
    assert s.status == "faulted"
    assert "pinned" in (s.fault or "")
    _at_rest(s, 4000, speed=0.1)


def test_energy_watchdog_trips(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(safety_mod, "ENERGY_LIMIT", 0.05)
    s = Session(SessionConfig(scenario="dual_master", environment=Environment(wall=False)))
    s.set_operator_goal(s.snapshot().target_position + [0.1, 0.0, 0.1], [1, 0, 0, 0], 0.0)
    s.step(1500)
    assert s.status == "faulted"
    assert "kinetic energy" in (s.fault or "")
    _at_rest(s, 4000, speed=0.1)


def test_operator_watchdog_freezes_then_damps_and_never_drifts() -> None:
    s = Session(SessionConfig(scenario="telesar", operator_timeout=0.2, environment=Environment(wall=False)))
    s.attach_driver("client-1")
    goal = s.snapshot().target_position + np.array([0.1, 0.0, 0.05])
    s.set_operator_goal(goal, [1, 0, 0, 0], s.operator.swivel)
    s.step(150)  # mid-motion
    assert s.operator_state == "active"
    s.step(100)  # > 0.2 s without input
    assert s.operator_state == "frozen"
    frozen = s.operator.p.copy()
    assert np.linalg.norm(frozen - goal) > 0.01  # ... not at the goal
    s.step(250)
    assert s.operator_state == "damped"
    s.step(2000)
    p1 = s.snapshot().master.position
    s.step(2000)
    p2 = s.snapshot().master.position
    assert np.linalg.norm(p2 - frozen) < 0.02  # stopped near where the grip was at the freeze
    assert np.linalg.norm(p2 - p1) < 0.002  # and stays there
    assert np.linalg.norm(s.operator.p - frozen) < 1e-12
    s.set_operator_goal(goal, [1, 0, 0, 0], s.operator.swivel)
    assert s.operator_state == "active"


def test_driver_disconnect_holds_at_once() -> None:
    s = Session(SessionConfig(scenario="telesar", operator_timeout=0.5))
    s.attach_driver("client-1")
    s.set_operator_goal(s.snapshot().target_position + [0.1, 0, 0], [1, 0, 0, 0], s.operator.swivel)
    s.step(100)
    s.detach_driver()
    assert s.operator_state == "frozen"
    held = s.operator.p.copy()
    s.step(600)
    assert s.operator_state == "damped"
    np.testing.assert_allclose(s.operator.p, held, atol=1e-12)


def test_align_before_track_after_reset_and_switch() -> None:
    """The slave is walked to the master slowly: at most ~ALIGN_SPEED on average."""
    s = Session(SessionConfig(scenario="telesar", environment=Environment(wall=False)))
    assert s.status == "running"  # both at home: nothing to align
    # Move the master alone (as if the operator moved while the slave was stopped).
    s.estop()
    s.reset()
    q = s.rig.master.binding.q()
    q[1] += 0.15
    s.rig.master.binding.set_state(q)
    s.set_control("symmetric")
    assert s.status == "aligning"
    duration = s.aligner.duration
    assert duration > 0.2
    start = s.snapshot().slave.position
    s.step(round(duration * 1000 / 2))
    mid = s.snapshot().slave.position
    assert s.status == "aligning"
    assert np.linalg.norm(mid - start) < 0.05 * duration  # slow
    s.step(round(duration * 1000 / 2) + 2000)
    assert s.status == "running"
    assert np.linalg.norm(s.snapshot().tracking_error[:3]) < 0.03
