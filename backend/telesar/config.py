"""Server settings, from the environment (prefix `TELESAR_`) or the command line.

Example: `TELESAR_PORT=9000 TELESAR_VIEWER=false telesar serve`.

Access (see `telesar.api.security`): the server binds 127.0.0.1 by default. With
`TELESAR_TOKEN` set, every state-changing REST call, the state stream and the 3D viewer
need the token (`Authorization: Bearer TOKEN`, `?token=TOKEN` on a WebSocket or a page, or
the cookie a page served with a valid `?token=` sets); reads need it too unless
`TELESAR_OPEN_READS=true`. Without a token everything is open (local use).
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_data_dir() -> Path:
    """`$XDG_DATA_HOME/telesar`, i.e. `~/.local/share/telesar` by default."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base).expanduser() / "telesar"


class Settings(BaseSettings):
    """Everything the server process can be told."""

    model_config = SettingsConfigDict(env_prefix="TELESAR_", extra="ignore")

    host: str = Field(default="127.0.0.1", description="bind address of the public port")
    port: int = Field(default=8000, ge=0, le=65535, description="the public port (0: any free port)")
    data_dir: Path = Field(
        default_factory=default_data_dir,
        description="data folder: recordings in <data_dir>/recordings/ (default "
        "$XDG_DATA_HOME/telesar, i.e. ~/.local/share/telesar)",
    )
    token: str | None = Field(
        default=None,
        description="access token; when set, writes, the stream and the viewer require it "
        "(Authorization: Bearer TOKEN or ?token=TOKEN); empty = no token",
    )
    open_reads: bool = Field(default=False, description="with a token: GET requests under /api need no token")
    cors_origins: str = Field(
        default="",
        description="comma-separated origins allowed by CORS (e.g. http://localhost:5173); "
        "empty: no CORS headers (browsers allow same-origin only)",
    )
    max_body_bytes: int = Field(
        default=64 * 1024, ge=1024, le=64 * 1024 * 1024, description="largest request body [bytes] (413)"
    )
    max_frame_bytes: int = Field(
        default=64 * 1024,
        ge=1024,
        le=16 * 1024 * 1024,
        description="largest message a state-stream client may send [bytes]",
    )
    rate_limit: float = Field(
        default=200.0,
        ge=0,
        le=1e6,
        description="write requests per second per client (token bucket; 0: no limit); "
        "e-stops are never limited",
    )
    rate_burst: int = Field(default=200, ge=1, le=1_000_000, description="token bucket size [requests]")
    lease_factor: float = Field(
        default=10.0,
        gt=0,
        le=1000,
        description="a REST control lock expires after the session's operator_timeout x this "
        "factor without a write from its holder",
    )
    default_session: bool = Field(default=True, description="create a realtime session at start-up")
    viewer: bool = Field(default=True, description="start a viser viewer per session")
    max_sessions: int = Field(default=16, ge=1, le=256, description="sessions one process may hold")
    runner: Literal["shared", "per_session"] = Field(
        default="shared",
        description="shared: the stepping workers (runner_workers) step all realtime sessions; "
        "per_session: one thread each",
    )
    # -- runner (telesar.sim.runner) --
    runner_core: Literal["c", "python"] = Field(
        default="c",
        description="c: each stepping worker's 1 kHz loop runs in the compiled engine's C core "
        "without the GIL (telesar.engine.crunner; falls back to python when the engine is not "
        "built); python: the loop in Python (telesar.sim.runner.Runner, the reference)",
    )
    runner_workers: int = Field(
        default=0,
        ge=0,
        le=256,
        description="stepping workers (threads) the shared runner spreads sessions over; 0: one per core",
    )
    runner_isolation: Literal["process", "thread"] = Field(
        default="process",
        description="process: each C stepping worker's 1 kHz loop runs in a worker process of its "
        "own over memory shared with the server (a worker that dies faults only its sessions; "
        "telesar.engine.arena); thread: in a thread of the server (falls back to it when shared "
        "memory cannot be mapped)",
    )
    runner_cpus: Literal["auto", "off"] = Field(
        default="auto",
        description="auto: while the stepping workers' load fits, their C loops run on the last "
        "half of the process's CPUs and every other thread on the rest, so they do not preempt "
        "the event loop (telesar.sim.cpu_split); off: the scheduler places every thread",
    )
    runner_priority: Literal["fifo", "rr", "nice", "normal"] = Field(
        default="fifo",
        description="scheduling priority each stepping thread asks for: real-time SCHED_FIFO / "
        "SCHED_RR (falls back to nice when not permitted), nice -10, or normal",
    )
    server_priority: Literal["rr", "nice", "normal"] = Field(
        default="nice",
        description="priority the server's threads ask for at start-up (a thread holding the GIL "
        "that other processes preempt delays the runner): nice (server_nice), rr (real-time "
        "SCHED_RR 5, below the stepping threads: holds real time on a busy machine, but a "
        "CPU-bound request then takes a core from normal processes), or normal",
    )
    runner_idle_poll: bool = Field(
        default=True,
        description="while the runner runs, ask the kernel to keep idle cores polling instead of "
        "halting (PM QoS /dev/cpu_dma_latency = 0 us, needs root): a tick after the 1 ms idle "
        "wait then finds warm caches; costs power; refused quietly when not permitted",
    )
    server_nice: int = Field(
        default=-10,
        ge=-20,
        le=19,
        description='nice value of server_priority "nice" (and the fallback of "rr")',
    )
    batch_ticks: int = Field(default=4, ge=1, le=100, description="most ticks a session catches up per pass")
    max_lag_s: float = Field(
        default=0.1, gt=0, le=10, description="lag [s] beyond which a realtime session drops ticks"
    )
    switch_interval_ms: float = Field(
        default=0.5, gt=0, le=100, description="Python thread switch interval [ms] (default 5 ms)"
    )
    log_level: str = Field(default="info", description="uvicorn log level")
    # -- hardening (telesar.api.origin, .limits, .jobs) ------------------------------------------
    allowed_hosts: str = Field(
        default="",
        description="comma-separated host names the server answers to (Host header); always "
        "also 127.0.0.1, localhost, [::1] and the bind address. Other names get 421 (DNS rebinding)",
    )
    trust_proxy: bool = Field(
        default=False, description="trust X-Forwarded-For / X-Forwarded-Proto from forwarded_allow_ips"
    )
    forwarded_allow_ips: str = Field(
        default="127.0.0.1", description="proxies whose forwarded headers are trusted (with trust_proxy)"
    )
    read_rate_limit: float = Field(
        default=300.0, ge=0, le=1e6, description="read requests per second per client address (0: no limit)"
    )
    read_rate_burst: int = Field(default=600, ge=1, le=1_000_000, description="read token bucket size")
    max_connections: int = Field(
        default=200, ge=4, le=100_000, description="open connections beyond which uvicorn answers 503"
    )
    header_timeout_s: float = Field(
        default=10.0, gt=0, le=600, description="time a client has to send a request's headers [s]"
    )
    max_playback_start_s: float = Field(
        default=600.0,
        gt=0,
        le=86400,
        description="longest fast-forward [s of sim time] a played-back recording may need (409 beyond)",
    )
    shutdown_timeout_s: float = Field(
        default=2.0, gt=0, le=60, description="time open connections get to close on SIGTERM [s]"
    )
    # -- research: telemetry buffer and recording limits ---------------------------------------
    telemetry_seconds: float = Field(
        default=10.0,
        ge=0.1,
        le=3600,
        description="telemetry buffer of a new session [s] (a session may ask for up to "
        "max_telemetry_seconds); each second holds 1000 rows of ~110 numbers, ~0.9 MB",
    )
    max_telemetry_seconds: float = Field(
        default=300.0,
        gt=0,
        le=3600,
        description="longest telemetry buffer a session may ask for [s] (~0.9 MB per second "
        "per session: 300 s = ~260 MB; 3600 s = ~3.1 GB)",
    )
    max_recording_seconds: float = Field(
        default=3600.0,
        gt=0,
        le=7 * 24 * 3600,
        description="a recording stops (with a `limit` event saying why) after this much sim time [s]",
    )
    max_recording_bytes: int = Field(
        default=2 * 1024**3,
        ge=64 * 1024,
        le=1024**4,
        description="a recording stops (with a `limit` event saying why) at this file size [bytes]",
    )

    @field_validator("token")
    @classmethod
    def _empty_token_is_none(cls, v: str | None) -> str | None:
        if v is None or not v.strip():
            return None
        if len(v) > 4096 or not all("!" <= ch <= "~" for ch in v):
            raise ValueError("token: at most 4096 printable ASCII characters, no spaces")
        return v

    @property
    def origins(self) -> list[str]:
        """`cors_origins` as a list."""
        return [o.strip() for o in self.cors_origins.split(",") if o.strip()]

    @property
    def hosts(self) -> set[str]:
        """Host names (lower case, no port) the server answers to."""
        names = {"127.0.0.1", "localhost", "[::1]", "::1"}
        if self.host not in ("0.0.0.0", "::", ""):
            names.add(self.host.lower())
        names.update(h.strip().lower() for h in self.allowed_hosts.split(",") if h.strip())
        return names

    @property
    def recordings_dir(self) -> Path:
        return Path(self.data_dir).expanduser() / "recordings"


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings (read once from the environment)."""
    return Settings()
