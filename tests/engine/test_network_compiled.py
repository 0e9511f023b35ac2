"""The network model (E7) in the compiled tick against the Python reference tick.

Per network (jitter and loss, a send rate below 1 kHz, Gilbert-Elliott bursts of heavy
loss, different settings per direction, a live change from the fixed delay line to the
ring, a reset): lockstep (the Python session's state copied into the compiled one each
tick) torques and telemetry within 1e-9 relative, the channel counters and the energy
telemetry's network columns equal each tick; free running within 1e-6 over 3 s with equal
counters. A frame held longer than the ring under heavy loss is delivered exactly (the
ring alone would hand out a newer one). Within the compiled engine: determinism, exact
save and restore, and the hand-over to a Python batch and back.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_differential import DUAL, TELESAR, Script, _at, _both, _close, _goal, _swivel_goal, lockstep

from telesar.sim.network import RING
from telesar.sim.session import Session, SessionConfig

engine = pytest.importorskip("telesar.engine")
if not engine.available():  # pragma: no cover - only without a C compiler at install
    pytest.skip(engine.unavailable_reason() or "", allow_module_level=True)

from telesar.engine.state_io import load_state, save_state  # noqa: E402
from telesar.sim.session import compiled_engine  # noqa: E402

JITTER_LOSS = {"delay_ms": 20, "jitter_ms": 5, "loss": 0.1}
RATE = {"delay_ms": 8, "rate_hz": 250}
#: Bursts of total loss that last ~2 s on average (mean good stretch 0.2 s), 5 % loss besides.
BURSTS = {
    "delay_ms": 10,
    "jitter_ms": 2,
    "loss": 0.05,
    "burst_enter": 0.005,
    "burst_exit": 0.0005,
    "burst_loss": 1.0,
}
SPLIT = {
    "to_slave": {"delay_ms": 15, "rate_hz": 200},
    "to_master": {"delay_ms": 3, "jitter_ms": 3, "loss": 0.2},
}


def _net(k: int, s: Session) -> dict[str, Any]:
    """What the channel reports this tick: its counters and the energy row's network part."""
    row = s.energy_telemetry.window(1)
    return {
        "tick": s.channel.tick,
        "stats": s.channel.stats(),
        "energy": [
            float(row[f][-1, 0])
            for f in (
                "t_energy",
                "delay_to_slave_ms",
                "delay_to_master_ms",
                "lost_to_slave",
                "lost_to_master",
            )
        ],
        "count": s.energy_telemetry.count,
    }


def _watched(script: Script, seen: dict[str, list[Any]]) -> Script:
    def drive(k: int, s: Session) -> None:
        if k > 0:
            seen[s.config.engine].append(_net(k, s))
        script(k, s)

    return drive


def _lockstep_net(config: SessionConfig, script: Script, ticks: int) -> tuple[Session, Session]:
    """`lockstep` with the channel's counters and energy rows compared after every tick."""
    seen: dict[str, list[Any]] = {"python": [], "compiled": []}
    ref, com = lockstep(config, _watched(script, seen), ticks)
    assert len(seen["compiled"]) == ticks - 1
    for k, (a, b) in enumerate(zip(seen["python"], seen["compiled"], strict=True)):
        assert a == b, f"tick {k + 1}: {a} != {b}"
    assert ref.channel.stats() == com.channel.stats()
    return ref, com


def test_lockstep_jitter_and_loss() -> None:
    _ref, com = _lockstep_net(replace(DUAL, network=JITTER_LOSS, seed=3), _goal([0.03, -0.02, 0.02]), 400)
    assert com.channel.stats()["to_slave"]["lost"] > 0 and not com.channel.legacy


def test_lockstep_send_rate_and_per_direction_settings() -> None:
    cfg = replace(TELESAR, network=SPLIT, seed=5, ft_noise=(0.1, 0.005), accel_noise=0.05)
    _ref, com = _lockstep_net(cfg, _swivel_goal([0.02, 0.02, -0.02], 0.1), 300)
    st = com.channel.stats()
    assert st["to_slave"]["sent"] == 60 and st["to_master"]["sent"] == 300  # 200 Hz vs 1 kHz
    _lockstep_net(replace(DUAL, network=RATE, law="symmetric"), _goal([0.02, 0.0, 0.03]), 250)


