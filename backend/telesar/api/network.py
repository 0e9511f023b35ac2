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
from pydantic import Field

from telesar.api import schemas
from telesar.api.deps import Driven, Entry
from telesar.api.errors import StrictJSONRoute

router = APIRouter(prefix="/api/sessions", tags=["network"], route_class=StrictJSONRoute)

_ERR: dict[int | str, dict[str, Any]] = {
    404: {"model": schemas.ErrorBody, "description": "unknown session"},
    422: {"model": schemas.ValidationErrorBody, "description": "a value is out of range"},
    409: {"model": schemas.LockConflict, "description": "another client holds the control lock"},
}


class LinkUpdate(schemas._Request):
    """One direction's settings; omitted fields keep their value."""

    delay_ms: float | None = Field(default=None, description="fixed one-way delay, 0..1000 ms")
    jitter_ms: float | None = Field(
        default=None, description="mean (= standard deviation) of the exponential extra delay, 0..100 ms"
    )
    loss: float | None = Field(default=None, description="packet loss probability (good state), 0..1")
    rate_hz: float | None = Field(default=None, description="send rate, 1..1000 Hz (hold-last-sample)")
    burst_enter: float | None = Field(default=None, description="P(good -> bad) per tick, 0..1")
    burst_exit: float | None = Field(default=None, description="P(bad -> good) per tick, 0 < p <= 1")
    burst_loss: float | None = Field(default=None, description="packet loss probability in the bad state, 0..1")


class NetworkUpdate(LinkUpdate):
    """Top-level fields: both directions; `to_slave` / `to_master`: one (applied after)."""

    to_slave: LinkUpdate | None = Field(default=None, description="master -> slave only")
    to_master: LinkUpdate | None = Field(default=None, description="slave -> master only")


class PassivityUpdate(schemas._Request):
    tool: str | None = Field(default=None, description="none, meter, tdpa or wave (wave: force_feedback only)")
    wave_b: float | None = Field(default=None, description="wave impedance b, 0.1..2000 N s/m")


def network_update(body: NetworkUpdate) -> dict[str, Any]:
    """The request as the session's `set_network` takes it (omitted fields left out)."""
    data = body.model_dump(exclude_none=True)
    return data


@router.get("/{session_id}/network", responses={404: _ERR[404]})
async def get_network(entry: Entry) -> dict[str, Any]:
    """Settings per direction, and per direction the delay applied this tick [ms], packets
    sent and lost since the last reset."""
    with entry.session.lock:
        return entry.session.network_state()


@router.put("/{session_id}/network", responses=_ERR)
async def put_network(entry: Driven, body: NetworkUpdate) -> dict[str, Any]:
    """Change the network (validated: 422 naming the field and its range; nothing changes)."""
    entry.session.set_network(network_update(body))
    with entry.session.lock:
        return entry.session.network_state()


@router.get("/{session_id}/passivity", responses={404: _ERR[404]})
async def get_passivity(entry: Entry) -> dict[str, Any]:
    """The tool, the wave impedance and the energy meters [J] (frames and ports:
    telesar.control.passivity)."""
    with entry.session.lock:
        return entry.session.passivity_state()


@router.put("/{session_id}/passivity", responses=_ERR)
async def put_passivity(entry: Driven, body: PassivityUpdate) -> dict[str, Any]:
    """Select the tool (the meters restart from zero)."""
    entry.session.set_passivity(body.model_dump(exclude_none=True))
    with entry.session.lock:
        return entry.session.passivity_state()
