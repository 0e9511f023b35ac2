"""The network model: delay and jitter distribution, loss rates, send rate, batching, the
channel consuming the schedule, and a jittery lossy run replaying bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from telesar.control.base import ChannelFrame
from telesar.control.task import TaskPose
from telesar.errors import ParameterError
from telesar.recording.queued import start_recording
from telesar.recording.replay import replay
from telesar.sim.channel import Channel
from telesar.sim.network import Link, LinkSettings, NetworkSettings, update_settings
from telesar.sim.session import Session, SessionConfig

N = 10_000


def test_delay_distribution_matches_settings() -> None:
    """Per delivered packet: latency = delay + Exp(mean jitter), rounded to the 1 ms tick.
    Tolerances over 10k packets: mean within 0.2 ms (the standard error is 0.05 ms), standard
    deviation within 5 % (+ the 1/12 ms^2 of rounding)."""
    delay, jitter = 40.0, 6.0
    link = Link(seed=7, direction=0, settings=LinkSettings(delay_ms=delay, jitter_ms=jitter, loss=0.05))
    sent, lost, arrival = link.packets(0, N + 1)
    k = np.arange(N + 1)
    ok = sent & ~lost & (k > 0)
    lat = (arrival - k)[ok]
    assert abs(lat.mean() - (delay + jitter)) < 0.2
    assert abs(lat.std() - np.sqrt(jitter**2 + 1 / 12)) < 0.05 * jitter
    assert lat.min() >= delay


def test_delay_the_slave_sees() -> None:
    """Through a Channel: the age of the frame the slave gets each tick is never below the
    fixed delay; without jitter it is exactly the delay."""
    ch = Channel(network=NetworkSettings(LinkSettings(delay_ms=25.0), LinkSettings(delay_ms=5.0)))
    ages = []
    for t in range(300):
        to_master, to_slave = ch.exchange(_frame(t), _frame(1000 + t))
        ages.append(ch.stats()["to_slave"]["delay_ms"])
        if t >= 25:
            assert to_slave.xd[0] == t - 25 and to_master.xd[0] == 1000 + t - 5
    assert ages[-1] == 25.0


@pytest.mark.parametrize("loss", [0.02, 0.2, 0.5])
def test_independent_loss_rate(loss: float) -> None:
    """Bernoulli loss over 10k packets within 4 standard errors."""
    link = Link(3, 1, LinkSettings(loss=loss))
    _, lost, _ = link.packets(1, N + 1)
    assert abs(lost.mean() - loss) < 4 * np.sqrt(loss * (1 - loss) / N)


def test_gilbert_elliott_bursts() -> None:
    """Long-run loss = (1 - pi_B) loss + pi_B burst_loss, pi_B = enter / (enter + exit);
    lost packets come in runs (mean run length far above the independent case's)."""
    s = LinkSettings(loss=0.01, burst_enter=0.002, burst_exit=0.05, burst_loss=0.9)
    link = Link(11, 0, s)
    _, lost, _ = link.packets(1, 400_001)
    assert abs(lost.mean() - s.mean_loss()) < 0.15 * s.mean_loss()
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0]) != 0))[::2]
    assert runs.mean() > 2.0  # independent loss at this rate (~5 %): 1.05


def test_send_rate_holds_the_last_sample() -> None:
    link = Link(0, 0, LinkSettings(rate_hz=100.0))
    idx = link.schedule(0, 100)
    assert np.array_equal(idx, np.repeat(np.arange(0, 100, 10), 10))


def test_schedule_is_batch_invariant_and_non_decreasing() -> None:
    s = LinkSettings(delay_ms=30, jitter_ms=8, loss=0.1, rate_hz=500, burst_enter=0.01, burst_exit=0.2)
    a = Link(5, 0, s).schedule(0, 6000)
    link = Link(5, 0, s)
    b = np.concatenate([link.schedule(i, 97) for i in range(0, 6000, 97)])[:6000]
    assert np.array_equal(a, b)
    assert np.all(np.diff(a) >= 0) and np.all(a <= np.arange(6000))


def test_heavy_jittery_loss_never_goes_back_in_time() -> None:
    """97 % loss with a long jitter tail: a look-back window with no delivered packet holds
    the newest frame sent before it (all of those have arrived), so the schedule does not
    depend on the batching and never decreases (it used to fall back to an older frame)."""
    s = LinkSettings(delay_ms=5, jitter_ms=20, loss=0.97)
    a = Link(27, 0, s).schedule(0, 3000)
    assert np.all(np.diff(a) >= 0)
    for chunk in (1, 97, 128):
        link = Link(27, 0, s)
        b = np.concatenate([link.schedule(i, chunk) for i in range(0, 3000, chunk)])[:3000]
        assert np.array_equal(a, b), chunk


def test_channel_uses_the_schedule() -> None:
    """What a ring-buffer channel gets from `schedule` is what the Python channel delivers."""
    net = NetworkSettings(
        LinkSettings(delay_ms=12, jitter_ms=4, loss=0.3), LinkSettings(delay_ms=3, loss=0.1)
    )
    ch = Channel(seed=9, network=net)
    got = [ch.exchange(_frame(t), _frame(t))[1].xd[0] for t in range(2000)]
    assert np.array_equal(np.array(got), ch.schedule(0, 0, 2000))


def test_full_loss_holds_the_last_frame() -> None:
    ch = Channel(network=NetworkSettings(LinkSettings(delay_ms=2), LinkSettings()))
    for t in range(10):
        ch.exchange(_frame(t), _frame(t))
    ch.set_network(update_settings(ch.network, {"to_slave": {"loss": 1.0}}))
    out = [ch.exchange(_frame(t), _frame(t))[1].xd[0] for t in range(10, 5000)]
    assert out[-1] == 9  # the last frame sent before the loss, delivered 2 ticks later


