"""The session: inputs, determinism, fault handling, bumpless switching, environment."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from telesar.errors import ParameterError, UnknownNameError
from telesar.sim import session as session_mod
from telesar.sim.config import Environment, SessionConfig
from telesar.sim.session import Session


def _goal(s: Session, dp=(0.05, 0.03, 0.04)) -> np.ndarray:
    p = s.snapshot().target_position + np.array(dp)
    s.set_operator_goal(p, [1, 0, 0, 0], s.operator.swivel)
    return p


def test_master_then_slave_move_toward_the_goal() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    start = s.snapshot()
    goal = _goal(s)
    d0_m = np.linalg.norm(start.master.position - goal)
    s.step(300)
    mid = s.snapshot()
    s.step(2700)
    end = s.snapshot()
    assert end.status == "running"
    # The master leads, the slave follows (its target is the master).
    assert np.linalg.norm(mid.master.position - goal) < 0.8 * d0_m
    assert np.linalg.norm(mid.slave.position - start.slave.position) < np.linalg.norm(
        mid.master.position - start.master.position
    )
    assert np.linalg.norm(end.master.position - goal) < 0.01
    assert np.linalg.norm(end.slave.position - goal) < 0.02
    assert np.linalg.norm(end.tracking_error[:3]) < 0.02


def test_same_seed_same_run_other_seed_other_noise() -> None:
    cfg = SessionConfig(scenario="telesar", seed=7, ft_noise=(0.2, 0.01), accel_noise=0.05)
    runs = []
    for seed in (7, 7, 8):
        s = Session(SessionConfig(**{**cfg.__dict__, "seed": seed}))
        _goal(s)
        s.step(400)
        runs.append(s.telemetry.window())
    for key in ("q_m", "q_s", "tau_m", "F_o", "F_e", "phi_measured"):
        np.testing.assert_array_equal(runs[0][key], runs[1][key])
    assert not np.array_equal(runs[0]["F_o"], runs[2]["F_o"])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"position": [np.nan, 0, 0], "wxyz": [1, 0, 0, 0]}, "position"),
        ({"position": [0.1, 0, 0, 0], "wxyz": [1, 0, 0, 0]}, "position"),
        ({"position": [5.0, 0, 0], "wxyz": [1, 0, 0, 0]}, "position"),
        ({"position": [0.2, 0, -0.2], "wxyz": [0, 0, 0, 0]}, "wxyz"),
        ({"position": [0.2, 0, -0.2], "wxyz": [1, 0, 0, np.inf]}, "wxyz"),
        ({"position": [0.2, 0, -0.2], "wxyz": [1, 0, 0, 0], "swivel": 7.0}, "swivel"),
    ],
)
def test_bad_operator_goal_is_refused_and_changes_nothing(kwargs: dict, name: str) -> None:
    s = Session()
    s.step(5)
    before = s.snapshot()
    with pytest.raises(ParameterError) as exc:
        s.set_operator_goal(**kwargs)
    assert exc.value.name == name
    s.step(5)
    after = s.snapshot()
    np.testing.assert_allclose(after.target_position, before.target_position, atol=1e-9)


def test_bad_control_changes_nothing() -> None:
    s = Session()
    with pytest.raises(UnknownNameError, match="force_feedback, impedance, symmetric"):
        s.set_control("pid")
    with pytest.raises(ParameterError, match=r"M\[0\]"):
        s.set_control(params={"M": [-6, 6, 6, 0.06, 0.06, 0.06]})
    s.step(2)
    assert s.law.name == "impedance"
    assert s.params["M"][0] == 6.0


def test_control_change_lands_between_ticks_and_is_logged() -> None:
    """A change made while another thread steps waits for the batch in progress (the session
    lock) and takes effect between two ticks; the input log records that tick."""
    s = Session()
    s.step(3)
    started = threading.Event()

    def run() -> None:
        with s.lock:
            started.set()
            s.step(300)

    th = threading.Thread(target=run)
    th.start()
    started.wait()
    s.set_control("symmetric", {"Kp": [100.0] * 3 + [1.0] * 3})
    th.join()
    assert s.law.name == "symmetric"
    assert s.params["Kp"][0] == 100.0
    entry = s.inputs[-1]
    assert entry["kind"] == "control" and entry["tick"] == 303


@pytest.mark.parametrize("law", ["symmetric", "force_feedback"])
def test_law_switch_mid_motion_is_bumpless(law: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Switching to a stiff servo (Kp = 1000 N/m) while master and slave are apart: the
    torque steps stay below 5% of the motor limits per tick, several times smaller than with
    an unblended switch; no NaN, no fault."""

    def max_step(blend: float) -> float:
        monkeypatch.setattr(session_mod, "BLEND_TIME", blend)
        s = Session(SessionConfig(scenario="telesar", environment=Environment(wall=False)))
        _goal(s, (0.08, 0.05, 0.06))
        s.step(400)
        s.set_control(law, {"Kp": [1000.0] * 3 + [5.0] * 3, "Kv": [60.0] * 3 + [0.5] * 3})
        s.step(300)
        tel = s.telemetry.window(320)
        assert s.status in ("running", "aligning")  # a law switch re-aligns the slave
        assert np.all(np.isfinite(tel["tau_s"])) and np.all(np.isfinite(tel["tau_m"]))
        dm = np.abs(np.diff(tel["tau_m"], axis=0)) / s.rig.master.model.tau_max
        ds = np.abs(np.diff(tel["tau_s"], axis=0)) / s.rig.slave.model.tau_max
        return float(max(dm.max(), ds.max()))

    blended = max_step(0.1)
    abrupt = max_step(0.001)
    assert blended < 0.05
    assert abrupt > 4 * blended


