"""The stereo robot head (models/telesar_head, telesar.sim.head): the model's ranges and
limits against its README, the arm's addresses unchanged by the head, the head following
an operator head orientation within its limits, and holding still under e-stop."""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from telesar.errors import ParameterError, StateError
from telesar.paths import models_dir
from telesar.sim import head as head_mod
from telesar.sim.session import Session, SessionConfig

HEAD_XML = models_dir() / "telesar_head" / "telesar_head.xml"
REMOTE_XML = models_dir() / "telesar_slave" / "scene_remote.xml"
SLAVE_XML = models_dir() / "telesar_slave" / "telesar_slave.xml"
#: The README's choices: range [deg] and torque limit [N m] per joint.
RANGES = {"head_pan_joint": (-80.0, 80.0), "head_tilt_joint": (-40.0, 60.0)}
TORQUE = 2.0


@pytest.mark.parametrize("path", [HEAD_XML, REMOTE_XML], ids=["head", "remote_scene"])
def test_head_ranges_torques_inertials_and_cameras(path) -> None:
    m = mujoco.MjModel.from_xml_path(str(path))
    for name, (lo, hi) in RANGES.items():
        j = m.joint(name).id
        assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[j]
        np.testing.assert_allclose(np.degrees(m.jnt_range[j]), [lo, hi], atol=1e-9)
        a = m.actuator(name.removesuffix("_joint"))
        assert m.actuator_trnid[a.id, 0] == j
        # An intvelocity servo: ctrl is the set-point's rate (the speed limit), act the
        # set-point (the usable range, 3 deg inside the stops), the torque at most 2 N m,
        # gravity feed-forward included (actuatorfrcrange with actuatorgravcomp).
        assert m.actuator_dyntype[a.id] == mujoco.mjtDyn.mjDYN_INTEGRATOR
        np.testing.assert_allclose(a.ctrlrange, [-head_mod.SPEED_LIMIT, head_mod.SPEED_LIMIT])
        np.testing.assert_allclose(np.degrees(m.actuator_actrange[a.id]), [lo + 3, hi - 3], atol=1e-5)
        np.testing.assert_allclose(a.forcerange, [-TORQUE, TORQUE])
        np.testing.assert_allclose(m.jnt_actfrcrange[j], [-TORQUE, TORQUE])
        assert m.jnt_actgravcomp[j]
        np.testing.assert_allclose(m.actuator_gainprm[a.id][0], 600.0)
        np.testing.assert_allclose(m.actuator_biasprm[a.id][1:3], [-600.0, -6.0])
        assert m.dof_armature[m.jnt_dofadr[j]] == pytest.approx(0.011)
    assert m.body("head_pan").mass[0] == pytest.approx(0.4)
    assert m.body("head_tilt").mass[0] == pytest.approx(0.9)
    for cam in ("eye_left", "eye_right"):
        assert m.cam_fovy[m.camera(cam).id] == pytest.approx(45.0)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    left, right = d.camera("eye_left"), d.camera("eye_right")
    assert left.xpos[1] - right.xpos[1] == pytest.approx(head_mod.DEFAULT_BASELINE)
    # At q = 0 both look along +x (camera -z) with z up (camera +y).
    for cam in (left, right):
        R = cam.xmat.reshape(3, 3)
        np.testing.assert_allclose(-R[:, 2], [1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(R[:, 1], [0, 0, 1], atol=1e-12)


def test_head_readme_lists_the_file_values() -> None:
    text = (HEAD_XML.parent / "README.md").read_text()
    assert "| pan range | -80 / +80 deg |" in text
    assert "| tilt range | -40 (up) / +60 (down) deg |" in text
    assert "2.0 N m per axis" in text and "`fovy` = 45 deg" in text
    assert re.search(r"\| `head_motor` \| head_pan, head_tilt \| 0.011 \| 0.02 \| 0.01 \|", text)


def test_the_arm_keeps_its_addresses_and_its_pinocchio_model() -> None:
    """The head joints come after the arm's in the remote scene; the arm's file has 7 dofs."""
    arm = mujoco.MjModel.from_xml_path(str(SLAVE_XML))
    assert arm.nv == 7
    s = Session()
    b = s.rig.slave.binding
    m = s.rig.remote.model
    assert [m.joint(int(j)).name for j in b.joint_ids] == [f"J{i}_joint" for i in range(1, 8)]
    assert list(b.qpos_adr) == list(range(7)) and list(b.act_ids) == list(range(7))
    assert s.rig.slave.model.nv == 7
    assert s.head is not None and s.head.qpos_adr == [7, 8]


def _session() -> Session:
    s = Session(SessionConfig())
    s.step(100)
    return s


def _run(s: Session, ticks: int, per_call: int = 1) -> None:
    """Step as the realtime runner does: `per_call` ticks per call."""
    for _ in range(ticks // per_call):
        s.step(per_call)


def test_head_follows_yaw_pitch_within_speed_and_range() -> None:
    s = _session()
    s.set_head(yaw=0.6, pitch=0.4)
    peak = 0.0
    for _ in range(60):
        s.step(10)
        h = s.snapshot().head
        assert h is not None
        peak = max(peak, float(np.abs(h.qd).max()))
    # The set-point moves at <= the limit; the PD lags it briefly (damped beyond the limit).
    assert head_mod.SPEED_LIMIT * 0.9 < peak <= head_mod.SPEED_LIMIT * 1.05
    np.testing.assert_allclose(h.q, [0.6, 0.4], atol=math.radians(0.05))
    assert not h.clamped and s.status == "running"
    # Beyond the range: clamped to the stops, and the head stays inside them.
    s.set_head(yaw=-2.0, pitch=-1.2)
    for _ in range(150):  # as the runner steps: a few ticks per call
        s.step(10)
    h = s.snapshot().head
    assert h.clamped
    # The usable range: the joint range less the virtual walls' 3 deg.
    np.testing.assert_allclose(h.target, np.radians([-77.0, -37.0]))
    assert np.all(h.q >= np.radians([-80.0, -40.0]) - 1e-3)
    np.testing.assert_allclose(h.q, h.target, atol=math.radians(0.1))


def test_quaternion_input_drops_roll_and_eyes_follow() -> None:
    s = _session()
    yaw, pitch, roll = 0.3, 0.5, 0.4
    s.set_head(wxyz=head_mod.wxyz_from_yaw_pitch(yaw, pitch, roll).tolist())
    _run(s, 800)
    h = s.snapshot().head
    np.testing.assert_allclose(h.q, [yaw, pitch], atol=1e-4)
    # The eyes look along the head's direction; their x axes stay horizontal (no roll).
    for eye in (h.left, h.right):
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, eye.wxyz)
        R = R.reshape(3, 3)
        look = -R[:, 2]
        np.testing.assert_allclose(
            look,
            [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)],
            atol=1e-6,
        )
        assert abs(R[2, 0]) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(h.left.position - h.right.position), head_mod.DEFAULT_BASELINE)


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_head_run_does_not_depend_on_how_its_ticks_are_batched(engine) -> None:
    """The head's rate command runs at fixed ticks (every HEAD_PERIOD), so stepping one
    tick per call, the runner's few ticks per call or long chunks gives the same bits."""
    from telesar import engine as engines
    from telesar.sim.session import HEAD_PERIOD

    if engine == "compiled" and not engines.available():
        pytest.skip(f"compiled engine unavailable: {engines.unavailable_reason()}")
    runs = []
    for pattern in ([1], [3, 4, 1, 4], [HEAD_PERIOD + 3, 7], "batched"):
        s = Session(SessionConfig(engine=engine))
        s.step(23)  # off a period boundary
        s.set_head(yaw=0.7, pitch=-0.3)
        done = 0
        while done < 400:
            if pattern == "batched":  # the runner's path: several sessions per call
                k = min(4, 400 - done)
                assert engines.step_compiled([s], k) == [None]
            else:
                k = min(pattern[done % len(pattern)], 400 - done)
                s.step(k)
            done += k
        runs.append((s.snapshot().head.q, s.rig.remote.data.qpos.copy()))
    for q, qpos in runs[1:]:
        np.testing.assert_array_equal(q, runs[0][0])
        np.testing.assert_array_equal(qpos, runs[0][1])
    assert abs(runs[0][0][0]) > 0.1  # the head did turn


