"""Issue 11: a recording's encoding and writing run in its own writer thread; the tick only
copies raw numbers into a bounded queue. Nothing recorded is lost (a full queue makes the
session wait, and says so), a stuck writer stops the recording instead of the session, and
every recording replays bit for bit. No wall-clock asserts: the writer is held by events."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from telesar.recording import reader
from telesar.recording.queued import QueuedRecorder, start_recording
from telesar.recording.replay import replay
from telesar.recording.writer import McapRecorder
from telesar.sim import state_io
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session


def _session(**kw: Any) -> Session:
    s = Session(SessionConfig(scenario="telesar", seed=7, ft_noise=(0.05, 0.002), **kw))
    s.set_operator_goal(s.operator.goal_p + [0.03, 0.01, 0.0], [1, 0, 0, 0], s.operator.swivel)
    s.step(120)
    return s


def _states_every_10(path: Path, first: int, last: int) -> None:
    ticks = [m["tick"] for m in reader.read(path).states]
    assert ticks == list(range(first, last + 1, 10)), (ticks[:3], ticks[-3:], first, last)


class _HeldWriter:
    """Holds the writer thread inside its first state write until `release()`."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.entered, self.go = threading.Event(), threading.Event()
        original = McapRecorder.write

        def write(rec: McapRecorder, topic: str, *a: Any, **kw: Any) -> None:
            if topic == "/telesar/state" and not self.go.is_set():
                self.entered.set()
                self.go.wait(60)
            original(rec, topic, *a, **kw)

        monkeypatch.setattr(McapRecorder, "write", write)

    def release(self) -> None:
        self.go.set()


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_the_tick_only_copies_and_the_writer_thread_encodes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, engine: str
) -> None:
    s = _session(engine=engine)
    calls: list[tuple[str, str, bool]] = []  # (what, thread, session lock held by the caller)

    def spy(name: str, fn: Any) -> Any:
        def wrapped(*a: Any, **kw: Any) -> Any:
            calls.append((name, threading.current_thread().name, s.lock._is_owned()))  # type: ignore[attr-defined]
            return fn(*a, **kw)

        return wrapped

    monkeypatch.setattr(McapRecorder, "write", spy("write", McapRecorder.write))
    monkeypatch.setattr(McapRecorder, "__init__", spy("open", McapRecorder.__init__))
    monkeypatch.setattr(state_io.SavedState, "encode", spy("encode", state_io.SavedState.encode))
    rec = start_recording(s, tmp_path / "r.mcap")
    s.set_environment(wall=False)
    s.step(300)
    s.estop("test")
    s.step(20)
    s.stop_recording()
    assert {c[0] for c in calls} == {"write", "open", "encode"}
    # Every encoding and write: in the writer thread, never under the session lock.
    assert {c[1] for c in calls} == {"telesar-recording-writer"}
    assert not any(c[2] for c in calls)
    assert (
        rec.queued == 0 and rec.stalls == 0 and rec.written == sum(c[0] == "write" for c in calls) - 1
    )  # + config
    _states_every_10(rec.path, 120, 440)
    data = reader.read(rec.path)
    assert data.complete and {m["kind"] for m in data.inputs} >= {"environment", "estop"}
    assert replay(rec.path).max_deviation == 0.0


def test_a_full_queue_makes_the_session_wait_and_loses_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = _session()
    held = _HeldWriter(monkeypatch)
    rec = QueuedRecorder.start(s, tmp_path / "full.mcap", max_queued=4, max_wait=120.0)
    stepping = threading.Thread(target=s.step, args=(400,))
    stepping.start()
    assert held.entered.wait(60)
    while rec.stalls == 0 and stepping.is_alive():  # the queue fills: the tick waits for room
        stepping.join(0.01)
    assert rec.stalls >= 1 and rec.queued <= 4 and stepping.is_alive()
    held.release()
    stepping.join(120)
    s.stop_recording()  # everything queued, then the summary
    assert rec.finished and rec.stop_reason is None and "fell behind" in (rec.note or "")
    _states_every_10(rec.path, 120, 520)
    assert reader.read(rec.path).complete
    assert replay(rec.path).max_deviation == 0.0


def test_a_stuck_writer_stops_the_recording_not_the_session(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = _session()
    held = _HeldWriter(monkeypatch)
    rec = QueuedRecorder.start(s, tmp_path / "stuck.mcap", max_queued=3, max_wait=0.05)
    s.step(300)  # the writer never makes room: after max_wait the recording stops, the session goes on
    assert s.total_ticks == 420 and rec.closed and "made no room" in (rec.stop_reason or "")
    assert s.snapshot().recording is None
    held.release()
    s.stop_recording()
    data = reader.read(rec.path)
    assert data.complete and data.events[-1]["kind"] == "limit"
    stopped_at = data.events[-1]["tick"]
    _states_every_10(rec.path, 120, stopped_at - 10)  # all queued before the stop
    assert replay(rec.path).max_deviation == 0.0


def test_the_start_snapshot_is_captured_under_the_lock_and_encoded_off_it(tmp_path: Path) -> None:
    """`Session.start_recording` hands the recorder copies: the state captured at the start
    encodes to the blob `save_state` gave then, whatever the session did since."""
    s = _session(engine="python")
    header: dict[str, Any] = {}

    class Keep:
        path, messages, closed = tmp_path / "none", 0, False

        def write(self, *a: Any) -> None:
            pass

        def close(self) -> None:
            pass

    s.start_recording(lambda h: header.update(h) or Keep())  # type: ignore[func-returns-value]
    blob = s.save_state()
    s.step(200)
    s.set_control("symmetric")
    encoded = header["snapshot"].encode()
    fresh = Session(s.config)
    fresh.restore_state(encoded)
    again = Session(s.config)
    again.restore_state(blob)
    assert fresh.total_ticks == again.total_ticks == 120
    fresh.step(50)
    again.step(50)
    np.testing.assert_array_equal(fresh.telemetry.window(50)["q_s"], again.telemetry.window(50)["q_s"])
    s.stop_recording()
