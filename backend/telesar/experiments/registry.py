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
    if not _EXPERIMENTS:
        from telesar.experiments import scenarios  # noqa: F401  (registers E1-E5)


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
    """Run experiment `name` headless (deterministic) and return its result (kept as the
    latest of its experiment for the figures, `telesar.experiments.figures`)."""
    result = get(name)()
    from telesar.experiments import figures

    figures.remember(result)
    return result


def format_table(result: Result) -> str:
    """A readable table of a result: our metrics beside the paper's."""
    from telesar.experiments.report import format_table as fmt

    return fmt(result)
