"""Access control and limits, as one ASGI middleware in front of the app.

- Token (`Settings.token`): without one everything is open (local use). With one:
  every request that is not a GET/HEAD/OPTIONS, every WebSocket (the state stream and the
  viewer relay) and the viewer pages need it; GETs under /api need it too unless
  `Settings.open_reads`. GET /api/health (liveness), the console page, /docs and
  /openapi.json stay open (they hold no state). Credentials, compared in constant time:
  `Authorization: Bearer TOKEN`; `?token=TOKEN` on a WebSocket or a page (not on REST
  calls: URLs end up in logs); or the `telesar_token` cookie that a page served with a
  valid `?token=` sets (HttpOnly, SameSite=Strict) -- viser's client connects to its page
  URL without the query string, so the cookie is what authenticates its websocket. A
  cookie alone is refused on writes and WebSockets whose `Origin` is another host.
  Refused: 401 with `WWW-Authenticate: Bearer` (a WebSocket gets the 401 as its handshake
  response).
- Request bodies: at most `Settings.max_body_bytes` (413 naming the limit), enforced on
  the declared length and on the bytes actually read.
- Writes (every method but GET/HEAD/OPTIONS): a token bucket of `Settings.rate_limit`
  requests/s and `rate_burst` per client address (shared with the client's stream
  messages); reads: `Settings.read_rate_limit` and `read_rate_burst`; 429 with
  `Retry-After` [s] when empty. E-stops and GET /api/health are never limited.
"""

from __future__ import annotations

import hmac
import json
import math
import re
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import parse_qs, quote, unquote, urlsplit

from telesar.config import Settings

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

COOKIE = "telesar_token"
CLIENT_HEADER = "x-telesar-client"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Paths that are never rate limited (a safety stop must always get through).
UNLIMITED = re.compile(r"^/api/sessions/[^/]+/estop/?$")
#: Client keys the rate limiter remembers (least recently used ones are forgotten).
MAX_BUCKETS = 4096

UNAUTHORIZED = (
    "missing or invalid token: send 'Authorization: Bearer <token>' (WebSocket or page: '?token=<token>')"
)


def _headers(scope: Scope) -> dict[str, str]:
    """Request headers, lower-case names; the first value of each (latin-1)."""
    out: dict[str, str] = {}
    for k, v in scope.get("headers") or ():
        name = k.decode("latin-1").lower()
        if name not in out:
            out[name] = v.decode("latin-1")
    return out


def cookie_values(header: str, name: str) -> list[str]:
    """Values of cookie `name` in a Cookie header. Parsed by hand: `http.cookies` drops every
    cookie after one it cannot parse, so an unrelated cookie for the host would hide ours."""
    out = []
    for part in header.split(";"):
        key, eq, value = part.strip().partition("=")
        if eq and key.strip() == name:
            out.append(value.strip().strip('"'))
    return out


def _same(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode("utf-8", "surrogateescape"), b.encode("utf-8", "surrogateescape"))


async def send_json(
    send: Send, status: int, body: dict[str, Any], headers: list[tuple[bytes, bytes]]
) -> None:
    """A complete JSON response (plain ASGI)."""
    data = json.dumps(body).encode()
    start_headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(data)).encode()),
        *headers,
    ]
    await send({"type": "http.response.start", "status": status, "headers": start_headers})
    await send({"type": "http.response.body", "body": data})


async def deny_ws(scope: Scope, receive: Receive, send: Send, status: int, detail: str) -> None:
    """Refuse a WebSocket handshake with an HTTP `status` and a JSON body (a server without
    the response extension closes it with 1008)."""
    message: Any = await receive()  # websocket.connect
    if message.get("type") != "websocket.connect":
        return
    if "websocket.http.response" in (scope.get("extensions") or {}):
        data = json.dumps({"detail": detail}).encode()
        await send(
            {
                "type": "websocket.http.response.start",
                "status": status,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(data)).encode()),
                ],
            }
        )
        await send({"type": "websocket.http.response.body", "body": data})
    else:
        await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})


