"""Load test of one server process: sessions, stream clients, churn; errors and memory.

Starts `telesar serve` on 127.0.0.1 (a free port, no default session, a temporary data
folder) in a subprocess, creates `--sessions` realtime sessions (default 8) and connects
`--clients` state-stream clients to each (default 2, at 30 Hz); the first client of each
session drives it (operator goals at 20 Hz, a 2 cm circle: it holds the control lock). Beside
them `--churn` clients (default 2) connect a stream, read two frames and disconnect, in a
loop, each followed by a REST read (GET .../state) and a `--churn-pause` (0.1 s). After `--seconds` s (default 60) it
reports: HTTP responses >= 500, error frames, unexpected closes and server log errors
(all must be 0), frames per client, churn cycles, the server's resident memory (RSS from
/proc/PID/status, sampled every 0.5 s; growth = end - the value after a warm-up of 20 % of
the run, at most 10 s; must stay within `--rss-bound-mb`, default 48 MiB), and every
session's runner statistics (real-time factor, overruns, slipped ticks, lateness, tick
cost). Talks only to 127.0.0.1 and stops the server at the end; the whole run is bounded
(`--seconds` + 120 s at most).

    python benchmarks/load.py [--seconds 60] [--sessions 8] [--viewer] [--json]

The sim is Python-bound (~0.2-0.4 ms per tick), so on a 2-core machine 8 realtime
sessions run below real time: the real-time factors are reported, not judged.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

from _server import HOST, Server, free_port

#: Lines in the server's log that count as server errors.
LOG_ERRORS = ("Traceback", "ERROR", "Exception in ASGI")


def rss_mb(pid: int) -> float | None:
    """Resident set size of `pid` [MiB] (None once it has exited)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class Stats:
    """Counters shared by the clients."""

    def __init__(self) -> None:
        self.http = 0
        self.http_5xx: list[str] = []
        self.error_frames: list[str] = []
        self.unexpected_closes: list[str] = []
        self.churn_cycles = 0
        self.goals = 0


class StreamClient:
    """A /stream client at `hz`; the driver also sends operator goals at 20 Hz."""

    def __init__(self, url: str, sid: str, stats: Stats, drive: bool) -> None:
        self.url, self.sid, self.stats, self.drive = url, sid, stats, drive
        self.frames = 0
        self.first: dict[str, Any] | None = None
        self.stopping = False

    async def run(self) -> None:
        try:
            async with connect(self.url, max_size=None, open_timeout=30) as ws:
                driver = asyncio.create_task(self._drive(ws)) if self.drive else None
                try:
                    async for raw in ws:
                        text = raw if isinstance(raw, str) else raw.decode("utf-8", "replace")
                        self.frames += 1
                        if self.first is None or self.frames % 30 == 0:
                            msg = json.loads(text)
                            if msg.get("type") == "error":
                                self.stats.error_frames.append(f"{self.sid}: {text[:200]}")
                            elif self.first is None:
                                self.first = msg
                        elif text.startswith('{"type":"error"'):
                            self.stats.error_frames.append(f"{self.sid}: {text[:200]}")
                finally:
                    if driver is not None:
                        driver.cancel()
                        await asyncio.gather(driver, return_exceptions=True)
        except (ConnectionClosed, OSError) as exc:
            if not self.stopping:
                self.stats.unexpected_closes.append(f"{self.sid}: {exc!r}")

    async def _drive(self, ws: ClientConnection) -> None:
        while self.first is None:
            await asyncio.sleep(0.01)
        centre = self.first["operator"]["goal"]["position"]
        k = 0
        while True:
            a = 2 * math.pi * k / 40  # a 2 cm circle in 2 s
            goal = [centre[0], centre[1] + 0.02 * math.cos(a) - 0.02, centre[2] + 0.02 * math.sin(a)]
            await ws.send(json.dumps({"operator": {"position": goal}}))
            self.stats.goals += 1
            k += 1
            await asyncio.sleep(0.05)


async def churn(
    base_ws: str, client: httpx.AsyncClient, ids: list[str], stats: Stats, offset: int, pause: float
) -> None:
    """Connect, read two frames, disconnect, read the state over REST, wait `pause` [s];
    forever, over the sessions in turn."""
    i = offset
    while True:
        await asyncio.sleep(pause)
        sid = ids[i % len(ids)]
        i += 1
        try:
            async with connect(f"{base_ws}/api/sessions/{sid}/stream?hz=60", open_timeout=30) as ws:
                for _ in range(2):
                    text = await asyncio.wait_for(ws.recv(), 10)
                    if str(text).startswith('{"type":"error"'):
                        stats.error_frames.append(f"churn {sid}: {str(text)[:200]}")
        except (ConnectionClosed, OSError, TimeoutError) as exc:
            stats.unexpected_closes.append(f"churn {sid}: {exc!r}")
        r = await client.get(f"/api/sessions/{sid}/state")
        stats.http += 1
        if r.status_code >= 500:
            stats.http_5xx.append(f"GET state {r.status_code}")
        stats.churn_cycles += 1


