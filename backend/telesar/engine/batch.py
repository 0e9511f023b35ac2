"""Batches: the Python side of a batch of compiled ticks (inputs due, the operator
watchdog, recording, faults) around one GIL-free C call for one or many sessions."""

from __future__ import annotations

import ctypes
from typing import TYPE_CHECKING

from telesar.engine.library import load

if TYPE_CHECKING:
    from telesar.engine.compiled import CompiledEngine
    from telesar.sim.session import Session


def _ticks_to_event(s: Session, n: int) -> int:
    """Ticks (<= n, >= 1) until the next Python-side event: a scheduled input, an operator
    watchdog transition, a recorded state."""
    k = n
    t0 = s.total_ticks
    due = s.journal._scheduled  # newest tick first
    if due:
        k = min(k, max(1, int(due[-1]["tick"]) - t0))
    if s.driver is not None or s.operator_state != "active":
        limit = {"active": 1.0, "frozen": 2.0}.get(s.operator_state)
        if limit is not None:
            wd = s.watchdog
            timeout = limit * wd.timeout
            # First tick t > t0 at which (t - seen) * dt > timeout, as OperatorWatchdog.check computes it.
            t = max(t0 + 1, wd.seen + int(timeout / wd.dt) - 1)
            while (t - wd.seen) * wd.dt <= timeout:
                t += 1
            k = min(k, max(1, t - t0))
    if s.recorder is not None:
        every = s.config.record_every
        k = min(k, every - t0 % every)
    return k


def _pre_tick(s: Session) -> None:
    """The part of `Session._tick` before the measurements: due inputs, operator watchdog."""
    for msg in s.journal.due(s.total_ticks):
        s.apply_input(msg["kind"], msg["data"])
    for state in s.watchdog.check(s.total_ticks):
        if state == "frozen":
            s._operator_frozen()
        else:
            s._operator_damped()


def _post_batch(s: Session, e: CompiledEngine) -> None:
    e.sync_out()
    e.rewind_noise(e.state.ticks_done)
    reason = e.trip_reason()
    if reason is not None:
        # The fault happened inside the last tick, before its tick count: report it there.
        s.total_ticks -= 1
        try:
            s._trip(reason)
        finally:
            s.total_ticks += 1
    if s.journal.recorder is not None and s.total_ticks % s.config.record_every == 0:
        s.journal.state(s.total_ticks, s.record_sample())  # copies; encoded by the recorder's thread


def _prepare(s: Session, e: CompiledEngine | None, left: int) -> int:
    """The Python side of a batch start; the ticks the batch may run (the C state is ready
    for them), or minus the ticks the Python tick ran instead."""
    if e is None:
        raise ValueError("step_compiled: a session without the compiled engine")
    _pre_tick(s)
    k = _ticks_to_event(s, left)
    if e.supported() is not None:
        for _ in range(k):  # a law the engine lacks, or a Python override: the Python tick
            s._tick()
        return -k
    e.sync_in()
    e.draw_noise(k)
    e._fill_delivery(k)
    e.state.ticks_todo = k
    return k


def step_many(sessions: list[Session], n: int, errors: list[BaseException | None] | None = None) -> None:
    """Advance each session n ticks; the C part of every round in one GIL-free call. With
    `errors` (one entry per session) a session that raises is recorded there and skipped
    for the rest of the call, and the others go on; without, the exception propagates."""
    if not sessions:
        return
    lib = load()
    if len(sessions) == 1 and errors is None:  # Session.step: no batch bookkeeping
        s = sessions[0]
        e = s._engine
        left = n
        while left > 0:
            k = _prepare(s, e, left)
            if k < 0:
                left += k
                continue
            lib.ts_run(e._one, 1)  # ctypes releases the GIL for the call
            _post_batch(s, e)
            left -= e.state.ticks_done
        return
    left_of = [n] * len(sessions)

    def failed(i: int, exc: BaseException) -> None:
        if errors is None:
            raise exc
        errors[i] = exc
        left_of[i] = 0

    while True:
        batch: list[tuple[int, Session, CompiledEngine]] = []
        for i, s in enumerate(sessions):
            if left_of[i] <= 0:
                continue
            try:
                k = _prepare(s, s._engine, left_of[i])
            except Exception as exc:
                failed(i, exc)
                continue
            if k < 0:
                left_of[i] += k
            else:
                batch.append((i, s, s._engine))
        if not batch:
            if max(left_of) <= 0:
                return
            continue
        ptrs = (ctypes.c_void_p * len(batch))(*[e.ptr.value for _, _, e in batch])
        lib.ts_run(ptrs, len(batch))  # ctypes releases the GIL for the call
        for i, s, e in batch:
            try:
                _post_batch(s, e)
            except Exception as exc:
                failed(i, exc)
                continue
            left_of[i] -= e.state.ticks_done
