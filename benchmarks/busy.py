"""Real time on a busy machine: the default session's RTF and tick lateness while a CPU
hog runs (one busy-loop process per core, normal priority).

Starts `telesar serve` on 127.0.0.1 (a free port, the default realtime session, viewers
on as a user runs it), starts the hogs, waits `--warmup` s, then samples the default
session's runner stats once per second for `--seconds` s (default 30). Stops the hogs
and the server at the end.

- `rtf`: simulated time / wall time over the whole measurement (the session's `t`);
- `lateness_p99_ms`: p99 tick lateness over the whole measurement, as the smallest step
  of the runner's lateness ladder (0, 0.25, 0.5, 1, 1.5, 2, 3, 5, 10, ... ms) that at most
  1 % of the ticks exceeded (an upper bound, exact to the step; from the runner's
  cumulative `late_ticks`); `late_share`: the share of ticks beyond each step;
- `window_p99_ms`: the median and worst of the runner's 1 s windows' p99 (sampled once
  per second); `lateness_max_ms`: the worst tick;
- `slipped_ticks`, `overruns`: during the measurement; `priority`: what the stepping
  thread was granted (e.g. "SCHED_FIFO 10" or "normal (not permitted)");
- `engine`: the default session's engine.
`--runner-priority normal` shows the same run without a raised priority.

    python benchmarks/busy.py [--json] [--seconds S] [--quick] [--no-hog]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import httpx

from _server import HOST, Server, free_port, late_share, p99_bound, telesar_env

HOG = "while True: pass"


def start_hogs(n: int) -> list[subprocess.Popen[bytes]]:
    """`n` busy-loop processes at normal priority."""
    return [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(n)]


async def run(args: argparse.Namespace) -> dict[str, Any]:
    port = free_port()
    server = Server(
        port,
        telesar_env(
            viewer=str(args.viewer).lower(),
            runner_priority=args.runner_priority,
            server_priority=args.server_priority,
        ),
    )
    hogs: list[subprocess.Popen[bytes]] = []
    try:
        async with httpx.AsyncClient(base_url=f"http://{HOST}:{port}", timeout=60) as client:
            await server.wait_up(client)
            if args.hog:
                hogs = start_hogs(os.cpu_count() or 1)
            await asyncio.sleep(args.warmup)

            async def state() -> dict[str, Any]:
                return (await client.get("/api/sessions/default/state")).json()

            s0, w0 = await state(), time.monotonic()
            p99: list[float] = []
            worst: list[float] = []
            for _ in range(max(1, round(args.seconds))):
                await asyncio.sleep(1.0)
                late = (await state())["runner"]["lateness_ms"]
                p99.append(late["p99"] if late else float("inf"))
                worst.append(late["max"] if late else float("inf"))
            s1, w1 = await state(), time.monotonic()
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait()
        server.stop()
    r0, r1 = s0["runner"], s1["runner"]
    share = late_share(r0["late_ticks"], r1["late_ticks"], r1["ticks"] - r0["ticks"])
    return {
        "rtf": round((s1["t"] - s0["t"]) / (w1 - w0), 4),
        "lateness_p99_ms": p99_bound(share),
        "late_share": {k: round(v, 5) for k, v in share.items()},
        "window_p99_ms": {"median": round(statistics.median(p99), 3), "max": round(max(p99), 3)},
        "lateness_max_ms": round(max(worst), 3),
        "slipped_ticks": r1["slipped_ticks"] - r0["slipped_ticks"],
        "overruns": r1["overruns"] - r0["overruns"],
        "tick_ms": r1["tick_ms"]["mean"] if r1["tick_ms"] else None,
        "priority": r1.get("priority"),
        "server_priority": args.server_priority,
        "engine": s1.get("engine", "python"),
        "hogs": len(hogs),
        "viewer": args.viewer,
        "seconds": round(w1 - w0, 2),
        "cpus": os.cpu_count(),
        "loadavg_before": LOAD_BEFORE,
    }


LOAD_BEFORE = [round(x, 2) for x in os.getloadavg()]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=30.0, help="measurement [s]")
    p.add_argument("--warmup", type=float, default=3.0, help="time with the hogs before measuring [s]")
    p.add_argument("--quick", action="store_true", help="short run: 5 s, 1 s warm-up")
    p.add_argument("--no-hog", dest="hog", action="store_false", help="measure without the CPU hog")
    p.add_argument("--no-viewer", dest="viewer", action="store_false", help="server without 3D viewers")
    p.add_argument(
        "--runner-priority",
        choices=["fifo", "rr", "nice", "normal"],
        default="fifo",
        help="TELESAR_RUNNER_PRIORITY",
    )
    p.add_argument(
        "--server-priority", choices=["nice", "rr", "normal"], default="nice", help="TELESAR_SERVER_PRIORITY"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    if args.quick:
        args.seconds, args.warmup = 5.0, 1.0
    r = asyncio.run(run(args))
    if args.json:
        print(json.dumps(r))
    else:
        print(
            f"rtf {r['rtf']}, lateness p99 <= {r['lateness_p99_ms']} ms (1 s windows' p99 "
            f"{r['window_p99_ms']} ms, worst tick {r['lateness_max_ms']} ms), slipped "
            f"{r['slipped_ticks']}, priority {r['priority']}, engine {r['engine']}, {r['hogs']} hog(s)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
