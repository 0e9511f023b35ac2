"""The layout of the threads over the CPUs (telesar.sim.cpu_split): decided from the workers'
measured load with hysteresis, applied to every thread; with stand-in threads and a given
time, so nothing here depends on this machine. One check on the real process at the end."""

from __future__ import annotations

import os
import threading

import pytest

from telesar.sim.cpu_split import ENTER_BELOW, LEAVE_ABOVE, CpuSplit


class Threads:
    """Stand-in threads: their ids and the CPU set each was given last."""

    def __init__(self, tids: list[int]) -> None:
        self.tids = tids
        self.cpus: dict[int, set[int]] = {}

    def list(self) -> list[int]:
        return list(self.tids)

    def apply(self, tid: int, cpus: set[int]) -> bool:
        self.cpus[tid] = set(cpus)
        return True


def _split(threads: Threads, cpus: tuple[int, ...] = (0, 1), **kw: object) -> CpuSplit:
    return CpuSplit("auto", cpus, threads=threads.list, apply=threads.apply, **kw)  # type: ignore[arg-type]


def _feed(split: CpuSplit, loads: list[float], workers: list[int], t0: float = 0.0) -> None:
    """Checks 1 s apart with the workers' load [fraction of their CPUs] over each second."""
    busy, t = 0.0, t0
    split.update(t, busy, workers)
    for load in loads:
        t += 1.0
        busy += load * len(split.worker_cpus)
        split.update(t, busy, workers)


def test_workers_get_the_last_cpus_and_the_rest_the_others_while_their_load_fits() -> None:
    th = Threads([10, 11, 12, 13])
    split = _split(th)
    assert (split.worker_cpus, split.other_cpus) == ({1}, {0})
    _feed(split, [0.3], workers=[12, 13])
    assert split.split and th.cpus == {10: {0}, 11: {0}, 12: {1}, 13: {1}}
    assert split.state["layout"] == "split" and split.state["worker_cpus"] == [1]
    assert split.state["worker_load"] == pytest.approx(0.3)
    assert split.reason == "split (worker load 30% of CPU [1])"


def test_the_layout_changes_only_past_each_threshold() -> None:
    th = Threads([1, 2, 3])
    split = _split(th, cpus=(0, 1, 2, 3))
    assert (split.worker_cpus, split.other_cpus) == ({2, 3}, {0, 1})
    between = (ENTER_BELOW + LEAVE_ABOVE) / 2
    _feed(split, [between], workers=[3])
    assert not split.split and th.cpus == {}  # starts shared, and stays so between the two
    _feed(split, [ENTER_BELOW - 0.05], workers=[3], t0=10)
    assert split.split and th.cpus[3] == {2, 3} and th.cpus[1] == {0, 1}
    _feed(split, [between], workers=[3], t0=20)
    assert split.split  # stays split between the two
    _feed(split, [LEAVE_ABOVE + 0.05], workers=[3], t0=30)
    assert not split.split and all(c == {0, 1, 2, 3} for c in th.cpus.values())
    assert split.reason.startswith("shared (worker load 80% of CPU [2, 3]")


def test_a_new_worker_thread_gets_the_workers_cpus_and_restore_gives_all_back() -> None:
    th = Threads([1, 2])
    split = _split(th)
    _feed(split, [0.2], workers=[2])
    th.tids.append(3)  # a worker started later (its thread inherited its creator's set)
    _feed(split, [0.2], workers=[2, 3], t0=10)
    assert th.cpus[3] == {1} and th.cpus[1] == {0}
    split.restore()
    assert not split.split and all(c == {0, 1} for c in th.cpus.values())


def test_a_load_over_less_than_a_period_is_not_taken() -> None:
    th = Threads([1, 2])
    split = _split(th)
    split.update(0.0, 0.0, [2])
    split.update(0.25, 0.25, [2])  # 100 % over a quarter second: a session being built
    assert split.load == 0.0 and not split.split
    split.update(1.0, 0.3, [2])
    assert split.load == pytest.approx(0.3) and split.split


