"""What the runner needs of a session, and the one call that advances a batch of them.

`Steppable` is the runner's whole view of a session (`telesar.sim.session.Session`
satisfies it; tests use small stand-ins). `step_all(sessions, n)` advances every session of
a batch by n ticks of 1 ms and is the single place where the compiled engine, which steps
several sessions in one call with the GIL released, plugs in.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

log = logging.getLogger("telesar.runner")

Listener = Callable[[str, dict[str, Any]], None]


class SnapshotLike(Protocol):
    """What the runner reads of a snapshot: the tick it was taken at."""

    @property
    def tick(self) -> int: ...


@runtime_checkable
class Steppable(Protocol):
    """A session as the runner drives it.

    - `tick`: ticks since the last reset (the runner paces on it);
    - `lock`: re-entrant lock the session holds while ticking or changing state;
    - `paused`: set by the runner, read by the session's status;
    - `listeners`: callables told of every session event (the runner invalidates its
      cached snapshot on each);
    - `step(n)`: advance n ticks of 1 ms; `reset()`: back to home, tick 0;
    - `snapshot()`: a consistent copy of the state (any thread);
    - `require_manual()`: raise StateError if the session cannot be stepped by hand.
    """

    tick: int
    paused: bool
    listeners: list[Listener]

    @property
    def lock(self) -> threading.RLock: ...

    def step(self, n: int = 1) -> None: ...
    def reset(self) -> None: ...
    def snapshot(self) -> Any: ...
    def require_manual(self) -> None: ...


def step_all(sessions: Sequence[Steppable], n: int = 1) -> list[BaseException | None]:
    """Advance each session of `sessions` by `n` ticks; entry i of the result is the
    exception session i raised (its remaining ticks of this call are skipped) or None.
    A failing session never keeps the others from stepping.

    Sessions on the compiled engine go to `telesar.engine.step_compiled`, which steps all
    of them in one GIL-free C call per round (and the others by `step(n)`); without any,
    the loop below (the reference every engine matches tick for tick)."""
    if any(getattr(s, "_engine", None) is not None for s in sessions):
        from telesar.engine import step_compiled  # only then: the engine imports sessions

        return step_compiled(sessions, n)  # type: ignore[arg-type]
    errors: list[BaseException | None] = [None] * len(sessions)
    for i, s in enumerate(sessions):
        try:
            s.step(n)
        except Exception as exc:  # isolated per session; the runner reports it
            errors[i] = exc
    return errors
