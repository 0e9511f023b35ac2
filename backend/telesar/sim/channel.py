"""The communication channel between the operator site and the remote site.

The paper's arms share memory: zero delay (the default). It is one object so that a
network can be put in between (`telesar.sim.network`): per direction, a `Link` decides
which sent frame is the newest delivered at each tick, and the channel hands that frame
out of a ring buffer of the frames sent (`network.RING` of them; a frame held longer than
that, under heavy loss, is kept aside as the last one delivered). `delay_ticks` is a fixed
delay in both directions (1 tick = 1 ms), kept for the callers that only need that.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from telesar.control.base import ChannelFrame
from telesar.sim.network import RING, Link, LinkSettings, NetworkSettings

#: Ticks of schedule computed at a time: by the Python tick, for a compiled tick's batches
#: (its fixed cost is ~80 us per direction: 0.13 us a tick in chunks of 1024).
BATCH, PLAN = 128, 1024
#: `_Direction.plan` codes, per tick: a packet offered (sent), lost in the network, and the
#: shared-memory shortcut (this tick's frame delivered, the age not updated).
SENT, LOST, IDEAL = 1, 2, 4


@dataclass
class LinkStats:
    """What a direction did so far (since the last reset): packets offered by the sender's
    rate, lost in the network, and the age [ticks] of the frame delivered this tick."""

    sent: int = 0
    lost: int = 0
    age: int = 0

    def as_dict(self) -> dict[str, float]:
        return {
            "delay_ms": float(self.age),
            "sent": self.sent,
            "lost": self.lost,
            "loss_rate": self.lost / self.sent if self.sent else 0.0,
        }


class _Direction:
    """One direction: its link, the ring of sent frames and the schedule being consumed."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.ring: list[ChannelFrame | None] = [None] * RING
        self.stats = LinkStats()
        self._start = 0
        self._sched = np.zeros(0, dtype=np.int64)
        self._sent: list[bool] = []
        self._lost: list[bool] = []
        self._code = np.zeros(0, dtype=np.int64)
        self._held_tick = -1  # send tick of the frame delivered last, and that frame
        self._held: ChannelFrame | None = None
        self.ideal = link.ideal

    def invalidate(self, tick: int) -> None:
        self._start, self._sched = tick, np.zeros(0, dtype=np.int64)
        self._code = self._sched
        self.ideal = self.link.ideal

    def deliver(self, tick: int, frame: ChannelFrame) -> ChannelFrame:
        if self.ideal:  # shared memory (the default): this tick's frame, nothing to look up
            self.stats.sent += 1
            self._held_tick, self._held = tick, frame
            return frame
        self.ring[tick % RING] = frame
        i = tick - self._start
        if i >= len(self._sched) or i < 0:
            self._fetch(tick, BATCH)
            i = 0
        k = int(self._sched[i])
        st = self.stats
        st.sent += self._sent[i]
        st.lost += self._lost[i]
        st.age = tick - k
        if k == self._held_tick and self._held is not None:
            return self._held  # held (it may be older than the ring by now: heavy loss)
        out = self.ring[k % RING]
        if out is None:  # pragma: no cover - the schedule only names frames sent
            raise AssertionError(f"frame of tick {k} not in the ring at tick {tick}")
        self._held_tick, self._held = k, out
        return out

    def _fetch(self, tick: int, n: int) -> None:
        """The schedule and the packet flags of ticks tick..tick+n-1 (a pure function of the
        link's history: how the ticks are batched does not matter)."""
        self._start = tick
        self._sched = self.link.schedule(tick, n)
        if self.link.ideal:  # every frame delivered in its own tick
            sent, lost = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
        else:
            sent, lost, _ = self.link.packets(tick, tick + n)
            lost = sent & lost
        self._sent, self._lost = sent.tolist(), lost.tolist()
        self._code = (sent * SENT + lost * LOST).astype(np.int64)

    def plan(self, tick: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """What `deliver` does at ticks tick..tick+n-1, for a compiled tick: the send tick
        of the frame delivered (int64) and a code (SENT | LOST | IDEAL) per tick."""
        if self.ideal:
            return np.arange(tick, tick + n, dtype=np.int64), np.full(n, SENT | IDEAL, dtype=np.int64)
        i = tick - self._start
        if i < 0 or i + n > len(self._code):
            self._fetch(tick, max(n, PLAN))
            i = 0
        return self._sched[i : i + n], self._code[i : i + n]

    def reset(self) -> None:
        self.ring = [None] * RING
        self.stats = LinkStats()
        self.link.reset()
        self.invalidate(0)
        self._held_tick, self._held = -1, None


class Channel:
    """Carries one `ChannelFrame` each way per tick through a network (ideal by default).

    A plain fixed delay, the same both ways (the paper's shared memory at 0), runs on two
    deques of the frames in flight (`_to_slave`, `_to_master`, `delay_ticks`), the line the
    compiled engine mirrors; any other network (jitter, loss, rate, bursts, one direction
    different, or a change of settings) runs on the ring and the links' schedules, and
    stays there until a reset. `legacy` says which.
    """

    def __init__(self, delay_ticks: int = 0, seed: int = 0, network: NetworkSettings | None = None) -> None:
        if delay_ticks < 0:
            raise ValueError("delay_ticks must be >= 0")
        if network is None:
            fixed = LinkSettings(delay_ms=float(delay_ticks))
            network = NetworkSettings(fixed, fixed)
        self.network = network
        self.tick = 0
        self._to_slave: deque[ChannelFrame] = deque()
        self._to_master: deque[ChannelFrame] = deque()
        self._dirs = (
            _Direction(Link(seed, 0, network.to_slave)),
            _Direction(Link(seed, 1, network.to_master)),
        )
        self.legacy = _plain_delay(network) is not None
        self.delay_ticks = _plain_delay(network) or 0
        self._last: tuple[ChannelFrame, ChannelFrame] | None = None  # the fixed delay's last frames sent
        # The compiled engine's write-back of the frames it holds and this object does not
        # yet (telesar.engine.compiled): run before anything here reads or moves frames.
        self._pull: Callable[[], None] | None = None

    def _sync(self) -> None:
        pull, self._pull = self._pull, None
        if pull is not None:
            pull()

    def exchange(
        self, from_master: ChannelFrame, from_slave: ChannelFrame
    ) -> tuple[ChannelFrame, ChannelFrame]:
        """Send both frames; return (frame delivered to the master, frame delivered to the slave)."""
        if self._pull is not None:
            self._sync()
        t = self.tick
        self.tick = t + 1
        if self.legacy:
            d = self.delay_ticks
            self._last = (from_master, from_slave)
            self._to_slave.append(from_master)
            self._to_master.append(from_slave)
            # Until the line has filled, deliver the oldest frame (the first one sent).
            to_slave = self._to_slave.popleft() if len(self._to_slave) > d else self._to_slave[0]
            to_master = self._to_master.popleft() if len(self._to_master) > d else self._to_master[0]
            for st in (self._dirs[0].stats, self._dirs[1].stats):
                st.sent += 1
                st.age = min(t, d)
            return to_master, to_slave
        to_slave = self._dirs[0].deliver(t, from_master)
        to_master = self._dirs[1].deliver(t, from_slave)
        return to_master, to_slave

    def set_network(self, network: NetworkSettings) -> None:
        """New settings for the frames sent from the next exchange on."""
        if self.legacy:
            plain = _plain_delay(network)
            if plain is not None and plain == self.delay_ticks:
                self.network = network
                return
            self._leave_legacy()
        self.network = network
        for d, s in zip(self._dirs, (network.to_slave, network.to_master), strict=True):
            d.link.set(s, self.tick)
            d.invalidate(self.tick)

    def _leave_legacy(self) -> None:
        """Move the frames in flight on the deques into the ring, at their send ticks; with
        none in flight (no delay) the last frame sent is the one delivered last."""
        self._sync()
        for i, (d, line) in enumerate(zip(self._dirs, (self._to_slave, self._to_master), strict=True)):
            first = self.tick - len(line)
            for j, frame in enumerate(line):
                d.ring[(first + j) % RING] = frame
            if line:
                d._held_tick, d._held = first, line[0]
            elif self._last is not None and self.tick > 0:
                d._held_tick, d._held = self.tick - 1, self._last[i]
            d.invalidate(self.tick)
        self._to_slave.clear()
        self._to_master.clear()
        self.legacy = False

    def stats(self) -> dict[str, dict[str, float]]:
        """Per direction: the delay applied this tick [ms], packets sent and lost."""
        return {"to_slave": self._dirs[0].stats.as_dict(), "to_master": self._dirs[1].stats.as_dict()}

    def link_stats(self) -> tuple[LinkStats, LinkStats]:
        """The live counters (to_slave, to_master): read only."""
        return self._dirs[0].stats, self._dirs[1].stats

    def schedule(self, direction: int, start: int, n: int) -> np.ndarray:
        """The send ticks of the frames delivered at ticks start..start+n-1 in `direction`
        (0: master -> slave, 1: slave -> master): the index buffer a ring-buffer channel
        consumes (`frame = ring[k % network.RING]`)."""
        return self._dirs[direction].link.schedule(start, n)

    def reset(self) -> None:
        self._pull = self._last = None
        self.tick = 0
        self._to_slave.clear()
        self._to_master.clear()
        for d in self._dirs:
            d.reset()
        self.legacy = _plain_delay(self.network) is not None
        self.delay_ticks = _plain_delay(self.network) or 0


def _plain_delay(network: NetworkSettings) -> int | None:
    """The delay [ticks] if the network is one whole-tick fixed delay both ways and nothing
    else, else None."""
    a, b = network.to_slave, network.to_master
    if a != b or a.delay_ms != int(a.delay_ms):
        return None
    return int(a.delay_ms) if a == LinkSettings(delay_ms=a.delay_ms) else None
