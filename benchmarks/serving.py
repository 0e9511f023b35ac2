"""A `telesar serve` subprocess for the benchmarks: start it on 127.0.0.1 (a free port),
wait for /api/health, pick the compiled engine when the server offers it, and stop it.
Talks only to 127.0.0.1."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import time
from typing import Any

import httpx

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def start_server(port: int, **settings: str) -> subprocess.Popen[bytes]:
    """`telesar serve` with `TELESAR_<NAME>=value` for each keyword (e.g. viewer="false")."""
    env = dict(os.environ)
    env["TELESAR_LOG_LEVEL"] = "warning"
    env.update({f"TELESAR_{k.upper()}": v for k, v in settings.items()})
    cmd = [sys.executable, "-m", "telesar", "serve", "--host", HOST, "--port", str(port)]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop_server(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


async def wait_up(client: httpx.AsyncClient, proc: subprocess.Popen[bytes], timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode}")
        try:
            if (await client.get("/api/health")).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        await asyncio.sleep(0.2)
    raise RuntimeError("server did not start")


async def engine_options(client: httpx.AsyncClient, engine: str = "compiled") -> dict[str, Any]:
    """`{"engine": engine}` for POST /api/sessions if the server's SessionCreate accepts
    that engine, else `{}` (the server's default engine)."""
    spec = (await client.get("/openapi.json")).json()
    prop = spec.get("components", {}).get("schemas", {}).get("SessionCreate", {}).get("properties", {})
    field = prop.get("engine")
    if field is None:
        return {}
    allowed = set(field.get("enum", ()))
    for alt in field.get("anyOf", ()):
        allowed.update(alt.get("enum", ()))
        if "const" in alt:
            allowed.add(alt["const"])
    return {"engine": engine} if not allowed or engine in allowed else {}


def late_share(before: dict[str, int], after: dict[str, int], ticks: int) -> dict[str, float]:
    """Share of `ticks` that finished more than X ms late between two `late_ticks` readings
    of the runner (keys: X)."""
    return {k: (after[k] - before[k]) / max(ticks, 1) for k in after}


def p99_bound(share: dict[str, float]) -> float:
    """The smallest lateness X [ms] of the runner's ladder with at most 1 % of ticks more
    than X late: an upper bound of the p99 lateness, exact to the ladder's step."""
    for key in sorted(share, key=float):
        if share[key] <= 0.01:
            return float(key)
    return float("inf")
