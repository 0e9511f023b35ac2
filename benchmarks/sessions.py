"""How many realtime sessions one server holds at 1 kHz, and how fast a manual session
steps through REST.

Starts `telesar serve` on 127.0.0.1 (a free port) in a subprocess and searches for the
most realtime sessions that all stay within p99 tick lateness <= `--threshold` ms
(default 2 ms) and RTF >= `--min-rtf` (default 0.99) over `--seconds` s (default 30),
each with a /stream WebSocket client at 30 Hz: counts double (1, 2, 4, ...) until one
fails or `--max` is reached, then bisect. Sessions are added and deleted on the same
server between trials; each trial waits `--warmup` s before measuring.

Per trial and session: RTF = simulated time / wall time over the whole measurement (from
the session's `t`, over the time between the arrivals of its first and last state
replies); p99 lateness over the measurement = the smallest step of the
runner's lateness ladder (0, 0.25, 0.5, 1, 1.5, 2, 3, 5, ... ms) that at most 1 % of its
ticks exceeded (exact to the step, from the runner's cumulative `late_ticks`); a session
holds when at most 1 % of its ticks were more than `--threshold` ms late. The trial's
figures are the worst session's; `window_p99_ms` gives the worst session's median and
worst 1 s window p99 (sampled once per second) beside them.

Figures (`--json` prints one JSON object):
- `sessions`: the most sessions that held (server without viewers);
- `sessions_with_viewer`: the same, each session also with a connected viser viewer (a
  WebSocket client of /viewer/{id}, frames counted; the server sends 30 fps);
- a trial holds only if every stream client also got at least `--min-rate` (default 0.9)
  of its rate and every viewer that share of 30 fps; `viewer_stalls` counts the connected
  viewers the server reports getting no frames (/api/health);
- `rest_step_rtf`: simulated seconds per wall second of POST /step on a manual session,
  through a server whose default session runs in real time beside it.
Each trial also prints `loop_cpu_ms_per_frame` (CPU of the server's event-loop thread per
frame its clients got), `server_cpu_cores` (the server's CPU time, its worker processes' included, over wall
time; `worker_processes_cpu_cores` theirs alone), `pss_mib` (proportional set size of the
server and of its worker processes) and
`client_errors` (connections that failed or ended). Sessions use the compiled engine when
the server offers it (`engine` on POST
/api/sessions), else the server's default; `engine` in the output says which. `idle`
says what the server's idle cores do (`/api/health`; `--idle-poll off` lets them halt).

    python benchmarks/sessions.py [--json] [--quick] [--only sessions|viewer|rest] [--idle-poll off]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import httpx
from websockets.asyncio.client import connect

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))
from viser_wire import SUBPROTOCOL, camera_message, encode

from _server import HOST, Server, engine_options, free_port, late_share, p99_bound, telesar_env
from telesar.sim.runner import LATE_LADDER_MS

#: The frame rate a session's viewer sends (telesar.viz.viewer.ViewerOptions.fps) [Hz].
VIEWER_FPS = 30.0


class Counter:
    """A WebSocket client that counts the frames it receives (without parsing them)."""

    def __init__(self, url: str, viser: bool = False) -> None:
        self.url, self.viser = url, viser
        self.frames = 0
        self.error: str | None = None  # why the connection ended, if it did
        self.task = asyncio.create_task(self.run())

    async def run(self) -> None:
        protocols = [SUBPROTOCOL] if self.viser else None
        try:
            async with connect(self.url, max_size=None, compression=None, subprotocols=protocols) as ws:  # type: ignore[arg-type]
                if self.viser:  # a connection becomes a viser client once it sends its camera
                    await ws.send(encode(camera_message((2.0, 0.0, 0.5))))
                async for _ in ws:
                    self.frames += 1
            self.error = "closed by the server"
        except Exception as exc:  # counted in the trial (`client_errors`), not lost in a task
            self.error = repr(exc)[:200]

    async def close(self) -> None:
        self.task.cancel()
        await asyncio.gather(self.task, return_exceptions=True)


class Fleet:
    """Realtime sessions on one server, each with its clients."""

    def __init__(
        self,
        client: httpx.AsyncClient,
        port: int,
        viewer: bool,
        extra: dict[str, Any],
        threshold: float,
        pid: int | None = None,
    ) -> None:
        self.client, self.port, self.viewer, self.extra = client, port, viewer, extra
        self.pid = pid  # the server's process (its CPU time is read from /proc), if known
        self.threshold = threshold  # [ms], a step of the runner's lateness ladder
        self.ids: list[str] = []
        self.clients: dict[str, list[Counter]] = {}
        self.engine: str | None = None

    async def resize(self, n: int, hz: float) -> None:
        while len(self.ids) > n:
            sid = self.ids.pop()
            for c in self.clients.pop(sid):
                await c.close()
            (await self.client.delete(f"/api/sessions/{sid}")).raise_for_status()
        while len(self.ids) < n:
            body = {"clock": "realtime", "seed": len(self.ids), **self.extra}
            r = await self.client.post("/api/sessions", json=body)
            r.raise_for_status()
            sid = r.json()["id"]
            self.ids.append(sid)
            ws = f"ws://{HOST}:{self.port}"
            clients = [Counter(f"{ws}/api/sessions/{sid}/stream?hz={hz:g}")]
            if self.viewer:
                clients.append(Counter(f"{ws}/viewer/{sid}", viser=True))
            self.clients[sid] = clients
        # A client an overloaded trial dropped is connected again: each trial measures its
        # sessions with live clients (else a trial after a failed one fails for its dead ones).
        for clients in self.clients.values():
            for i, c in enumerate(clients):
                if c.task.done():
                    clients[i] = Counter(c.url, c.viser)

    async def states(self) -> list[dict[str, Any]]:
        return [s for s, _ in await self.stamped()]

    async def stamped(self) -> list[tuple[dict[str, Any], float]]:
        """Each session's state with the time [s] its reply arrived (each its own: the
        replies of many sessions arrive over some milliseconds)."""

        async def one(sid: str) -> tuple[dict[str, Any], float]:
            r = await self.client.get(f"/api/sessions/{sid}/state")
            return r.json(), time.monotonic()

        return list(await asyncio.gather(*(one(i) for i in self.ids)))

    def cpu_s(self) -> tuple[float, float, float] | None:
        """CPU time [s] of the server's main thread (its event loop), of the whole process
        and of its child processes (the stepping workers' processes, settings.
        runner_isolation), or None where /proc does not tell."""
        if self.pid is None:
            return None
        try:

            def read(path: str) -> float:
                f = Path(path).read_text().rsplit(")", 1)[1].split()
                return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")

            kids = 0.0
            for c in self.children():
                with contextlib.suppress(OSError):  # a child that ended meanwhile
                    kids += read(f"/proc/{c}/stat")
            return read(f"/proc/{self.pid}/task/{self.pid}/stat"), read(f"/proc/{self.pid}/stat"), kids
        except (OSError, ValueError, IndexError):
            return None

    def children(self) -> set[str]:
        """Pids of the server's child processes (its worker processes)."""
        out: set[str] = set()
        if self.pid is None:
            return out
        with contextlib.suppress(OSError):
            for task in Path(f"/proc/{self.pid}/task").iterdir():
                with contextlib.suppress(OSError):  # a thread that ended meanwhile
                    out.update((task / "children").read_text().split())
        return out

    def pss_mib(self) -> dict[str, float] | None:
        """Proportional set size [MiB] of the server and of its worker processes together
        (pages they share, the shared region's among them, counted once)."""
        if self.pid is None:
            return None

        def pss(pid: str) -> float:
            for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
                if line.startswith("Pss:"):
                    return int(line.split()[1]) / 1024
            return 0.0

        try:
            kids = sum(pss(c) for c in self.children())
            return {"server": round(pss(str(self.pid)), 1), "worker_processes": round(kids, 1)}
        except (OSError, ValueError):
            return None

    async def measure(self, seconds: float) -> dict[str, Any]:
        cpu0 = self.cpu_s()
        first = await self.stamped()
        s0, w0 = [s for s, _ in first], time.monotonic()
        self.engine = s0[0].get("engine", "python")
        f0 = {sid: [c.frames for c in cs] for sid, cs in self.clients.items()}
        p99: list[list[float]] = [[] for _ in self.ids]
        for _ in range(max(1, round(seconds))):
            await asyncio.sleep(1.0)
            for i, st in enumerate(await self.states()):
                late = st["runner"]["lateness_ms"]
                p99[i].append(late["p99"] if late else float("inf"))
        last = await self.stamped()
        s1, w1 = [s for s, _ in last], time.monotonic()
        wall = w1 - w0
        # Per session: sim time over the wall time between its own two replies.
        rtf = [(b["t"] - a["t"]) / (wb - wa) for (a, wa), (b, wb) in zip(first, last, strict=True)]
        rates = [
            [(c.frames - f) / wall for c, f in zip(cs, f0[sid], strict=True)]
            for sid, cs in self.clients.items()
        ]
        health = (await self.client.get("/api/health")).json()
        shares = [
            late_share(
                a["runner"]["late_ticks"],
                b["runner"]["late_ticks"],
                b["runner"]["ticks"] - a["runner"]["ticks"],
            )
            for a, b in zip(s0, s1, strict=True)
        ]
        key = f"{self.threshold:g}"
        out: dict[str, Any] = {
            "sessions": len(self.ids),
            "p99_lateness_ms": max(p99_bound(sh) for sh in shares),
            f"max_share_late_{key}ms": round(max(sh[key] for sh in shares), 5),
            "window_p99_ms": {
                "median": round(max(statistics.median(p) for p in p99), 3),
                "max": round(max(max(p) for p in p99), 3),
            },
            "min_rtf": round(min(rtf), 4),
            "slipped_ticks": sum(
                b["runner"]["slipped_ticks"] - a["runner"]["slipped_ticks"]
                for a, b in zip(s0, s1, strict=True)
            ),
            "tick_ms": round(statistics.mean(s["runner"]["tick_ms"]["mean"] for s in s1), 4),
            "min_stream_hz": round(min(r[0] for r in rates), 2),
            "runner_load": health["runner_load"],
            "priority": s1[0]["runner"].get("priority"),
        }
        if self.viewer:
            out["min_viewer_fps"] = round(min(r[1] for r in rates), 2)
            # Connected viewers the server sees getting no frames (telesar.viz.liveness).
            out["viewer_stalls"] = len(health.get("viewer_stalls", []))
        errors = [c.error for cs in self.clients.values() for c in cs if c.error is not None]
        out["client_errors"] = len(errors)
        if errors:
            out["client_error"] = errors[0]
        cpu1 = self.cpu_s()
        if cpu0 is not None and cpu1 is not None:
            frames = sum(
                c.frames - f for sid, cs in self.clients.items() for c, f in zip(cs, f0[sid], strict=True)
            )
            # The loop's CPU per frame sent (stream and viewer frames; the loop also answers
            # the state reads of this benchmark), and the server's share of the machine.
            out["loop_cpu_ms_per_frame"] = round((cpu1[0] - cpu0[0]) * 1e3 / max(frames, 1), 3)
            out["server_cpu_cores"] = round((cpu1[1] + cpu1[2] - cpu0[1] - cpu0[2]) / wall, 3)
            out["worker_processes_cpu_cores"] = round((cpu1[2] - cpu0[2]) / wall, 3)
        mem = self.pss_mib()
        if mem is not None:
            out["pss_mib"] = mem
        return out