class TokenBucket:
    """`rate` tokens per second up to `burst`; `take()` returns 0 or the wait [s]."""

    __slots__ = ("burst", "rate", "stamp", "tokens")

    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, float(burst)
        self.tokens = float(burst)
        self.stamp = time.monotonic()

    def take(self, now: float | None = None, cost: float = 1.0) -> float:
        now = time.monotonic() if now is None else now
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        cost = min(cost, self.burst)  # one request never costs more than a full bucket
        if self.tokens >= cost:
            self.tokens -= cost
            return 0.0
        return (cost - self.tokens) / self.rate


class RateLimiter:
    """One token bucket per client key, the least recently used forgotten past MAX_BUCKETS."""

    def __init__(self, rate: float, burst: int, max_keys: int = MAX_BUCKETS) -> None:
        self.rate, self.burst, self.max_keys = rate, burst, max_keys
        self._buckets: OrderedDict[str, TokenBucket] = OrderedDict()

    def take(self, key: str, cost: float = 1.0) -> float:
        bucket = self._buckets.get(key)
        if bucket is None:
            bucket = self._buckets[key] = TokenBucket(self.rate, self.burst)
            while len(self._buckets) > self.max_keys:
                self._buckets.popitem(last=False)
        else:
            self._buckets.move_to_end(key)
        return bucket.take(cost=cost)


class SharedBucket:
    """One client's bucket in a `RateLimiter` (`take()` as `TokenBucket.take`)."""

    def __init__(self, limiter: RateLimiter, key: str) -> None:
        self.limiter, self.key = limiter, key
        self.rate = limiter.rate

    def take(self) -> float:
        return self.limiter.take(self.key)


