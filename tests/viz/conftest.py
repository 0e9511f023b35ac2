"""Fixtures of the viewer tests: a manually stepped session, fake runner controls, a hub
with the session's viewer open, and protocol clients connected to it."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from viser_wire import ViserClient

from telesar.sim.config import SessionConfig
from telesar.sim.session import Session
from telesar.sim.snapshot import Snapshot
from telesar.viz.hub import ViewerHub
from telesar.viz.viewer import SessionViewer


class FakeControls:
    """The runner controls a viewer gets (the session is stepped by the test itself)."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self._paused = False
        self.calls: list[str] = []
        self.called = threading.Event()

    @property
    def paused(self) -> bool:
        return self._paused

    def pause(self) -> None:
        self._paused = True
        self._done("pause")

    def resume(self) -> None:
        self._paused = False
        self._done("resume")

    def reset(self) -> None:
        self.session.reset()
        self._done("reset")

    def live_tick(self) -> int:
        return self.session.tick

    def stats(self) -> dict[str, Any]:
        return {"rtf": 1.0, "overruns": 3, "lateness_ms": {"p50": 0.1, "p99": 0.4, "max": 0.9}}

    def snapshot(
        self, max_age: float = 0.005, min_tick: int | None = None, wait: float | None = None
    ) -> Snapshot:
        return self.session.snapshot()

    def _done(self, name: str) -> None:
        self.calls.append(name)
        self.called.set()


class Events:
    """Session events as REST would cause them, waitable."""

    def __init__(self, session: Session) -> None:
        self.seen: list[tuple[str, dict[str, Any]]] = []
        self._cond = threading.Condition()
        session.listeners.append(self._on)

    def _on(self, event: str, data: dict[str, Any]) -> None:
        with self._cond:
            self.seen.append((event, data))
            self._cond.notify_all()

    def wait(self, event: str, count: int = 1, timeout: float = 5.0) -> dict[str, Any]:
        """Wait for the `count`-th event of a kind; returns its data."""
        with self._cond:
            ok = self._cond.wait_for(lambda: sum(e == event for e, _ in self.seen) >= count, timeout)
            assert ok, f"no {event!r} event #{count} within {timeout} s (seen {[e for e, _ in self.seen]})"
            return [d for e, d in self.seen if e == event][count - 1]


class Twin:
    """A session, its controls and its open viewer."""

    def __init__(self, scenario: str) -> None:
        self.session = Session(SessionConfig(scenario=scenario))
        self.controls = FakeControls(self.session)
        self.events = Events(self.session)
        self.hub = ViewerHub()
        self.port = self.hub.open("test", self.session, self.controls)
        viewer = self.hub.viewer("test")
        assert viewer is not None
        self.viewer: SessionViewer = viewer
        self.clients: list[ViserClient] = []

    def client(self) -> ViserClient:
        c = ViserClient.to_port(self.port)
        self.clients.append(c)
        c.wait_for(lambda c: "/hand_target" in "".join(c.nodes) and c.gui_by_label("law"))
        return c

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.hub.stop_all()


@pytest.fixture
def make_twin() -> Iterator[Callable[[str], Twin]]:
    twins: list[Twin] = []

    def make(scenario: str = "telesar") -> Twin:
        twins.append(Twin(scenario))
        return twins[-1]

    yield make
    for t in twins:
        t.close()


@pytest.fixture
def twin(make_twin: Callable[[str], Twin]) -> Twin:
    return make_twin("telesar")
