"""The real-time runner (telesar.sim.runner) with stand-in sessions of known tick cost, on
a fake clock: every figure below is exact, whatever the machine's speed or load."""

from __future__ import annotations

import threading
import time
import types
from typing import Any

import pytest

from telesar.errors import StateError
from telesar.sim.clock import FakeClock
from telesar.sim.priority import raise_priority, raise_server_priority
from telesar.sim.runner import Runner, RunnerPool, SessionRunner
from telesar.sim.steppable import Steppable, step_all


class FakeSession:
    """Counts ticks; each tick moves the fake clock by `cost` [s]; `fail_at` makes a tick
    raise."""

    def __init__(self, clock: FakeClock, cost: float = 0.0, fail_at: int | None = None) -> None:
        self.clock = clock
        self.tick = 0
        self.cost = cost
        self.fail_at = fail_at
        self.lock = threading.RLock()
        self.paused = False
        self.listeners: list[Any] = []
        self.resets = 0

    def step(self, n: int = 1) -> None:
        with self.lock:
            for _ in range(n):
                if self.fail_at is not None and self.tick >= self.fail_at:
                    raise RuntimeError("boom")
                self.clock.advance(self.cost)
                self.tick += 1

    def reset(self) -> None:
        with self.lock:
            self.tick = 0
            self.resets += 1

    def snapshot(self) -> object:
        return types.SimpleNamespace(tick=self.tick, taken_by=threading.current_thread().name)

    def require_manual(self) -> None:
        pass


@pytest.fixture()
def clock() -> FakeClock:
    return FakeClock()


def _workers() -> list[Any]:
    """The Python runner (the reference) and, when the engine is built, the C-core one:
    every pacing test below holds for both."""
    from telesar import engine

    if not engine.available():
        return [Runner]
    from telesar.engine.crunner import CRunner

    return [Runner, CRunner]


@pytest.fixture(params=_workers(), ids=lambda w: w.__name__)
def worker(request: pytest.FixtureRequest) -> Any:
    return request.param


@pytest.fixture()
def runner(clock: FakeClock, worker: Any) -> Runner:
    return worker(batch=4, max_lag=0.1, clock=clock)  # type: ignore[no-any-return]


def run_until(runner: Runner, clock: FakeClock, t: float) -> None:
    """Drive the worker pass by pass until the clock reads `t` [s]."""
    while clock.monotonic() < t - 1e-12:
        runner.cycle()


def test_fake_session_is_steppable(clock: FakeClock) -> None:
    assert isinstance(FakeSession(clock), Steppable)


def test_realtime_runs_at_clock_rate(runner: Runner, clock: FakeClock) -> None:
    s = FakeSession(clock)
    h = runner.add(s)
    run_until(runner, clock, 1.0)
    assert s.tick == 1000  # ticks 0..999, released before t = 1 s
    st = h.stats()
    assert st["clock"] == "realtime" and st["ticks"] == 1000
    assert st["rtf"] == pytest.approx(1.0, abs=2e-3)
    assert st["window_ticks"] == 1000 and st["slipped_ticks"] == 0 and st["overruns"] == 0
    assert st["lateness_ms"]["max"] == pytest.approx(-1.0)  # each done at its release
    assert st["error"] is None and st["behind_ms"] == 0.0
    assert runner.calls == 1000 and clock.sleeps == 1000  # one step_all call per tick


def test_pause_resume_reset_do_not_catch_up(runner: Runner, clock: FakeClock) -> None:
    s = FakeSession(clock)
    h = runner.add(s)
    run_until(runner, clock, 0.2)
    h.pause()
    k = s.tick
    clock.advance(0.3)
    runner.cycle()  # nothing released: an idle sleep
    assert s.tick == k and h.paused and s.paused and h.stats()["rtf"] is None
    h.resume()
    assert not s.paused
    run_until(runner, clock, clock.monotonic() + 0.1)
    assert s.tick == k + 100  # 0.1 s of ticks, not the 0.3 s it was paused
    h.reset()
    assert s.resets == 1 and s.tick == 0
    run_until(runner, clock, clock.monotonic() + 0.1)
    assert s.tick == 100 and h.stats()["slipped_ticks"] == 0


