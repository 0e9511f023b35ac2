"""Routes under /api/experiments: the paper's experiments E1..E7, run headless (running
one is a job: `telesar.api.routes.experiment_jobs`)."""

from __future__ import annotations

from fastapi import APIRouter

from telesar.api.errors import StrictJSONRoute
from telesar.experiments import registry

router = APIRouter(prefix="/api/experiments", tags=["experiments"], route_class=StrictJSONRoute)


@router.get("", response_model=list[str])
async def list_experiments() -> list[str]:
    """Names of the experiments."""
    return registry.names()
