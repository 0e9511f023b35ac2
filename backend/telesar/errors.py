"""The error hierarchy. Every message names what was wrong and what is allowed."""

from __future__ import annotations

from collections.abc import Iterable


class TelesarError(Exception):
    """Base of all telesar errors."""


class ParameterError(TelesarError, ValueError):
    """A parameter is not finite, has the wrong shape, or is out of its allowed range."""

    def __init__(self, name: str, message: str, allowed: str | None = None) -> None:
        self.name = name
        self.allowed = allowed
        text = f"{name}: {message}"
        if allowed:
            text += f" (allowed: {allowed})"
        super().__init__(text)


class UnknownNameError(TelesarError, KeyError):
    """A name (law, experiment, scenario, ...) is not one of the valid ones."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0])


class UnreachableError(TelesarError, ValueError):
    """An inverse-kinematics target is out of the arm's reach or joint range."""


class StateError(TelesarError, RuntimeError):
    """An action does not fit the current state (e.g. stepping a realtime session)."""


class BackendError(TelesarError, RuntimeError):
    """A distributed backend (Dask, Ray) is not installed, or its cluster cannot be reached."""