def test_nan_torque_trips_a_safe_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    s = Session(SessionConfig(scenario="telesar"))
    _goal(s)
    s.step(200)
    ctl = s.controllers[1]
    monkeypatch.setattr(ctl, "torque", lambda m, r: np.full(7, np.nan))
    s.step(1)
    assert s.status == "faulted"
    assert "non-finite" in (s.fault or "")
    s.step(3000)
    snap = s.snapshot()
    for arm in (snap.master, snap.slave):
        assert np.all(np.isfinite(arm.q)) and np.all(np.isfinite(arm.tau))
        assert np.max(np.abs(arm.qd)) < 0.05  # damped to rest
    s.reset()
    assert s.status == "running" and s.fault is None


def test_nan_state_is_restored_not_propagated() -> None:
    s = Session(SessionConfig(scenario="dual_master"))
    s.step(10)
    s.rig.slave.binding.world.data.qvel[0] = np.nan
    s.step(1)
    assert s.status == "faulted"
    s.step(50)
    snap = s.snapshot()
    assert np.all(np.isfinite(snap.slave.q)) and np.all(np.isfinite(snap.slave.qd))
    assert np.all(np.isfinite(s.telemetry.window(50)["q_s"]))


def test_runaway_speed_trips() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    s.step(2)
    s.rig.slave.binding.world.data.qvel[s.rig.slave.binding.dof_adr[4]] = 50.0
    s.step(1)
    assert s.status == "faulted"
    assert "joint speed" in (s.fault or "")


def test_forearm_weight_reaches_both_engines() -> None:
    s = Session(SessionConfig(scenario="telesar"))
    m = s.rig.remote.model
    body = s.rig.weight_body
    q = s.rig.slave.home_q
    g0 = s.rig.slave.model.gravity(q)
    s.set_environment(forearm_weight=True)
    s.step(1)
    assert m.body_mass[body] == pytest.approx(0.5)
    g1 = s.rig.slave.model.gravity(q)
    assert np.abs(g1 - g0).max() > 0.3  # 0.5 kg x 9.81 N at ~0.1-0.3 m
    np.testing.assert_allclose(s.rig.slave.model.nominal_gravity(q), g0)
    s.set_environment(forearm_weight=False)
    s.step(1)
    assert m.body_mass[body] == 0.0
    np.testing.assert_allclose(s.rig.slave.model.gravity(q), g0, atol=1e-12)


def test_wall_moves_and_disappears() -> None:
    s = Session(SessionConfig(scenario="telesar", environment=Environment(wall=True, wall_x=0.5)))
    d, mid = s.rig.remote.data, s.rig.wall_mocap
    assert d.mocap_pos[mid][0] == pytest.approx(0.51)
    s.set_environment(wall_x=0.6)
    s.step(1)
    assert d.mocap_pos[mid][0] == pytest.approx(0.61)
    s.set_environment(wall=False)
    s.step(1)
    assert d.mocap_pos[mid][0] > 2.0
    with pytest.raises(ParameterError, match="wall_x"):
        s.set_environment(wall_x=3.0)
    with pytest.raises(ParameterError, match="unknown environment option"):
        s.set_environment(gravity=0.0)


def test_telemetry_window_is_ordered_and_bounded() -> None:
    s = Session(SessionConfig(scenario="dual_master", telemetry_seconds=0.5))
    s.step(800)
    w = s.telemetry.window()
    t = w["t"][:, 0]
    assert len(t) == 500
    assert np.all(np.diff(t) > 0)
    assert t[-1] == pytest.approx(0.8)
    assert len(s.telemetry.window(100)["t"]) == 100


def test_listeners_hear_changes() -> None:
    s = Session()
    events: list[str] = []
    s.listeners.append(lambda e, d: events.append(e))
    s.set_control(params={"K": [30.0] * 3 + [0.2] * 3})
    s.set_environment(wall=False)
    s.set_operator_goal([0.3, -0.05, -0.3], [1, 0, 0, 0], 0.0)
    assert events == ["control", "environment", "operator"]


def test_huge_but_finite_inputs_are_refused_not_faulting() -> None:
    s = Session()
    with pytest.raises(ParameterError, match="position"):
        s.set_operator_goal([1e308, 1e308, 0], [1, 0, 0, 0], 0.0)
    s.set_operator_goal(s.snapshot().target_position, [1e308, 1e308, 0, 0], s.operator.swivel)
    s.step(20)
    assert s.status == "running"
    np.testing.assert_allclose(s.snapshot().goal_wxyz, [np.sqrt(0.5), np.sqrt(0.5), 0, 0])


def test_telemetry_stride_ends_at_the_newest_row() -> None:
    s = Session(SessionConfig(scenario="dual_master"))
    s.step(100)
    t = s.telemetry.window(100, stride=10)["t"][:, 0]
    assert len(t) == 10 and t[-1] == pytest.approx(0.1) and np.allclose(np.diff(t), 0.01)
