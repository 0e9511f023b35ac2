"""The viewer relay: one browser WebSocket piped both ways to a session's viser server on
ws://127.0.0.1:{port}, with the client's subprotocol (`viser-v<version>`) passed through:
viser rejects a connection whose version does not match its own. The routes that serve
the page and accept the socket are in `telesar.api.routes.viewer`.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.resources
import logging
from functools import lru_cache

import websockets
from fastapi import WebSocket
from starlette.websockets import WebSocketDisconnect
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed
from websockets.typing import Subprotocol

log = logging.getLogger("telesar.api")

#: Largest message relayed [bytes] (viser's own limit).
MAX_MESSAGE = 50 * 1024 * 1024
#: Close codes that may not be sent in a close frame.
_RESERVED = {1005, 1006, 1015}


@lru_cache(maxsize=1)
def client_page() -> bytes:
    """viser's self-contained client page from the installed wheel."""
    return (importlib.resources.files("viser") / "client" / "build" / "index.html").read_bytes()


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


async def relay(ws: WebSocket, port: int, session_id: str) -> None:
    """Connect to viser on `port`, accept `ws` with viser's subprotocol and pipe both ways
    until either side closes (1011 if viser cannot be reached)."""
    offered = list(ws.scope.get("subprotocols") or [])
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{port}",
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
