"""A network between the operator site and the remote site: delay, jitter, loss, send rate.

One `Link` per direction (master -> slave, slave -> master). Time is the channel's tick
(1 ms). The sender offers one frame per tick; a `Link` decides only *which* sent frame is
the newest one delivered at each tick, as the send tick of that frame. That decision is a
pure function of the seed, the direction and the settings history, computed in batches
(`Link.schedule(start, n) -> int64 array`), so a compiled tick whose channel is a ring
buffer of sent frames can consume the same index buffer as the Python `Channel`.

The model, per packet sent at tick k (all draws keyed by (seed, direction, k), so they do
not depend on how the ticks are batched):
- Send rate: the sender transmits at ticks where floor(k rate / 1000) steps (k = 0
  included); in between the receiver holds the last sample it got.
- Delay: arrival tick a_k = k + round(delay_ms + J_k), with J_k exponential with mean
  `jitter_ms` (so its standard deviation is `jitter_ms` too: a queueing delay), truncated
  at JITTER_CAP x the mean (P = e^-10, 4.5e-5 of the packets).
- Loss: a packet is lost with probability `loss` in the good state of a Gilbert-Elliott
  channel and `burst_loss` in its bad state; the channel enters the bad state with
  probability `burst_enter` per tick and leaves it with `burst_exit` per tick (mean burst
  length 1 / burst_exit ms, fraction of time bad burst_enter / (burst_enter + burst_exit)).
  With burst_enter = 0 the loss is independent (Bernoulli).
- Reordering: packets may overtake each other in the network (jitter). The receiver
  never goes back in time: it uses the newest *sent* frame that has arrived, and a packet
  older than one already used is discarded as stale (what a UDP teleoperation receiver with
  sequence numbers does; holding packets in order instead would add head-of-line delay to
  every packet behind a late one). So the delivered send tick is non-decreasing.
- The first frame (tick 0) stands for the state both sides know at start: it counts as
  delivered at tick 0 and is never lost.

Settings change live: a packet uses the settings in force at its send tick (packets in
flight keep their arrival times).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from telesar.errors import ParameterError

Array = np.ndarray

#: Largest fixed one-way delay [ms] and jitter mean [ms] accepted.
MAX_DELAY_MS = 1000.0
MAX_JITTER_MS = 100.0
#: Jitter samples are truncated at this multiple of their mean.
JITTER_CAP = 10.0
#: Longest delay a packet can have [ticks]: the sent-frame ring must hold this many + 1.
MAX_LATENCY_TICKS = int(MAX_DELAY_MS + JITTER_CAP * MAX_JITTER_MS) + 1
#: Size of the ring buffer of sent frames (a power of two > MAX_LATENCY_TICKS).
RING = 4096
#: Packets per block of random draws.
BLOCK = 4096
DIRECTIONS = ("to_slave", "to_master")


@dataclass(frozen=True)
class LinkSettings:
    """One direction's network. Delays in ms, probabilities per packet (loss) or per tick
    (burst transitions), rate in Hz."""

    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    rate_hz: float = 1000.0
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    burst_loss: float = 1.0

    @property
    def ideal(self) -> bool:
        """True for the paper's shared memory: every frame delivered in its own tick."""
        return (
            self.delay_ms == 0.0
            and self.jitter_ms == 0.0
            and self.loss == 0.0
            and self.rate_hz == 1000.0
            and self.burst_enter == 0.0
        )

    def max_latency(self) -> int:
        """Longest delay [ticks] a packet sent under these settings can have."""
        return round(self.delay_ms + JITTER_CAP * self.jitter_ms) + 1

    def mean_loss(self) -> float:
        """Long-run fraction of packets lost."""
        if self.burst_enter <= 0.0:
            return self.loss
        bad = self.burst_enter / (self.burst_enter + self.burst_exit)
        return (1.0 - bad) * self.loss + bad * self.burst_loss


#: Field -> (low, high, unit, low exclusive).
LIMITS: dict[str, tuple[float, float, str, bool]] = {
    "delay_ms": (0.0, MAX_DELAY_MS, "ms", False),
    "jitter_ms": (0.0, MAX_JITTER_MS, "ms", False),
    "loss": (0.0, 1.0, "", False),
    "rate_hz": (1.0, 1000.0, "Hz", False),
    "burst_enter": (0.0, 1.0, "per tick", False),
    "burst_exit": (0.0, 1.0, "per tick", True),
    "burst_loss": (0.0, 1.0, "", False),
}


def _allowed(name: str) -> str:
    lo, hi, unit, lo_open = LIMITS[name]
    return f"{lo:g} {'<' if lo_open else '<='} {name} <= {hi:g} {unit}".rstrip()