class Guard:
    """The middleware (see the module notes)."""

    def __init__(
        self,
        app: ASGIApp,
        settings: Settings,
        limiter: RateLimiter | None = None,
        read_limiter: RateLimiter | None = None,
    ) -> None:
        self.app = app
        self.token = settings.token
        self.open_reads = settings.open_reads
        self.max_body = settings.max_body_bytes
        self.limiter = limiter
        self.read_limiter = read_limiter

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind == "websocket":
            await self._websocket(scope, receive, send)
        elif kind == "http":
            await self._http(scope, receive, send)
        else:
            await self.app(scope, receive, send)

    # -- credentials -------------------------------------------------------------------------
    def _credential(self, scope: Scope, headers: dict[str, str], query_ok: bool) -> tuple[bool, str]:
        """(authorised, how: "header" | "query" | "cookie" | "")."""
        token = self.token
        assert token is not None
        auth = headers.get("authorization", "")
        scheme, _, value = auth.partition(" ")
        if scheme.lower() == "bearer" and value.strip() and _same(value.strip(), token):
            return True, "header"
        if query_ok:
            for value in parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", []):
                if _same(value, token):
                    return True, "query"
        for value in cookie_values(headers.get("cookie", ""), COOKIE):
            if _same(unquote(value), token):
                return True, "cookie"
        return False, ""

    @staticmethod
    def _same_origin(headers: dict[str, str]) -> bool:
        """A cookie-authenticated write or WebSocket must come from this server's pages."""
        origin = headers.get("origin")
        if not origin:
            return True  # not a browser, or a same-origin GET
        try:
            return urlsplit(origin).netloc.lower() == headers.get("host", "").lower()
        except ValueError:
            return False

    def _set_cookie(self) -> tuple[bytes, bytes]:
        assert self.token is not None
        value = quote(self.token, safe="")
        return b"set-cookie", f"{COOKIE}={value}; Path=/; HttpOnly; SameSite=Strict".encode()

    # -- WebSockets ----------------------------------------------------------------------------
    async def _websocket(self, scope: Scope, receive: Receive, send: Send) -> None:
        client = (scope.get("client") or ("?", 0))[0]
        if self.limiter is not None and self.limiter.take(client) > 0:  # a handshake is a write
            await deny_ws(scope, receive, send, 429, "too many requests from this client; retry later")
            return
        if self.token is not None:
            headers = _headers(scope)
            ok, how = self._credential(scope, headers, query_ok=True)
            if not ok or (how == "cookie" and not self._same_origin(headers)):
                await self._deny_websocket(scope, receive, send)
                return
        await self.app(scope, receive, send)

    @staticmethod
    async def _deny_websocket(scope: Scope, receive: Receive, send: Send) -> None:
        await receive()  # websocket.connect
        if "websocket.http.response" in (scope.get("extensions") or {}):
            data = json.dumps({"detail": UNAUTHORIZED}).encode()
            await send(
                {
                    "type": "websocket.http.response.start",
                    "status": 401,
                    "headers": [
                        (b"content-type", b"application/json"),
                        (b"content-length", str(len(data)).encode()),
                        (b"www-authenticate", b'Bearer realm="telesar"'),
                    ],
                }
            )
            await send({"type": "websocket.http.response.body", "body": data})
        else:  # the server cannot send a response: refuse the handshake (403)
            await send({"type": "websocket.close", "code": 1008, "reason": "unauthorized"})

    # -- HTTP ----------------------------------------------------------------------------------
    async def _http(self, scope: Scope, receive: Receive, send: Send) -> None:
        method = scope.get("method", "GET").upper()
        path: str = scope.get("path", "")
        safe = method in SAFE_METHODS
        headers: dict[str, str] | None = None
        if self.token is not None and method != "OPTIONS":
            headers = _headers(scope)
            api = path == "/api" or path.startswith("/api/")
            viewer = path.startswith("/viewer")
            needed = not safe or viewer or (api and not self.open_reads and path != "/api/health")
            ok, how = self._credential(scope, headers, query_ok=safe and not api)
            if ok and how == "cookie" and not safe and not self._same_origin(headers):
                ok = False
            if needed and not ok:
                await send_json(
                    send, 401, {"detail": UNAUTHORIZED}, [(b"www-authenticate", b'Bearer realm="telesar"')]
                )
                return
            if ok and how == "query":  # a page opened with ?token=: its websocket uses the cookie
                send = self._with_cookie(send)
        # Limits are keyed on the peer address (a client cannot choose it; forwarded headers
        # count only with Settings.trust_proxy, through uvicorn).
        client = (scope.get("client") or ("?", 0))[0]
        limiter, kind = (self.read_limiter, "read") if safe else (self.limiter, "write")
        if (
            limiter is not None
            and not UNLIMITED.match(path)
            and path != "/api/health"
            and method != "OPTIONS"
        ):
            wait = limiter.take(client)
            if wait > 0:
                retry = max(1, math.ceil(wait))
                detail = (
                    f"too many {kind} requests: at most {limiter.rate:g}/s "
                    f"(bursts of {limiter.burst}) per client; retry after {retry} s"
                )
                await send_json(send, 429, {"detail": detail}, [(b"retry-after", str(retry).encode())])
                return
        if not safe:
            bounded = await self._bounded_body(scope, receive, send, headers or _headers(scope))
            if bounded is None:
                return
            receive = bounded
        await self.app(scope, receive, send)

    def _with_cookie(self, send: Send) -> Send:
        cookie = self._set_cookie()

        async def wrapped(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = dict(message)
                message["headers"] = [*message.get("headers", []), cookie]
            await send(message)

        return wrapped

    async def _bounded_body(
        self, scope: Scope, receive: Receive, send: Send, headers: dict[str, str]
    ) -> Receive | None:
        """Read the whole body (at most max_body bytes) and hand it on; None once a 413 or
        the client's disconnect has ended the request."""
        limit = self.max_body
        too_big = {
            "detail": f"request body too large: at most {limit} bytes ({limit // 1024} KiB) are accepted"
        }
        declared = headers.get("content-length")
        if declared is not None:
            try:
                if int(declared) > limit:
                    await send_json(send, 413, too_big, [(b"connection", b"close")])
                    return None
            except ValueError:
                await send_json(send, 400, {"detail": "invalid Content-Length header"}, [])
                return None
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return None
            body = message.get("body", b"")
            size += len(body)
            if size > limit:
                await send_json(send, 413, too_big, [(b"connection", b"close")])
                return None
            chunks.append(body)
            if not message.get("more_body", False):
                break
        whole = b"".join(chunks)
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": whole, "more_body": False}
            return await receive()

        return replay
