"""The paper's experiments E1-E5 (section 4.3): `run(name)` returns the JSON-ready result
`{"experiment": NAME, "metrics": {...}, "paper": {...}, ...}`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from telesar.errors import UnknownNameError

Result = dict[str, Any]
_EXPERIMENTS: dict[str, Callable[[], Result]] = {}


def experiment(name: str) -> Callable[[Callable[[], Result]], Callable[[], Result]]:
    def deco(fn: Callable[[], Result]) -> Callable[[], Result]:
        _EXPERIMENTS[name] = fn
        return fn

    return deco


def _load() -> None:
    # Imported every time (cached by Python): importing one module alone registers only its own.
    from telesar.experiments import head, scenarios  # noqa: F401  (register E1-E5; E6, issue 9)


def names() -> list[str]:
    _load()
    return sorted(_EXPERIMENTS)


def get(name: str) -> Callable[[], Result]:
    _load()
    try:
        return _EXPERIMENTS[name]
    except KeyError:
        raise UnknownNameError("experiment", name, [*_EXPERIMENTS, "all"]) from None


def run(name: str) -> Result:
    """Run experiment `name` headless (deterministic) and return its result."""
    return get(name)()


def format_table(result: Result) -> str:
    """A readable table of a result: our metrics beside the paper's."""
    from telesar.experiments.report import format_table as fmt

    return fmt(result)
