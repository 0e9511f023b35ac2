"""Connection-level limits of the public port: the uvicorn settings `telesar serve` uses
(and the tests' servers), a header timeout, and tokens kept out of the access log.

- Incoming WebSocket messages are refused while being read once they pass
  `Settings.max_frame_bytes` (uvicorn's `ws_max_size`: close 1009 without buffering the
  rest); pings every 5 s close a connection whose peer stops answering within 5 s; a
  connection the app closes for a flood (1008) is not read any further.
- A client has `Settings.header_timeout_s` to send a request's headers (uvicorn itself
  waits forever for a half-sent request), at most 16 KiB of them (h11's incomplete-event
  limit), and an idle keep-alive connection is closed after 5 s.
- At most `Settings.max_connections` connections or requests at once (503 beyond).
- On SIGTERM open connections get `Settings.shutdown_timeout_s`, then are cut.
- Forwarded headers are trusted only with `Settings.trust_proxy`, and then only from
  `Settings.forwarded_allow_ips` (uvicorn trusts them from loopback by default).
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
from collections.abc import Callable
from typing import Any

from fastapi import HTTPException, Request
from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from telesar.api.security import RateLimiter
from telesar.config import Settings

#: Telemetry numbers a client address may fetch per second, and in one burst.
TELEMETRY_RATE = 1_000_000
TELEMETRY_BURST = 3_000_000

#: The ASGI scope extension under which a WebSocket connection offers `send_text_now`
#: (`RefusingWebSocketsProtocol`): {"send": callable(bytes) -> bool}.
SEND_NOW = "telesar.send_text_now"
#: Largest header block [bytes] h11 buffers before refusing the request.
MAX_HEADER_BYTES = 16 * 1024
#: WebSocket keep-alive: ping interval and pong timeout [s].
WS_PING = 5.0

_TOKEN = re.compile(r"(?i)(token=)[^&\s\"]*")


class TimedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with a deadline for each request's headers."""

    header_timeout = 10.0  # [s] (set per server by `uvicorn_options`)

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_header_deadline()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        self._arm_header_deadline()

    def _arm_header_deadline(self) -> None:
        waiting_for = self.cycle  # a new request replaces the cycle: then the deadline is moot
        self.loop.call_later(self.header_timeout, self._header_deadline, waiting_for)

    def _header_deadline(self, waiting_for: Any) -> None:
        transport = self.transport
        if transport.is_closing() or transport.get_protocol() is not self:  # closed or upgraded
            return
        if self.cycle is waiting_for:
            transport.close()


class RefusingWebSocketsProtocol(WebSocketsSansIOProtocol):
    """uvicorn's WebSocket protocol with two bounds on what a connection costs the loop.

    - Its input is parsed a little per turn of the event loop: uvicorn parses a whole read
      (up to 256 KiB) at once, which for a flood of small messages is ~16,000 frames and
      ~60 ms of one callback that every other request (an e-stop) waits behind. Here a read
      goes to a backlog, parsed `READ_SLICE` bytes at a time, at most `TURN_BYTES` per turn
      and only while fewer than `MAX_QUEUED` messages wait for the app; reading from the
      socket pauses while there is a backlog (TCP pushes back on the peer).
    - A connection the app closes with 1008 (policy: a flood, `telesar.api.routes.stream`) is
      read no further: uvicorn would read and discard everything the peer sends until its
      close reply (up to 10 s of a flood); here reading stops at once, the backlog is
      dropped and the socket is closed `REFUSED_LINGER` s later (the peer has had our close
      frame), aborted if still open `REFUSED_ABORT` s later (a peer that does not read keeps
      the write buffer full).

    It also offers the app a way to send a text frame without the ASGI round trip
    (`SEND_NOW` in the scope's extensions: `send_text_now`): a state stream sends ~1000
    frames a second, and the ASGI send (Starlette's state checks and exception wrapper,
    an awaited flow-control event, the text encoded again to UTF-8) cost about a fifth of
    each frame's time on the loop.
    """

    refused = False  # closed for a flood: never read again

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._backlog = bytearray()  # read from the socket, not parsed yet
        self._pump_due = False  # a `_pump` is scheduled for the next turn
        # What parsing cost (the tests read it): messages parsed, and the most messages and
        # bytes parsed in one turn of the loop.
        self.messages = self.most_per_turn = self.most_bytes = 0

    def handle_connect(self, event: Any) -> None:
        super().handle_connect(event)
        scope = getattr(self, "scope", None)  # not set for a refused handshake
        if scope is not None:
            scope["extensions"][SEND_NOW] = {"send": self.send_text_now}

    def send_text_now(self, payload: bytes) -> bool:
        """Write a text frame of the UTF-8 `payload` now, as the ASGI send would; False
        (nothing written) unless the connection is open and its write buffer has room:
        then the caller uses the ASGI send, which waits for room."""
        if (
            not self.writable.is_set()
            or self.disconnected
            or self.close_sent
            or not self.handshake_complete
            or self.initial_response is not None
            or self.transport.is_closing()
        ):
            return False
        self.conn.send_text(payload)
        self.transport.write(b"".join(self.conn.data_to_send()))
        return True

    def data_received(self, data: bytes) -> None:
        if self.refused:
            return
        self._backlog += data
        if not self._pump_due:  # else the scheduled turn parses it
            self._pump()

    def _pump(self) -> None:
        """Parse at most one turn's share of the backlog, then yield to the loop."""
        self._pump_due = False
        transport = self.transport
        fed, before = 0, self.messages
        while self._backlog and not self.refused and not transport.is_closing():
            if fed >= TURN_BYTES or self.queue.qsize() >= MAX_QUEUED:
                break
            piece = bytes(self._backlog[:READ_SLICE])
            del self._backlog[:READ_SLICE]
            fed += len(piece)
            super().data_received(piece)
        self.most_bytes = max(self.most_bytes, fed)
        self.most_per_turn = max(self.most_per_turn, self.messages - before)
        if self.refused or transport.is_closing():
            self._backlog.clear()
            return
        if self._backlog:
            transport.pause_reading()  # the backlog first; `receive` and the next turn go on
            if self.queue.qsize() < MAX_QUEUED:
                self._schedule_pump()
        elif not self.read_paused:
            transport.resume_reading()

    def _schedule_pump(self) -> None:
        if not self._pump_due:
            self._pump_due = True
            self.loop.call_soon(self._pump)

    def send_receive_event_to_app(self) -> None:
        self.messages += 1
        super().send_receive_event_to_app()

    def connection_lost(self, exc: Exception | None) -> None:
        self._backlog.clear()
        super().connection_lost(exc)

    async def send(self, message: Any) -> None:
        closing = message.get("type") == "websocket.close" and not self.close_sent
        await super().send(message)
        if closing and message.get("code") == 1008 and self.close_sent and not self.transport.is_closing():
            self.refused = True
            self._backlog.clear()
            self.transport.pause_reading()
            if self.close_timer is not None:
                self.close_timer.cancel()
            transport = self.transport
            self.close_timer = self.loop.call_later(REFUSED_LINGER, transport.close)
            self.loop.call_later(REFUSED_ABORT, transport.abort)

    async def receive(self) -> Any:
        if self.refused:
            return await self.queue.get()  # the disconnect queued by the close; reading stays paused
        message = await super().receive()
        if self._backlog and not self.transport.is_closing():  # uvicorn resumed reading: the backlog first
            self.transport.pause_reading()
            self._schedule_pump()
        return message


