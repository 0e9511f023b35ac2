"""Worker processes (issue 7): a C runner whose 1 kHz loop runs in a process of its own over
memory shared with the server (telesar.engine.arena, csrc/ts_arena.c, csrc/ts_worker.c).

What is checked: the shared region's blocks; that MuJoCo's models and data land in it; that
a worker process steps a session bit for bit as `Session.step` does, with inputs, noise,
a network model and an operator script arriving while it runs (so every buffer the tick
reads is the server's, not a copy from the fork); that a session with a buffer outside the
region is refused with the reason; and that a worker process killed by a signal faults its
own sessions, says how it ended, and leaves the other worker's session running. Waits are
bounded and wait on progress; no speed is asserted.
"""

from __future__ import annotations

import ctypes
import os
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
import pytest
from test_crunner import _drive, _one_of_two_workers_ends, _same

from telesar import engine
from telesar.control.base import DT
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session

pytestmark = pytest.mark.skipif(not engine.available(), reason=f"{engine.unavailable_reason()}")

Action = Callable[[Session], object]
DEADLINE = 60.0  # [s] bound of every wait on progress


@pytest.fixture(scope="module")
def arena():  # type: ignore[no-untyped-def]
    from telesar.engine import arena

    assert arena.install() is None
    return arena


def _process_runner(name: str = "telesar-worker-test"):  # type: ignore[no-untyped-def]
    from telesar.engine.crunner import CRunner

    r = CRunner(name, priority="normal", isolation="process")
    assert r.isolation == "process", r.isolation_reason
    return r


