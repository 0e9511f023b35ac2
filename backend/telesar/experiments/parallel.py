"""Several experiments at once, one process per core: each experiment is a deterministic
headless run of its own sessions, so running them side by side gives the same results as
one after another, in about 1 / cores of the time."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

from telesar.experiments import registry


def _workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _run(name: str) -> registry.Result:
    """In a worker process: `registry.run` as this process has it (a forked worker sees
    what the parent's module holds)."""
    return registry.run(name)


def run_many(names: Sequence[str], workers: int = 0) -> dict[str, registry.Result]:
    """Results of `names` (validated first: UnknownNameError names the valid ones), keyed
    in the order given; `workers` processes (0: one per core; 1: in this process)."""
    for name in names:
        registry.get(name)
    count = min(len(names), workers if workers > 0 else _workers())
    if count <= 1:
        return {name: registry.run(name) for name in names}
    # fork: the children start with this process's imports (no second start-up cost).
    ctx = multiprocessing.get_context(
        "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    )
    with ProcessPoolExecutor(max_workers=count, mp_context=ctx) as pool:
        return dict(zip(names, pool.map(_run, names), strict=True))
