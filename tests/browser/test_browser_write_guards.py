"""Issue 12, in a real headless Chromium against a real `telesar serve`: the console's
Delete and Start recording are writes, refused while another client holds the session's
control lock (the page shows who holds it) and allowed once it is released."""

from __future__ import annotations

import json
import threading
import urllib.error
import urllib.request
from typing import Any

import pytest
from browser_support import CHROMIUM, SKIP_REASON, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not CHROMIUM.exists(), reason=SKIP_REASON)]


def test_console_delete_and_recording_obey_the_lock(server: Any, new_page: Any) -> None:
    sid = server.post("/api/sessions", {"clock": "manual"})["id"]
    lease = server.post(f"/api/sessions/{sid}/lock", {"client": "alice"})["lease"]  # alice drives it
    stop = threading.Event()
    renew_errors: list[str] = []
    keep = threading.Thread(target=_keep_alive, args=(server, sid, lease, stop, renew_errors), daemon=True)
    keep.start()  # her lease would lapse after 10 s without a write: she renews it
    page = new_page
    page.goto(server.url + "/", timeout=120_000)  # a loaded machine (other jobs) is slow to serve it
    page.wait_for_selector("body[data-ready='true']", timeout=120_000)
    row = page.locator(f"#sessions-body tr[data-id='{sid}']")
    row.wait_for(timeout=60_000)

    _delete(page, row)
    msg = page.wait_for_selector(f".message-error[data-context='session-{sid}']", timeout=30_000).inner_text()
    assert "alice" in msg and "takeover" in msg
    assert sid in {s["id"] for s in server.get("/api/sessions")}

    row.click()  # select it: the recordings panel acts on the selected session
    page.wait_for_function(
        f"document.querySelector('#live-session')?.textContent.includes('{sid}')", timeout=30_000
    )
    page.wait_for_selector("#rec-start:not([disabled])", timeout=30_000)
    page.click("#rec-start")
    msg = page.wait_for_selector(
        ".message-error[data-context='recordings-action']", timeout=30_000
    ).inner_text()
    assert "alice" in msg
    assert server.get(f"/api/sessions/{sid}/state")["recording"] is None

    stop.set()
    keep.join(30)
    assert renew_errors == []
    _lease_call(server, "DELETE", sid, lease)  # alice lets go: the page's writes are open again
    assert server.get(f"/api/sessions/{sid}/lock")["holder"] is None
    page.click("#rec-start")
    wait_until(lambda: server.get(f"/api/sessions/{sid}/state")["recording"] is not None, 15, "recording")
    page.click("#rec-stop")
    wait_until(lambda: server.get(f"/api/sessions/{sid}/state")["recording"] is None, 15, "stopped")
    _delete(page, row)
    wait_until(lambda: sid not in {s["id"] for s in server.get("/api/sessions")}, 15, "the delete")
    assert page.js_errors == []


def _delete(page: Any, row: Any) -> None:
    """Delete, confirmed: the second click while the button still says Confirm (it re-arms
    after a few seconds, and the table re-renders: a loaded machine may take that long)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    btn = row.locator("button[data-action='delete']")
    for _ in range(3):
        try:
            btn.click(timeout=30_000)
            if btn.inner_text(timeout=30_000) == "Confirm":
                btn.click(timeout=30_000)
                return
        except PlaywrightTimeout:
            if row.count() == 0:  # deleted meanwhile: the confirm went through
                return
            raise
    raise AssertionError("the Delete button never asked for confirmation")


def _lease_call(server: Any, method: str, sid: str, lease: str, body: Any = None) -> int:
    """A lock call with alice's lease (POST renews, DELETE releases)."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(f"{server.url}/api/sessions/{sid}/lock", data=data, method=method)
    req.add_header("X-Telesar-Lease", lease)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(req, timeout=30) as res:
        return int(res.status)


def _keep_alive(server: Any, sid: str, lease: str, stop: threading.Event, errors: list[str]) -> None:
    while not stop.wait(1.0):
        try:
            _lease_call(server, "POST", sid, lease, {"client": "alice"})
        except urllib.error.HTTPError as exc:  # reported by the test
            errors.append(f"{exc.code}: {exc.read().decode(errors='replace')}")
