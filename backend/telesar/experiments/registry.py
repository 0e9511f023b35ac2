"""The paper's experiments E1-E5 (section 4.3) and E6 (the stereo head), listed explicitly (as
`telesar.control.registry` lists the laws): `run(name)` returns the JSON-ready
`ExperimentResult.as_dict()`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from telesar.errors import UnknownNameError
from telesar.experiments import figure_data, head, scenarios, stability
from telesar.experiments.result import ExperimentResult

Result = dict[str, Any]

EXPERIMENTS: dict[str, Callable[[], ExperimentResult]] = {
    "E1": scenarios.e1,
    "E2": scenarios.e2,
    "E3": scenarios.e3,
    "E4": scenarios.e4,
    "E5": scenarios.e5,
    "E6": head.e6,  # issue 9: the stereo head
    "E7": stability.e7,  # issue 10: the stability map under delay
}


#: What `telesar experiment all` runs: the paper's experiments. E7, our stability map, is a
#: sweep of 162 runs (~80 s of CPU): it runs by name.
ALL = ("E1", "E2", "E3", "E4", "E5", "E6")


def names() -> list[str]:
    return sorted(EXPERIMENTS)


def paper_names() -> list[str]:
    """The experiments of `all` (the paper's: E1-E6)."""
    return list(ALL)


def get(name: str) -> Callable[[], ExperimentResult]:
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise UnknownNameError("experiment", name, [*EXPERIMENTS, "all"]) from None


def run(name: str) -> Result:
    """Run experiment `name` headless (deterministic) and return its result as JSON-ready
    data (`ExperimentResult.as_dict`), kept as the latest of its experiment for the figures
    (`telesar.experiments.figures`)."""
    result = get(name)().as_dict()
    figure_data.remember(result)
    return result