def test_an_overloaded_session_slips_instead_of_bursting(runner: Runner, clock: FakeClock) -> None:
    s = FakeSession(clock, cost=0.0015)  # 1.5 ms per 1 ms tick: cannot keep up
    h = runner.add(s)
    run_until(runner, clock, 1.0)
    st = h.stats()
    assert st["slipped_ticks"] > 0 and st["overruns"] > 0
    assert 0.9 * (1 / 1.5) < st["rtf"] < 1 / 1.5  # 1.5 ms per tick, less the yields below
    assert st["lateness_ms"]["p99"] > 50.0
    # Without the slip it would be 333 ms behind after 1 s; with it, at most max_lag
    # (100 ms) plus one pass of `batch` ticks.
    assert st["behind_ms"] <= 100.0 + 4 * 1.5 + 1.0
    # It never sleeps on its own: every 20 ms it yields 2 ms (other threads need the GIL).
    assert 30 <= runner.yields <= 1000 / 20


def test_a_stall_is_caught_up_in_bounded_bursts(runner: Runner, clock: FakeClock) -> None:
    s = FakeSession(clock)
    h = runner.add(s)
    run_until(runner, clock, 0.5)
    k, sleeps = s.tick, clock.sleeps
    clock.advance(0.0205)  # the thread was kept off the CPU for 20.5 ms: 21 ticks released
    runner.run_pass()
    assert s.tick == k + 4  # one pass: at most `batch` ticks
    for _ in range(5):
        runner.run_pass()  # passes follow each other without sleeping until caught up
    assert s.tick == k + 21 and clock.sleeps == sleeps
    st = h.stats()
    assert st["slipped_ticks"] == 0 and st["overruns"] == 20  # 20 were due by then; none dropped
    assert st["lateness_ms"]["max"] == pytest.approx(19.5)
    late = st["late_ticks"]  # lateness 19.5, 18.5, ..., 0.5 ms, then -0.5 ms
    assert late["0"] == 20 and late["10"] == 10 and late["1"] == 19 and late["20"] == 0
    clock.advance(0.300)  # beyond max_lag: the backlog beyond one burst is dropped
    runner.run_pass()
    assert h.stats()["slipped_ticks"] == 300 - 4 and s.tick == k + 21 + 4


def test_shared_runner_keeps_two_light_sessions_on_time(runner: Runner, clock: FakeClock) -> None:
    a, b = FakeSession(clock, cost=0.0002), FakeSession(clock, cost=0.0002)
    ha, hb = runner.add(a), runner.add(b)
    run_until(runner, clock, 1.0)
    for h in (ha, hb):
        st = h.stats()
        assert st["rtf"] == pytest.approx(1.0, abs=2e-3)
        assert st["overruns"] == 0 and st["slipped_ticks"] == 0
        assert st["lateness_ms"]["max"] == pytest.approx(-0.6)  # both in one 0.4 ms call
        assert st["tick_ms"]["mean"] == pytest.approx(0.2)  # each one's share of the call
    assert a.tick == b.tick  # one step_all call steps both: neither starves
    assert runner.calls == a.tick
    runner.remove(ha)
    k, kb = a.tick, b.tick
    run_until(runner, clock, 1.1)
    assert a.tick == k and b.tick == kb + 100


def test_a_failing_session_is_paused_and_the_others_run(runner: Runner, clock: FakeClock) -> None:
    bad, good = FakeSession(clock, fail_at=50), FakeSession(clock)
    hb, hg = runner.add(bad), runner.add(good)
    run_until(runner, clock, 0.3)
    assert hb.paused and bad.paused and "boom" in (hb.stats()["error"] or "") and bad.tick == 50
    k = good.tick
    run_until(runner, clock, 0.4)
    assert good.tick == k + 100 and hg.stats()["error"] is None


def test_step_all_isolates_a_failing_session(clock: FakeClock) -> None:
    bad, good = FakeSession(clock, fail_at=1), FakeSession(clock)
    errors = step_all([bad, good], 3)
    assert isinstance(errors[0], RuntimeError) and errors[1] is None
    assert bad.tick == 1 and good.tick == 3


def test_manual_sessions_step_exactly_and_only_when_asked(clock: FakeClock) -> None:
    s = FakeSession(clock, cost=0.0001)
    h = SessionRunner(s, "manual", timebase=clock)
    assert s.tick == 0
    h.step_ticks(123)
    st = h.stats()
    assert s.tick == 123 and st["ticks"] == 123 and st["rtf"] == pytest.approx(10.0)
    h.pause()
    with pytest.raises(StateError, match="paused"):
        h.step_ticks(1)
    h.resume()
    h.step_ticks(1)
    assert s.tick == 124
    rt = SessionRunner(FakeSession(clock), "realtime", timebase=clock)
    with pytest.raises(StateError, match="realtime"):
        rt.step_ticks(1)
    with pytest.raises(ValueError, match="clock"):
        SessionRunner(FakeSession(clock), "sundial")  # type: ignore[arg-type]