async def sweep(args: argparse.Namespace, viewer: bool) -> dict[str, Any]:
    """The most sessions that hold, by doubling then bisection."""
    port = free_port()
    server = Server(
        port,
        telesar_env(
            default_session="false",
            viewer=str(viewer).lower(),
            max_sessions=str(args.max + 1),
            rate_limit="0",
            server_priority=args.server_priority,
            runner_idle_poll=str(args.idle_poll == "on").lower(),
        ),
        args.server_log,
    )
    trials: list[dict[str, Any]] = []
    idle = None
    try:
        # Idle connections expire before the server's keep-alive (5 s) closes them: no
        # request goes out on a connection the server is closing.
        limits = httpx.Limits(keepalive_expiry=2.0)
        async with httpx.AsyncClient(base_url=f"http://{HOST}:{port}", timeout=120, limits=limits) as client:
            await server.wait_up(client)
            idle = (await client.get("/api/health")).json().get("idle")  # what idle cores do
            fleet = Fleet(client, port, viewer, await engine_options(client), args.threshold, server.pid)
            good, bad, n = 0, args.max + 1, 1
            started = time.monotonic()
            while bad - good > 1 and time.monotonic() - started < args.timeout:
                await fleet.resize(n, args.hz)
                await asyncio.sleep(args.warmup)
                limit = args.trial_timeout if args.trial_timeout > 0 else 3 * args.seconds + 60
                try:
                    # An overloaded server answers slowly: one trial took 11 min at 64 sessions.
                    trial = await asyncio.wait_for(fleet.measure(args.seconds), limit)
                except (
                    httpx.HTTPError,
                    TimeoutError,
                ) as exc:  # the server could not answer in time: not held
                    trial = {
                        "sessions": n,
                        "error": repr(exc),
                        f"max_share_late_{args.threshold:g}ms": 1.0,
                        "min_rtf": 0.0,
                    }
                late = trial[f"max_share_late_{args.threshold:g}ms"]
                # A session holds only if its clients also get their frames: a stream (and
                # a viewer) that falls below --min-rate of its rate is not a 30 Hz client.
                rates_ok = trial.get("min_stream_hz", 0.0) >= args.min_rate * args.hz and (
                    not viewer or trial.get("min_viewer_fps", 0.0) >= args.min_rate * VIEWER_FPS
                )
                trial["held"] = late <= 0.01 and trial["min_rtf"] >= args.min_rtf and rates_ok
                trials.append(trial)
                if not args.json:
                    print(f"  viewer={viewer} {json.dumps(trial)}", flush=True)
                else:
                    print(f"  viewer={viewer} {json.dumps(trial)}", file=sys.stderr, flush=True)
                if trial["held"]:
                    good = n
                    n = min(2 * n, args.max) if bad > args.max else (good + bad) // 2
                else:
                    bad = n
                    n = (good + bad) // 2
                if n in (good, bad):
                    break
            await fleet.resize(0, args.hz)
    finally:
        server.stop()
    return {"sessions": good, "engine": fleet.engine, "idle": idle, "trials": trials}


