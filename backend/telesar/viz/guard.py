"""The viser servers are reachable only through the public port's authenticated relay.

Each session's viser server listens on an ephemeral port of 127.0.0.1, which any local
process (or a web page that finds the port) could open. `install()` puts a hook into the
opening handshake of every viser server of this process: a connection (WebSocket or
plain HTTP) must present the per-server random secret `register(port)` returned, in the
`X-Telesar-Relay` header, which only `telesar.api.viser_relay` sends; anything else gets
403 before viser sees it. A port with no registered secret refuses everyone (fail
closed). It also silences viser's console output (its banner prints the internal port)
and removes its share-URL handler (a client could otherwise open a public tunnel).
"""

from __future__ import annotations

import hmac
import http
import secrets
import threading
from typing import Any

import websockets.asyncio.server as ws_server

RELAY_HEADER = "X-Telesar-Relay"

_secrets: dict[int, str] = {}
_lock = threading.Lock()
_original_serve: Any = None


def register(port: int) -> str:
    """A new secret for the viser server on `port` (replacing any earlier one)."""
    secret = secrets.token_urlsafe(32)
    with _lock:
        _secrets[int(port)] = secret
    return secret


def unregister(port: int) -> None:
    with _lock:
        _secrets.pop(int(port), None)


def secret_of(port: int) -> str | None:
    with _lock:
        return _secrets.get(int(port))


def allowed(port: int, presented: str | None) -> bool:
    """The handshake on `port` presented its server's secret."""
    secret = secret_of(port)
    return secret is not None and presented is not None and hmac.compare_digest(presented, secret)


def _guard(inner: Any) -> Any:
    def process_request(connection: Any, request: Any) -> Any:
        port = int(connection.local_address[1])
        if not allowed(port, request.headers.get(RELAY_HEADER)):
            return connection.respond(http.HTTPStatus.FORBIDDEN, "viewer: open it through the console port\n")
        return inner(connection, request) if inner is not None else None

    return process_request


def install() -> None:
    """Guard viser's servers (idempotent; call before creating one)."""
    global _original_serve
    with _lock:
        if _original_serve is not None:
            return
        original = _original_serve = ws_server.serve

        class GuardedServe(original):  # type: ignore[misc, valid-type]
            def __init__(self, handler: Any, *args: Any, **kwargs: Any) -> None:
                if str(getattr(handler, "__module__", "")).startswith("viser"):
                    kwargs["process_request"] = _guard(kwargs.get("process_request"))
                super().__init__(handler, *args, **kwargs)

        ws_server.serve = GuardedServe  # type: ignore[misc]
    import rich

    rich.reconfigure(quiet=True)  # viser's banner and notices (the server logs what matters)


def harden(server: Any) -> None:
    """Per-server settings: no share-URL tunnel."""
    from viser import _messages

    infra = server._websock_server
    infra._incoming_handlers.pop(_messages.ShareUrlRequest, None)
