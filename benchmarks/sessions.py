"""How many realtime sessions one server process holds at 1 kHz.

Starts `telesar serve` on 127.0.0.1 (a free port, no default session) in a subprocess, then
adds realtime sessions one at a time, each with a "viewer": a /stream WebSocket at 30 Hz.
After each addition it waits `--warmup` s, then samples every session's runner stats once
per second for `--seconds` s. A step's figure is the worst session's p99 tick lateness
over the last second (median of the samples). The sweep stops when that passes
`--threshold` ms (default 2 ms), or at `--max` sessions; `sessions` is the last count that
stayed within it. Talks only to 127.0.0.1 and stops the server at the end.

    python benchmarks/sessions.py [--runner shared|per_session] [--viser] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
import time
from typing import Any

import httpx
from websockets.asyncio.client import connect

from _server import HOST, Server, free_port


class Viewer:
    """A /stream client at `hz` that counts frames (without parsing them)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.frames = 0
        self.task: asyncio.Task[None] | None = None

    async def run(self) -> None:
        async with connect(self.url, max_size=None) as ws:
            async for _ in ws:
                self.frames += 1

    def start(self) -> None:
        self.task = asyncio.create_task(self.run())


async def sample(client: httpx.AsyncClient, ids: list[str]) -> list[dict[str, Any]]:
    states = await asyncio.gather(*(client.get(f"/api/sessions/{i}/state") for i in ids))
    return [s.json()["runner"] for s in states]


async def sweep(args: argparse.Namespace) -> dict[str, Any]:
    port = free_port()
    base = f"http://{HOST}:{port}"
    server = Server(
        port,
        {
            "TELESAR_DEFAULT_SESSION": "false",
            "TELESAR_VIEWER": "true" if args.viser else "false",
            "TELESAR_RUNNER": args.runner,
            "TELESAR_MAX_SESSIONS": str(args.max),
            "TELESAR_LOG_LEVEL": "warning",
        },
    )
    steps: list[dict[str, Any]] = []
    viewers: list[Viewer] = []
    started = time.monotonic()
    try:
        async with httpx.AsyncClient(base_url=base, timeout=60) as client:
            await server.wait_up(client)
            ids: list[str] = []
            while len(ids) < args.max and time.monotonic() - started < args.timeout:
                r = await client.post("/api/sessions", json={"clock": "realtime", "seed": len(ids)})
                r.raise_for_status()
                sid = r.json()["id"]
                ids.append(sid)
                v = Viewer(f"ws://{HOST}:{port}/api/sessions/{sid}/stream?hz={args.hz:g}")
                v.start()
                viewers.append(v)
                await asyncio.sleep(args.warmup)
                f0 = [v.frames for v in viewers]
                t0 = time.monotonic()
                p99s: list[float] = []
                p50s: list[float] = []
                rtfs: list[float] = []
                slipped0 = sum(s["slipped_ticks"] for s in await sample(client, ids))
                for _ in range(max(1, round(args.seconds))):
                    await asyncio.sleep(1.0)
                    stats = await sample(client, ids)
                    p99s.append(max(s["lateness_ms"]["p99"] for s in stats))
                    p50s.append(max(s["lateness_ms"]["p50"] for s in stats))
                    rtfs.append(min(s["rtf"] or 0.0 for s in stats))
                dt = time.monotonic() - t0
                slipped = sum(s["slipped_ticks"] for s in stats) - slipped0
                fps = [(v.frames - f) / dt for v, f in zip(viewers, f0, strict=True)]
                tick = statistics.mean(s["tick_ms"]["mean"] for s in stats)
                health = (await client.get("/api/health")).json()
                step = {
                    "sessions": len(ids),
                    "p99_lateness_ms": round(statistics.median(p99s), 3),
                    "p50_lateness_ms": round(statistics.median(p50s), 3),
                    "min_rtf": round(min(rtfs), 4),
                    "slipped_ticks": slipped,
                    "tick_ms": round(tick, 4),
                    "min_stream_hz": round(min(fps), 2),
                    "runner_load": health["runner_load"],
                }
                steps.append(step)
                if not args.json:
                    print(
                        f"{step['sessions']:3d} sessions: p99 lateness {step['p99_lateness_ms']:7.3f} ms, "
                        f"p50 {step['p50_lateness_ms']:7.3f} ms, min rtf {step['min_rtf']:.3f}, "
                        f"slipped {slipped:5d}, tick {tick:.3f} ms, streams >= {min(fps):5.1f} Hz",
                        flush=True,
                    )
                if step["p99_lateness_ms"] > args.threshold:
                    break
    finally:
        for v in viewers:
            if v.task is not None:
                v.task.cancel()
        await asyncio.gather(*(v.task for v in viewers if v.task is not None), return_exceptions=True)
        server.stop(15)
    held = [s for s in steps if s["p99_lateness_ms"] <= args.threshold]
    best = held[-1] if held else None
    return {
        "sessions": best["sessions"] if best else 0,
        "p99_lateness_ms": best["p99_lateness_ms"]
        if best
        else (steps[0]["p99_lateness_ms"] if steps else None),
        "threshold_ms": args.threshold,
        "stream_hz": args.hz,
        "runner": args.runner,
        "viser": args.viser,
        "cpus": os.cpu_count(),
        "loadavg_before": LOAD_BEFORE,
        "steps": steps,
    }


LOAD_BEFORE = [round(x, 2) for x in os.getloadavg()]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runner", choices=["shared", "per_session"], default="shared")
    p.add_argument("--viser", action="store_true", help="also run a viser viewer per session")
    p.add_argument("--hz", type=float, default=30.0, help="stream rate of each viewer [Hz]")
    p.add_argument("--threshold", type=float, default=2.0, help="p99 lateness limit [ms]")
    p.add_argument("--max", type=int, default=16, help="most sessions to try")
    p.add_argument("--warmup", type=float, default=1.5, help="settling time per step [s]")
    p.add_argument("--seconds", type=float, default=3.0, help="measurement per step [s]")
    p.add_argument("--timeout", type=float, default=300.0, help="stop the sweep after [s]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    result = asyncio.run(sweep(args))
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"=> {result['sessions']} realtime session(s) at 1 kHz with a {args.hz:g} Hz stream each "
            f"within p99 lateness {args.threshold:g} ms (runner {args.runner}, viser {args.viser}, "
            f"{result['cpus']} CPUs, load before {result['loadavg_before']})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
