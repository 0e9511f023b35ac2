"""Recording benchmark: what a recording costs the stepping thread, before and after the
writer thread (issue 11), what starting one holds the session lock for (issue 12), and
that its replay costs what it lasts.

Measured on the telesar scenario (impedance law, a goal moving the arms, the default
engine: compiled where it is built), one run, both ways alternated:
- `before`: the recorder encodes and writes in the stepping thread, and a start encodes the
  snapshot and opens the file under the session lock (a `McapRecorder` attached directly,
  as `start_recording` did before the writer thread);
- `after`: `start_recording` (`telesar.recording.queued`): the tick copies raw numbers into
  a bounded queue, a writer thread encodes and writes.
Per way: `start_lock_ms` (the session lock held by one start), `tick_us` (stepping as fast
as possible, 1000-tick calls: the writer, when there is one, competes for the GIL),
`paced_tick_us` (4-tick calls 4 ms apart, the server runner's default batch at real time:
only the stepping call is timed; `paced_tick_cpu_us`: the stepping thread's CPU time in
those calls, which a loaded machine disturbs less, but which leaves out waits for the GIL), `record_us` (what one recorded state costs the stepping
thread: `Session.record_state` before, `Session.record_sample` after), and after only
`writer_us_per_record` (the writer thread's CPU time per message written) and `stalls`
(writes that waited for the writer). `off` rows: no recording. Overheads are per tick;
a state is recorded every 10 ticks.
Also: `save_ms`, `restore_ms`, `snapshot_bytes` of one state blob, `mcap_bytes_per_s`, and
`replay_s[age]`, the wall time of `telesar replay` of a `--length` s recording started
after `age` s of session life (the start snapshot makes both the same).
Wall-clock figures on a shared machine vary (`load_avg` is printed): compare the rows of
one run.

    python benchmarks/recording.py           # readable
    python benchmarks/recording.py --json    # one JSON object
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from telesar.recording.queued import start_recording
from telesar.recording.replay import replay
from telesar.recording.writer import McapRecorder
from telesar.sim.session import Session, SessionConfig

PACED_BATCH = 4  # ticks per runner pass (Settings.batch_ticks)
PACED_PERIOD = 0.004  # [s] between passes at real time


def _session(age_s: float, engine: str | None = None) -> Session:
    cfg = SessionConfig(scenario="telesar", seed=1)
    s = Session(cfg if engine is None else SessionConfig(scenario="telesar", seed=1, engine=engine))
    s.set_operator_goal(s.operator.goal_p + [0.04, 0.02, 0.0], [1, 0, 0, 0], s.operator.swivel)
    s.step(round(age_s * 1000))
    return s


def _fast_us(s: Session, ticks: int) -> tuple[float, float]:
    """Wall and stepping-thread CPU time per tick [us] of one `step(ticks)`."""
    t0, c0 = time.perf_counter(), time.thread_time()
    s.step(ticks)
    return (time.perf_counter() - t0) / ticks * 1e6, (time.thread_time() - c0) / ticks * 1e6


def _paced_us(s: Session, ticks: int) -> tuple[float, float]:
    """Wall and CPU time per tick [us] of the stepping calls only, 4 ticks every 4 ms."""
    spent = cpu = 0.0
    for _ in range(ticks // PACED_BATCH):
        t0, c0 = time.perf_counter(), time.thread_time()
        s.step(PACED_BATCH)
        spent += time.perf_counter() - t0
        cpu += time.thread_time() - c0
        time.sleep(PACED_PERIOD)
    return spent / ticks * 1e6, cpu / ticks * 1e6


def _put(row: dict[str, list[float]], name: str, wall_cpu: tuple[float, float]) -> None:
    row.setdefault(f"{name}_us", []).append(wall_cpu[0])
    row.setdefault(f"{name}_cpu_us", []).append(wall_cpu[1])


def _per_call_us(fn: Callable[[], Any], n: int = 200) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def _start_before(s: Session, path: Path) -> Any:
    """The start as it was: snapshot encoded, file opened, header written under the lock."""

    def open_recorder(header: dict[str, Any]) -> McapRecorder:
        snapshot = header.pop("snapshot").encode()
        return McapRecorder(path, header, snapshot=snapshot, rig=s.rig)

    return s.start_recording(open_recorder)


def _timed_start(s: Session, start: Callable[[], Any]) -> tuple[Any, float]:
    """Start a recording; the time the session lock was held by it [s] (the lock's
    acquire and release wrapped for the call)."""
    real = s.lock
    held = [0.0]

    class Timed:
        def __enter__(self) -> None:
            real.acquire()
            self.t0 = time.perf_counter()

        def __exit__(self, *exc: Any) -> None:
            held[0] += time.perf_counter() - self.t0
            real.release()

    s.lock = Timed()  # type: ignore[assignment]
    try:
        rec = start()
    finally:
        s.lock = real
    return rec, held[0]


def run(
    length: float, ages: tuple[float, float], repeats: int, paced_ticks: int, engine: str | None = None
) -> dict[str, Any]:
    s = _session(0.5, engine)
    save, restore = [], []
    blob = b""
    for _ in range(repeats):
        t0 = time.perf_counter()
        blob = s.save_state()
        save.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        s.restore_state(blob)
        restore.append(time.perf_counter() - t0)
    out: dict[str, Any] = {
        "engine": s.config.engine,
        "load_avg": os.getloadavg()[0],
        "save_ms": 1e3 * statistics.median(save),
        "restore_ms": 1e3 * statistics.median(restore),
        "snapshot_bytes": len(blob),
    }
    ticks = round(length * 1000)
    rows: dict[str, dict[str, list[float]]] = {"off": {}, "before": {}, "after": {}}
    extra: dict[str, list[float]] = {"writer_us_per_record": [], "stalls": [], "bytes_per_s": []}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(repeats):
            _put(rows["off"], "tick", _fast_us(s, ticks))
            _put(rows["off"], "paced_tick", _paced_us(s, paced_ticks))
            for way in ("before", "after"):
                path = Path(tmp) / f"{way}{rep}.mcap"
                if way == "before":
                    rec, lock_s = _timed_start(s, lambda p=path: _start_before(s, p))  # type: ignore[misc]
                else:
                    rec, lock_s = _timed_start(s, lambda p=path: start_recording(s, p))  # type: ignore[misc]
                r = rows[way]
                r.setdefault("start_lock_ms", []).append(lock_s * 1e3)
                _put(r, "tick", _fast_us(s, ticks))
                _put(r, "paced_tick", _paced_us(s, paced_ticks))
                s.stop_recording()
                if way == "after":
                    extra["writer_us_per_record"].append(rec.writer_cpu_s / max(1, rec.written) * 1e6)
                    extra["stalls"].append(rec.stalls)
                    extra["bytes_per_s"].append(rec.bytes / ((ticks + paced_ticks) / 1000))
        rows["before"]["record_us"] = [_per_call_us(s.record_state)]
        rows["after"]["record_us"] = [_per_call_us(s.record_sample)]
        for way, r in rows.items():
            out[way] = {k: statistics.median(v) for k, v in r.items()}
        for way in ("before", "after"):
            for k in ("tick", "paced_tick", "paced_tick_cpu"):
                out[way][f"{k}_overhead_us"] = out[way][f"{k}_us"] - out["off"][f"{k}_us"]
        out["after"]["writer_us_per_record"] = statistics.median(extra["writer_us_per_record"])
        out["after"]["stalls"] = int(max(extra["stalls"]))
        out["mcap_bytes_per_s"] = statistics.median(extra["bytes_per_s"])
        out["replay_s"] = {}
        for age in ages:
            old = _session(age, engine)
            rec = start_recording(old, str(Path(tmp) / f"age{age:g}.mcap"))
            old.step(ticks)
            old.stop_recording()
            t0 = time.perf_counter()
            report = replay(rec.path)
            out["replay_s"][f"{age:g}"] = time.perf_counter() - t0
            assert report.max_deviation == 0.0, report.deviation
            out.setdefault("replayed_ticks", report.ticks)
    out["length_s"] = length
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--length", type=float, default=1.0, help="fast-stepped recording [s of sim time] (default 1)"
    )
    ap.add_argument("--paced-ticks", type=int, default=1000, help="ticks of the paced rows (default 1000)")
    ap.add_argument(
        "--ages", type=float, nargs=2, default=(1.0, 20.0), help="session ages [s] (default 1 20)"
    )
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--engine", choices=("compiled", "python"), default=None, help="default: compiled if built"
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    out = run(args.length, tuple(args.ages), args.repeats, args.paced_ticks, args.engine)
    if args.json:
        print(json.dumps(out))
        return
    print(f"engine {out['engine']}, load average {out['load_avg']:.1f}")
    print(
        f"save_state {out['save_ms']:.1f} ms, restore_state {out['restore_ms']:.1f} ms, {out['snapshot_bytes']} bytes"
    )
    off = out["off"]
    print(
        f"off:    tick {off['tick_us']:.1f} us fast; paced {off['paced_tick_us']:.1f} us "
        f"({off['paced_tick_cpu_us']:.1f} us CPU)"
    )
    for way in ("before", "after"):
        r = out[way]
        line = (
            f"{way + ':':7s} start holds the lock {r['start_lock_ms']:.2f} ms; tick {r['tick_us']:.1f} us fast "
            f"({r['tick_overhead_us']:+.1f}); paced {r['paced_tick_us']:.1f} us ({r['paced_tick_overhead_us']:+.1f}), "
            f"CPU {r['paced_tick_cpu_us']:.1f} us ({r['paced_tick_cpu_overhead_us']:+.1f}); "
            f"per record in the tick {r['record_us']:.1f} us"
        )
        if way == "after":
            line += f"; writer {r['writer_us_per_record']:.0f} us CPU per message, {r['stalls']} stalls"
        print(line)
    print(f"MCAP {out['mcap_bytes_per_s'] / 1e3:.0f} kB per s of sim time")
    for age, sec in out["replay_s"].items():
        print(
            f"replay of a {out['length_s']:g} s recording started at age {age} s: {sec:.2f} s ({out['replayed_ticks']} ticks)"
        )


if __name__ == "__main__":
    main()
