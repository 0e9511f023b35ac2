"""Fixtures of the browser tests: a real `telesar serve` subprocess on a free port of
127.0.0.1, and Debian's headless Chromium driven by Playwright's Python API.

Chromium renders WebGL in software (SwiftShader); as root, with no GPU and no network, it
needs the flags in `CHROMIUM_ARGS`. `playwright install` cannot download browsers here, so
Debian's `chromium` is launched through `executable_path`.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from browser_support import CHROMIUM, CHROMIUM_ARGS, LOCAL, STARTUP_TIMEOUT, VIEWPORT


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """A running `telesar serve` and a tiny JSON client for it."""

    def __init__(self, url: str, proc: subprocess.Popen[bytes], log: Path) -> None:
        self.url = url
        self.proc = proc
        self.log = log

    def request(self, method: str, path: str, body: Any = None, timeout: float = 30.0) -> Any:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", "application/json")
        with urllib.request.urlopen(req, timeout=timeout) as res:
            text = res.read()
        return json.loads(text) if text else None

    def get(self, path: str) -> Any:
        return self.request("GET", path)

    def post(self, path: str, body: Any = None) -> Any:
        return self.request("POST", path, {} if body is None else body)

    def delete(self, path: str) -> Any:
        return self.request("DELETE", path)

    def log_tail(self, n: int = 40) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return "(no log)"


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """`python -m telesar serve --port <free>` on 127.0.0.1, until the end of the session."""
    workdir = tmp_path_factory.mktemp("telesar-server")
    log = workdir / "server.log"
    port = _free_port()
    env = {
        **os.environ,
        "TELESAR_HOST": "127.0.0.1",
        "TELESAR_DATA_DIR": str(workdir / "data"),
        "TELESAR_LOG_LEVEL": "warning",
    }
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "telesar", "serve", "--host", "127.0.0.1", "--port", str(port)],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
    srv = Server(f"http://127.0.0.1:{port}", proc, log)
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while True:
            if proc.poll() is not None:
                pytest.fail(f"telesar serve exited with {proc.returncode}:\n{srv.log_tail()}")
            try:
                if srv.get("/api/health").get("status") == "ok":
                    break
            except (urllib.error.URLError, ConnectionError, TimeoutError, json.JSONDecodeError):
                pass
            if time.monotonic() > deadline:
                pytest.fail(
                    f"telesar serve did not answer /api/health in {STARTUP_TIMEOUT:g} s:\n{srv.log_tail()}"
                )
            time.sleep(0.25)
        yield srv
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@pytest.fixture(scope="session")
def playwright_driver() -> Iterator[Any]:
    """One Playwright for the whole run: the sync API refuses a second one while the first
    runs (a browser of its own in a module would fail after the shared context started)."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        yield pw


@pytest.fixture(scope="session")
def browser_context(playwright_driver: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """Headless Debian Chromium with a fresh user-data-dir (one context for all tests)."""
    pw = playwright_driver
    profile = tmp_path_factory.mktemp("chromium-profile")
    context = pw.chromium.launch_persistent_context(
        str(profile),
        executable_path=str(CHROMIUM),
        headless=True,
        args=CHROMIUM_ARGS,
        viewport=VIEWPORT,
    )
    # Closed network: anything but the test server is refused at once, and recorded
    # (the console must not need a CDN).
    context.external_requests = []

    def refuse(route: Any) -> None:
        context.external_requests.append(route.request.url)
        route.abort()

    # Only non-local URLs are intercepted: local traffic never waits for Python.
    context.route(lambda url: not url.startswith(LOCAL), refuse)
    try:
        yield context
    finally:
        context.close()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture
def new_page(browser_context: Any) -> Iterator[Any]:
    """A fresh tab; uncaught page errors are collected on `page.js_errors`."""
    page = browser_context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.js_errors = errors
    try:
        yield page
    finally:
        page.close()


@pytest.fixture(scope="session")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where screenshots go (printed, so a developer can look at them)."""
    path = Path(os.environ.get("TELESAR_SHOTS") or tmp_path_factory.mktemp("screenshots"))
    path.mkdir(parents=True, exist_ok=True)
    print(f"\nbrowser screenshots: {path}")
    return path
