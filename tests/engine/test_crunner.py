"""The C-core runner (telesar.engine.crunner) against `Session.step`: a realtime session it
paces on a fake clock, with inputs, an e-stop, a law switch, network models and a fault
arriving between ticks, is tick for tick (bit for bit) the session `step(n)` gives; its
windows, locks and removal. Pacing figures common to both runners are in
tests/api/test_api_runner.py (run against both)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from telesar import engine
from telesar.engine import batch
from telesar.sim.clock import FakeClock
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session

pytestmark = pytest.mark.skipif(not engine.available(), reason=f"{engine.unavailable_reason()}")

Action = Callable[[Session], object]


def _runner(clock: FakeClock):  # type: ignore[no-untyped-def]
    from telesar.engine.crunner import CRunner

    return CRunner(batch=4, max_lag=0.1, clock=clock, priority="normal")


def _same(a: Session, b: Session) -> None:
    sa, sb = a.snapshot(), b.snapshot()
    assert sa.tick == sb.tick
    for side in ("master", "slave"):
        for f in ("q", "qd", "tau"):
            assert getattr(getattr(sa, side), f).tolist() == getattr(getattr(sb, side), f).tolist(), (side, f)
    assert sa.status == sb.status and sa.fault == sb.fault
    wa, wb = a.telemetry_window(), b.telemetry_window()
    assert wa.keys() == wb.keys()
    for k in wa:
        np.testing.assert_array_equal(wa[k], wb[k], err_msg=k)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state


def _drive(
    s: Session,
    ref: Session,
    advance: Callable[[int], None],
    actions: dict[int, Action],
    until: int,
    exact: bool,
) -> None:
    """Advance the runner's `s` to each action's tick (`advance`), close its window there,
    apply the action, and step `ref` to the tick the window closed at with the same action.
    `exact`: the window closes at the action's tick itself (a fake clock)."""
    done = 0
    for tick in sorted(actions) + [until]:
        advance(tick)
        with s.lock:  # the runner's window closes here: s.tick is where C left it
            at = s.tick
            assert not exact or at == tick, (at, tick)
            if tick in actions:
                actions[tick](s)
        ref.step(at - done)
        if tick in actions:
            actions[tick](ref)
        done = at


def _lockstep(config: SessionConfig, actions: dict[int, Action], until: int) -> tuple[Session, Session]:
    """Run `config` under the C runner on a fake clock and by `step`, applying each action
    when the session reaches its tick; return (runner's, reference)."""
    clock = FakeClock()
    r = _runner(clock)
    s, ref = Session(config), Session(config)
    h = r.add(s)

    def advance(tick: int) -> None:
        while h.live_tick() < tick:
            r.cycle()

    _drive(s, ref, advance, actions, until, exact=True)
    r.remove(h)
    return s, ref


def test_runner_windows_equal_step_with_inputs_arriving() -> None:
    goal = np.array([0.25, -0.05, -0.2])
    actions: dict[int, Action] = {
        37: lambda s: s.set_operator_goal(goal, np.array([1.0, 0.0, 0.0, 0.0])),
        151: lambda s: s.set_control("symmetric"),
        263: lambda s: s.set_operator_goal(goal + 0.02, np.array([1.0, 0.0, 0.0, 0.0])),
        420: lambda s: s.estop("test"),
    }
    a, b = _lockstep(SessionConfig(engine="compiled", seed=3), actions, 600)
    _same(a, b)
    assert a.estopped and a.law.name == "symmetric"


def test_runner_windows_with_a_network_model_set_live() -> None:
    """A network model set live on the default line runs in the C windows (the ring),
    changed again, then no network (still the ring until a reset)."""
    actions: dict[int, Action] = {
        50: lambda s: s.set_network({"delay_ms": 20, "jitter_ms": 5, "loss": 0.1}),
        150: lambda s: s.set_network({"to_master": {"rate_hz": 200}}),
        250: lambda s: s.set_network({"delay_ms": 0, "jitter_ms": 0, "loss": 0.0, "rate_hz": 1000}),
    }
    a, b = _lockstep(SessionConfig(engine="compiled", seed=5), actions, 400)
    _same(a, b)
    assert a.channel.stats() == b.channel.stats() and not a.channel.legacy