def test_lockstep_bursts_of_heavy_loss() -> None:
    """Gilbert-Elliott bursts: the frame delivered last is delivered again for hundreds of
    ticks (a packet lost, or none arrived)."""
    _ref, com = _lockstep_net(replace(DUAL, network=BURSTS, seed=1), _goal([0.03, 0.02, 0.0]), 700)
    ages = [row[0] for row in com.energy_telemetry.window()["delay_to_slave_ms"]]
    assert max(ages) > 300  # a burst held one frame for > 0.3 s


def test_lockstep_live_network_from_the_fixed_delay_line_and_a_law_switch() -> None:
    """The default line (no delay), then a network set live (the ring takes over with the
    last frame sent), changed again, then a law switch while it runs."""
    script = _both(
        _goal([0.03, 0.0, 0.02]),
        _at(120, lambda s: s.set_network(JITTER_LOSS)),
        _at(260, lambda s: s.set_network({"to_master": {"rate_hz": 100, "loss": 0.0}})),
        _at(330, lambda s: s.set_control("symmetric")),
    )
    _ref, com = _lockstep_net(DUAL, script, 450)
    assert not com.channel.legacy and com.law.name == "symmetric"
    script = _both(_goal([0.02, 0.01, 0.0]), _at(80, lambda s: s.set_network({"jitter_ms": 4})))
    _lockstep_net(replace(DUAL, channel_delay_ticks=6), script, 200)  # a delay line in flight


def test_lockstep_reset_with_a_network_and_back_to_the_line() -> None:
    """A reset with the network on (the ring from tick 0 again), then a reset after the
    settings became a plain delay (the fixed delay line again)."""
    plain = {"delay_ms": 4, "jitter_ms": 0, "loss": 0, "burst_enter": 0, "burst_exit": 1}
    script = _both(
        _goal([0.03, 0.01, 0.02]),
        _at(150, lambda s: s.reset()),
        _at(
            160, lambda s: s.set_operator_goal(s.operator.p + np.array([0.02, 0.0, 0.02]), [1, 0, 0, 0], 0.0)
        ),
        _at(260, lambda s: s.set_network(plain)),
        _at(300, lambda s: s.reset()),
    )
    _ref, com = _lockstep_net(replace(DUAL, network=BURSTS, seed=6), script, 420)
    assert com.channel.legacy and com.channel.delay_ticks == 4 and com.tick == 120


# -- free running -----------------------------------------------------------------------------
def _free(config: SessionConfig, script: Script, ticks: int, batch: int = 50) -> Session:
    s = Session(replace(config, telemetry_seconds=ticks / 1000))
    for k in range(0, ticks, batch):
        script(k, s)
        s.step(min(batch, ticks - k))
    return s


def _agree(a: Session, b: Session) -> None:
    ta, tb = a.telemetry.window(), b.telemetry.window()
    for f in ta:
        _close(tb[f], ta[f], f, rtol=1e-6)
    assert a.channel.stats() == b.channel.stats()
    assert a.channel.tick == b.channel.tick
    ea, eb = a.energy_telemetry.window(), b.energy_telemetry.window()
    for f in ea:
        assert ea[f].tobytes() == eb[f].tobytes(), f


def _pair(config: SessionConfig, script: Script, ticks: int) -> tuple[Session, Session]:
    a = _free(replace(config, engine="python"), script, ticks)
    b = _free(replace(config, engine="compiled"), script, ticks)
    _agree(a, b)
    return a, b


_MOVE = _both(_goal([0.04, -0.03, 0.02]), _at(1500, lambda s: s.set_control("symmetric")))


