"""What a viewer or the server may do to a running session besides its inputs: pause,
resume, reset, read the pacing figures and the shared snapshot.
`telesar.sim.runner.SessionRunner` provides it."""

from __future__ import annotations

from typing import Any, Protocol

from telesar.sim.snapshot import Snapshot


class Controls(Protocol):
    """The runner-side controls of one session."""

    @property
    def paused(self) -> bool: ...
    def pause(self) -> None: ...
    def resume(self) -> None: ...
    def reset(self) -> None: ...
    def stats(self) -> dict[str, Any]: ...
    def live_tick(self) -> int:
        """The session's tick count now (`session.tick` may lag behind a C runner's)."""
        ...

    def snapshot(
        self, max_age: float = 0.005, min_tick: int | None = None, wait: float | None = None
    ) -> Snapshot:
        """The session's shared snapshot, not older than tick `min_tick`; a running
        session's is taken by its runner (a reader waits up to `wait` [s] for it), so a
        reader rarely holds the session lock."""
        ...