def test_runner_windows_with_bursts_of_loss() -> None:
    """Gilbert-Elliott bursts of heavy loss from the start, a goal, a law switch and a
    change of the network: the runner's windows are tick for tick (bit for bit) `step`'s,
    counters and energy telemetry included."""
    net = {
        "delay_ms": 10,
        "jitter_ms": 3,
        "loss": 0.05,
        "burst_enter": 0.01,
        "burst_exit": 0.02,
        "burst_loss": 1.0,
    }
    goal = np.array([0.25, -0.05, -0.2])
    actions: dict[int, Action] = {
        30: lambda s: s.set_operator_goal(goal, np.array([1.0, 0.0, 0.0, 0.0])),
        300: lambda s: s.set_control("symmetric"),
        420: lambda s: s.set_network({"jitter_ms": 6}),
    }
    a, b = _lockstep(
        SessionConfig(engine="compiled", seed=9, scenario="dual_master", network=net), actions, 700
    )
    _same(a, b)
    assert a.channel.stats() == b.channel.stats() and a.channel.stats()["to_slave"]["lost"] > 0
    assert a._engine.supported() is None  # the C tick ran the network
    ea, eb = a.energy_telemetry.window(), b.energy_telemetry.window()
    for k in ea:
        np.testing.assert_array_equal(ea[k], eb[k], err_msg=k)


def test_a_fault_inside_a_window_is_reported_at_its_tick() -> None:
    """A fault the C tick trips (a joint of the master's world set past the runaway
    speed) ends the window there; the runner reports it at the tick `step` does, with
    the same reason, and the session goes on with its safe torque."""

    def blow_up(s: Session) -> None:
        s.rig.worlds[0].data.qvel[0] = 40.0  # rad/s: faster than the runaway limit

    a, b = _lockstep(SessionConfig(engine="compiled", seed=1), {60: blow_up}, 300)
    _same(a, b)
    assert a.fault is not None and a.status == "faulted"


class _Spy:
    """A recorder that keeps what it is given (topic, tick, payload)."""

    def __init__(self) -> None:
        self.got: list[tuple[str, int, str]] = []

    @property
    def path(self) -> str:
        return "spy"

    @property
    def messages(self) -> int:
        return len(self.got)

    def write(self, topic: str, tick: int, payload: dict[str, object]) -> None:
        self.got.append((topic, tick, repr(payload)))

    def close(self) -> None:
        pass


def test_recorded_messages_are_those_of_step() -> None:
    """A recording started mid-run: its header snapshot, inputs and states are the ones
    `step` records (windows end at each recorded state)."""
    spies: list[_Spy] = []
    headers: list[str] = []
    blobs: list[bytes] = []

    def record(s: Session) -> None:
        spy = _Spy()

        def open_recorder(header: dict[str, object]) -> _Spy:
            headers.append(repr({k: v for k, v in header.items() if k != "snapshot"}))
            blobs.append(header["snapshot"].encode())  # type: ignore[attr-defined]  # a SavedState
            return spy

        s.start_recording(open_recorder)
        spies.append(spy)

    goal = np.array([0.2, 0.0, -0.25])
    actions: dict[int, Action] = {
        73: record,
        190: lambda s: s.set_operator_goal(goal, np.array([1.0, 0.0, 0.0, 0.0])),
    }
    a, b = _lockstep(SessionConfig(engine="compiled", seed=8), actions, 400)
    _same(a, b)
    ours, theirs = spies
    assert headers[0] == headers[1]
    assert len(ours.got) > 10 and ours.got == theirs.got
    # The start snapshots (raw C state: they hold pointers) restore to the same run.
    x, y = (
        Session(SessionConfig(engine="compiled", seed=8)),
        Session(SessionConfig(engine="compiled", seed=8)),
    )
    x.restore_state(blobs[0])
    y.restore_state(blobs[1])
    x.step(50)
    y.step(50)
    _same(x, y)


def test_removal_stops_stepping_and_restores_the_plain_lock() -> None:
    clock = FakeClock()
    r = _runner(clock)
    s = Session(SessionConfig(engine="compiled", seed=2))
    plain = s.lock
    h = r.add(s)
    assert s.lock is not plain
    for _ in range(30):
        r.cycle()
    r.remove(h)
    k = s.tick
    assert s.lock is plain and k > 0
    for _ in range(30):
        r.cycle()
    assert s.tick == k
    s.step(5)  # a plain session again
    assert s.tick == k + 5


def test_the_c_loop_steps_on_the_wall_clock_without_the_gil() -> None:
    """The real loop thread: the session advances while this thread holds the GIL in a
    pure-Python busy loop (bounded waits, no speed asserted)."""
    from telesar.engine.crunner import CRunner

    r = CRunner(priority="normal")
    s = Session(SessionConfig(engine="compiled", seed=4))
    h = r.add(s)
    r.start()
    try:
        deadline = time.monotonic() + 30
        while h.live_tick() < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        k0 = h.live_tick()
        t_end = time.monotonic() + 0.3
        n = 0
        while time.monotonic() < t_end:  # holds the GIL but for the interpreter's switches
            n += 1
        assert h.live_tick() > k0 and r.alive()
        ev = threading.Event()
        s.listeners.append(lambda kind, data: ev.set() if kind == "estop" else None)
        s.estop("test")  # an input through the window lock while C runs
        assert ev.is_set() and s.estopped
    finally:
        r.stop()
        r.remove(h)
    assert not r.alive()
    st = h.stats()
    assert st["core"] == "c" and st["ticks"] > 0


