"""The 3D viewer through the public port: GET /viewer/{id}/ serves viser's client page and
a WebSocket at /viewer/{id} (the page connects to its own URL, http -> ws, trailing slash
removed) is relayed both ways to the session's viser server on ws://127.0.0.1:{port},
with the client's subprotocol (`viser-v<version>`) passed through: viser rejects a
connection whose version does not match its own.

With a token configured both need it (`telesar.api.security`): open the page as
/viewer/{id}/?token=TOKEN; viser's client connects to the page URL without its query
string, so its websocket is authenticated by the cookie the page response sets.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.resources
import logging
from functools import lru_cache

import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import HTMLResponse, RedirectResponse
from starlette.websockets import WebSocketDisconnect
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed
from websockets.typing import Subprotocol

from telesar.api.manager import SessionManager
from telesar.api.schemas import ErrorBody
from telesar.viz.guard import RELAY_HEADER

router = APIRouter(tags=["viewer"])
log = logging.getLogger("telesar.api")

#: Largest message relayed [bytes] (viser's own limit).
MAX_MESSAGE = 50 * 1024 * 1024
#: The JSON error body of the page's 404 and 503 (the page itself is HTML).
_ERROR = ErrorBody.model_json_schema()
#: Close codes that may not be sent in a close frame.
_RESERVED = {1005, 1006, 1015}


@lru_cache(maxsize=1)
def client_page() -> bytes:
    """viser's self-contained client page from the installed wheel."""
    return (importlib.resources.files("viser") / "client" / "build" / "index.html").read_bytes()


def _manager(app: object) -> SessionManager:
    return app.state.manager  # type: ignore[attr-defined]


@router.get("/viewer/{session_id}", include_in_schema=False)
async def viewer_redirect(session_id: str) -> RedirectResponse:
    return RedirectResponse(f"/viewer/{session_id}/")


@router.get(
    "/viewer/{session_id}/",
    response_class=HTMLResponse,
    summary="The 3D viewer of a session (viser client page)",
    responses={
        404: {"description": "unknown session", "content": {"application/json": {"schema": _ERROR}}},
        503: {
            "description": "the 3D viewer is disabled",
            "content": {"application/json": {"schema": _ERROR}},
        },
    },
)
async def viewer_page(session_id: str, request: Request) -> HTMLResponse:
    manager = _manager(request.app)
    if manager.get(session_id) is None:
        ids = ", ".join(sorted(manager.sessions)) or "none"
        raise HTTPException(404, f"unknown session {session_id!r}; sessions: {ids}")
    if manager.hub is None:
        raise HTTPException(503, "the 3D viewer is disabled on this server")
    return HTMLResponse(client_page(), headers={"Cache-Control": "no-cache"})


def _close_code(code: int | None, fallback: int = 1011) -> int:
    """A close code that may be sent on (reserved or missing ones become `fallback`)."""
    return fallback if code is None or code in _RESERVED or not 1000 <= code <= 4999 else code


async def _client_to_viser(ws: WebSocket, upstream: ClientConnection) -> None:
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            await upstream.close(_close_code(msg.get("code"), fallback=1000))
            return
        if msg.get("bytes") is not None:
            await upstream.send(msg["bytes"])
        elif msg.get("text") is not None:
            await upstream.send(msg["text"])


async def _viser_to_client(ws: WebSocket, upstream: ClientConnection) -> None:
    try:
        async for data in upstream:
            if isinstance(data, bytes):
                await ws.send_bytes(data)
            else:
                await ws.send_text(data)
    except ConnectionClosed:
        pass
    code = _close_code(upstream.close_code)
    with contextlib.suppress(Exception):
        await ws.close(code, upstream.close_reason or "")


@router.websocket("/viewer/{session_id}")
@router.websocket("/viewer/{session_id}/")
async def viewer_socket(ws: WebSocket, session_id: str) -> None:
    """Relay one viewer connection to the session's viser server."""
    manager = _manager(ws.app)
    hub = manager.hub
    port = hub.port_of(session_id) if hub is not None and manager.get(session_id) else None
    if port is None:
        await ws.close(4404, f"no viewer for session {session_id!r}")
        return
    offered = list(ws.scope.get("subprotocols") or [])
    secret = getattr(hub, "relay_secret", lambda _sid: None)(session_id)
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{port}",
            additional_headers={RELAY_HEADER: secret} if secret else None,  # telesar.viz.guard
            subprotocols=[Subprotocol(p) for p in offered] or None,
            max_size=MAX_MESSAGE,
            compression=None,
            open_timeout=5,
            ping_interval=None,
        )
    except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as exc:
        log.warning("viewer relay for %s could not reach viser on port %s: %r", session_id, port, exc)
        await ws.close(1011, "viewer unavailable")
        return
    await ws.accept(subprotocol=upstream.subprotocol)
    tasks = [
        asyncio.create_task(_client_to_viser(ws, upstream)),
        asyncio.create_task(_viser_to_client(ws, upstream)),
    ]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for result in await asyncio.gather(*tasks, return_exceptions=True):
            if isinstance(result, Exception) and not isinstance(
                result, ConnectionClosed | WebSocketDisconnect | RuntimeError | ConnectionError
            ):
                log.warning("viewer relay for %s: %r", session_id, result)
        await upstream.close()