@pytest.mark.parametrize(
    "config",
    [
        replace(DUAL, network=JITTER_LOSS, seed=2),
        replace(DUAL, network=RATE, law="force_feedback", ft_noise=(0.1, 0.005)),
        replace(TELESAR, network=SPLIT, seed=4),
    ],
    ids=["jitter-loss", "rate", "per-direction"],
)
def test_free_running_agreement_3s(config: SessionConfig) -> None:
    _pair(config, _MOVE, 3000)


def test_free_running_live_network_and_reset() -> None:
    """A network set live on the default line, a reset (back to the line: the settings
    are a plain delay then), and a network again."""

    def drive(k: int, s: Session) -> None:
        _MOVE(k, s)
        if k == 600:
            s.set_network(
                {"delay_ms": 30, "jitter_ms": 8, "loss": 0.2, "burst_enter": 0.01, "burst_exit": 0.1}
            )
        if k == 1200:
            plain = {"delay_ms": 5, "jitter_ms": 0, "loss": 0, "burst_enter": 0, "burst_exit": 1}
            s.set_network(plain)  # a plain delay: still the ring until a reset
        if k == 1500:
            s.reset()
            assert s.channel.legacy and s.channel.delay_ticks == 5
        if k == 2000:
            s.set_network({"rate_hz": 300})

    _a, b = _pair(DUAL, drive, 3000)
    assert not b.channel.legacy and b.tick == 1500


def test_a_frame_held_longer_than_the_ring_is_delivered_exactly() -> None:
    """Total loss to the slave from tick 300 on: 4.5 s later the slave still gets the frame
    of tick 299 (through the frame held aside: the ring has long overwritten it), as the
    Python channel delivers it."""
    script = _both(_goal([0.05, -0.03, 0.03]), _at(300, lambda s: s.set_network({"to_slave": {"loss": 1.0}})))
    cfg = replace(DUAL, network={"delay_ms": 1})
    a, b = _pair(cfg, script, 4800)
    age = b.channel.stats()["to_slave"]["delay_ms"]
    assert age > RING and age == 4800 - 300
    b.channel._sync()  # the frames C holds, written back as a Python tick would need them
    ha, hb = a.channel._dirs[0]._held, b.channel._dirs[0]._held
    assert ha is not None and hb is not None and b.channel._dirs[0]._held_tick == 299
    assert np.allclose(ha.pose.x, hb.pose.x, rtol=1e-9, atol=0)
    oldest = b.channel._dirs[0].ring[(4800 - RING) % RING]  # the oldest frame left in the ring
    assert oldest is not None and float(np.max(np.abs(hb.pose.x - oldest.pose.x))) > 1e-4


def test_lockstep_across_the_ring_with_a_frame_held() -> None:
    """Lockstep where the frame held through a total loss to the slave ages past the ring
    (the Python session runs alone up to there): every tick the compiled tick delivers the
    held frame, not the oldest one in the ring."""
    cfg = replace(DUAL, network={"delay_ms": 2, "jitter_ms": 1})
    ref = Session(replace(cfg, engine="python"))
    com = Session(replace(cfg, engine="compiled"))
    ref.set_operator_goal(ref.operator.p + np.array([0.05, -0.03, 0.03]), [1, 0, 0, 0], 0.0)
    ref.step(40)
    ref.set_network({"to_slave": {"loss": 1.0}})
    ref.step(RING - 40)
    mirror = compiled_engine(ref)
    ages = []
    for k in range(120):
        load_state(com._engine, save_state(mirror))
        ref.step(1)
        com.step(1)
        _close(com.tau_s, ref.tau_s, f"tick {k} tau_s")
        _close(com.tau_m, ref.tau_m, f"tick {k} tau_m")
        assert com.channel.stats() == ref.channel.stats()
        ages.append(com.channel.stats()["to_slave"]["delay_ms"])
    assert min(ages) < RING < max(ages)  # the held frame left the ring during the run


def test_bursts_hold_a_frame_beyond_the_ring_in_both_engines() -> None:
    """Gilbert-Elliott bursts of total loss, one of them longer than the ring (4.1 s)."""
    cfg = replace(DUAL, network={**BURSTS, "burst_exit": 0.0001}, seed=1)  # a 4.99 s burst
    _a, b = _pair(cfg, _goal([0.04, 0.0, -0.02]), 4600)
    ages = b.energy_telemetry.window()["delay_to_slave_ms"][:, 0]
    assert ages.max() > RING  # the held frame outlived the ring


