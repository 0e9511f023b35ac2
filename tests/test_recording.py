"""Recording to MCAP, crash safety, and deterministic replay."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from telesar import cli
from telesar.recording import reader
from telesar.recording.queued import start_recording
from telesar.recording.replay import replay
from telesar.sim.config import Environment, SessionConfig
from telesar.sim.session import Session


def _drive(s: Session, steps: int = 1500) -> None:
    """A little of everything a user does: goals, a law switch, M/B/K, the environment."""
    home = s.snapshot().target_position
    s.set_operator_goal(home + [0.05, 0.02, 0.03], [1, 0, 0, 0], s.operator.swivel)
    s.step(steps // 3)
    s.set_control("symmetric")
    s.set_environment(wall_x=0.45, forearm_weight=True)
    s.step(steps // 3)
    s.set_control("impedance", {"K": [40.0] * 3 + [0.3] * 3})
    s.set_operator_goal(home + [0.0, -0.03, 0.0], [0.9962, 0.0, 0.0872, 0.0], s.operator.swivel)
    s.step(steps // 3)


def test_recording_replays_exactly(tmp_path: Path) -> None:
    s = Session(SessionConfig(scenario="telesar", seed=3, ft_noise=(0.1, 0.005), accel_noise=0.05))
    s.step(200)  # before the recording starts: replay must redo it from the inputs
    s.set_operator_goal(s.snapshot().target_position + [0.02, 0, 0], [1, 0, 0, 0], s.operator.swivel)
    s.step(100)
    rec = start_recording(s, str(tmp_path / "run.mcap"))
    _drive(s)
    s.estop("test")
    s.step(50)
    s.stop_recording()
    assert rec.closed and rec.bytes > 1000

    data = reader.read(rec.path)
    assert data.complete
    assert data.config["session"]["seed"] == 3
    assert {m["kind"] for m in data.inputs} >= {"goal", "control", "environment", "estop"}
    assert len(data.states) >= 150  # 100 Hz over 1.55 s
    assert data.states[-1]["status"] == "estopped"

    report = replay(rec.path)
    assert report.states == len(data.states)
    # Same machine, same seed, same inputs at the same ticks: the same run, bit for bit.
    assert report.max_deviation == 0.0, report.deviation


def test_replay_detects_a_different_run(tmp_path: Path) -> None:
    s = Session(SessionConfig(scenario="dual_master"))
    rec = start_recording(s, str(tmp_path / "a.mcap"))
    _drive(s, 600)
    s.stop_recording()
    # Tamper: a recorded goal that differs from what was run.
    path = tmp_path / "b.mcap"
    data = reader.read(rec.path)
    from telesar.recording.writer import McapRecorder

    fake = McapRecorder(path, data.config)
    for m in data.inputs:
        if m["kind"] == "goal":
            m = {**m, "data": {**m["data"], "position": (np.array(m["data"]["position"]) + 0.01).tolist()}}
        fake.write("/telesar/input", m["tick"], m)
    for st in data.states:
        fake.write("/telesar/state", st["tick"], st)
    fake.close()
    assert replay(path).deviation["q_m"] > 1e-4


def test_cli_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = Session(SessionConfig(scenario="dual_master", environment=Environment(wall=False)))
    rec = start_recording(s, str(tmp_path / "c.mcap"))
    _drive(s, 300)
    s.stop_recording()
    assert cli.main(["replay", str(rec.path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["max_deviation"] == 0.0 and out["states"] >= 30
    assert cli.main(["replay", str(tmp_path / "missing.mcap")]) == 3  # cannot open (telesar.recording.checks)


CHILD = textwrap.dedent(
    """
    import sys
    from telesar.recording.queued import start_recording
    from telesar.sim.config import SessionConfig
    from telesar.sim.session import Session
    s = Session(SessionConfig(scenario="dual_master"))
    # The recorder's clock is the sim time: it flushes every 0.5 s of the run, however fast
    # or slow this machine steps it (a wall clock made the test depend on the load).
    start_recording(s, sys.argv[1], clock=lambda: s.t)
    s.set_operator_goal(s.snapshot().target_position + [0.03, 0, 0], [1, 0, 0, 0], 0.0)
    print("started", flush=True)
    while True:
        s.step(10)
        if s.tick % 50 == 0:
            print(s.t, flush=True)  # the parent learns how far the run got
    """
)


def test_kill_9_keeps_all_but_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "started"
    progress: list[float] = []
    reader_thread = threading.Thread(
        target=lambda: progress.extend(float(x) for x in child.stdout), daemon=True
    )
    reader_thread.start()
    deadline = time.monotonic() + 120
    while not progress or progress[-1] < 1.5:  # the run got past 1.5 s of sim time
        assert time.monotonic() < deadline and child.poll() is None, "the child did not progress"
        time.sleep(0.05)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    reader_thread.join(timeout=5)
    at_kill = progress[-1]  # sim time the child had reached (reported every 50 ms)
    assert at_kill > 1.0
    data = reader.read(path)
    assert not data.complete  # no summary: the writer never finished
    last_t = data.states[-1]["tick"] * 0.001
    assert last_t >= at_kill - 1.0  # at most the last second is lost
    ticks = [m["tick"] for m in data.states]
    assert ticks == sorted(ticks) and np.all(np.diff(ticks) == 10)
    assert replay(path).max_deviation == 0.0


def test_playback_session_reenacts_the_recording(tmp_path: Path) -> None:
    from telesar.recording.replay import playback_session

    s = Session(SessionConfig(scenario="telesar"))
    s.step(100)
    rec = start_recording(s, str(tmp_path / "p.mcap"))
    _drive(s, 900)
    s.stop_recording()
    states = {m["tick"]: m for m in reader.read(rec.path).states}
    p = playback_session(rec.path)
    assert p.total_ticks == 100  # fast-forwarded to where the recording started
    while p.total_ticks < max(states):
        p.step(10)
        theirs = states.get(p.total_ticks)
        if theirs is not None:
            np.testing.assert_array_equal(p.record_state()["q_s"], theirs["q_s"])
    assert p.law.name == "impedance" and p.params["K"][0] == 40.0  # the recorded switches happened


def test_recorder_flushes_on_its_injected_clock(tmp_path: Path) -> None:
    """The flush is due after flush_interval of the recorder's clock, not of the wall."""
    from telesar.recording.writer import McapRecorder

    now = [0.0]
    rec = McapRecorder(tmp_path / "clock.mcap", {"session": {}}, flush_interval=0.5, clock=lambda: now[0])
    size = rec.bytes
    rec.write("/telesar/event", 1, {"tick": 1, "kind": "x", "reason": "y"})
    assert rec.bytes == size  # 0 s on its clock: still in the chunk
    now[0] = 0.49
    rec.write("/telesar/event", 2, {"tick": 2, "kind": "x", "reason": "y"})
    assert rec.bytes == size
    now[0] = 0.5
    rec.write("/telesar/event", 3, {"tick": 3, "kind": "x", "reason": "y"})
    assert rec.bytes > size  # due: the chunk went to the file
    rec.close()


