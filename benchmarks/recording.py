"""Recording benchmark: what a recording costs, and that its replay costs what it lasts.

Measured on the telesar scenario (impedance law, a goal moving the arms):
- `save_ms`, `restore_ms`, `snapshot_bytes`: one `Session.save_state()` / `restore_state()`
  (`telesar.sim.state_io`) and the blob's size;
- `tick_us` / `tick_recording_us`: a tick without and with a recording in progress (the
  recorder writes the state and the Foxglove channels every 10 ticks), and the overhead;
- `mcap_bytes_per_s`: the MCAP file's growth per second of sim time;
- `replay_s[age]`: wall time of `telesar replay` of a recording of `--length` s started
  after `age` s of session life, for two ages: with the start snapshot both cost the same.
Wall-clock figures on a shared machine vary; read them as orders of magnitude.

    python benchmarks/recording.py           # readable
    python benchmarks/recording.py --json    # one JSON object
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from telesar.recording.replay import replay
from telesar.recording.writer import start_recording
from telesar.sim.session import Session, SessionConfig


def _session(age_s: float) -> Session:
    s = Session(SessionConfig(scenario="telesar", seed=1))
    s.set_operator_goal(s.operator.goal_p + [0.04, 0.02, 0.0], [1, 0, 0, 0], s.operator.swivel)
    s.step(round(age_s * 1000))
    return s


def _per_tick_us(s: Session, ticks: int) -> float:
    t0 = time.perf_counter()
    s.step(ticks)
    return (time.perf_counter() - t0) / ticks * 1e6


def run(length: float, ages: tuple[float, float], repeats: int) -> dict[str, Any]:
    s = _session(0.5)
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
        "save_ms": 1e3 * statistics.median(save),
        "restore_ms": 1e3 * statistics.median(restore),
        "snapshot_bytes": len(blob),
    }
    with tempfile.TemporaryDirectory() as tmp:
        ticks = round(length * 1000)
        plain = [_per_tick_us(s, ticks) for _ in range(repeats)]
        rec = start_recording(s, str(Path(tmp) / "bench.mcap"))
        recording = [_per_tick_us(s, ticks) for _ in range(repeats)]
        s.stop_recording()
        out["tick_us"] = statistics.median(plain)
        out["tick_recording_us"] = statistics.median(recording)
        out["recording_overhead_us"] = out["tick_recording_us"] - out["tick_us"]
        out["mcap_bytes_per_s"] = rec.bytes / (repeats * length)
        out["replay_s"] = {}
        for age in ages:
            old = _session(age)
            r = start_recording(old, str(Path(tmp) / f"age{age:g}.mcap"))
            old.step(ticks)
            old.stop_recording()
            t0 = time.perf_counter()
            report = replay(r.path)
            out["replay_s"][f"{age:g}"] = time.perf_counter() - t0
            assert report.max_deviation == 0.0, report.deviation
            out.setdefault("replayed_ticks", report.ticks)
    out["length_s"] = length
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=1.0, help="recording length [s of sim time] (default 1)")
    ap.add_argument(
        "--ages", type=float, nargs=2, default=(1.0, 20.0), help="session ages [s] (default 1 20)"
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    out = run(args.length, tuple(args.ages), args.repeats)
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"save_state {out['save_ms']:.1f} ms, restore_state {out['restore_ms']:.1f} ms, {out['snapshot_bytes']} bytes"
    )
    print(
        f"tick {out['tick_us']:.0f} us, while recording {out['tick_recording_us']:.0f} us "
        f"(+{out['recording_overhead_us']:.0f} us); MCAP {out['mcap_bytes_per_s'] / 1e3:.0f} kB per s of sim time"
    )
    for age, sec in out["replay_s"].items():
        print(
            f"replay of a {out['length_s']:g} s recording started at age {age} s: {sec:.2f} s ({out['replayed_ticks']} ticks)"
        )


if __name__ == "__main__":
    main()
