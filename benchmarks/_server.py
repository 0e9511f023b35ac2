"""What the server benchmarks share: a free port on 127.0.0.1, a `telesar serve`
subprocess configured through TELESAR_* variables (inherited ones dropped, so the shell
does not change a run), waiting until it answers, and a graceful stop."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import httpx

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def telesar_env(**settings: str) -> dict[str, str]:
    """`TELESAR_<NAME>: value` for each keyword (e.g. viewer="false"), log level warning."""
    return {"TELESAR_LOG_LEVEL": "warning", **{f"TELESAR_{k.upper()}": v for k, v in settings.items()}}


class Server:
    """A `telesar serve` subprocess on HOST:`port` with `settings` (TELESAR_* names ->
    values); its output goes to `log_path` (None: discarded)."""

    def __init__(self, port: int, settings: Mapping[str, str], log_path: Path | None = None) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("TELESAR_")}
        env.update(settings)
        cmd = [sys.executable, "-m", "telesar", "serve", "--host", HOST, "--port", str(port)]
        self.port = port
        self.url = f"http://{HOST}:{port}"
        self.ws_url = f"ws://{HOST}:{port}"
        self._log: IO[bytes] | None = open(log_path, "wb") if log_path is not None else None  # noqa: SIM115
        out = self._log if self._log is not None else subprocess.DEVNULL
        self.proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)

    @property
    def pid(self) -> int:
        return self.proc.pid

    async def wait_up(self, client: httpx.AsyncClient, timeout: float = 120) -> None:
        """Until GET /api/health answers 200 (RuntimeError if the server exits or is slow)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}")
            with contextlib.suppress(httpx.HTTPError):
                if (await client.get("/api/health")).status_code == 200:
                    return
            await asyncio.sleep(0.2)
        raise RuntimeError("server did not start")

    def stop(self, timeout: float = 30) -> int:
        """SIGTERM (uvicorn shuts down gracefully: the lifespan closes sessions), then kill
        after `timeout` [s]; the exit code."""
        proc = self.proc
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._log is not None:
            self._log.close()
        return int(proc.returncode)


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