def test_late_recording_replays_from_its_snapshot(tmp_path: Path) -> None:
    """A recording started late in a long session carries the state at its start: replay
    and playback simulate only the recording's own ticks, and replay matches bit for bit."""
    s = Session(SessionConfig(scenario="telesar", seed=5, ft_noise=(0.05, 0.002)))
    s.set_operator_goal(s.snapshot().target_position + [0.03, 0, 0], [1, 0, 0, 0], s.operator.swivel)
    s.step(3000)  # the session's age before recording: none of it is re-simulated
    start = s.total_ticks
    rec = start_recording(s, str(tmp_path / "late.mcap"))
    s.set_control("impedance", {"K": [30.0] * 3 + [0.3] * 3})
    s.step(400)
    s.stop_recording()

    data = reader.read(rec.path)
    assert data.snapshot is not None and min(m["tick"] for m in data.inputs) >= start
    seen: list[tuple[int, int]] = []
    report = replay(rec.path, progress=lambda done, total: seen.append((done, total)))
    assert report.ticks == 400 and seen[-1] == (400, 400)
    assert report.max_deviation == 0.0, report.deviation

    from telesar.recording.replay import playback_session

    play = playback_session(rec.path)
    assert play.total_ticks == start  # restored, not fast-forwarded


def test_input_log_is_bounded() -> None:
    from telesar.sim.journal import InputJournal

    journal = InputJournal(cap=3)
    for tick in range(10):
        journal.log(tick, "reset", {})
    assert [m["tick"] for m in journal.entries] == [7, 8, 9]
    s = Session(SessionConfig(scenario="dual_master"))
    for _ in range(5):
        s.reset()
    assert [m["kind"] for m in s.inputs] == ["reset"] * 5
