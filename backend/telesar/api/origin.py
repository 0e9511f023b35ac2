"""Browsers are kept out even without a token: `Host` and `Origin` checks (ASGI middleware).

- `Host` must name this server (`Settings.hosts`: loopback names, the bind address and
  `Settings.allowed_hosts`; `*` there allows any). A page on another name that resolves to
  127.0.0.1 (DNS rebinding) gets 421 on every request and WebSocket.
- `Origin`, when a browser sends it, must be this server's own (scheme-less host:port
  equal to `Host`) or one of `Settings.cors_origins`, on every WebSocket and every request
  that is not GET/HEAD/OPTIONS. Browsers always send it on WebSockets and on cross-site
  POST/PUT/DELETE, so a foreign page can neither open the stream nor post without a body;
  clients that are not browsers send no Origin and are not affected.
Refused: 403 (421 for a wrong Host) with `{"detail": ...}`; a WebSocket gets it as its
handshake response.
"""

from __future__ import annotations

from urllib.parse import urlsplit

from telesar.api.security import SAFE_METHODS, ASGIApp, Receive, Scope, Send, _headers, deny_ws, send_json
from telesar.config import Settings


def host_name(host: str) -> str:
    """`Host` header value without its port, lower case ("[::1]:80" -> "[::1]")."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[: host.find("]") + 1] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


class OriginGuard:
    """The middleware (see the module notes)."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        names = settings.hosts
        self.any_host = "*" in names
        self.hosts = names
        self.origins = {o.rstrip("/").lower() for o in settings.origins}

    def refusal(self, scope: Scope) -> tuple[int, str] | None:
        """(status, detail) if the request must be refused, else None."""
        headers = _headers(scope)
        host = headers.get("host", "")
        if not self.any_host and host_name(host) not in self.hosts:
            return 421, (
                f"host {host!r} is not a name of this server (allowed: {', '.join(sorted(self.hosts))}; "
                "add it to TELESAR_ALLOWED_HOSTS)"
            )
        origin = headers.get("origin")
        state_changing = (
            scope["type"] == "websocket" or scope.get("method", "GET").upper() not in SAFE_METHODS
        )
        if origin is None or not state_changing:
            return None
        if origin.rstrip("/").lower() in self.origins:
            return None
        try:
            same = urlsplit(origin).netloc.lower() == host.lower() and bool(host)
        except ValueError:
            same = False
        if same:
            return None
        return 403, (
            f"origin {origin!r} may not change this server's state (only its own pages and "
            "TELESAR_CORS_ORIGINS may)"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        refused = self.refusal(scope)
        if refused is None:
            await self.app(scope, receive, send)
        elif scope["type"] == "http":
            await send_json(send, refused[0], {"detail": refused[1]}, [])
        else:
            await deny_ws(scope, receive, send, *refused)
