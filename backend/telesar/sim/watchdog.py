"""The operator watchdog: with a driver attached, no operator input for `timeout` [s]
freezes the target (the master holds its pose); twice that adds damping on the master.
It never drifts: the target stays where it was. A driver that leaves freezes it at once.

The watchdog only tracks the state (`active`, `frozen`, `damped`) and returns its
transitions; the session acts on them (freezes the operator, logs and tells listeners).
"""

from __future__ import annotations

from typing import Literal

State = Literal["active", "frozen", "damped"]

_NONE: tuple[State, ...] = ()


class OperatorWatchdog:
    """Driver, last input (a tick count) and state of a session's operator."""

    def __init__(self, timeout: float, dt: float) -> None:
        self.timeout = timeout  # [s]
        self.dt = dt  # [s] per tick
        self.driver: str | None = None
        self.seen = 0  # tick of the driver's last input
        self.state: State = "active"

    def reset(self, tick: int) -> None:
        """The session was reset at `tick`: the operator is active again."""
        self.state = "active"
        self.seen = tick

    def input(self, tick: int) -> None:
        """An operator input arrived at `tick`."""
        self.seen = tick
        self.state = "active"

    def attach(self, name: str, tick: int) -> None:
        self.driver = name
        self.input(tick)

    def detach(self) -> bool:
        """The driver left; True if there was one (the caller then freezes)."""
        if self.driver is None:
            return False
        self.driver = None
        return True

    def freeze(self, tick: int) -> None:
        """Frozen at `tick`; damping follows after another timeout."""
        self.state = "frozen"
        self.seen = min(self.seen, tick - round(self.timeout / self.dt))

    def damp(self) -> None:
        self.state = "damped"

    def check(self, tick: int) -> tuple[State, ...]:
        """The transitions due at `tick` (none, "frozen", "damped" or both, in order)."""
        if self.driver is None and self.state == "active":
            return _NONE
        idle = (tick - self.seen) * self.dt
        out: tuple[State, ...] = _NONE
        if self.state == "active" and idle > self.timeout:
            self.freeze(tick)
            out = ("frozen",)
        if self.state == "frozen" and idle > 2 * self.timeout:
            self.damp()
            out = (*out, "damped")
        return out