def test_head_stays_still_under_estop_and_refuses_inputs() -> None:
    s = _session()
    s.set_head(yaw=1.0, pitch=0.5)
    _run(s, 120)  # moving fast
    s.estop()
    _run(s, 200)  # braking to a stop
    q0 = s.snapshot().head.q
    with pytest.raises(StateError):
        s.set_head(yaw=-1.0, pitch=0.0)
    _run(s, 1000)
    h = s.snapshot().head
    assert h.holding
    np.testing.assert_allclose(h.q, q0, atol=math.radians(0.01))
    s.reset()
    s.set_head(yaw=0.2, pitch=0.0)  # accepted again after reset


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"yaw": 4.0, "pitch": 0.0}, "yaw"),
        ({"yaw": 0.0, "pitch": 2.0}, "pitch"),
        ({"yaw": float("nan"), "pitch": 0.0}, "yaw"),
        ({"wxyz": [0, 0, 0, 0]}, "wxyz"),
        ({"wxyz": [1, 0, 0]}, "wxyz"),
        ({"baseline": 0.08}, "baseline"),
        ({"yaw": 0.1}, "yaw"),
    ],
)
def test_bad_head_inputs_name_the_field(kwargs, field) -> None:
    s = _session()
    with pytest.raises(ParameterError) as err:
        s.set_head(**kwargs)
    assert err.value.name == field and err.value.allowed