def test_settings_are_validated_with_field_and_range() -> None:
    with pytest.raises(ParameterError, match=r"to_master\.loss.*0 <= loss <= 1"):
        update_settings(NetworkSettings(), {"to_master": {"loss": 1.5}})
    with pytest.raises(ParameterError, match="delay_ms"):
        update_settings(NetworkSettings(), {"delay_ms": -1})
    with pytest.raises(ParameterError, match="rate_hz"):
        update_settings(NetworkSettings(), {"rate_hz": 2000})
    with pytest.raises(ParameterError, match="burst_exit"):
        update_settings(NetworkSettings(), {"burst_exit": 0})
    both = update_settings(NetworkSettings(), {"delay_ms": 10, "to_slave": {"delay_ms": 20}})
    assert both.to_slave.delay_ms == 20 and both.to_master.delay_ms == 10


def test_jittery_lossy_run_replays_bit_for_bit(tmp_path: Path) -> None:
    net = {"delay_ms": 20, "jitter_ms": 5, "loss": 0.1, "rate_hz": 500}
    s = Session(SessionConfig(scenario="dual_master", seed=4, network=net, passivity={"tool": "tdpa"}))
    rec = start_recording(s, str(tmp_path / "net.mcap"))
    home = s.snapshot().target_position
    s.set_operator_goal(home + [0.04, 0.02, 0.0], [1, 0, 0, 0], 0.0)
    s.step(400)
    s.set_network({"to_master": {"delay_ms": 60, "burst_enter": 0.01, "burst_exit": 0.1}})
    s.set_control("symmetric")
    s.step(500)
    state = s.network_state()
    assert state["to_slave"]["lost"] > 0 and state["to_master"]["delay_ms"] >= 60
    s.stop_recording()
    report = replay(rec.path)
    assert report.max_deviation == 0.0, report.deviation


def _frame(tag: int) -> ChannelFrame:
    return ChannelFrame(TaskPose(np.zeros(1), None), np.array([float(tag)]), np.zeros(1))


def test_fixed_delay_line_hands_over_to_the_ring() -> None:
    """A plain fixed delay runs on the deques the compiled engine mirrors; switching to a
    jittery network mid-run delivers what a channel on the ring all along delivers."""
    fixed = NetworkSettings(LinkSettings(delay_ms=5), LinkSettings(delay_ms=5))
    a, b = Channel(seed=2, network=fixed), Channel(seed=2, network=fixed)
    assert a.legacy and a.delay_ticks == 5
    b._leave_legacy()
    got_a, got_b = [], []
    jitter = update_settings(fixed, {"jitter_ms": 4, "loss": 0.2})
    for t in range(600):
        if t == 100:
            a.set_network(jitter)
            b.set_network(jitter)
        got_a.append(a.exchange(_frame(t), _frame(t))[1].xd[0])
        got_b.append(b.exchange(_frame(t), _frame(t))[1].xd[0])
    assert not a.legacy
    assert got_a == got_b
    assert got_a[:10] == [0.0] * 6 + [1.0, 2.0, 3.0, 4.0]


def test_a_live_network_on_the_zero_delay_line() -> None:
    """The default channel (no delay: nothing in flight between ticks) switched to a
    network mid-run: until new packets arrive each side keeps the last frame sent before
    the switch (it used to look for it in the ring and fail)."""
    ch = Channel()
    for t in range(5):
        ch.exchange(_frame(t), _frame(100 + t))
    ch.set_network(NetworkSettings(LinkSettings(delay_ms=5), LinkSettings(delay_ms=3)))
    got = [ch.exchange(_frame(t), _frame(100 + t)) for t in range(5, 12)]
    assert [g[1].xd[0] for g in got] == [4, 4, 4, 4, 4, 5, 6]
    assert [g[0].xd[0] for g in got] == [104, 104, 104, 105, 106, 107, 108]


def test_plan_is_what_the_channel_delivers() -> None:
    """`_Direction.plan` (a compiled tick's delivery) over batches of any length, a live
    change included, names the frames and counts the packets `deliver` does."""
    from telesar.sim.channel import IDEAL, LOST, SENT

    net = NetworkSettings(LinkSettings(delay_ms=9, jitter_ms=4, loss=0.3, rate_hz=400), LinkSettings())
    ref, plan = Channel(seed=3, network=net), Channel(seed=3, network=net)
    t = 0
    for n in (1, 7, 302, 2, 1100, 64):
        if t == 310:
            for ch in (ref, plan):
                ch.set_network(update_settings(ch.network, {"to_master": {"loss": 0.5}}))
        planned = [plan._dirs[d].plan(t, n) for d in range(2)]
        before = [(st.sent, st.lost) for st in ref.link_stats()]
        got: list[list[float]] = [[], []]
        for i in range(n):
            to_master, to_slave = ref.exchange(_frame(t + i), _frame(t + i))
            got[0].append(to_slave.xd[0])
            got[1].append(to_master.xd[0])
        for d, (k, code) in enumerate(planned):
            st = ref.link_stats()[d]
            assert got[d] == k.tolist(), (t, d)
            assert st.sent - before[d][0] == np.count_nonzero(code & SENT)
            assert st.lost - before[d][1] == np.count_nonzero(code & LOST)
            assert np.all((code & IDEAL) != 0) == (d == 1 and t < 310)  # shared memory until the change
        t += n
