"""Routes under /api/experiments: the paper's experiments E1..E6, run headless."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response

from telesar.api import schemas
from telesar.api.errors import StrictJSONRoute
from telesar.api.jsonutil import SafeJSONResponse
from telesar.experiments import registry

router = APIRouter(prefix="/api/experiments", tags=["experiments"], route_class=StrictJSONRoute)

T = TypeVar("T")


async def run_in_daemon_thread(fn: Callable[[], T]) -> T:
    """Run `fn` in a daemon thread (so a long experiment never blocks shutdown)."""
    loop = asyncio.get_running_loop()
    future: asyncio.Future[T] = loop.create_future()

    def target() -> None:
        try:
            result = fn()
        except BaseException as exc:  # delivered to the awaiting request
            loop.call_soon_threadsafe(_set, future, None, exc)
        else:
            loop.call_soon_threadsafe(_set, future, result, None)

    threading.Thread(target=target, name="telesar-experiment", daemon=True).start()
    return await future


def _set(future: asyncio.Future[Any], result: Any, exc: BaseException | None) -> None:
    if future.done():
        return
    if exc is not None:
        future.set_exception(exc)
    else:
        future.set_result(result)


@router.get("", response_model=list[str])
async def list_experiments() -> list[str]:
    """Names of the experiments."""
    return registry.names()


@router.post(
    "/{name}",
    responses={
        200: {"model": schemas.ExperimentResult, "description": "the result"},
        404: {"model": schemas.ErrorBody, "description": "unknown experiment"},
    },
)
async def run_experiment(name: str, request: Request) -> Response:
    """Run one experiment headless (deterministic; seconds to a minute) and return the same
    JSON object as `telesar experiment NAME --json` (`ExperimentResult`)."""
    names = registry.names()
    if name not in names:
        raise HTTPException(404, f"unknown experiment {name!r}; valid: {', '.join(names)}")
    async with request.app.state.experiments:  # one at a time: each keeps a core busy
        result = await run_in_daemon_thread(lambda: registry.run(name))
    return SafeJSONResponse(result)
