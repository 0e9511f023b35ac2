"""What a viewer or the server may do to a running session besides its inputs: pause,
resume, reset and read the pacing figures. `telesar.sim.runner.SessionRunner` provides it."""

from __future__ import annotations

from typing import Any, Protocol


class Controls(Protocol):
    """The runner-side controls of one session."""

    @property
    def paused(self) -> bool: ...
    def pause(self) -> None: ...
    def resume(self) -> None: ...
    def reset(self) -> None: ...
    def stats(self) -> dict[str, Any]: ...
