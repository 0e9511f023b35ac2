"""Routes under /api/experiments: the paper's experiments E1..E5, run headless (running
one is a job: `telesar.api.experiment_jobs`)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from telesar.api.errors import StrictJSONRoute

router = APIRouter(prefix="/api/experiments", tags=["experiments"], route_class=StrictJSONRoute)


def _names() -> list[str]:
    from telesar.experiments import registry

    try:
        return registry.names()
    except ImportError as exc:
        raise HTTPException(503, f"experiments are not available: {exc}") from None


@router.get("", response_model=list[str])
async def list_experiments() -> list[str]:
    """Names of the experiments."""
    return _names()
