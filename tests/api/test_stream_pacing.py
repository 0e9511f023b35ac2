"""The state stream's pacing on the event loop's clock, run in virtual time (`looptime`):
frames at the asked rate, on the grid of whole periods, no burst after a stalled send, and
a rate change taking effect at once. No wall clock is involved, so a busy machine cannot
change what these tests see (the live-server test only checks the rates stay distinct)."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
from types import SimpleNamespace
from typing import Any

import looptime
import pytest

from telesar.api.routes import stream
from telesar.config import Settings


class _Socket:
    """A WebSocket that records when (loop time [s]) each text frame was sent; the send
    at `stall_at` [s] or later, once, takes `stall_s` [s]."""

    def __init__(self, stall_at: float | None = None, stall_s: float = 0.0) -> None:
        self.sent: list[float] = []
        self.stall_at, self.stall_s = stall_at, stall_s
        self.client = SimpleNamespace(host="test")
        self.scope: dict[str, Any] = {}  # no direct send offered: every frame is an ASGI send
        self.app = SimpleNamespace(state=SimpleNamespace())

    async def send_text(self, text: str) -> None:
        now = asyncio.get_running_loop().time()
        if self.stall_at is not None and now >= self.stall_at:
            self.stall_at = None
            await asyncio.sleep(self.stall_s)  # a client that stopped reading for a while
        self.sent.append(now)
        if len(self.sent) > 1000:  # a sender that sends the same grid point again spins
            raise AssertionError(f"1000 frames by {now:.6f} s")

    async def close(self, code: int, reason: str) -> None:  # pragma: no cover - not deleted here
        raise AssertionError(f"closed {code} {reason}")


def _run(
    ws: _Socket,
    hz: float,
    seconds: float,
    monkeypatch: pytest.MonkeyPatch,
    during: Any = None,
    ms_timers: bool = False,
) -> list[float]:
    """Run one stream's sender for `seconds` of virtual time; its frames' send times [s].
    `ms_timers`: timers fire at their time rounded down to the ms, as uvloop's (uvicorn's
    loop when installed) do, i.e. up to 1 ms before the loop's clock reaches it."""
    entry = SimpleNamespace(id="s", handle=SimpleNamespace(prefetch=lambda: False), lease_timeout=1.0)
    manager = SimpleNamespace(get=lambda sid: entry)
    monkeypatch.setattr(stream, "_frame_now", lambda e: b"{}")
    s = stream._Stream(ws, manager, entry, hz, "c", Settings())  # type: ignore[arg-type]

    async def main() -> None:
        task = asyncio.create_task(s.sender())
        if during is not None:
            await during(s)
        await asyncio.sleep(seconds - asyncio.get_running_loop().time() + START)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    loop = looptime.new_event_loop(start=START, resolution=1e-7)
    if ms_timers:
        call_at = loop.call_at

        def early(when: float, callback: Any, *args: Any, context: Any = None) -> Any:
            return call_at(math.floor(when * 1000.0) / 1000.0, callback, *args, context=context)

        loop.call_at = early  # type: ignore[method-assign]
    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    return [t - START for t in ws.sent]


#: Virtual loop time at the start [s] (not a whole number of periods of any rate here).
START = 1000.01


@pytest.mark.parametrize("ms_timers", [False, True], ids=["exact timers", "ms timers (uvloop)"])
@pytest.mark.parametrize("hz", [10.0, 30.0, 60.0])
def test_frames_come_at_the_asked_rate_on_the_grid(
    hz: float, ms_timers: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    sent = _run(_Socket(), hz, 2.0, monkeypatch, ms_timers=ms_timers)
    assert len(sent) in (int(2 * hz), int(2 * hz) + 1), len(sent)  # the first frame at once
    assert sent[0] == pytest.approx(0.0, abs=1e-9)
    early = 1e-3 if ms_timers else 0.0  # [s] a timer may fire before its time
    grid = [(t + START) * hz for t in sent[1:]]  # later ones on whole periods of the loop clock
    assert all(-early * hz - 1e-4 < g - round(g) < 1e-4 for g in grid), grid[:5]  # periods
    gaps = [b - a for a, b in itertools.pairwise(sent[1:])]
    assert all(g == pytest.approx(1 / hz, abs=1e-6 + early) for g in gaps), min(gaps)


def test_a_stalled_send_is_not_made_up_with_a_burst(monkeypatch: pytest.MonkeyPatch) -> None:
    """A send that takes 0.5 s (a client that stopped reading) costs the frames of those
    0.5 s: one frame goes out at once when it ends (the newest one due), and the next ones
    come on the grid again, not back to back to catch up."""
    ws = _Socket(stall_at=START + 0.5, stall_s=0.5)
    sent = _run(ws, 30.0, 2.0, monkeypatch)
    stalled = next(i for i, t in enumerate(sent) if t >= 0.5)
    assert sent[stalled + 1] == pytest.approx(sent[stalled] + 0.5, abs=1e-6)  # at once after it
    after = sent[stalled + 2 :]
    assert after[0] - sent[stalled + 1] <= 1 / 30 + 1e-6
    gaps = [b - a for a, b in itertools.pairwise(after)]
    assert all(g == pytest.approx(1 / 30, abs=1e-6) for g in gaps), min(gaps)
    assert 60 - 15 - 1 <= len(sent) <= 60 - 15 + 2, len(sent)


def test_a_late_frame_is_sent_not_dropped(monkeypatch: pytest.MonkeyPatch) -> None:
    """A send that takes 1.2 periods (the loop busy with other streams' frames) delays the
    next frame, which then goes out at once: no frame of the asked rate is lost."""
    ws = _Socket(stall_at=START + 0.5, stall_s=1.2 / 30)
    sent = _run(ws, 30.0, 2.0, monkeypatch)
    assert len(sent) in (60, 61), len(sent)
    stalled = next(i for i, t in enumerate(sent) if t >= 0.5)
    assert sent[stalled + 1] == pytest.approx(sent[stalled] + 1.2 / 30, abs=1e-6)
    assert sent[stalled + 2] == pytest.approx(sent[stalled] + 2 / 30, abs=1e-6)  # back on the grid


def test_a_rate_change_takes_effect_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    async def slow_down(s: stream._Stream) -> None:
        await asyncio.sleep(1.0)
        s.handle({"hz": 5})  # as the client's {"hz": 5} message does

    sent = _run(_Socket(), 30.0, 2.0, monkeypatch, during=slow_down)
    before = [t for t in sent if t < 1.0]
    after = [t for t in sent if t >= 1.0]
    assert len(before) in (30, 31)
    assert after[0] - 1.0 < 1e-6  # the change wakes the sender: a frame at the new rate now
    gaps = [b - a for a, b in itertools.pairwise(after)]
    assert gaps and all(g <= 0.2 + 1e-6 for g in gaps) and min(gaps) > 1 / 30 + 1e-3
    assert len(after) in (5, 6)
