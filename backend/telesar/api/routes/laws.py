"""Routes under /api/laws: the control laws and their parameters."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from telesar.api import schemas
from telesar.api.errors import StrictJSONRoute
from telesar.control import registry

router = APIRouter(prefix="/api/laws", tags=["laws"], route_class=StrictJSONRoute)


@router.get("", response_model=list[schemas.LawInfo])
async def list_laws() -> list[dict[str, Any]]:
    """Every law with its parameters: defaults, SI units and allowed ranges."""
    return [registry.load(name).describe() for name in registry.names()]


@router.get(
    "/{name}", response_model=schemas.LawInfo, responses={422: {"model": schemas.ValidationErrorBody}}
)
async def get_law(name: str) -> dict[str, Any]:
    """One law (422 listing the valid names if unknown)."""
    return registry.load(name).describe()
