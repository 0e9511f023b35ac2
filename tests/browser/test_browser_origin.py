"""Issue 12, item 3 in a real browser: with no token set (local use), a foreign web page
can neither open the state stream, take the lock, nor POST (create, pause), and a
rebinding host name is refused. Also item 2's "no viser banner with the internal port"."""

from __future__ import annotations

import http.server
import threading
from collections.abc import Iterator
from typing import Any

import pytest
from browser_support import CHROMIUM, CHROMIUM_ARGS, SKIP_REASON

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason=SKIP_REASON)

ATTACK = """<!doctype html><html><body><script>
window.results = {ws: "pending", posts: []};
const target = "%(target)s";
const ws = new WebSocket(target.replace("http", "ws") + "/api/sessions/default/stream?client=evil");
ws.onopen = () => {
  window.results.ws = "open";
  ws.send(JSON.stringify({operator: {position: [0.3, -0.05, -0.26]}, takeover: true}));
};
ws.onerror = () => { window.results.ws = "error"; };
ws.onclose = () => { if (window.results.ws !== "open") window.results.ws = "refused"; };
for (const path of ["/api/sessions", "/api/sessions/default/pause", "/api/sessions/default/lock"]) {
  fetch(target + path, {method: "POST", mode: "no-cors"})
    .then(() => window.results.posts.push(path)).catch(() => window.results.posts.push(path));
}
</script></body></html>"""


@pytest.fixture(scope="module")
def attacker(server: Any) -> Iterator[str]:
    """A foreign page on another port of 127.0.0.1 (another origin)."""
    page = (ATTACK % {"target": server.url}).encode()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(page)))
            self.end_headers()
            self.wfile.write(page)

        def log_message(self, *args: Any) -> None:
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()


@pytest.fixture(scope="module")
def browser(playwright_driver: Any) -> Iterator[Any]:
    """Chromium that resolves rebind.test to 127.0.0.1 (a DNS-rebinding attacker's name)."""
    b = playwright_driver.chromium.launch(
        executable_path=str(CHROMIUM),
        headless=True,
        args=[*CHROMIUM_ARGS, "--host-resolver-rules=MAP rebind.test 127.0.0.1"],
    )
    try:
        yield b
    finally:
        b.close()


def test_foreign_page_cannot_stream_lock_or_post(server: Any, attacker: str, browser: Any) -> None:
    before = server.get("/api/sessions")
    page = browser.new_page()
    try:
        page.goto(attacker)
        page.wait_for_function(
            "window.results.ws !== 'pending' && window.results.posts.length === 3", timeout=30000
        )
        results = page.evaluate("window.results")
    finally:
        page.close()
    assert results["ws"] == "refused", results
    assert len(server.get("/api/sessions")) == len(before)  # nothing created
    state = server.get("/api/sessions/default/state")
    assert state["paused"] is False and state["driver"] is None
    assert server.get("/api/sessions/default/lock")["holder"] is None


def test_rebinding_host_name_is_refused(server: Any, browser: Any) -> None:
    port = server.url.rsplit(":", 1)[1]
    page = browser.new_page()
    try:
        response = page.goto(f"http://rebind.test:{port}/")
        assert response is not None and response.status == 421
        code = page.evaluate("fetch('/api/sessions', {method: 'POST'}).then(r => r.status)")
        assert code == 421
    finally:
        page.close()
    # The real name still works.
    assert server.get("/api/health")["status"] == "ok"


def test_no_viser_banner_with_the_internal_port(server: Any) -> None:
    text = server.log.read_text(errors="replace")
    assert "viser" not in text.lower() and "websocket" not in text.lower(), text[-2000:]