def validate_link(base: LinkSettings, changes: dict[str, Any], prefix: str = "") -> LinkSettings:
    """`base` with `changes` applied; ParameterError naming the field and its range."""
    out: dict[str, float] = {}
    for name, value in changes.items():
        field = f"{prefix}{name}"
        if name not in LIMITS:
            raise ParameterError(field, "unknown network setting", ", ".join(LIMITS))
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(field, f"{value!r} is not a number", _allowed(name))
        v = float(value)
        lo, hi, _, lo_open = LIMITS[name]
        if not math.isfinite(v) or v > hi or v < lo or (lo_open and v <= lo):
            raise ParameterError(field, f"{v:g} is out of range", _allowed(name))
        out[name] = v
    return replace(base, **out)


@dataclass(frozen=True)
class NetworkSettings:
    """Both directions."""

    to_slave: LinkSettings = LinkSettings()
    to_master: LinkSettings = LinkSettings()

    def as_dict(self) -> dict[str, dict[str, float]]:
        # Flat float fields: a copy of each instance dict is `asdict` without its deep
        # copy (this runs in every snapshot, i.e. every viewer and stream frame).
        return {"to_slave": dict(vars(self.to_slave)), "to_master": dict(vars(self.to_master))}

    @staticmethod
    def from_dict(data: dict[str, Any] | None) -> NetworkSettings:
        return update_settings(NetworkSettings(), data or {})


def update_settings(base: NetworkSettings, data: dict[str, Any]) -> NetworkSettings:
    """Apply a settings change: top-level fields set both directions, `to_slave` /
    `to_master` objects one direction (applied after the top-level ones)."""
    if not isinstance(data, dict):
        raise ParameterError("network", f"{data!r} is not an object", "an object of network settings")
    both = {k: v for k, v in data.items() if k not in DIRECTIONS}
    out = {d: validate_link(getattr(base, d), both) for d in DIRECTIONS}
    for d in DIRECTIONS:
        part = data.get(d)
        if part is None:
            continue
        if not isinstance(part, dict):
            raise ParameterError(d, f"{part!r} is not an object", "an object of network settings")
        out[d] = validate_link(out[d], part, prefix=f"{d}.")
    return NetworkSettings(**out)


SETTING_NAMES = tuple(f.name for f in fields(LinkSettings))


