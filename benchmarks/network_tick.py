"""Network-model tick benchmark: the compiled and the Python tick with a network on (E7).

The drive and timing of `benchmarks/tick.py` (telesar scenario, impedance law, an operator
goal every 50 ticks, only `Session.step(50)` timed, thread CPU time, batches of the two
engines alternating, median of batch means), per network row:

- `none`: the paper's shared memory (the fixed delay line, for comparison);
- `jitter_loss`: 20 ms delay, 5 ms jitter, 10 % loss both ways;
- `bursts`: 10 ms delay, 2 ms jitter, 5 % loss and Gilbert-Elliott bursts of total loss;
- `split`: 15 ms at 200 Hz to the slave, 3 ms with 3 ms jitter and 20 % loss back.

Per row `tick_us` (compiled), `python_tick_us`, `step1_us` (compiled, one `step(1)` per
tick) and `python_over_tick`.

    python benchmarks/network_tick.py            # readable table
    python benchmarks/network_tick.py --json     # one JSON object
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
from dataclasses import replace
from typing import Any

import tick
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session

NETWORKS: dict[str, dict[str, Any] | None] = {
    "none": None,
    "jitter_loss": {"delay_ms": 20, "jitter_ms": 5, "loss": 0.1},
    "bursts": {
        "delay_ms": 10,
        "jitter_ms": 2,
        "loss": 0.05,
        "burst_enter": 0.005,
        "burst_exit": 0.02,
        "burst_loss": 1.0,
    },
    "split": {
        "to_slave": {"delay_ms": 15, "rate_hz": 200},
        "to_master": {"delay_ms": 3, "jitter_ms": 3, "loss": 0.2},
    },
}


def measure(name: str, batches: int, ticks: int, python_ticks: int) -> dict[str, Any]:
    base = SessionConfig(scenario="telesar", network=NETWORKS[name], telemetry_seconds=10.0)
    com = Session(replace(base, engine="compiled"))
    ref = Session(replace(base, engine="python"))
    scripts = {id(com): tick.Script(com), id(ref): tick.Script(ref)}
    for s in (com, ref):  # the arms moving and packets in flight when timing starts
        tick.time_ticks(s, scripts[id(s)], 200)
    tick_s, py_s, step1_s = [], [], []
    for _ in range(batches):
        tick_s.append(tick.time_ticks(com, scripts[id(com)], ticks))
        py_s.append(tick.time_ticks(ref, scripts[id(ref)], python_ticks))
        step1_s.append(tick.time_step1(com, scripts[id(com)], max(50, ticks // 5)))
    tick_us = statistics.median(tick_s) * 1e6
    py_us = statistics.median(py_s) * 1e6
    engine = com._engine
    return {
        "network": name,
        "tick_us": round(tick_us, 2),
        "python_tick_us": round(py_us, 2),
        "step1_us": round(statistics.median(step1_s) * 1e6, 2),
        "python_over_tick": round(py_us / tick_us, 2),
        "compiled_ran": engine is not None and engine.supported() is None,
        "lost_to_slave": com.channel.stats()["to_slave"]["lost"],
        "status": com.status,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--batches", type=int, default=5, help="batches per row (default 5)")
    ap.add_argument("--ticks", type=int, default=1000, help="compiled ticks per batch (default 1000)")
    ap.add_argument("--python-ticks", type=int, default=200, help="Python ticks per batch (default 200)")
    ap.add_argument("--wall", action="store_true", help="time wall-clock instead of thread CPU time")
    args = ap.parse_args(argv)
    if args.wall:
        import time

        tick.CLOCK = time.perf_counter
    rows = [measure(n, args.batches, args.ticks, args.python_ticks) for n in NETWORKS]
    m = tick.machine()
    if args.json:
        print(
            json.dumps(
                {
                    "clock": "wall" if args.wall else "thread_cpu",
                    "batches": args.batches,
                    "date": dt.date.today().isoformat(),
                    "machine": m,
                    "rows": rows,
                },
                indent=2,
            )
        )
        return
    print(f"network tick benchmark: {args.batches} batches per row; {m['nproc']} cores, load {m['loadavg']}")
    print(f"{'network':12s} {'tick us':>8s} {'python us':>10s} {'step(1) us':>11s} {'py/tick':>8s}  compiled")
    for r in rows:
        print(
            f"{r['network']:12s} {r['tick_us']:8.2f} {r['python_tick_us']:10.2f} {r['step1_us']:11.2f} "
            f"{r['python_over_tick']:8.2f}  {r['compiled_ran']}"
        )


if __name__ == "__main__":
    main()
