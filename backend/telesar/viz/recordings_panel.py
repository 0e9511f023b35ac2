"""The 3D viewer's Recordings folder: start/stop this session's recording, the list of
recordings (size, duration, law, status) with a download link, play (a new realtime session
re-enacts it; a link opens its viewer) and delete.

The viewer knows nothing of the recordings folder: the server hands it a `Recordings`
provider (`telesar.api.viewer_recordings`); start and stop say which viewer client asked,
so the provider can refuse them while another client holds the control lock. Button callbacks only hand the work to the
viewer's worker (`Actions.submit`); errors come back as the viewer's red notifications.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import viser

from telesar.viz.gui import set_value

#: Seconds between two refreshes of the list from the frame thread.
REFRESH_S = 2.0


class Recordings(Protocol):
    """What the panel may ask of the server (all blocking; call from a worker)."""

    session_id: str

    # client_id: the viewer client that asked (the control lock decides whether it may).
    def start(self, client_id: int | None) -> str: ...
    def stop(self, client_id: int | None) -> str | None: ...
    def list(self) -> list[dict[str, Any]]: ...
    def play(self, rec_id: str) -> str: ...
    def delete(self, rec_id: str) -> None: ...


class Actions(Protocol):
    def rejected(self, client: viser.ClientHandle | None, what: str, exc: Exception) -> None: ...
    def submit(self, fn: Any) -> None: ...


def _client_id(event: viser.GuiEvent) -> int | None:
    return None if event.client is None else int(event.client.client_id)


def _size(b: int) -> str:
    return f"{b / 1e6:.2f} MB" if b >= 1e6 else f"{b / 1e3:.1f} kB"


def table(items: list[dict[str, Any]], session_id: str) -> str:
    """The list as markdown, newest first, with download links."""
    if not items:
        return "No recordings yet."
    rows = ["| recording | law | status | duration | size |", "|---|---|---|---:|---:|"]
    for r in reversed(items):
        mine = " (this session)" if r.get("session") == session_id else f" (session {r.get('session')})"
        dur = "—" if r.get("seconds") is None else f"{r['seconds']:.2f} s"
        note = f" — {r['note']}" if r.get("note") else ""
        rows.append(
            f"| [{r['id']}]({r['url']}){mine} | {r.get('law') or '—'} | {r['state']}{note} | {dur} | "
            f"{_size(int(r.get('bytes') or 0))} |"
        )
    return (
        "\n".join(rows) + "\n\nThe id links download the MCAP file (open it in Foxglove or `telesar replay`)."
    )


class RecordingsPanel:
    """The Recordings folder of one viewer."""

    def __init__(self, server: viser.ViserServer, provider: Recordings, actions: Actions) -> None:
        self.provider = provider
        self.actions = actions
        gui = server.gui
        with gui.add_folder("Recordings", order=7, expand_by_default=False):
            self.start_button = gui.add_button("Start recording", color="red")
            self.stop_button = gui.add_button("Stop recording", disabled=True)
            self.list_text = gui.add_markdown("No recordings yet.")
            self.choice = gui.add_dropdown("recording", ("—",), initial_value="—")
            self.play_button = gui.add_button("Play (new session)")
            self.delete_button = gui.add_button("Delete")
            self.result = gui.add_markdown("")
        self.start_button.on_click(self._on_start)
        self.stop_button.on_click(self._on_stop)
        self.play_button.on_click(self._on_play)
        self.delete_button.on_click(self._on_delete)
        self.items: list[dict[str, Any]] = []
        self._shown = ""
        self._next = 0.0

    # -- callbacks (viser's loop): hand the work to the viewer's worker ----------------------
    async def _on_start(self, event: viser.GuiEvent) -> None:
        cid = _client_id(event)
        self._run(event, "start recording", lambda: self.provider.start(cid))

    async def _on_stop(self, event: viser.GuiEvent) -> None:
        cid = _client_id(event)
        self._run(event, "stop recording", lambda: self.provider.stop(cid))

    async def _on_play(self, event: viser.GuiEvent) -> None:
        rec_id = str(self.choice.value)

        def play() -> None:
            url = self.provider.play(rec_id)
            self.result.content = f"Playing {rec_id}: [open the playback viewer]({url})"

        self._run(event, "play", play)

    async def _on_delete(self, event: viser.GuiEvent) -> None:
        rec_id = str(self.choice.value)

        def delete() -> None:
            self.provider.delete(rec_id)
            self.result.content = f"Deleted {rec_id}."

        self._run(event, "delete recording", delete)

    def _run(self, event: viser.GuiEvent, what: str, fn: Any) -> None:
        client = event.client

        def job() -> None:
            try:
                fn()
            except Exception as exc:  # shown to the client who asked
                self.actions.rejected(client, what, exc)
            self.refresh()

        self.actions.submit(job)

    # -- the list -----------------------------------------------------------------------------
    def maybe_refresh(self) -> None:
        """Refresh at most every REFRESH_S (the frame thread calls this)."""
        now = time.monotonic()
        if now >= self._next:
            self.refresh()

    def refresh(self) -> None:
        self._next = time.monotonic() + REFRESH_S
        try:
            self.items = self.provider.list()
        except Exception:  # the server is shutting down: keep what is shown
            return
        sid = self.provider.session_id
        text = table(self.items, sid)
        if text != self._shown:
            self.list_text.content = text
            self._shown = text
        recording = any(r.get("session") == sid and r.get("state") == "recording" for r in self.items)
        self.start_button.disabled = recording
        self.stop_button.disabled = not recording
        ids = tuple(r["id"] for r in reversed(self.items)) or ("—",)
        if tuple(self.choice.options) != ids:
            keep = self.choice.value if self.choice.value in ids else ids[0]
            self.choice.options = ids
            set_value(self.choice, keep)