# -- within the compiled engine ----------------------------------------------------------------
NETWORKED = replace(DUAL, engine="compiled", network=BURSTS, seed=7, ft_noise=(0.1, 0.005))


def test_compiled_network_is_deterministic() -> None:
    a, b = _free(NETWORKED, _MOVE, 1500), _free(NETWORKED, _MOVE, 1500)
    for f, v in a.telemetry.window().items():
        assert v.tobytes() == b.telemetry.window()[f].tobytes(), f
    assert a.channel.stats() == b.channel.stats()


def test_state_save_and_restore_with_a_network_is_exact() -> None:
    """Save mid-run with frames in flight and one held, run, restore (into the same session,
    and into a fresh one on the default line), run again: the same ticks bit for bit."""
    s = Session(NETWORKED)
    s.set_operator_goal(s.operator.p + [0.03, 0.0, 0.02], [1, 0, 0, 0], 0.0)
    s.step(400)
    s.set_network({"to_master": {"delay_ms": 40, "jitter_ms": 10}})
    s.step(50)
    blob = save_state(s._engine)
    s.step(700)
    first, stats = s.telemetry.window(700), s.channel.stats()
    for target in (s, Session(replace(NETWORKED, network=None))):
        load_state(target._engine, blob)
        assert target.total_ticks == 450 and not target.channel.legacy
        target.step(300)
        target.step(400)
        again = target.telemetry.window(700)
        for f in first:
            assert first[f].tobytes() == again[f].tobytes(), f
        assert target.channel.stats() == stats


def test_a_python_batch_in_between_continues_exactly() -> None:
    """Ticks the compiled engine hands to the Python tick (an unsupported batch) pick up the
    frames C holds; C then picks up the Python ticks' frames: the run is the Python run."""
    cfg = replace(DUAL, network=JITTER_LOSS, seed=8)

    def drive(k: int, s: Session) -> None:
        _MOVE(k, s)
        e = s._engine
        if e is not None and k == 700:
            e.supported = lambda: "a test's Python batch"  # type: ignore[method-assign]
        if e is not None and k == 1000:
            del e.supported

    a = _free(replace(cfg, engine="python"), drive, 2000)
    b = _free(replace(cfg, engine="compiled"), drive, 2000)
    _agree(a, b)


def test_replay_of_a_compiled_recording_with_a_network_is_exact(tmp_path: Path) -> None:
    """A recording started mid-run (its snapshot holds the network's state) with network
    changes while it records replays bit for bit."""
    from telesar.recording.queued import start_recording
    from telesar.recording.replay import replay

    s = Session(replace(NETWORKED, network=JITTER_LOSS))
    s.step(120)
    rec = start_recording(s, str(tmp_path / "net.mcap"))
    s.set_operator_goal(s.operator.p + [0.03, 0.0, 0.0], [1, 0, 0, 0], 0.0)
    s.step(300)
    s.set_network({"to_master": {"delay_ms": 60, "burst_enter": 0.01, "burst_exit": 0.1}})
    s.step(300)
    s.stop_recording()
    report = replay(rec.path)
    assert report.states >= 6
    assert report.max_deviation == 0.0, report.deviation


def test_a_network_set_after_a_state_capture_holds_the_last_frames() -> None:
    """On the default line, a state capture (a full copy into C) right before a live
    network: the frames held are the last ones sent, as in the Python engine."""
    runs = []
    for eng in ("python", "compiled"):
        s = Session(replace(DUAL, engine=eng))
        s.set_operator_goal(s.operator.p + np.array([0.03, 0.0, 0.02]), [1, 0, 0, 0], 0.0)
        s.step(151)
        s.save_state()
        s.set_network({"delay_ms": 30})
        s.step(100)
        runs.append(s)
    _agree(*runs)