@pytest.mark.parametrize(
    ("mode", "cpus", "why"),
    [("off", (0, 1), "off (settings.runner_cpus)"), ("auto", (0,), "off (1 CPU: nothing to split)")],
)
def test_nothing_is_moved_when_off_or_with_one_cpu(mode: str, cpus: tuple[int, ...], why: str) -> None:
    th = Threads([1, 2])
    split = CpuSplit(mode, cpus, threads=th.list, apply=th.apply)  # type: ignore[arg-type]
    _feed(split, [0.1, 0.1], workers=[2])
    assert not split.split and th.cpus == {} and split.reason == why


def test_no_worker_loop_means_no_split() -> None:
    th = Threads([1, 2])
    split = _split(th)
    _feed(split, [0.1, 0.1], workers=[])  # Python workers: their loops need the GIL
    assert not split.split and split.reason == "shared (no C worker loop running)"


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_the_real_threads_of_this_process_are_moved_and_moved_back() -> None:
    cpus = os.sched_getaffinity(0)
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait, daemon=True)
    worker.start()
    assert worker.native_id is not None
    split = CpuSplit("auto")
    try:
        split.update(0.0, 0.0, [worker.native_id])
        split.update(1.0, 0.1, [worker.native_id])
        assert split.split
        assert os.sched_getaffinity(worker.native_id) == split.worker_cpus
        assert os.sched_getaffinity(0) == split.other_cpus  # this (the main) thread
    finally:
        split.restore()
        stop.set()
    assert os.sched_getaffinity(0) == cpus


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_a_server_puts_its_c_workers_on_their_cpus_and_says_so(tmp_path: object) -> None:
    """Through the app: with a realtime session stepping, GET /api/health reports the split
    and the worker processes are on the workers' CPUs (the server's threads on the others); closing the app gives every
    thread all CPUs back. (Bounded waits, no speed asserted.)"""
    import time

    from fastapi.testclient import TestClient

    from telesar.api.app import create_app
    from telesar.config import Settings

    cpus = os.sched_getaffinity(0)
    settings = Settings(default_session=True, viewer=False, runner_idle_poll=False, data_dir=tmp_path)
    with TestClient(create_app(settings)) as client:
        deadline = time.monotonic() + 30
        while (state := client.get("/api/health").json()["cpus"])["layout"] != "split":
            assert time.monotonic() < deadline, state
            time.sleep(0.1)
        workers = client.get("/api/health").json()["workers"]
        assert workers and all(w["isolation"] == "process" and w["pid"] for w in workers), workers
        for w in workers:  # each worker's 1 kHz loop is a process of its own
            assert os.sched_getaffinity(w["pid"]) == set(state["worker_cpus"])
        for t in threading.enumerate():  # no thread of the server is on the workers' CPUs
            if t.native_id is not None:
                assert os.sched_getaffinity(t.native_id) == set(state["other_cpus"]), t.name
        assert os.sched_getaffinity(0) == set(state["other_cpus"])
        assert set(state["worker_cpus"]) | set(state["other_cpus"]) == cpus
    assert os.sched_getaffinity(0) == cpus


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_an_experiment_job_takes_all_the_servers_cpus_back() -> None:
    """A job's process inherits the CPUs of the event loop's thread (confined while split):
    it takes the server's CPUs back before it runs (here in a thread standing in for that
    process: the job fails at once on an unknown experiment, and reports it)."""
    import multiprocessing

    from telesar.api.routes.experiment_jobs import _child

    cpus = os.sched_getaffinity(0)
    seen: dict[str, object] = {}
    parent, child = multiprocessing.Pipe(duplex=False)

    def job() -> None:
        os.sched_setaffinity(0, {min(cpus)})  # as the split leaves the event loop's thread
        _child("no-such-experiment", child, cpus)
        seen["cpus"] = os.sched_getaffinity(0)

    t = threading.Thread(target=job)
    t.start()
    t.join(60)
    kind, _ = parent.recv()
    assert kind == "error" and seen["cpus"] == cpus
