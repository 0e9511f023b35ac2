"""The console page's network form in headless Chromium: a bad value shows the server's 422
naming the field; a good one sets the network and the readout shows the delay applied."""

from __future__ import annotations

from typing import Any

import pytest
from browser_support import CHROMIUM, SKIP_REASON, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not CHROMIUM.exists(), reason=SKIP_REASON)]


def plot_length(page: Any, name: str) -> int:
    return int(page.evaluate("(n) => window.__telesar.seriesLength(n)", name))


def test_network_form(server: Any, new_page: Any) -> None:
    page = new_page
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='true']", timeout=30_000)
    page.wait_for_selector("#sessions-body tr[data-id='default']", timeout=30_000)
    page.fill("#net-loss", "3")
    page.click("#net-apply")
    msg = page.wait_for_selector(".message-error[data-context='network']", timeout=10_000).inner_text()
    assert "HTTP 422" in msg and "loss" in msg, msg
    page.fill("#net-loss", "0.1")
    page.fill("#net-delay_ms", "25")
    page.select_option("#net-tool", "meter")
    page.click("#net-apply")
    wait_until(
        lambda: server.get("/api/sessions/default/network")["settings"]["to_slave"]["delay_ms"] == 25.0,
        10,
        "the network set",
    )
    wait_until(lambda: "applied" in page.inner_text("#net-status"), 10, "the form applied")
    assert server.get("/api/sessions/default/passivity")["tool"] == "meter", page.inner_text("body")[-800:]
    wait_until(lambda: "delay applied 25" in page.inner_text("#net-readout"), 10, "the readout")
    wait_until(lambda: plot_length(page, "live:energy") > 5, 10, "the energy plot filling")
    server.request("PUT", "/api/sessions/default/network", {"delay_ms": 0, "loss": 0})
    server.request("PUT", "/api/sessions/default/passivity", {"tool": "none"})
    assert page.js_errors == []
