"""Routes of the robot head (issue 9): the operator's head input, the head state, the
server-rendered eye images and the remote scene's description for the HMD page.

- `PUT /api/sessions/{id}/head {"wxyz": [...]}` or `{"yaw": .., "pitch": ..}` (and/or
  `baseline`): the HMD's orientation. The head is a device of its own (the ADL1 linkage
  of the paper), so it does not take the arm's control lock; e-stop stops it (409).
- `GET /api/sessions/{id}/eyes?eye=left|right|both&width=&height=&format=jpeg|png`: MuJoCo
  offscreen images of the eyes (`telesar.sim.eyes`); both = left | right side by side.
- `GET /api/sessions/{id}/scene`: geoms of the remote scene (`head_schemas.scene_dict`).
"""

from __future__ import annotations

import asyncio
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, Response

from telesar.api import schemas
from telesar.api.deps import Entry
from telesar.api.errors import StrictJSONRoute
from telesar.api.head_schemas import HeadState, HeadUpdate, head_dict, scene_dict
from telesar.api.jsonutil import dumps
from telesar.api.manager import ManagedSession
from telesar.errors import ParameterError, StateError
from telesar.sim import eyes

router = APIRouter(prefix="/api/sessions", tags=["head"], route_class=StrictJSONRoute)

_ERR: dict[int | str, dict[str, Any]] = {
    404: {"model": schemas.ErrorBody, "description": "unknown session"},
    409: {"model": schemas.ErrorBody, "description": "no head, or the head is held (e-stop)"},
    503: {"model": schemas.ErrorBody, "description": "the eye renderer is busy (GET .../eyes)"},
    422: {"model": schemas.ValidationErrorBody, "description": "a value is invalid"},
}


def _head(entry: ManagedSession) -> dict[str, Any]:
    h = head_dict(entry.snapshot().head)
    if h is None:
        raise StateError(f"scenario {entry.request.scenario!r} has no robot head")
    return h


@router.get("/{session_id}/head", response_model=HeadState, responses=_ERR)
async def get_head(entry: Entry) -> dict[str, Any]:
    """The head: joint angles, target, set-point, torques, eye poses (slave shoulder frame)."""
    return _head(entry)


@router.put("/{session_id}/head", response_model=HeadState, responses=_ERR)
async def put_head(entry: Entry, body: HeadUpdate) -> dict[str, Any]:
    """Set the operator's head orientation (wxyz, or yaw and pitch [rad]) and/or the camera
    baseline [m]; applied at the next tick. Returns the head state before that tick."""
    entry.session.set_head(body.yaw, body.pitch, body.wxyz, body.baseline, body.seq)
    return _head(entry)


@router.get("/{session_id}/scene", responses=_ERR)
async def get_scene(entry: Entry) -> Response:
    """The remote scene's geoms for a browser renderer (see `head_schemas.scene_dict`)."""
    state = entry.session.eye_state()
    return Response(dumps(scene_dict(state.model, state.geom_rgba)), media_type="application/json")


@router.get(
    "/{session_id}/eyes",
    responses={**_ERR, 200: {"content": {"image/jpeg": {}, "image/png": {}}, "description": "the image"}},
    response_class=Response,
)
async def get_eyes(
    entry: Entry,
    eye: Annotated[
        Literal["left", "right", "both"], Query(description="which eye; both = left | right")
    ] = "both",
    width: Annotated[int, Query(ge=16, le=eyes.MAX_WIDTH, description="width of one eye [px]")] = 320,
    height: Annotated[int, Query(ge=16, le=eyes.MAX_HEIGHT, description="height [px]")] = 240,
    format: Annotated[Literal["jpeg", "png"], Query(description="image format")] = "jpeg",
) -> Response:
    """MuJoCo offscreen images of the robot's eyes (EGL or OSMesa, chosen automatically; 409
    naming what to install if neither works). The state is copied under the session lock;
    the rendering runs on the renderer's own thread, off the event loop."""
    session = entry.session
    if session.head is None:
        raise StateError(f"scenario {entry.request.scenario!r} has no robot head")
    renderer = eyes.shared_renderer()
    await asyncio.to_thread(eyes.gl_backend)  # the first call probes in a child process
    state = session.eye_state()
    # Read after the copy (taken under the session lock): a C runner's open window leaves
    # session.total_ticks behind until a lock closes it, and the lock just did.
    tick = session.total_ticks
    which = ("left", "right") if eye == "both" else (eye,)
    try:
        future = renderer.submit(state, which, width, height)
    except ValueError as exc:
        raise ParameterError("width", str(exc), f"16..{eyes.MAX_WIDTH} x 16..{eyes.MAX_HEIGHT} px") from None
    except eyes.RendererBusyError as exc:
        raise HTTPException(503, str(exc), headers={"Retry-After": "1"}) from None
    images = await asyncio.wrap_future(future)
    body = await asyncio.to_thread(eyes.encode, images, format)
    return Response(
        body,
        media_type=f"image/{format}",
        headers={"X-Telesar-Tick": str(tick), "X-Telesar-GL": eyes.gl_backend(), "Cache-Control": "no-store"},
    )