def _wait(cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + DEADLINE
    while not cond():
        assert time.monotonic() < deadline, what
        time.sleep(0.005)


def test_blocks_are_zeroed_aligned_reused_and_freed(arena) -> None:  # type: ignore[no-untyped-def]
    lib = arena._lib()
    used = arena.usage()["used"]
    a = arena.zeros((100, 3))
    assert arena.contains(a.ctypes.data) and a.ctypes.data % 64 == 0
    assert not a.any() and a.flags.writeable and a.flags.c_contiguous
    a[:] = 7.0
    addr = a.ctypes.data
    assert arena.usage()["used"] > used
    del a
    b = arena.zeros((100, 3))  # the same class: the block freed above, zeroed again
    assert b.ctypes.data == addr and not b.any()
    big = arena.zeros(1 << 20)  # 8 MiB: a block that gives its pages back when freed
    big[:] = 1.0
    del big, b
    assert arena.usage()["used"] == used
    private = np.ones(4)
    assert arena.shared(private) is not private and arena.contains(arena.shared(private).ctypes.data)
    s = arena.zeros(4)
    assert arena.shared(s) is s
    assert not arena.contains(private.ctypes.data)
    lib.ts_arena_free(None)  # ignored


def test_mujoco_allocates_models_and_data_in_the_region(arena) -> None:  # type: ignore[no-untyped-def]
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    d = mujoco.MjData(m)
    assert arena.contains(m._address) and arena.contains(d._address)
    assert arena.contains(d.qpos.ctypes.data) and arena.contains(m.body_mass.ctypes.data)
    mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all()


def _run_against_step(config: SessionConfig, actions: dict[int, Action], until: int) -> None:
    """Step `config` in a worker process; at each action's tick (or just after: the wall
    clock decides) close the window, apply it, and step a reference `Session` to the same
    tick with the same action: the two stay bit for bit equal."""
    r = _process_runner()
    s, ref = Session(config), Session(config)
    h = r.add(s)
    r.start()
    try:
        _wait(lambda: r.pid is not None, "the worker process starts")
        pid = r.pid or 0
        assert pid != os.getpid() and os.path.exists(f"/proc/{pid}")
        _drive(s, ref, lambda t: _wait(lambda: h.live_tick() >= t, f"tick {t}"), actions, until, exact=False)
        with s.lock:
            ref.step(s.tick - ref.tick)
            _same(s, ref)
            assert s.channel.stats() == ref.channel.stats()
        assert h.stats()["core"] == "c" and s._engine is not None and s._engine.supported() is None
    finally:
        r.stop()
        r.remove(h)
    assert not os.path.exists(f"/proc/{pid}"), "the stopped worker process is reaped"
    assert r.died is None


def test_a_worker_process_steps_as_step_does_with_inputs_noise_and_a_network(arena) -> None:  # type: ignore[no-untyped-def]
    goal = np.array([0.25, -0.05, -0.2])
    actions: dict[int, Action] = {
        100: lambda s: s.set_operator_goal(goal, np.array([1.0, 0.0, 0.0, 0.0])),
        300: lambda s: s.set_network({"delay_ms": 20, "jitter_ms": 5, "loss": 0.1}),
        600: lambda s: s.set_control("symmetric"),
        800: lambda s: s.estop("test"),
    }
    cfg = SessionConfig(
        engine="compiled", seed=3, ft_noise=(0.1, 0.005), accel_noise=0.05, channel_delay_ticks=7
    )
    _run_against_step(cfg, actions, 1100)


def test_a_worker_process_runs_an_operator_script_set_while_it_runs(arena) -> None:  # type: ignore[no-untyped-def]
    from telesar.experiments.base import sample
    from telesar.experiments.motion import waypoints

    def script(s: Session) -> None:
        p0, R0 = s.rig.master.binding.wrist_pose()
        press = p0 + np.array([0.03, 0.0, 0.02])
        traj = waypoints(p0, R0, [(0.02, 0.15, press), (0.2, 0.1, press + [0.0, 0.02, 0.0])], swivel=0.1)
        s.set_operator_script(sample(traj, 400 * DT))

    cfg = SessionConfig(scenario="dual_master", engine="compiled", seed=8, ft_noise=(0.1, 0.005))
    _run_against_step(cfg, {50: script}, 700)


def test_a_session_with_a_buffer_outside_the_region_is_refused_with_the_reason(arena) -> None:  # type: ignore[no-untyped-def]
    s = Session(SessionConfig(engine="compiled", seed=1))
    e = s._engine
    assert e is not None and arena.unshared(e.ptr.value) is None
    private = np.full_like(s.telemetry._buf, np.nan)  # as a buffer made before the region
    s.telemetry._buf = private
    e._tel_buf, e.state.tel_buf = private, private.ctypes.data
    assert arena.unshared(e.ptr.value) == "the telemetry buffer"
    r = _process_runner()
    h = r.add(s)
    r.start()
    try:
        _wait(lambda: h.stats()["error"] is not None, "the session is refused")
        assert "telemetry buffer is not shared" in h.stats()["error"]
        assert s.tick == 0  # no tick ran on the server's stale copy
    finally:
        r.stop()
        r.remove(h)


def test_a_killed_worker_process_faults_its_sessions_and_the_other_worker_goes_on(arena) -> None:  # type: ignore[no-untyped-def]
    killed: list[int] = []

    def kill(a: Any) -> str:
        pid = a.pid
        assert pid is not None
        killed.append(pid)
        os.kill(pid, signal.SIGKILL)  # as a crash in the tick would end it
        return f"worker process {pid} was killed by SIGKILL"

    def then(a: Any, b: Any, sa: list[Session], ha: list[Any], hb: Any) -> None:
        assert b.pid is not None and b.pid != killed[0]  # a process of its own
        with sa[0].lock:  # the dead worker's slots are usable: an input is answered
            sa[0].estop("after the worker died")
        assert sa[0].estopped
        assert not a.alive() and b.alive() and a.loop_tids() == []

    a, b, _, ha, hb = _one_of_two_workers_ends(_process_runner, kill, then)
    # The killed process was waiting on the core's condition variables: freeing the core
    # must not wait for it (pthread_cond_destroy would, for ever).
    for h in (*ha, hb):
        (a if h in ha else b).remove(h)
    freeing = threading.Thread(target=a.__del__, daemon=True)
    freeing.start()
    freeing.join(DEADLINE)
    assert not freeing.is_alive(), "freeing the dead worker's core hangs"


def test_a_fake_clock_keeps_the_loop_in_process_and_says_why() -> None:
    from telesar.engine.crunner import CRunner
    from telesar.sim.clock import FakeClock

    r = CRunner(clock=FakeClock(), priority="normal", isolation="process")
    assert r.isolation == "thread" and "fake clock" in (r.isolation_reason or "")
    with pytest.raises(ValueError, match="isolation"):
        CRunner(isolation="fiber")  # type: ignore[arg-type]


def test_the_pace_and_core_of_a_process_worker_are_shared(arena) -> None:  # type: ignore[no-untyped-def]
    r = _process_runner()
    s = Session(SessionConfig(engine="compiled", seed=2))
    h = r.add(s)
    try:
        assert arena.contains(r.core.value) and arena.contains(ctypes.addressof(h.pace))
    finally:
        r.remove(h)
