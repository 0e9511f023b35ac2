"""The operator script (telesar.sim.script): targets handed to the tick ahead of time give,
on both engines, the same bits as setting the target before each one-tick step, and the
compiled engine runs a scripted run in long C batches."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from c_calls import count_c_calls

from telesar import engine
from telesar.control.base import DT
from telesar.errors import ParameterError
from telesar.experiments.base import run_scripted, sample
from telesar.experiments.motion import Trajectory, rotate_about_z, waypoints
from telesar.sim import script
from telesar.sim.config import Environment, SessionConfig
from telesar.sim.session import Session

ENGINES = [
    "python",
    pytest.param("compiled", marks=pytest.mark.skipif(not engine.available(), reason="no engine")),
]


def _trajectory(s: Session) -> Trajectory:
    p0, R0 = s.rig.master.binding.wrist_pose()
    press = p0 + np.array([0.03, 0.0, 0.02])
    return waypoints(p0, R0, [(0.02, 0.15, press), (0.2, 0.1, press + [0.0, 0.02, 0.0])], swivel=0.1)


def _bits(s: Session) -> dict[str, bytes]:
    out = {k: v.tobytes() for k, v in s.telemetry.window().items()}
    op = s.operator
    for name in ("p", "R", "v", "w", "goal_p", "goal_R"):
        out[name] = np.asarray(getattr(op, name)).tobytes()
    out["swivel"] = np.array([op.swivel, op.swivel_rate, op.goal_swivel, op.scripted]).tobytes()
    out["qpos"] = b"".join(w.data.qpos.tobytes() for w in s.rig.worlds)
    return out


@pytest.mark.parametrize("eng", ENGINES)
@pytest.mark.parametrize("scenario", ["telesar", "dual_master"])
def test_a_script_gives_the_bits_of_a_target_per_tick(eng: str, scenario: str) -> None:
    cfg = SessionConfig(scenario=scenario, engine=eng, ft_noise=(0.1, 0.005), telemetry_seconds=0.5)
    ref, run = Session(cfg), Session(cfg)
    traj = _trajectory(ref)
    n = 400
    for k in range(n):  # the reference: a target, then one tick
        h = traj(k * DT)
        ref.operator.set_target(h.p, h.R, h.v, h.w, h.swivel)
        ref.step(1)
    rows = sample(traj, n * DT)
    run.set_operator_script(rows[:150])
    run.step(37)  # a batch that ends inside the script
    run.step(113)
    run.set_operator_script(rows[150:])
    run.step(n - 150)
    assert _bits(run) == _bits(ref)
    run.step(20)  # past its end the target stays at the last row, the goal with it
    np.testing.assert_array_equal(run.operator.p, rows[-1, 0:3])
    np.testing.assert_array_equal(run.operator.goal_p, rows[-1, 0:3])
    assert run.operator.scripted


def test_sampled_trajectories_are_the_per_tick_samples() -> None:
    """`sample` (vectorised for waypoints) holds what the trajectory gives at each tick."""
    s = Session(SessionConfig(scenario="dual_master", axes="yaw"))
    p0, R0 = s.rig.master.binding.wrist_pose()
    turn = rotate_about_z(p0, R0, p0 - [0.3, 0.0, 0.0], lambda t: (0.4 * np.sin(3 * t), 1.2 * np.cos(3 * t)))
    for traj in (_trajectory(s), turn):
        rows = sample(traj, 0.4)
        per_tick = [traj(k * DT) for k in range(400)]
        expected = np.array([script.pack(h.p, h.R, h.v, h.w, h.swivel) for h in per_tick])
        assert rows.tobytes() == expected.tobytes()


@pytest.mark.skipif(not engine.available(), reason="no engine")
def test_a_scripted_run_steps_in_long_c_batches(monkeypatch: pytest.MonkeyPatch) -> None:
    """`run_scripted` hands each batch of targets to the engine: one C call per batch (up
    to an event, at most 1000 ticks), and the run is that of a target per tick."""
    calls = count_c_calls(monkeypatch)
    cfg = SessionConfig(scenario="dual_master", environment=Environment(wall=False))
    traj = _trajectory(Session(cfg))
    events = [(0.25, lambda s: s.set_environment(wall=True, wall_x=0.3))]
    s, _ = run_scripted(cfg, traj, 1.5, events)
    assert len(calls) == 3  # 0-250 ms, 250-1250 capped at 1000 ticks, the rest
    ref = Session(replace(cfg, telemetry_seconds=1.51))
    for k in range(1500):
        if k == 250:
            ref.set_environment(wall=True, wall_x=0.3)
        h = traj(k * DT)
        ref.operator.set_target(h.p, h.R, h.v, h.w, h.swivel)
        ref.step(1)
    assert _bits(s) == _bits(ref)


def test_bad_scripts_name_the_field() -> None:
    s = Session(SessionConfig(scenario="dual_master"))
    for rows in (np.zeros((3, 7)), np.full((2, script.WIDTH), np.nan), np.zeros(script.WIDTH)):
        with pytest.raises(ParameterError) as err:
            s.set_operator_script(rows)
        assert err.value.name == "rows" and err.value.allowed
