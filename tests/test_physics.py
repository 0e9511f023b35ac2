"""The paper's claims about the three laws, checked on the simulated system.

- eq 5: in steady contact under the impedance law, F_o = F_e;
- eq 22: under the symmetric law the operator feels both arms' inertia and friction;
- eq 27: under the force-feedback law, the master's dynamics divided by 1 + K_f plus
  K_f / (1 + K_f) F_e.
"""

from __future__ import annotations

import numpy as np
import pytest

from telesar.experiments.base import rms, run_scripted, window
from telesar.experiments.motion import rotate_about_z, waypoints
from telesar.sim.config import Environment, SessionConfig
from telesar.sim.session import Session

#: Stiffer than the paper's 19.6 N/m so that contact forces (~10 N) dwarf the gears' static
#: friction (~1 N at the grip), which no smooth friction model cancels at rest. eq 5 does
#: not depend on M, B, K.
STIFF = {"K": [200.0] * 3 + [2.0] * 3, "B": [80.0] * 3 + [0.5] * 3}
STIFF_PD = {"Kp": [200.0] * 3 + [2.0] * 3, "Kv": [80.0] * 3 + [0.5] * 3}


def _push_and_hold(scenario: str, wall_x: float, law: str, params: dict) -> dict[str, np.ndarray]:
    ref = Session(SessionConfig(scenario=scenario, environment=Environment(wall=False)))
    p0, R0 = ref.rig.master.binding.wrist_pose()
    traj = waypoints(p0, R0, [(0.5, 2.0, p0 + np.array([0.12, 0.0, 0.0]))], swivel=ref.operator.swivel)
    cfg = SessionConfig(
        scenario=scenario, law=law, params=params, environment=Environment(wall=True, wall_x=wall_x)
    )
    _, tel = run_scripted(cfg, traj, 7.0)
    return tel


def _steady_forces(tel: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    sel = window(tel, 5.0, 7.0)
    return tel["F_o"][sel, :3].mean(0), tel["F_e"][sel, :3].mean(0)


@pytest.mark.parametrize(("scenario", "wall_x"), [("telesar", 0.47), ("dual_master", 0.30)])
def test_eq5_steady_contact_impedance_gives_equal_forces(scenario: str, wall_x: float) -> None:
    """|F_o - F_e| <= 5% of |F_e| (force vectors, the last 2 s of a 5 s hold against a wall)."""
    f_o, f_e = _steady_forces(_push_and_hold(scenario, wall_x, "impedance", STIFF))
    assert np.linalg.norm(f_e) > 5.0  # a real push
    assert f_e[0] > 0  # the slave pushes the wall (+x) ...
    assert np.linalg.norm(f_o - f_e) <= 0.05 * np.linalg.norm(f_e)  # ... and the operator feels it


def test_eq5_does_not_hold_for_force_feedback() -> None:
    """The same check fails for the force-feedback law: F_o ~ K_f / (1 + K_f) F_e (eq 27)."""
    f_o, f_e = _steady_forces(_push_and_hold("dual_master", 0.30, "force_feedback", STIFF_PD))
    assert np.linalg.norm(f_e) > 5.0
    assert np.linalg.norm(f_o - f_e) > 0.2 * np.linalg.norm(f_e)
    assert np.linalg.norm(f_o) == pytest.approx(2.0 / 3.0 * np.linalg.norm(f_e), rel=0.1)


def _yaw_swing(law: str) -> tuple[Session, dict[str, np.ndarray]]:
    """Experiment-1 rig (shoulder yaw only), the hand swinging 0.2 rad at 0.5 Hz, no wall."""
    ref = Session(SessionConfig(scenario="dual_master", axes="yaw", environment=Environment(wall=False)))
    p0, R0 = ref.rig.master.binding.wrist_pose()
    axis = ref.rig.master.model.frame_pose(ref.rig.master.home_q, "master_link1")[0]
    w = 2 * np.pi * 0.5
    traj = rotate_about_z(p0, R0, axis, lambda t: (0.2 * np.sin(w * t), 0.2 * w * np.cos(w * t)))
    cfg = SessionConfig(scenario="dual_master", axes="yaw", law=law, environment=Environment(wall=False))
    return run_scripted(cfg, traj, 4.0)


def _arm_force(session: Session, side: str, tel: dict[str, np.ndarray]) -> np.ndarray:
    """Task force [N] the arm's own dynamics need: (I qdd + d qd + Coulomb) / (dX/dq), with
    I the yaw inertia (armature included) and d, Coulomb the MJCF friction: eq 22's M, B."""
    arm = getattr(session.rig, "master" if side == "m" else "slave")
    qd = tel[f"qd_{side}"][:, 0]
    qdd = np.gradient(qd, 0.001)
    inertia = arm.model.mass_matrix(arm.home_q)[0, 0]
    d, fc = arm.model.model.damping[0], arm.model.model.friction[0]
    return (inertia * qdd + d * qd + fc * np.tanh(qd / 0.01)) / arm.task.gain


def _true_operator_force(session: Session, tel: dict[str, np.ndarray]) -> np.ndarray:
    m = session.rig.master
    return np.array(
        [
            m.task.force(m.task.state(m.model, tel["q_m"][k], tel["qd_m"][k]), tel["F_o_true"][k])[0]
            for k in range(len(tel["t"]))
        ]
    )


def test_eq22_symmetric_operator_feels_both_arms() -> None:
    """F_o = M_m Xdd_m + B_m Xd_m + M_s Xdd_s + B_s Xd_s + F_e, residual <= 8% RMS; leaving
    out the slave's term misses by more than 30%."""
    s, tel = _yaw_swing("symmetric")
    sel = window(tel, 1.0, 4.0)
    f_o = _true_operator_force(s, tel)
    f_e = -tel["f_task_s"][:, 0]
    predicted = _arm_force(s, "m", tel) + _arm_force(s, "s", tel) + f_e
    assert rms(f_o[sel]) > 1.0
    assert rms((f_o - predicted)[sel]) <= 0.08 * rms(f_o[sel])
    master_only = _arm_force(s, "m", tel) + f_e
    assert rms((f_o - master_only)[sel]) > 0.3 * rms(f_o[sel])


def test_eq27_force_feedback_divides_the_master_dynamics() -> None:
    """F_o = (M_m Xdd_m + B_m Xd_m) / (1 + K_f) + K_f / (1 + K_f) F_e, residual <= 15% RMS
    (the F/T filter delays the force loop); without the 1 / (1 + K_f) it misses by > 100%."""
    s, tel = _yaw_swing("force_feedback")
    kf = float(s.params["Kf"][0])
    sel = window(tel, 1.0, 4.0)
    f_o = _true_operator_force(s, tel)
    f_e = -tel["f_task_s"][:, 0]
    arm_m = _arm_force(s, "m", tel)
    predicted = arm_m / (1 + kf) + kf / (1 + kf) * f_e
    assert rms(f_o[sel]) > 0.2
    assert rms((f_o - predicted)[sel]) <= 0.15 * rms(f_o[sel])
    assert rms((f_o - (arm_m + f_e))[sel]) > 1.0 * rms(f_o[sel])
