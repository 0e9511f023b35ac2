"""The stepping workers as processes, through `telesar serve` (issue 7): `/api/health` lists
each worker's process; a worker process that is killed faults its own sessions with how it
ended (their state says so, `runner_errors` lists it) while the other worker's session keeps
running and a new session goes to the live worker; and the worker processes end with the
server, even when it is killed. Bounded waits on progress; no speed asserted."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx
import pytest
from test_api_hardening import _until

from telesar import engine

pytestmark = pytest.mark.skipif(not engine.available(), reason=f"{engine.unavailable_reason()}")
WAIT = 90.0  # [s] bound of every wait on progress


def _get(url: str) -> Any:
    try:
        r = httpx.get(url, timeout=10)
    except httpx.HTTPError:
        return None
    return r.json() if r.status_code == 200 else None


def _parent(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state in ("Z", "X")  # dead, not yet reaped by init


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="worker processes are Linux's")
def test_a_killed_worker_faults_only_its_sessions_and_workers_end_with_the_server(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {
        **{k: v for k, v in os.environ.items() if not k.startswith("TELESAR_")},
        "TELESAR_DATA_DIR": str(tmp_path),
        "TELESAR_VIEWER": "false",
        "TELESAR_RUNNER_WORKERS": "2",
        "TELESAR_RUNNER_PRIORITY": "normal",
        "TELESAR_RUNNER_IDLE_POLL": "false",
        "TELESAR_LOG_LEVEL": "info",
    }
    url = f"http://127.0.0.1:{port}"
    with (tmp_path / "server.log").open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "telesar", "serve", "--host", "127.0.0.1", "--port", str(port)],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
    try:
        health = _until(lambda: _get(f"{url}/api/health"), "server start", WAIT)
        workers = health["workers"]
        assert [w["isolation"] for w in workers] == ["process", "process"], workers
        pids = [w["pid"] for w in workers]
        assert all(pids) and len(set(pids)) == 2 and proc.pid not in pids
        assert all(_parent(p) == proc.pid for p in pids)  # the server's own children
        with httpx.Client(base_url=url, timeout=60) as h:
            other = h.post("/api/sessions", json={}).json()["id"]
            states = {sid: h.get(f"/api/sessions/{sid}/state").json() for sid in ("default", other)}
            on = {sid: st["runner"]["worker"] for sid, st in states.items()}
            assert sorted(on.values()) == [0, 1], on  # one session per worker
            _until(
                lambda: all(h.get(f"/api/sessions/{s}/state").json()["t"] > 0.05 for s in on),
                "both step",
                WAIT,
            )
            victim = pids[on["default"]]
            os.kill(victim, signal.SIGKILL)

            def faulted() -> Any:
                st = h.get("/api/sessions/default/state").json()
                return st if st["status"] == "faulted" else None

            st = _until(faulted, "the default session reports the dead worker", WAIT)
            assert f"worker process {victim} was killed by SIGKILL" in (st["fault"] or ""), st["fault"]
            errors = h.get("/api/health").json()["runner_errors"]
            assert len(errors) == 1 and str(victim) in errors[0]
            t0 = h.get(f"/api/sessions/{other}/state").json()["t"]
            _until(
                lambda: h.get(f"/api/sessions/{other}/state").json()["t"] > t0 + 0.2,
                "the other goes on",
                WAIT,
            )
            assert h.get(f"/api/sessions/{other}/state").json()["status"] != "faulted"
            late = h.post("/api/sessions", json={}).json()["id"]  # goes to the live worker
            assert h.get(f"/api/sessions/{late}/state").json()["runner"]["worker"] == on[other]
            _until(
                lambda: h.get(f"/api/sessions/{late}/state").json()["t"] > 0.05, "a new session steps", WAIT
            )
            assert h.post("/api/sessions/default/estop", json={}).status_code == 200  # answered at once
        survivor = pids[on[other]]
        proc.kill()  # no shutdown: the worker process must not outlive the server
        proc.wait(30)
        _until(lambda: _gone(survivor), "the worker process ends with the server", timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
