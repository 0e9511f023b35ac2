"""The 3D viewer's Recordings folder against a real app and viewer hub: start, stop, list
(size, duration, law, status, download link), play (a new session with its viewer) and
delete, through the folder's own button callbacks."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from fastapi.testclient import TestClient

from telesar.api.app import create_app
from telesar.config import Settings


def _until(fn: Callable[[], Any], what: str, timeout: float = 20.0) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = fn()
        if out:
            return out
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _click(handler: Callable[[Any], Any]) -> None:
    """Run a button's async callback as viser would, on a loop of its own (a thread: the
    test process may already run a loop, e.g. Playwright's)."""
    t = threading.Thread(target=lambda: asyncio.run(handler(SimpleNamespace(client=None))))
    t.start()
    t.join(10)


def test_viewer_recordings_folder(tmp_path: Path) -> None:
    # The in-process TestClient calls itself "testserver": a name the Host check must know.
    settings = Settings(default_session=False, viewer=True, data_dir=tmp_path, allowed_hosts="testserver")
    with TestClient(create_app(settings)) as c:
        sid = c.post("/api/sessions", json={"clock": "manual"}).json()["id"]
        manager = c.app.state.manager  # type: ignore[attr-defined]
        viewer = manager.hub.viewer(sid)
        panel = viewer.insight.recordings
        assert panel is not None and panel.provider.session_id == sid

        _click(panel._on_start)
        rec = _until(lambda: next((r for r in panel.items if r["state"] == "recording"), None), "recording")
        assert panel.start_button.disabled and not panel.stop_button.disabled
        c.post(f"/api/sessions/{sid}/step", json={"seconds": 0.3})
        _click(panel._on_stop)
        done = _until(lambda: next((r for r in panel.items if r["state"] == "complete"), None), "complete")
        assert done["id"] == rec["id"] and done["law"] == "impedance" and done["seconds"] > 0.25
        text = panel.list_text.content
        assert f"[{rec['id']}](/api/recordings/{rec['id']})" in text and "(this session)" in text
        assert "impedance" in text and "complete" in text and " kB" in text
        assert panel.choice.value == rec["id"]

        before = {s["id"] for s in c.get("/api/sessions").json()}
        _click(panel._on_play)
        _until(lambda: "open the playback viewer" in panel.result.content, "play")
        (played,) = {s["id"] for s in c.get("/api/sessions").json()} - before
        assert f"(/viewer/{played}/)" in panel.result.content
        assert manager.hub.viewer(played) is not None

        _click(panel._on_delete)
        _until(lambda: not panel.items, "the delete")
        assert c.get("/api/recordings").json() == []
        assert "No recordings yet." in panel.list_text.content