def test_baseline_moves_the_cameras_and_replays() -> None:
    s = _session()
    s.set_head(baseline=0.054)
    s.step(2)
    h = s.snapshot().head
    assert np.linalg.norm(h.left.position - h.right.position) == pytest.approx(0.054)
    kinds = [e["kind"] for e in s.inputs]
    assert "head" in kinds


def test_dual_master_has_no_head() -> None:
    s = Session(SessionConfig(scenario="dual_master"))
    assert s.head is None and s.snapshot().head is None
    with pytest.raises(StateError):
        s.set_head(yaw=0.0, pitch=0.0)


def test_head_inputs_are_recorded_and_replay_exactly(tmp_path) -> None:
    from telesar.recording import reader
    from telesar.recording.queued import start_recording
    from telesar.recording.replay import replay

    s = _session()
    rec = start_recording(s, tmp_path / "head.mcap")
    s.set_head(yaw=0.3, pitch=0.2, seq=1)
    _run(s, 300)  # one tick per call, as the runner and the replay step
    s.set_head(wxyz=head_mod.wxyz_from_yaw_pitch(-0.2, 0.5, 0.3).tolist(), baseline=0.07)
    _run(s, 300)
    s.stop_recording()
    data = reader.read(rec.path)
    assert [m["kind"] for m in data.inputs].count("head") == 2
    assert data.states[-1]["q_head"] == pytest.approx([-0.2, 0.5], abs=0.02)
    report = replay(rec.path)
    assert report.deviation["q_head"] == 0.0 and report.max_deviation == 0.0


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_saved_state_carries_the_moving_head(engine) -> None:
    """A session saved while its head turns continues bit for bit after a restore (a
    recording starts from such a snapshot)."""
    from telesar import engine as engines

    if engine == "compiled" and not engines.available():
        pytest.skip(f"compiled engine unavailable: {engines.unavailable_reason()}")
    s = Session(SessionConfig(engine=engine))
    s.step(50)
    s.set_head(yaw=0.8, pitch=0.3, baseline=0.07)
    s.step(37)  # mid-motion, off a command boundary
    blob = s.save_state()
    s.step(300)
    after = (s.snapshot().head.q, s.rig.remote.data.qpos.copy())
    other = Session(SessionConfig(engine=engine))
    other.restore_state(blob)
    assert other.head is not None and other.head.baseline == 0.07
    other.step(300)
    np.testing.assert_array_equal(other.snapshot().head.q, after[0])
    np.testing.assert_array_equal(other.rig.remote.data.qpos, after[1])
