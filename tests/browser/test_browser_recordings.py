"""In a real headless Chromium against a real `telesar serve`: every page loads with all
non-loopback requests refused (no CDN: /docs is served offline), the Live panel selects a
session on load, and the recordings panel starts, stops, lists, plays and deletes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from browser_support import CHROMIUM, SKIP_REASON, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not CHROMIUM.exists(), reason=SKIP_REASON)]


def _console(page: Any, server: Any) -> None:
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='true']", timeout=30_000)
    # Ready means a session is selected (the auto-refresh in flight must not leave none).
    assert "default" in page.inner_text("#live-session")


def test_every_page_loads_offline(server: Any, new_page: Any, browser_context: Any, shots: Path) -> None:
    browser_context.external_requests.clear()
    page = new_page
    _console(page, server)
    # The pacing figures are explained where they are shown.
    page.wait_for_function(
        "document.querySelector('#ro-pacing')?.textContent.includes('overruns')", timeout=15_000
    )
    assert "Real-time factor" in page.get_attribute("#ro-rtf >> xpath=..", "title")
    assert "Slipped ticks" in page.get_attribute("#ro-pacing >> xpath=..", "title")
    assert "lateness" in page.inner_text("#pacing-help summary")
    page.goto(server.url + "/docs")
    page.wait_for_selector(".swagger-ui .info .title", timeout=30_000)
    assert "telesar" in page.inner_text(".swagger-ui .info .title")
    page.wait_for_selector(".opblock-tag", timeout=30_000)  # the operations, from /openapi.json
    page.screenshot(path=str(shots / "docs-offline.png"))
    page.goto(server.url + "/viewer/default/")
    page.wait_for_selector("canvas", timeout=60_000)
    assert browser_context.external_requests == []
    assert page.js_errors == []


def _row(page: Any, rec_id: str) -> Any:
    return page.locator(f"#rec-body tr[data-id='{rec_id}']")


def test_recordings_panel_start_stop_list_play_delete(
    server: Any, new_page: Any, browser_context: Any, shots: Path
) -> None:
    page = new_page
    _console(page, server)
    before = {r["id"] for r in server.get("/api/recordings")}
    page.click("#rec-start")
    rec_id = wait_until(
        lambda: next((r["id"] for r in server.get("/api/recordings") if r["id"] not in before), None),
        15,
        "a new recording",
    )
    page.wait_for_selector(f"#rec-body tr[data-id='{rec_id}'][data-state='recording']", timeout=15_000)
    assert page.is_disabled("#rec-start") and not page.is_disabled("#rec-stop")
    page.wait_for_timeout(800)  # record a little
    page.click("#rec-stop")
    page.wait_for_selector(f"#rec-body tr[data-id='{rec_id}'][data-state='complete']", timeout=15_000)
    cells = _row(page, rec_id).locator("td").all_inner_texts()
    assert cells[1] == "default" and cells[2] == "impedance" and cells[3].startswith("complete")
    assert float(cells[4].removesuffix(" s")) > 0.3 and cells[5].endswith(("kB", "MB"))
    href = _row(page, rec_id).locator("a[data-action='download']").get_attribute("href")
    assert href.endswith(f"api/recordings/{rec_id}")
    page.screenshot(path=str(shots / "recordings.png"), full_page=True)

    sessions_before = {s["id"] for s in server.get("/api/sessions")}
    with browser_context.expect_page(timeout=30_000) as popup:
        _row(page, rec_id).locator("button[data-action='play']").click()
    viewer = popup.value
    viewer.wait_for_url("**/viewer/*/", timeout=30_000)
    played = wait_until(
        lambda: next((s["id"] for s in server.get("/api/sessions") if s["id"] not in sessions_before), None),
        15,
        "the playback session",
    )
    assert f"/viewer/{played}/" in viewer.url
    viewer.close()

    delete = _row(page, rec_id).locator("button[data-action='delete']")
    delete.click()
    _row(page, rec_id).locator("button[data-action='delete']").click()  # confirm
    wait_until(lambda: _row(page, rec_id).count() == 0, 15, "the row to go")
    assert rec_id not in {r["id"] for r in server.get("/api/recordings")}
    server.delete(f"/api/sessions/{played}")
    assert page.js_errors == []