def test_snapshot_is_shared_within_max_age(clock: FakeClock) -> None:
    s = FakeSession(clock)
    h = SessionRunner(s, "manual", timebase=clock)
    a = h.snapshot()
    assert h.snapshot() is a  # same tick: the same object
    h.step_ticks(1)
    assert h.snapshot(max_age=0.0) is not a


def test_pool_spreads_sessions_over_workers(clock: FakeClock, worker: Any) -> None:
    pool = RunnerPool(workers=2, clock=clock, priority="normal", worker=worker)
    handles = [pool.add(FakeSession(clock)) for _ in range(4)]
    assert [h.worker for h in handles] == [0, 1, 0, 1] and len(pool) == 4
    pool.remove(handles[0])
    assert handles[0].removed and len(pool) == 3
    assert pool.add(FakeSession(clock)).worker == 0  # the emptier worker


def test_worker_thread_paces_on_the_injected_clock(clock: FakeClock, worker: Any) -> None:
    """The real loop in its thread, on a fake clock that jumps to each release."""
    r = worker(clock=clock, priority="normal")
    s = FakeSession(clock)
    h = r.add(s)
    r.start()
    try:
        deadline = time.monotonic() + 30  # a bound on waiting, not a speed requirement
        while s.tick < 2000 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert r.alive() and s.tick >= 2000
    finally:
        r.stop()
    assert not r.alive()
    st = h.stats()
    assert st["priority"] == "normal (not requested)" and st["slipped_ticks"] == 0
    assert st["overruns"] == 0 and st["rtf"] == pytest.approx(1.0, abs=2e-3)


def test_priority_is_reported_and_checked() -> None:
    assert raise_priority("normal") == "normal (not requested)"
    with pytest.raises(ValueError, match="policy"):
        raise_priority("turbo")  # type: ignore[arg-type]
    got: list[str] = []
    t = threading.Thread(target=lambda: got.append(raise_priority("nice", nice=5)))
    t.start()
    t.join()
    assert got == ["nice 5"]  # raising niceness (lowering priority) is always permitted
    assert raise_server_priority("normal") == "normal (not requested)"
    t = threading.Thread(target=lambda: got.append(raise_server_priority("nice", nice=6)))
    t.start()
    t.join()
    assert got[-1] == "nice 6"


def test_a_realtime_snapshot_is_taken_by_the_worker(runner: Runner, clock: FakeClock) -> None:
    """Readers never compute a running session's snapshot under its lock themselves: the
    worker takes it after its next step (here the test thread plays the worker)."""
    s = FakeSession(clock)
    h = runner.add(s)
    assert h.snapshot().taken_by == threading.current_thread().name  # no worker running
    h._publisher = lambda: True  # as if the worker thread ran
    h.publish_wait = 60.0  # a bound on waiting, not a speed requirement
    got: list[Any] = []
    reader = threading.Thread(target=lambda: got.append(h.snapshot(max_age=10.0, min_tick=1)), name="reader")
    reader.start()
    deadline = time.monotonic() + 30
    while not h._wanted and time.monotonic() < deadline:
        time.sleep(0.001)
    assert h._wanted and not got  # the reader waits for the worker
    runner.cycle()
    reader.join(30)
    assert got and got[0].taken_by == threading.current_thread().name and got[0].tick == 1
    h.prefetch()
    runner.cycle()  # a prefetched snapshot is taken after the step, read without waiting
    assert h.snapshot(max_age=10.0, min_tick=2).tick == 2


def test_step_all_steps_compiled_sessions_like_step() -> None:
    """The runner's batch call gives each compiled session the state `step(n)` gives it."""
    from telesar import engine
    from telesar.sim.config import SessionConfig
    from telesar.sim.session import Session

    if not engine.available():
        pytest.skip(f"compiled engine not built: {engine.unavailable_reason()}")
    batch = [Session(SessionConfig(engine="compiled", seed=i)) for i in range(3)]
    alone = [Session(SessionConfig(engine="compiled", seed=i)) for i in range(3)]
    for _ in range(5):
        assert step_all(batch, 7) == [None, None, None]
        for s in alone:
            s.step(7)
    for a, b in zip(batch, alone, strict=True):
        sa, sb = a.snapshot(), b.snapshot()
        assert sa.tick == sb.tick == 35
        assert sa.master.q.tolist() == sb.master.q.tolist() and sa.slave.tau.tolist() == sb.slave.tau.tolist()
