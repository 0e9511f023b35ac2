"""What a compiled tick costs once its session's memory is no longer in the CPU's caches.

`tick.py` times one session ticking back to back: its data stays in L1/L2 and a tick
costs its compute. A runner steps all its sessions once per millisecond and sleeps in
between, so each session's tick finds its data evicted, by the other sessions of the
worker and by whatever ran while the loop slept. This script measures the compiled tick
(telesar / impedance, `ts_advance` of one tick on an open window, this thread's CPU time)
in three ways, in one run:

- `hot_us`: one session, tick after tick (as `tick.py`);
- `round_robin_us[K]`: K sessions, one tick each in turn, no sleep (the other sessions'
  data evicts each one's: how the cost grows with the sessions a worker steps);
- `evicted_us[MiB]`: one session, with MiB of other memory read and written between two
  ticks (every cache line of the session's data that does not survive is a miss);
- `slept_us`: one session, with a 1 ms sleep between ticks (what a runner's pass pays
  for its first session: the thread's caches after the idle wait).

    python benchmarks/footprint.py [--json]
"""

from __future__ import annotations

import argparse
import ctypes
import datetime as dt
import json
import statistics
import time
from typing import Any

import numpy as np

from telesar.engine import load
from telesar.engine.batch import open_window
from telesar.sim.config import SessionConfig
from telesar.sim.session import Session

ROUND_ROBIN = (1, 2, 4, 8, 16, 24)
EVICT_MIB = (0.0, 0.5, 1.0, 2.0, 4.0)
TICKS = 3000  # per figure


def _sessions(k: int, ticks: int) -> tuple[list[Session], list[int]]:
    out = [Session(SessionConfig(seed=i)) for i in range(k)]
    for s in out:
        s.step(200)  # past the start transient
        open_window(s, s._engine, ticks + 10)  # C steps them on its own from here
    return out, [int(s._engine.ptr.value) for s in out]


def main() -> dict[str, Any]:
    lib = load()
    lib.ts_advance.argtypes = [ctypes.c_void_p, ctypes.c_int64]
    lib.ts_advance.restype = ctypes.c_int64
    clock = time.thread_time
    _, (p,) = _sessions(1, 4 * TICKS)
    one: list[float] = []
    for _ in range(TICKS):
        a = clock()
        lib.ts_advance(p, 1)
        one.append(clock() - a)
    evicted: dict[str, float] = {}
    for mib in EVICT_MIB:
        other = np.zeros(max(1, int(mib * (1 << 20)) // 8))
        cost = []
        for _ in range(TICKS // 5):
            other += 1.0  # reads and writes every line of `other`
            a = clock()
            lib.ts_advance(p, 1)
            cost.append(clock() - a)
        evicted[f"{mib:g}"] = round(statistics.median(cost) * 1e6, 1)
    slept = []
    for _ in range(TICKS // 5):
        time.sleep(0.001)
        a = clock()
        lib.ts_advance(p, 1)
        slept.append(clock() - a)
    ring: dict[str, float] = {}
    sessions, ptrs = _sessions(max(ROUND_ROBIN), 3 * TICKS)  # session 0 ticks in every round
    for k in ROUND_ROBIN:
        per_round = []
        for r in range(TICKS // k + 5):
            a = clock()
            for q in ptrs[:k]:
                lib.ts_advance(q, 1)
            if r >= 5:  # the first rounds warm the caches up
                per_round.append((clock() - a) / k)
        ring[str(k)] = round(statistics.median(per_round) * 1e6, 1)
    del sessions
    return {
        "hot_us": round(statistics.median(one) * 1e6, 1),
        "round_robin_us": ring,
        "evicted_us": evicted,
        "slept_us": round(statistics.median(slept) * 1e6, 1),
        "clock": "thread_cpu",
        "date": dt.date.today().isoformat(),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    out = main()
    if args.json:
        print(json.dumps(out))
    else:
        print(f"hot tick {out['hot_us']} us; after a 1 ms sleep {out['slept_us']} us")
        print("K sessions in turn [us/tick]:", out["round_robin_us"])
        print("MiB evicted between ticks [us/tick]:", out["evicted_us"])
