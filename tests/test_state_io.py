"""Session state snapshots (`telesar.sim.state_io`): save, restore, continue bit for bit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from telesar.errors import StateError
from telesar.sim import state_io
from telesar.sim.session import Session, SessionConfig

NOISY = SessionConfig(
    scenario="telesar", seed=3, ft_noise=(0.1, 0.005), accel_noise=0.05, channel_delay_ticks=3
)


def _busy(s: Session) -> None:
    """Leave a session mid-everything: a goal under way, a law switch being blended in
    and re-aligning, frames in flight in a delayed channel, noise drawn."""
    s.step(300)
    s.set_operator_goal(s.snapshot().target_position + [0.05, 0.0, 0.02], [1, 0, 0, 0], s.operator.swivel)
    s.step(50)
    s.set_control("symmetric")
    s.step(30)
    assert s._blend_from is not None


@pytest.mark.parametrize(
    "config",
    [
        replace(NOISY, engine="python"),
        SessionConfig(scenario="dual_master", seed=1, engine="python"),
        NOISY,  # the default engine (compiled where built: its own blob, handed over)
        # a jittery lossy network and a passivity tool (issue 10): their state is saved too
        SessionConfig(
            scenario="dual_master",
            seed=2,
            engine="python",
            law="symmetric",
            network={"delay_ms": 20.0, "jitter_ms": 5.0, "loss": 0.05},
            passivity={"tool": "tdpa"},
        ),
    ],
)
def test_restored_session_continues_bit_for_bit(config: SessionConfig) -> None:
    a = Session(config)
    _busy(a)
    blob = a.save_state()
    b = Session(config)
    b.restore_state(blob)
    assert (b.total_ticks, b.tick, b.law.name) == (a.total_ticks, a.tick, a.law.name)
    a.step(400)
    b.step(400)
    ra, rb = a.telemetry.window(400), b.telemetry.window(400)
    for key in ra:
        assert np.array_equal(ra[key], rb[key], equal_nan=True), key
    assert a.rng.bit_generator.state == b.rng.bit_generator.state


def test_faulted_and_estopped_states_survive() -> None:
    a = Session(SessionConfig(scenario="dual_master"))
    a.step(20)
    a.estop("test")
    a._trip("a test fault")
    b = Session(SessionConfig(scenario="dual_master"))
    b.restore_state(a.save_state())
    assert b.status == "estopped" and b.fault == "a test fault"


def test_blob_is_versioned_and_checked() -> None:
    a = Session(SessionConfig(scenario="dual_master", engine="python"))
    blob = a.save_state()
    head = state_io.describe(blob)
    assert head["format"] == state_io.FORMAT and head["version"] == state_io.VERSION
    assert head["scenario"] == "dual_master" and head["bytes"] == len(blob)
    other = Session(SessionConfig(scenario="telesar", engine="python"))
    with pytest.raises(StateError, match="scenario 'dual_master'"):
        other.restore_state(blob)
    with pytest.raises(StateError, match="not a telesar session state"):
        other.restore_state(b"garbage")
