"""Issue 12: starting a recording holds the session lock only for copies; the snapshot's
encoding and the file's header are written by the recording's writer thread. Through a real
server: an e-stop posted while a start is held inside that encoding is answered, and the
recording replays from its snapshot with deviation 0. The start is held by an event, not
timed: no wall-clock asserts."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest

from telesar.api.app import create_app
from telesar.config import Settings
from telesar.recording import reader
from telesar.recording.replay import replay
from telesar.sim import state_io

GOAL = {"position": [0.3, -0.05, -0.26]}


@pytest.fixture(scope="module")
def served(start_server: Callable[[Any], Any]) -> Any:
    app = create_app(Settings(viewer=False, default_session=False))
    return app, start_server(app)


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_estop_during_a_recording_start_is_answered_and_the_recording_replays(
    served: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path, engine: str
) -> None:
    app, server = served
    with httpx.Client(base_url=server.url, timeout=120) as h:
        sid = h.post("/api/sessions", json={"clock": "manual", "engine": engine}).json()["id"]
        base = f"/api/sessions/{sid}"
        assert h.put(f"{base}/operator", json=GOAL).status_code == 200
        assert h.post(f"{base}/step", json={"seconds": 0.3}).status_code == 200
        session = app.state.manager.get(sid).session

        entered, go = threading.Event(), threading.Event()
        under_lock: list[bool] = []
        encode = state_io.SavedState.encode

        def held_encode(saved: state_io.SavedState) -> bytes:
            under_lock.append(session.lock._is_owned())  # type: ignore[attr-defined]
            entered.set()
            go.wait(60)  # the start is held here, inside the snapshot's encoding
            return encode(saved)

        monkeypatch.setattr(state_io.SavedState, "encode", held_encode)
        out: dict[str, Any] = {}
        start = threading.Thread(
            target=lambda: out.update(r=h.post(f"{base}/recording", json={"action": "start"}))
        )
        start.start()
        assert entered.wait(60)
        # The start is under way (held in the encoding): the same session's e-stop is answered.
        estop = h.post(f"{base}/estop")
        assert estop.status_code == 200 and estop.json()["status"] == "estopped"
        assert h.get("/api/health").status_code == 200
        assert start.is_alive() and "r" not in out
        go.set()
        start.join(60)
        assert out["r"].status_code == 200, out["r"].text
        assert under_lock == [False]  # encoded in the writer thread, the session lock free
        rec_id = out["r"].json()["id"]
        assert h.post(f"{base}/step", json={"seconds": 0.2}).status_code == 200
        assert h.post(f"{base}/recording", json={"action": "stop"}).status_code == 200
        path = tmp_path / "rec.mcap"
        path.write_bytes(h.get(f"/api/recordings/{rec_id}").content)
        data = reader.read(path)
        assert data.complete and data.snapshot is not None
        assert [m["kind"] for m in data.inputs] == ["estop"]  # after the snapshot: recorded
        assert data.states[0]["tick"] == 300 and data.states[-1]["status"] == "estopped"
        report = replay(path)
        assert report.ticks == 200 and report.max_deviation == 0.0, report.deviation
        h.delete(base)