def test_a_pools_workers_step_on_staggered_grids() -> None:
    """Each C worker of a pool releases its sessions' ticks on its own 1 kHz grid, offset
    by DT / workers from the others': aligned grids made all workers step in the same part
    of each millisecond, at real-time priority, and took every core from the event loop
    there. (Not started: the anchors are set when a session is added.)"""
    from telesar.control.base import DT
    from telesar.engine.crunner import CRunner
    from telesar.sim.runner import RunnerPool

    pool = RunnerPool(2, worker=CRunner, priority="normal")
    dt_ns = round(DT * 1e9)
    handles = [pool.add(Session(SessionConfig(engine="compiled", seed=k))) for k in range(4)]
    phases = sorted({int(h.pace.t0_ns) % dt_ns for h in handles})  # type: ignore[attr-defined]
    assert phases == [0, dt_ns // 2]
    for w in pool.workers:
        assert {int(h.pace.t0_ns) % dt_ns for h in w._handles} == {w.phase_ns}
    for h in handles:
        pool.remove(h)


#: Snapshot values a C reader derives itself (`ts_snapshot_derive`): held to rounding.
_DERIVED = (
    ".master.position",
    ".master.wxyz",
    ".slave.position",
    ".slave.wxyz",
    ".tracking_error",
    ".target_wxyz",
)


def _flat(x: object, key: str = "") -> dict[str, object]:
    """Every leaf of a snapshot by its path; arrays as (dtype, shape, bytes): bit for bit."""
    import dataclasses

    if dataclasses.is_dataclass(x):
        x = {f.name: getattr(x, f.name) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {k: v for name, item in x.items() for k, v in _flat(item, f"{key}.{name}").items()}
    if isinstance(x, tuple | list):
        return {k: v for i, item in enumerate(x) for k, v in _flat(item, f"{key}[{i}]").items()}
    if isinstance(x, np.ndarray):
        return {key: (x.dtype.str, x.shape, x.tobytes())}
    return {key: (type(x).__name__, repr(x))}


@pytest.mark.parametrize(
    "config",
    [
        SessionConfig(engine="compiled", seed=2),
        SessionConfig(engine="compiled", seed=4, scenario="dual_master"),
        SessionConfig(engine="compiled", seed=6, scenario="dual_master", axes="yaw", law="force_feedback"),
        SessionConfig(
            engine="compiled",
            seed=8,
            scenario="dual_master",
            network={"delay_ms": 9, "jitter_ms": 4, "loss": 0.2},
        ),
    ],
    ids=["telesar", "dual_master", "yaw", "network"],
)
def test_a_snapshot_read_inside_a_window_is_the_closed_windows(
    config: SessionConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A snapshot taken while a window is open reads C's state in place (the window stays
    open) and is, field for field and bit for bit, the snapshot `step` leaves at that tick
    (the values C derives from the copy, `_DERIVED`, to 1e-12): with a goal, a head turn
    and a law switch arriving between the reads."""
    clock = FakeClock()
    r = _runner(clock)
    s, ref = Session(config), Session(config)
    h = r.add(s)
    goal = np.array([0.25, -0.05, -0.2])
    inputs: dict[int, Action] = {
        40: lambda x: x.set_operator_goal(goal, np.array([1.0, 0.0, 0.0, 0.0])),
        90: lambda x: x.set_head(0.3, -0.1, None, None, 7) if x.head is not None else None,
        200: lambda x: x.set_control("symmetric"),
    }
    closed: list[int] = []
    worst: dict[str, float] = {}
    read = 0
    for target in (23, 40, 57, 90, 131, 200, 260, 377):
        while h.live_tick() < target:
            r.cycle()
        assert h._window, "the runner has a window open"
        h.invalidate()
        monkeypatch.setattr(batch, "close_window", lambda *a: closed.append(1))
        live = h.snapshot(max_age=0, wait=0)
        monkeypatch.undo()
        assert not closed and h._window, "reading the snapshot left the window open"
        ref.step(live.tick - ref.tick)
        a, b = _flat(live), _flat(ref.snapshot())
        assert a.keys() == b.keys()
        assert [k for k in a if a[k] != b[k] and k not in _DERIVED] == [], live.tick
        # C's forward kinematics (MuJoCo) and rotation helpers against Pinocchio and numpy:
        # the same values to rounding.
        for k in _DERIVED:
            got, want = (np.frombuffer(x[k][2]) for x in (a, b))
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"{k} at {live.tick}")
            worst[k] = max(worst.get(k, 0.0), float(np.max(np.abs(got - want))))
        read += 1
        if target in inputs:
            for x in (s, ref):
                inputs[target](x)
    assert read == 8 and s.law.name == "symmetric"
    assert h._copy is not None, "the reads went through C's copy"
    print(config.scenario, "largest difference of C's derived values:", worst)
    r.remove(h)


def _one_of_two_workers_ends(
    make: Callable[[str], Any], end: Callable[[Any], str], then: Callable[..., None] | None = None
) -> tuple[Any, Any, list[Session], list[Any], Any]:
    """Two wall-clock workers made by `make(name)`, "worker-a" with two sessions and
    "worker-b" with one, all stepping; then `end(a)` ends a's loop and returns what
    `a.died` must say. a's sessions are faulted with that reason and stop stepping; b's
    session goes on. `then(a, b, sa, ha, hb)` checks more before both are stopped.
    Returns (a, b, sa, ha, hb). (Waits on progress, bounded; not on time.)"""
    a, b = make("worker-a"), make("worker-b")
    sa = [Session(SessionConfig(engine="compiled", seed=i)) for i in range(2)]
    sb = Session(SessionConfig(engine="compiled", seed=9))
    ha, hb = [a.add(s) for s in sa], b.add(sb)
    a.start()
    b.start()
    deadline = time.monotonic() + 60

    def until(cond: Callable[[], bool], what: str) -> None:
        while not cond():
            assert time.monotonic() < deadline, what
            time.sleep(0.005)

    try:
        until(lambda: min(h.live_tick() for h in (*ha, hb)) >= 50, "all sessions step")
        why = end(a)
        until(
            lambda: a.died is not None and all(s.fault is not None for s in sa), "worker-a's sessions fault"
        )
        assert a.died is not None and "worker-a" in a.died and why in a.died, a.died
        for s, h in zip(sa, ha, strict=True):
            assert s.status == "faulted" and s.fault == a.died
            assert "worker stopped" in (h.stats()["error"] or "")
        frozen = [h.live_tick() for h in ha]
        start = hb.live_tick()
        until(lambda: hb.live_tick() >= start + 200, "the other worker's session goes on")
        assert [h.live_tick() for h in ha] == frozen and sb.fault is None and b.died is None
        if then is not None:
            then(a, b, sa, ha, hb)
    finally:
        a.stop()
        b.stop()
    return a, b, sa, ha, hb


def test_a_worker_whose_loop_ends_faults_its_sessions_and_the_others_go_on() -> None:
    """One of two wall-clock workers loses its 1 kHz loop (it returns as on a stop, but
    nobody stopped the worker): its sessions are reported faulted with the reason and stop
    stepping; the other worker's session keeps stepping."""
    from telesar.engine.crunner import CRunner

    def end(a: CRunner) -> str:
        a.lib.ts_runner_stop(a.core)  # the loop returns without a stop request
        return "loop returned"

    _one_of_two_workers_ends(lambda name: CRunner(name, priority="normal"), end)


def test_a_slot_held_by_python_is_looked_at_again_soon() -> None:
    """A pass that finds a session's slot held (a reader copying its state, a window lock)
    comes back to it within TS_RETRY_NS instead of sleeping until the next release of
    the others or the idle wait: a reader's copy does not wake the loop, and with one
    session per worker the loop slept 200 ms and dropped the ticks (slipped)."""
    clock = FakeClock()
    r = _runner(clock)
    h = r.add(Session(SessionConfig(engine="compiled", seed=1)))
    r.cycle()
    now = clock.monotonic()
    r.lib.ts_runner_lock(r.core, h.slot)
    try:
        nxt = r.run_pass()
    finally:
        r.lib.ts_runner_unlock(r.core, h.slot)
    assert 0 < nxt - now <= 1e-4 + 1e-9
    r.remove(h)


def test_a_reader_of_an_open_window_copies_it_itself_without_asking_the_service_thread() -> None:
    """While a window is open a read is a copy on the reader's thread: `prefetch` asks the
    service thread for nothing and `snapshot` never waits for it, even with a long
    `publish_wait`; with the window closed (the Python engine) the service thread is asked."""
    clock = FakeClock()
    r = _runner(clock)
    s = Session(SessionConfig(engine="compiled", seed=3))
    h = r.add(s)
    h.publish_wait = 3600.0  # a wait for the service thread would hang the test
    while h.live_tick() < 30:
        r.cycle()
    assert h._window
    assert h.prefetch() is False and not h._wanted
    snap = h.snapshot(max_age=0, min_tick=h.live_tick())
    assert snap.tick == h.live_tick() and h._window
    r.remove(h)
    p = Session(SessionConfig(engine="python", seed=3))
    hp = r.add(p)
    r.cycle()
    assert not hp._window and hp.prefetch() is True and hp._wanted
    r.remove(hp)
