"""The review's load cases against a running `telesar serve` (issue 12): while each runs,
the default session's real-time factor and the worst e-stop and /api/health latencies.

Cases (each `--seconds` long, default 4 s):
- idle: nothing but the probes;
- long_step_delete: a 60 s POST .../step on a manual session, deleted 1 s later;
- telemetry_flood: 8 clients fetching the largest telemetry window allowed, back to back;
- stream_floods: 4 state streams sending 60 KiB messages as fast as they can, one sending
  a 1 MiB message, one flooding small ones;
- session_churn: sessions created and deleted back to back;
- slow_clients: 40 half-sent requests and 8 streams that never read.
Probes: an e-stop + reset of a probe session every 0.2 s, GET /api/health every 0.1 s,
the default session's sim time at the start and end (RTF = sim time / wall time), the
server's worst event-loop lag (`loop_lag_ms` of GET /api/health). `--trace FILE` runs the
server under `_looptrace.py` (the loop's stacks while it stalls).
`--repeat N` runs every case N times: per case the worst figures and every run ("runs").
Then memory: the server's resident size after `--cycles` create/delete cycles against
after the first one. `--json` prints one object {"cases": {...}, "memory": {...}}.

    python benchmarks/abuse.py --json
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
from websockets.sync.client import connect

GOAL = {"position": [0.3, -0.05, -0.26]}


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


class Probe:
    """E-stop and health latencies [ms] while a case runs, and the server's worst event-loop
    lag [ms] (GET /api/health's `loop_lag_ms`, the worst of the last second)."""

    def __init__(self, base: str, session: str) -> None:
        self.base, self.session = base, session
        self.estop: list[float] = []
        self.health: list[float] = []
        self.lag: list[float] = []
        self.stop = threading.Event()

    def _estops(self) -> None:
        with httpx.Client(base_url=self.base, timeout=60) as h:
            while not self.stop.is_set():
                t = time.perf_counter()
                r = h.post(f"/api/sessions/{self.session}/estop")
                self.estop.append((time.perf_counter() - t) * 1e3)
                assert r.status_code == 200, r.text
                h.post(f"/api/sessions/{self.session}/reset")
                self.stop.wait(0.2)

    def _healths(self) -> None:
        with httpx.Client(base_url=self.base, timeout=60) as h:
            while not self.stop.is_set():
                t = time.perf_counter()
                r = h.get("/api/health")
                self.health.append((time.perf_counter() - t) * 1e3)
                self.lag.append(float(r.json().get("loop_lag_ms", float("nan"))))
                self.stop.wait(0.1)

    def __enter__(self) -> Probe:
        self.threads = [threading.Thread(target=f, daemon=True) for f in (self._estops, self._healths)]
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(60)


def sim_time(h: httpx.Client) -> float:
    for _ in range(100):
        r = h.get("/api/sessions/default/state")
        if r.status_code == 200:
            return float(r.json()["t"])
        time.sleep(0.05)  # rate limited by the flood of the same address
    raise RuntimeError("no state")


# -- the load cases (each returns when `stop` is set) --------------------------------------------
def idle(base: str, ws: str, stop: threading.Event) -> None:
    stop.wait()


def long_step_delete(base: str, ws: str, stop: threading.Event) -> None:
    with httpx.Client(base_url=base, timeout=120) as h:
        sid = h.post("/api/sessions", json={"clock": "manual"}).json()["id"]
        t = threading.Thread(
            target=lambda: h.post(f"/api/sessions/{sid}/step", json={"seconds": 60}), daemon=True
        )
        t.start()
        stop.wait(1.0)
        h.delete(f"/api/sessions/{sid}")
        t.join(60)
        stop.wait()


def telemetry_flood(base: str, ws: str, stop: threading.Event) -> None:
    def client() -> None:
        with httpx.Client(base_url=base, timeout=60) as h:
            while not stop.is_set():
                r = h.get("/api/sessions/default/telemetry", params={"seconds": 10, "hz": 100})
                if r.status_code == 429:
                    stop.wait(0.05)

    threads = [threading.Thread(target=client, daemon=True) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def stream_floods(base: str, ws: str, stop: threading.Event) -> None:
    big = json.dumps({"hz": 30, "pad": "x" * (60 * 1024)})

    def flood(message: str) -> None:
        try:
            with connect(f"{ws}/api/sessions/default/stream?hz=60", open_timeout=10, max_size=None) as c:
                while not stop.is_set():
                    c.send(message)
        except Exception:
            pass  # closed by the server (too big) or at the end

    messages = [big] * 4 + ["x" * (1024 * 1024), json.dumps({"hz": 60})]
    threads = [threading.Thread(target=flood, args=(m,), daemon=True) for m in messages]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def session_churn(base: str, ws: str, stop: threading.Event) -> None:
    with httpx.Client(base_url=base, timeout=60) as h:
        while not stop.is_set():
            r = h.post("/api/sessions", json={})
            if r.status_code == 201:
                h.delete(f"/api/sessions/{r.json()['id']}")
            else:
                stop.wait(0.05)


def slow_clients(base: str, ws: str, stop: threading.Event) -> None:
    host, port = base.removeprefix("http://").split(":")
    socks = []
    for _ in range(40):
        s = socket.create_connection((host, int(port)))
        s.sendall(b"POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 1000\r\n")
        socks.append(s)
    readers = [connect(f"{ws}/api/sessions/default/stream?hz=60", open_timeout=10) for _ in range(8)]
    stop.wait()  # the streams are never read: their socket buffers fill
    for s in socks:
        s.close()
    for r in readers:
        r.close()


CASES: dict[str, Callable[[str, str, threading.Event], None]] = {
    "idle": idle,
    "long_step_delete": long_step_delete,
    "telemetry_flood": telemetry_flood,
    "stream_floods": stream_floods,
    "session_churn": session_churn,
    "slow_clients": slow_clients,
}


def run_case(base: str, ws: str, name: str, seconds: float, probe_session: str) -> dict[str, Any]:
    with httpx.Client(base_url=base, timeout=60) as h:
        t0, w0 = sim_time(h), time.perf_counter()
        stop = threading.Event()
        load = threading.Thread(target=CASES[name], args=(base, ws, stop), daemon=True)
        with Probe(base, probe_session) as probe:  # through the case's teardown too
            load.start()
            time.sleep(seconds)
            stop.set()
            load.join(60)
        t1, w1 = sim_time(h), time.perf_counter()
        time.sleep(1.0)  # the loop-lag window (1 s) forgets this case before the next
    return {
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "rtf": round((t1 - t0) / (w1 - w0), 3),
        "estop_max_ms": round(max(probe.estop, default=float("nan")), 1),
        "estop_p50_ms": round(statistics.median(probe.estop), 1) if probe.estop else float("nan"),
        "estop_n": len(probe.estop),
        "health_max_ms": round(max(probe.health, default=float("nan")), 1),
        "loop_lag_max_ms": round(max(probe.lag, default=float("nan")), 1),
    }


def worst(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One case's repeated runs: the worst figure of each (lowest RTF, highest latencies)
    and every run under "runs"."""
    if len(runs) == 1:
        return runs[0]
    out: dict[str, Any] = {}
    for key in runs[0]:
        values = [r[key] for r in runs]
        out[key] = min(values) if key == "rtf" else max(values)
    out["estop_p50_ms"] = round(statistics.median(r["estop_p50_ms"] for r in runs), 1)
    out["estop_n"] = sum(r["estop_n"] for r in runs)
    return {**out, "runs": runs}


def stop_server(server: subprocess.Popen[bytes], timeout: float = 20) -> dict[str, Any]:
    """SIGTERM, then SIGKILL after `timeout` [s]: how long it took [s] and the exit code
    (never leaves the server running)."""
    t = time.perf_counter()
    server.terminate()
    try:
        server.wait(timeout)
        killed = False
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()
        killed = True
    return {"seconds": round(time.perf_counter() - t, 2), "exit_code": server.returncode, "killed": killed}


def memory(base: str, pid: int, cycles: int) -> dict[str, Any]:
    with httpx.Client(base_url=base, timeout=60) as h:

        def cycle() -> None:
            sid = h.post("/api/sessions", json={}).json()["id"]
            h.delete(f"/api/sessions/{sid}")

        cycle()
        start = rss_mib(pid)
        for _ in range(cycles):
            cycle()
        end = rss_mib(pid)
    return {
        "cycles": cycles,
        "start_mib": round(start, 1),
        "end_mib": round(end, 1),
        "grown_mib": round(end - start, 1),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=4.0, help="length of each case [s]")
    p.add_argument("--cycles", type=int, default=100, help="create/delete cycles for the memory figure")
    p.add_argument("--cases", default=",".join(CASES), help="comma-separated cases")
    p.add_argument("--repeat", type=int, default=1, help="run each case this many times (all runs reported)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--server-log", metavar="FILE", help="the server's output to FILE (default: discarded)")
    p.add_argument(
        "--trace",
        metavar="FILE",
        help="run the server under benchmarks/_looptrace.py: the loop's stalled stacks to FILE (JSON)",
    )
    args = p.parse_args()
    port = _port()
    data = tempfile.mkdtemp(prefix="telesar-abuse-")
    env = {**os.environ, "TELESAR_DATA_DIR": data, "TELESAR_LOG_LEVEL": "warning"}
    cmd = [sys.executable, "-m", "telesar", "serve"]
    if args.trace:
        env["TELESAR_LOOPTRACE"] = os.path.abspath(args.trace)
        cmd = [sys.executable, os.path.join(os.path.dirname(__file__), "_looptrace.py")]
    log = open(args.server_log, "wb") if args.server_log else None  # noqa: SIM115
    out = log if log is not None else subprocess.DEVNULL
    server = subprocess.Popen(
        [*cmd, "--host", "127.0.0.1", "--port", str(port)], env=env, stdout=out, stderr=subprocess.STDOUT
    )
    base, ws = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{base}/api/health", timeout=5).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise SystemExit("server did not start")
            time.sleep(0.25)
        probe = httpx.post(f"{base}/api/sessions", json={}, timeout=60).json()["id"]
        time.sleep(1.0)  # the default session settles
        names = args.cases.split(",")
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
        for _ in range(args.repeat):
            for name in names:
                runs[name].append(run_case(base, ws, name, args.seconds, probe))
        cases = {name: worst(r) for name, r in runs.items()}
        mem = memory(base, server.pid, args.cycles)
    finally:
        stopped = stop_server(server)
        if log is not None:
            log.close()
    out = {"seconds_per_case": args.seconds, "cases": cases, "memory": mem, "shutdown": stopped}
    if args.json:
        print(json.dumps(out))
    else:
        for name, c in cases.items():
            print(
                f"{name:18s} RTF {c['rtf']:.3f}  e-stop max {c['estop_max_ms']:7.1f} ms  "
                f"health max {c['health_max_ms']:7.1f} ms  loop lag max {c['loop_lag_max_ms']:7.1f} ms"
            )
        print(
            f"memory: {mem['start_mib']} MiB -> {mem['end_mib']} MiB after {mem['cycles']} create/delete cycles"
        )
        print(
            f"shutdown: {stopped['seconds']} s, exit code {stopped['exit_code']}, killed {stopped['killed']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