class Link:
    """One direction's network: which sent frame is the newest delivered, per tick.

    `history` is a list of (from_tick, settings), from_tick ascending, the first at 0: a
    packet sent at tick k uses the last entry with from_tick <= k.
    """

    def __init__(self, seed: int, direction: int, settings: LinkSettings | None = None) -> None:
        self.seed = int(seed)
        self.direction = int(direction)
        self.history: list[tuple[int, LinkSettings]] = [(0, settings or LinkSettings())]
        self._blocks: dict[int, tuple[Array, Array, Array]] = {}
        self._ge: dict[int, Array] = {}  # block -> bad-state flags (Gilbert-Elliott)
        self._floor = (0, 0)  # (k0, newest frame arrived by k0) of the last heavy-loss scan

    @property
    def settings(self) -> LinkSettings:
        return self.history[-1][1]

    def set(self, settings: LinkSettings, from_tick: int) -> None:
        """Use `settings` for packets sent at ticks >= from_tick."""
        self.history = [h for h in self.history if h[0] < from_tick] + [(from_tick, settings)]
        if self.history[0][0] != 0:
            self.history.insert(0, (0, LinkSettings()))
        self._ge = {b: v for b, v in self._ge.items() if (b + 1) * BLOCK <= from_tick}
        self._floor = (0, 0)

    def reset(self) -> None:
        """Back to tick 0 with the current settings."""
        self.history = [(0, self.settings)]
        self._ge.clear()
        self._floor = (0, 0)

    # -- per-packet draws --------------------------------------------------------------------
    def _draws(self, b: int) -> tuple[Array, Array, Array]:
        """Uniform draws of block b: (jitter, loss, Gilbert-Elliott transition)."""
        got = self._blocks.get(b)
        if got is None:
            rng = np.random.default_rng([self.seed, self.direction, b, 0x7E1E5A2])
            u = rng.random((3, BLOCK))
            got = (u[0], u[1], u[2])
            if len(self._blocks) > 8:
                self._blocks.clear()
            self._blocks[b] = got
        return got

    def _settings_arrays(self, k: Array) -> dict[str, Array]:
        starts = np.array([h[0] for h in self.history])
        idx = np.searchsorted(starts, k, side="right") - 1
        return {name: np.array([getattr(h[1], name) for h in self.history])[idx] for name in SETTING_NAMES}

    def _bad(self, b: int) -> Array:
        """Gilbert-Elliott state (True = bad) at each tick of block b, computed in order
        from tick 0 (the chain starts good)."""
        got = self._ge.get(b)
        if got is not None:
            return got
        first = max([kb + 1 for kb in self._ge if kb < b], default=0)
        for kb in range(first, b + 1):
            prev = False if kb == 0 else bool(self._ge[kb - 1][-1])
            k = np.arange(kb * BLOCK, (kb + 1) * BLOCK)
            s = self._settings_arrays(k)
            u = self._draws(kb)[2]
            enter, leave = (u < s["burst_enter"]).tolist(), (u < s["burst_exit"]).tolist()
            out = np.empty(BLOCK, dtype=bool)
            state = prev
            for i in range(BLOCK):
                state = (not leave[i]) if state else enter[i]
                out[i] = state
            self._ge[kb] = out
        if len(self._ge) > 8:
            self._ge = {kb: v for kb, v in self._ge.items() if kb >= b - 2}
        return self._ge[b]

    def packets(self, k0: int, k1: int) -> tuple[Array, Array, Array]:
        """Packets offered at ticks k0..k1-1: (sent, lost, arrival tick). Arrival is only
        meaningful where sent and not lost."""
        k = np.arange(k0, k1)
        s = self._settings_arrays(k)
        uj = np.empty(len(k))
        ul = np.empty(len(k))
        bad = np.zeros(len(k), dtype=bool)
        burst = any(h[1].burst_enter > 0.0 for h in self.history)
        for b in range(k0 // BLOCK, (k1 - 1) // BLOCK + 1 if k1 > k0 else k0 // BLOCK):
            lo, hi = max(k0, b * BLOCK), min(k1, (b + 1) * BLOCK)
            jit, los, _ = self._draws(b)
            uj[lo - k0 : hi - k0] = jit[lo - b * BLOCK : hi - b * BLOCK]
            ul[lo - k0 : hi - k0] = los[lo - b * BLOCK : hi - b * BLOCK]
            if burst:
                bad[lo - k0 : hi - k0] = self._bad(b)[lo - b * BLOCK : hi - b * BLOCK]
        rate = s["rate_hz"]
        sent = np.floor(k * rate / 1000.0) != np.floor((k - 1) * rate / 1000.0)
        sent |= k == 0
        p_loss = np.where(bad, s["burst_loss"], s["loss"])
        lost = (ul < p_loss) & (k != 0)
        # Exponential by inversion, truncated at JITTER_CAP means: -ln(1 - u) <= JITTER_CAP.
        jitter = s["jitter_ms"] * np.minimum(-np.log1p(-uj), JITTER_CAP)
        arrival = k + np.floor(s["delay_ms"] + jitter + 0.5).astype(np.int64)
        arrival[k == 0] = 0
        return sent, lost, arrival

    def max_latency(self) -> int:
        return max(h[1].max_latency() for h in self.history)

    @property
    def ideal(self) -> bool:
        """Every frame delivered in its own tick, all along the history."""
        return len(self.history) == 1 and self.settings.ideal

    def schedule(self, start: int, n: int) -> Array:
        """For ticks start..start+n-1, the send tick of the newest frame delivered (int64)."""
        if n <= 0:
            return np.zeros(0, dtype=np.int64)
        if self.ideal:
            return np.arange(start, start + n, dtype=np.int64)
        back = self.max_latency()
        k0 = max(0, start - back)
        sent, lost, arrival = self.packets(k0, start + n)
        k = np.arange(k0, start + n, dtype=np.int64)
        ok = sent & ~lost & (arrival < start + n)
        best = np.full(n, -1, dtype=np.int64)
        np.maximum.at(best, np.maximum(arrival[ok] - start, 0), k[ok])
        out = np.maximum.accumulate(best)
        if out[0] < 0:  # nothing arrived in the look-back window: hold the last before it
            out[out < 0] = self._latest_before(k0)
        return out

    def _latest_before(self, k0: int) -> int:
        """The newest frame sent before k0 and not lost (0 if none): only needed when the
        look-back window holds no delivered packet (heavy loss). A packet is at most
        `max_latency() - 1` ticks late, so every packet sent before k0 = start - that has
        arrived by the window's start: the answer depends on k0 alone (not on how the ticks
        are batched, and never older than what an earlier tick got). Scans back from k0,
        resuming from the last answer (kc, vc): vc is the newest before kc."""
        kc, vc = self._floor
        lo_limit = kc if kc <= k0 else 0
        end = k0
        while end > lo_limit:
            lo = max(lo_limit, end - BLOCK)
            sent, lost, _ = self.packets(lo, end)
            ok = np.flatnonzero(sent & ~lost)
            if len(ok):
                self._floor = (k0, lo + int(ok[-1]))
                return self._floor[1]
            end = lo
        value = vc if kc <= k0 else 0
        self._floor = (k0, value)
        return value
