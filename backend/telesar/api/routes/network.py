"""Routes for the network between the sites and the passivity tool of a session:
GET/PUT /api/sessions/{id}/network, GET/PUT /api/sessions/{id}/passivity.

Network settings (`telesar.sim.network`): delay_ms (fixed one-way delay), jitter_ms (mean =
standard deviation of an exponential extra delay per packet), loss (0-1, per packet),
rate_hz (send rate, hold-last-sample between packets), burst_enter / burst_exit (per-tick
Gilbert-Elliott transition probabilities), burst_loss (loss in the bad state). Top-level
fields set both directions; `to_slave` / `to_master` objects set one. Changes go through the
control lock like the other writes, and are recorded (replayable)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from telesar.api import schemas
from telesar.api.deps import Driven, Entry
from telesar.api.errors import StrictJSONRoute

router = APIRouter(prefix="/api/sessions", tags=["network"], route_class=StrictJSONRoute)

_ERR: dict[int | str, dict[str, Any]] = {
    404: {"model": schemas.ErrorBody, "description": "unknown session"},
    422: {"model": schemas.ValidationErrorBody, "description": "a value is out of range"},
    409: {"model": schemas.LockConflict, "description": "another client holds the control lock"},
}


@router.get("/{session_id}/network", responses={404: _ERR[404]})
async def get_network(entry: Entry) -> dict[str, Any]:
    """Settings per direction, and per direction the delay applied this tick [ms], packets
    sent and lost since the last reset."""
    return entry.session.network_state()


@router.put("/{session_id}/network", responses=_ERR)
async def put_network(entry: Driven, body: schemas.NetworkUpdate) -> dict[str, Any]:
    """Change the network (validated: 422 naming the field and its range; nothing changes)."""
    entry.session.set_network(body.model_dump(exclude_none=True))
    return entry.session.network_state()


@router.get("/{session_id}/passivity", responses={404: _ERR[404]})
async def get_passivity(entry: Entry) -> dict[str, Any]:
    """The tool, the wave impedance and the energy meters [J] (frames and ports:
    telesar.control.passivity)."""
    return entry.session.passivity_state()


@router.put("/{session_id}/passivity", responses=_ERR)
async def put_passivity(entry: Driven, body: schemas.PassivityUpdate) -> dict[str, Any]:
    """Select the tool (the meters restart from zero)."""
    entry.session.set_passivity(body.model_dump(exclude_none=True))
    return entry.session.passivity_state()