#: Input parsing per connection and turn of the loop: slices [bytes], at most TURN_BYTES
#: [bytes] a turn (a 64 KiB message takes four turns), and none while MAX_QUEUED messages
#: wait for the app. A slice of 1 KiB holds at most 146 frames (7 bytes each: ~0.6 ms).
READ_SLICE, TURN_BYTES, MAX_QUEUED = 1024, 16384, 8
#: After a refusal close (1008): time until the socket is closed, and until it is aborted [s].
REFUSED_LINGER, REFUSED_ABORT = 0.5, 5.0


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """Keyword arguments of `uvicorn.run` / `uvicorn.Config` for `settings`."""
    protocol = type("TimedH11", (TimedH11Protocol,), {"header_timeout": settings.header_timeout_s})
    return {
        "http": protocol,
        "h11_max_incomplete_event_size": MAX_HEADER_BYTES,
        "timeout_keep_alive": 5,
        "limit_concurrency": settings.max_connections,
        "timeout_graceful_shutdown": settings.shutdown_timeout_s,
        "ws": RefusingWebSocketsProtocol,
        "ws_max_size": settings.max_frame_bytes,
        "ws_ping_interval": WS_PING,
        "ws_ping_timeout": WS_PING,
        "ws_per_message_deflate": False,  # viser's frames are binary; compression costs CPU
        "proxy_headers": settings.trust_proxy,
        "forwarded_allow_ips": settings.forwarded_allow_ips if settings.trust_proxy else None,
        "server_header": False,
    }


class RedactTokens(logging.Filter):
    """Replaces `token=...` in log records (uvicorn's access log prints query strings)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple) and record.args:
            record.args = tuple(
                _TOKEN.sub(r"\1[redacted]", a) if isinstance(a, str) else a for a in record.args
            )
        if isinstance(record.msg, str) and "token=" in record.msg.lower():
            record.msg = _TOKEN.sub(r"\1[redacted]", record.msg)
        return True


def redact_access_logs() -> None:
    """Install `RedactTokens` on uvicorn's loggers (idempotent)."""
    for name in ("uvicorn.access", "uvicorn.error", "uvicorn"):
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in logger.filters):
            logger.addFilter(RedactTokens())


def telemetry_charge(request: Request) -> Callable[[int], None]:
    """A callback that takes `values` from the caller's telemetry budget (429 if empty).
    Expensive reads cost what they cost: a 250,000-number window is 250,000 tokens."""
    state = request.app.state
    limiter = getattr(state, "telemetry_budget", None)
    if limiter is None:
        limiter = state.telemetry_budget = RateLimiter(TELEMETRY_RATE, TELEMETRY_BURST)
    key = request.client.host if request.client is not None else "?"

    def charge(values: int) -> None:
        wait = limiter.take(key, cost=float(values))
        if wait > 0:
            retry = max(1, math.ceil(wait))
            raise HTTPException(
                429,
                f"telemetry budget spent: at most {TELEMETRY_RATE} numbers/s per client; retry after {retry} s",
                headers={"Retry-After": str(retry)},
            )

    return charge