async def rest_step(args: argparse.Namespace) -> dict[str, Any]:
    """Sim seconds per wall second of POST /step on a manual session, default session live."""
    port = free_port()
    server = Server(
        port, telesar_env(default_session="true", rate_limit="0", server_priority=args.server_priority)
    )
    try:
        async with httpx.AsyncClient(base_url=f"http://{HOST}:{port}", timeout=600) as client:
            await server.wait_up(client)
            extra = await engine_options(client)
            r = await client.post("/api/sessions", json={"clock": "manual", **extra})
            r.raise_for_status()
            sid = r.json()["id"]
            await client.post(f"/api/sessions/{sid}/step", json={"seconds": 0.1})  # warm up
            t0 = (await client.get(f"/api/sessions/{sid}/state")).json()["t"]
            w0 = time.monotonic()
            for _ in range(args.steps):
                (
                    await client.post(f"/api/sessions/{sid}/step", json={"seconds": args.step_seconds})
                ).raise_for_status()
            wall = time.monotonic() - w0
            state = (await client.get(f"/api/sessions/{sid}/state")).json()
            default = (await client.get("/api/sessions/default/state")).json()["runner"]
    finally:
        server.stop()
    return {
        "rest_step_rtf": round((state["t"] - t0) / wall, 3),
        "simulated_s": round(state["t"] - t0, 3),
        "wall_s": round(wall, 3),
        "engine": state.get("engine", "python"),
        "default_session_rtf": default["rtf"],
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hz", type=float, default=30.0, help="stream rate of each session's client [Hz]")
    p.add_argument(
        "--threshold", type=float, default=2.0, help="p99 lateness limit [ms], a step of the runner's ladder"
    )
    p.add_argument("--min-rtf", type=float, default=0.99, help="real-time factor every session must hold")
    p.add_argument(
        "--min-rate",
        type=float,
        default=0.9,
        help="share of the asked stream rate (and of the viewer's 30 fps) every client must get",
    )
    p.add_argument("--max", type=int, default=64, help="most sessions to try")
    p.add_argument("--warmup", type=float, default=3.0, help="settling time per trial [s]")
    p.add_argument("--seconds", type=float, default=30.0, help="measurement per trial [s]")
    p.add_argument("--timeout", type=float, default=900.0, help="start no trial of a sweep after [s]")
    p.add_argument(
        "--trial-timeout",
        type=float,
        default=0.0,
        help="a trial's measurement that takes longer [s] is not held (0: 3 x --seconds + 60)",
    )
    p.add_argument("--steps", type=int, default=3, help="POST /step requests for rest_step_rtf")
    p.add_argument("--step-seconds", type=float, default=10.0, help="simulated seconds per POST /step")
    p.add_argument(
        "--server-priority", choices=["nice", "rr", "normal"], default="nice", help="TELESAR_SERVER_PRIORITY"
    )
    p.add_argument(
        "--idle-poll",
        choices=["on", "off"],
        default="on",
        help="TELESAR_RUNNER_IDLE_POLL: idle cores poll (the server's default) or halt",
    )
    p.add_argument("--only", choices=["sessions", "viewer", "rest"], help="measure one figure only")
    p.add_argument("--quick", action="store_true", help="short run: 3 s trials, 1 s warm-up, <= 16 sessions")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--server-log", type=Path, default=None, help="write the server's output to this file")
    args = p.parse_args()
    if args.threshold not in LATE_LADDER_MS:
        p.error(f"--threshold: {args.threshold:g} ms is not a step of the runner's ladder {LATE_LADDER_MS}")
    if args.quick:
        args.seconds, args.warmup, args.max = 3.0, 1.0, min(args.max, 16)
        args.steps, args.step_seconds = 1, 3.0
    load_before = [round(x, 2) for x in os.getloadavg()]
    result: dict[str, Any] = {"cpus": os.cpu_count(), "loadavg_before": load_before}
    if args.only in (None, "sessions"):
        r = asyncio.run(sweep(args, viewer=False))
        result.update(sessions=r["sessions"], engine=r["engine"], idle=r["idle"], sessions_trials=r["trials"])
    if args.only in (None, "viewer"):
        r = asyncio.run(sweep(args, viewer=True))
        result.update(
            sessions_with_viewer=r["sessions"], engine=r["engine"], idle=r["idle"], viewer_trials=r["trials"]
        )
    if args.only in (None, "rest"):
        result.update(asyncio.run(rest_step(args)))
    result.update(
        threshold_ms=args.threshold,
        server_priority=args.server_priority,
        idle_poll=args.idle_poll,
        min_rtf=args.min_rtf,
        min_rate=args.min_rate,
        seconds=args.seconds,
        stream_hz=args.hz,
        quick=args.quick,
    )
    if args.json:
        print(json.dumps(result))
    else:
        for key in ("sessions", "sessions_with_viewer", "rest_step_rtf", "engine"):
            if key in result:
                print(f"{key}: {result[key]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
