"""The 3D viewer through the public port: GET /viewer/{id}/ serves viser's client page and
a WebSocket at /viewer/{id} (the page connects to its own URL, http -> ws, trailing slash
removed) is relayed both ways to the session's viser server (`telesar.api.viser_relay`).

With a token configured both need it (`telesar.api.security`): open the page as
/viewer/{id}/?token=TOKEN; viser's client connects to the page URL without its query
string, so its websocket is authenticated by the cookie the page response sets.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, WebSocket
from fastapi.responses import HTMLResponse, RedirectResponse

from telesar.api.deps import Manager, get_manager, not_found
from telesar.api.viser_relay import client_page, relay

router = APIRouter(tags=["viewer"])


@router.get("/viewer/{session_id}", include_in_schema=False)
async def viewer_redirect(session_id: str) -> RedirectResponse:
    return RedirectResponse(f"/viewer/{session_id}/")


@router.get(
    "/viewer/{session_id}/",
    response_class=HTMLResponse,
    summary="The 3D viewer of a session (viser client page)",
)
async def viewer_page(session_id: str, manager: Manager) -> HTMLResponse:
    if manager.get(session_id) is None:
        raise not_found(manager, session_id)
    if manager.hub is None:
        raise HTTPException(503, "the 3D viewer is disabled on this server")
    return HTMLResponse(client_page(), headers={"Cache-Control": "no-cache"})


@router.websocket("/viewer/{session_id}")
@router.websocket("/viewer/{session_id}/")
async def viewer_socket(ws: WebSocket, session_id: str) -> None:
    """Relay one viewer connection to the session's viser server."""
    manager = get_manager(ws)
    hub = manager.hub
    port = hub.port_of(session_id) if hub is not None and manager.get(session_id) else None
    if port is None:
        await ws.close(4404, f"no viewer for session {session_id!r}")
        return
    await relay(ws, port, session_id)