async def sample_rss(pid: int, out: list[tuple[float, float]], t0: float) -> None:
    while True:
        v = rss_mb(pid)
        if v is not None:
            out.append((time.monotonic() - t0, v))
        await asyncio.sleep(0.5)


def _summary(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    return {
        "min": round(min(values), 4),
        "median": round(statistics.median(values), 4),
        "max": round(max(values), 4),
    }


async def run(
    seconds: float = 60.0,
    sessions: int = 8,
    clients: int = 2,
    churners: int = 2,
    hz: float = 30.0,
    viewer: bool = False,
    rss_bound_mb: float = 48.0,
    churn_pause: float = 0.1,
    drive: bool = True,
) -> dict[str, Any]:
    """Run the load and return the report (see the module notes)."""
    port = free_port()
    base, base_ws = f"http://{HOST}:{port}", f"ws://{HOST}:{port}"
    stats = Stats()
    tmp = tempfile.TemporaryDirectory(prefix="telesar-load-")
    log_path = Path(tmp.name) / "server.log"
    server = Server(
        port,
        {
            "TELESAR_DEFAULT_SESSION": "false",
            "TELESAR_VIEWER": "true" if viewer else "false",
            "TELESAR_DATA_DIR": tmp.name,
            "TELESAR_LOG_LEVEL": "warning",
            "TELESAR_MAX_SESSIONS": "64",
        },
        log_path,
    )
    streams: list[StreamClient] = []
    tasks: list[asyncio.Task[None]] = []
    rss: list[tuple[float, float]] = []
    report: dict[str, Any] = {}
    try:
        async with httpx.AsyncClient(base_url=base, timeout=60) as client:
            await server.wait_up(client, timeout=90)
            t0 = time.monotonic()
            tasks.append(asyncio.create_task(sample_rss(server.pid, rss, t0)))
            ids: list[str] = []
            for i in range(sessions):
                r = await client.post("/api/sessions", json={"clock": "realtime", "seed": i})
                stats.http += 1
                if r.status_code != 201:
                    raise RuntimeError(f"create session: {r.status_code} {r.text}")
                ids.append(r.json()["id"])
            created = time.monotonic() - t0
            for sid in ids:
                for c in range(clients):
                    s = StreamClient(
                        f"{base_ws}/api/sessions/{sid}/stream?hz={hz:g}&client=load-{sid}-{c}",
                        sid,
                        stats,
                        drive=drive and c == 0,
                    )
                    streams.append(s)
                    tasks.append(asyncio.create_task(s.run()))
            for k in range(churners):
                tasks.append(asyncio.create_task(churn(base_ws, client, ids, stats, k, churn_pause)))
            start = time.monotonic()
            warmup = min(10.0, 0.2 * seconds)
            await asyncio.sleep(warmup)
            baseline = rss_mb(server.pid) or 0.0
            frames0 = [s.frames for s in streams]
            await asyncio.sleep(max(0.0, seconds - warmup))
            elapsed = time.monotonic() - start
            measured = elapsed - warmup
            frames = [s.frames - f for s, f in zip(streams, frames0, strict=True)]
            states = []
            for sid in ids:
                r = await client.get(f"/api/sessions/{sid}/state")
                stats.http += 1
                if r.status_code >= 500:
                    stats.http_5xx.append(f"GET state {r.status_code}")
                states.append(r.json() if r.status_code == 200 else {})
            health = (await client.get("/api/health")).json()
            end_rss = rss_mb(server.pid) or 0.0
            for s in streams:
                s.stopping = True
            runner = {sid: st.get("runner") for sid, st in zip(ids, states, strict=True)}
            rtfs = [r["rtf"] for r in runner.values() if r and r.get("rtf") is not None]
            drivers = [st.get("driver") for st in states]
            peak = max((v for _, v in rss), default=end_rss)
            report = {
                "seconds": round(elapsed, 2),
                "sessions": sessions,
                "clients_per_session": clients,
                "stream_hz": hz,
                "viewer": viewer,
                "cpus": os.cpu_count(),
                "session_create_s": round(created, 2),
                "frames_per_client_hz": _summary([f / measured for f in frames]),
                "goals_sent": stats.goals,
                "churn_cycles": stats.churn_cycles,
                "churn_pause_s": churn_pause,
                "http_requests": stats.http,
                "http_5xx": len(stats.http_5xx),
                "error_frames": len(stats.error_frames),
                "unexpected_closes": len(stats.unexpected_closes),
                "drivers_held": sum(1 for d in drivers if d),
                "drive": drive,
                "rss_mb": {
                    "start": round(rss[0][1], 1) if rss else None,
                    "baseline": round(baseline, 1),
                    "peak": round(peak, 1),
                    "end": round(end_rss, 1),
                    "growth": round(end_rss - baseline, 1),
                    "bound": rss_bound_mb,
                    "every_5s": [round(v, 1) for _, v in rss[::10]],  # sampled every 0.5 s
                },
                "runner_load": health.get("runner_load"),
                "rtf": _summary(rtfs),
                "runner": runner,
                "samples": [s for s in (stats.http_5xx + stats.error_frames + stats.unexpected_closes)[:10]],
            }
    finally:
        for s in streams:
            s.stopping = True
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        code = await asyncio.to_thread(server.stop)
        log = log_path.read_text(errors="replace") if log_path.exists() else ""
        tmp.cleanup()
    errors = [line for line in log.splitlines() if any(m in line for m in LOG_ERRORS)]
    report["server_log_errors"] = len(errors)
    report["server_log_samples"] = errors[:10]
    report["server_exit_code"] = code
    report["ok"] = bool(
        report.get("http_5xx") == 0
        and report.get("error_frames") == 0
        and report.get("unexpected_closes") == 0
        and not errors
        and report.get("rss_mb", {}).get("growth", math.inf) <= rss_bound_mb
        and all(report.get("runner", {}).values())
        and len(report.get("runner", {})) == sessions
    )
    return report


def _print(r: dict[str, Any]) -> None:
    m = r["rss_mb"]
    print(
        f"{r['sessions']} sessions x {r['clients_per_session']} streams at {r['stream_hz']:g} Hz "
        f"(+ churn), {r['seconds']} s, viewer {r['viewer']}, {r['cpus']} CPUs"
    )
    print(
        f"  errors: http 5xx {r['http_5xx']}, error frames {r['error_frames']}, unexpected closes "
        f"{r['unexpected_closes']}, server log {r['server_log_errors']}"
    )
    print(
        f"  streams: {r['frames_per_client_hz']} frames/s per client; goals sent {r['goals_sent']}; "
        f"churn cycles {r['churn_cycles']}; drivers {r['drivers_held']}/{r['sessions']}"
    )
    print(
        f"  RSS [MiB]: start {m['start']}, after warm-up {m['baseline']}, peak {m['peak']}, end {m['end']}, "
        f"growth {m['growth']} (bound {m['bound']})"
    )
    print(f"  runner load {r['runner_load']}, rtf {r['rtf']}")
    for sid, st in r["runner"].items():
        if st:
            print(
                f"    {sid}: rtf {st['rtf']}, ticks {st['ticks']}, overruns {st['overruns']}, "
                f"slipped {st['slipped_ticks']}, lateness {st['lateness_ms']}, tick {st['tick_ms']}"
            )
    print("  => OK" if r["ok"] else f"  => FAILED {r['samples'] + r['server_log_samples']}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=60.0, help="length of the run [s]")
    p.add_argument("--sessions", type=int, default=8)
    p.add_argument("--clients", type=int, default=2, help="stream clients per session")
    p.add_argument("--churn", type=int, default=2, help="clients that connect and disconnect in a loop")
    p.add_argument("--churn-pause", type=float, default=0.1, help="pause between churn cycles [s]")
    p.add_argument("--hz", type=float, default=30.0, help="stream rate [Hz]")
    p.add_argument("--viewer", action="store_true", help="also run a viser viewer per session")
    p.add_argument("--rss-bound-mb", type=float, default=48.0, help="allowed RSS growth [MiB]")
    p.add_argument("--no-drive", action="store_true", help="no client sends operator goals")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args()
    coro = run(
        a.seconds,
        a.sessions,
        a.clients,
        a.churn,
        a.hz,
        a.viewer,
        a.rss_bound_mb,
        a.churn_pause,
        not a.no_drive,
    )
    report = asyncio.run(asyncio.wait_for(coro, a.seconds + 120))
    if a.json:
        print(json.dumps(report))
    else:
        _print(report)
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
