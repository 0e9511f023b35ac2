"""WS /api/sessions/{id}/stream?hz=N&client=NAME: state frames (the body of GET .../state)
as JSON text at the rate the client asks, 0 < hz <= 60 (default 30).

The client may send JSON text messages (at most `Settings.max_frame_bytes`, and at most
`Settings.rate_limit` per second):
- `{"hz": N}` changes the rate;
- `{"operator": {...}}` sets the operator goal like PUT .../operator and takes the
  session's control lock for this client (named `client`, default `stream-<hex>`): it is
  then the session's driver, and the operator watchdog holds the master if its goals stop
  coming (after the session's operator timeout) and at once when it disconnects, which
  releases the lock. If another client holds the lock the goal is refused (error 409
  naming the holder) unless the message also has `"takeover": true`;
- `{"release": true}` gives the lock back;
- `{"head": {"wxyz": [...]} | {"yaw": .., "pitch": ..}, "seq": n}` sets the operator's
  head orientation like PUT .../head (no control lock: the head is its own device).
With `?head=1` the stream also sends `{"type": "head", ...}` messages (the head state and
the remote bodies' poses, `telesar.api.head_schemas.head_frame`) after each state frame; with
`?head=only` it sends only those (the HMD page), and for HEAD_BURST s after a head input
at least every HEAD_BURST_PERIOD s, so a turn shows without waiting for the next frame.
A bad message (binary, not JSON, too big, wrong fields or values, too many) gets an
`{"type": "error", "status": 4xx, "detail": ...}` frame and changes nothing; past
REFUSAL_BURST refused messages (refilled at REFUSAL_RATE/s) a last error frame (429) and
close 1008, after which the connection is not read any further.

Close codes: 4404 unknown session, 4410 session deleted, 1008 bad hz or client in the URL
or too many refused messages.
With a token configured the handshake needs it (401 otherwise; `telesar.api.security`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import re
from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError
from websockets.exceptions import ConnectionClosed

from telesar.api.deps import get_manager, get_settings
from telesar.api.driving import CLIENT_PATTERN, Lease, LockHeldError
from telesar.api.estop import lock_is_free
from telesar.api.head_schemas import HeadUpdate, head_frame
from telesar.api.jsonutil import dumps, loads_strict
from telesar.api.limits import SEND_NOW
from telesar.api.manager import ManagedSession, SessionManager
from telesar.api.schemas import NetworkUpdate, OperatorUpdate
from telesar.api.security import SharedBucket, TokenBucket
from telesar.api.state import state_json
from telesar.config import Settings
from telesar.errors import StateError, TelesarError
from telesar.sim.runner import PREFETCH

router = APIRouter(tags=["stream"])
log = logging.getLogger("telesar.api")

#: Exceptions that only mean the client went away.
_GONE = (WebSocketDisconnect, ConnectionError, RuntimeError, ConnectionClosed)

#: Each connection's allowance of refused messages (too many, malformed, invalid; not
#: 408/409, which a well-behaved client meets in a race): REFUSAL_BURST, refilled at
#: REFUSAL_RATE per s. A connection over it gets a last error frame and is closed (1008)
#: and not read any further (`telesar.api.limits.RefusingWebSocketProtocol`), so a flood
#: costs the loop at most this many messages.
REFUSAL_BURST, REFUSAL_RATE = 50, 1.0
#: Refusals that do not count against the allowance.
_EXCUSED = frozenset({408, 409})
#: Longest a state frame may take to send [s] before the connection is dropped.
SEND_DEADLINE = 5.0
#: A frame whose snapshot would wait on the loop for the session lock (a tick batch or a
#: long request holds it) is put off until after the next prefetch, at most MAX_DEFERRED
#: times in a row; then it is taken in a worker thread.
MAX_DEFERRED = 3
MAX_HZ = 60.0
#: Oldest snapshot [s] a frame shows while the session ticks (below the shortest period).
SNAPSHOT_AGE = 0.01
DEFAULT_HZ = 30.0
_CLIENT = re.compile(CLIENT_PATTERN)
_KEYS = {"hz", "operator", "takeover", "release", "network", "head"}
#: After a head input, head frames go out at least every HEAD_BURST_PERIOD [s] for HEAD_BURST [s].
HEAD_BURST, HEAD_BURST_PERIOD = 0.3, 0.001
USAGE = (
    'expected a JSON object: {"hz": N}, {"operator": {"position": [x, y, z], "wxyz": [4], '
    '"swivel": s}, "takeover": false}, {"network": {network settings}} and/or {"release": true}'
)


class BadMessageError(ValueError):
    """A client message that is refused, with the HTTP-like status of its error frame."""

    def __init__(self, status: int, detail: Any, **extra: Any) -> None:
        super().__init__(str(detail))
        self.status, self.detail, self.extra = status, detail, extra


def _rate(value: Any) -> float:
    """A frame rate [Hz] in (0, 60], or ValueError naming the range."""
    try:
        hz = float(value)
    except (TypeError, ValueError):
        hz = math.nan
    if isinstance(value, bool) or not math.isfinite(hz) or not 0 < hz <= MAX_HZ:
        raise ValueError(f"hz: {value!r} is not allowed (allowed: 0 < hz <= {MAX_HZ:g} Hz)")
    return hz


def _validation_items(exc: ValidationError, where: str = "operator") -> list[dict[str, Any]]:
    """pydantic errors as plain JSON (type, loc, msg)."""
    return [
        {"type": str(e.get("type", "")), "loc": [where, *e.get("loc", ())], "msg": str(e.get("msg", ""))}
        for e in exc.errors(include_url=False)
    ]


def _frame_now(entry: ManagedSession) -> bytes | None:
    """`_frame`, or None instead of waiting for the session lock (a tick batch or a long
    request holds it): the event loop calls this. (Only a probe: holding the session lock
    while the runner's snapshot lock is taken would invert their order and deadlock.)"""
    if not lock_is_free(entry):
        return None
    return _frame(entry)


def _frame(entry: ManagedSession) -> bytes:
    """The state frame (UTF-8 JSON), shared by every stream of the session while its
    snapshot is (one taken up to SNAPSHOT_AGE ago: the viewer's frame of this period,
    `FRAME_OFFSET` after the grid the streams send on, is one when this loop runs late)."""
    return state_json(entry, entry.snapshot(SNAPSHOT_AGE))


class _Stream:
    def __init__(
        self,
        ws: WebSocket,
        manager: SessionManager,
        entry: ManagedSession,
        hz: float,
        client: str,
        settings: Settings,
    ) -> None:
        self.ws, self.manager, self.entry, self.hz = ws, manager, entry, hz
        self.client = client
        self.max_frame = settings.max_frame_bytes
        # One allowance per client address, shared with its REST writes and other streams.
        limiter = getattr(ws.app.state, "write_limiter", None)
        host = ws.client.host if ws.client is not None else "?"
        self.bucket = None if limiter is None else SharedBucket(limiter, host)
        self.send_lock = asyncio.Lock()
        self.lease: Lease | None = None  # our hold on the control lock
        self.rate_changed = asyncio.Event()
        self.head_mode = "off"  # off | 1 (state + head frames) | only (head frames)
        self.head_burst_until = 0.0
        self.refusals = TokenBucket(REFUSAL_RATE, REFUSAL_BURST)
        self.deferred = 0  # frames put off in a row because the session lock was held
        self._grid = (0.0, 0)  # (rate [Hz], index) of the grid point last waited for
        # The server's direct write of a text frame, if it offers one (`limits.SEND_NOW`).
        self._send_now = ws.scope.get("extensions", {}).get(SEND_NOW, {}).get("send")

    async def send(self, text: str) -> None:
        async with self.send_lock:
            await self.ws.send_text(text)

    async def send_frame(self, payload: bytes) -> None:
        """Send a state frame (UTF-8 JSON text): written at once when the socket has room
        and no other send waits (the frames stay in order), else through the ASGI send,
        which waits for room; a client that stops reading for SEND_DEADLINE s ends it."""
        if self._send_now is not None and not self.send_lock.locked() and self._send_now(payload):
            return
        async with asyncio.timeout(SEND_DEADLINE):  # no task per frame, unlike wait_for
            await self.send(payload.decode())

    async def sender(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            if self.manager.get(self.entry.id) is not self.entry:
                await self.ws.close(4410, "session deleted")
                return
            if self.entry.handle.prefetch():  # the worker takes the snapshot: no wait below
                await asyncio.sleep(PREFETCH)
            # A client that stops reading fills the socket: the send stalls, and ends it.
            if self.head_mode != "only":
                text = _frame_now(self.entry)
                if text is None:  # the session is mid-tick: try again after the next prefetch
                    self.deferred += 1
                    if self.deferred <= MAX_DEFERRED:
                        continue
                    text = await asyncio.to_thread(_frame, self.entry)  # waits for the lock, off the loop
                self.deferred = 0
                await self.send_frame(text)
            if self.head_mode != "off":
                head = head_frame(self.entry)
                if head is not None:
                    async with asyncio.timeout(SEND_DEADLINE):
                        await self.send(head)
            now = loop.time()
            next_at = self._next_frame_at(now)
            if now < self.head_burst_until:
                next_at = min(next_at, now + HEAD_BURST_PERIOD)
            self.rate_changed.clear()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout_at(next_at):
                    await self.rate_changed.wait()

    def _next_frame_at(self, now: float) -> float:
        """When [s, loop clock] the next frame is due, `now` just after a frame was sent.

        Frames are due on the grid of whole periods of the loop's clock: all streams of one
        rate send in the same loop iteration (one wake-up of the loop for all of them
        instead of one each). The next one is the grid point after the one last waited
        for (uvloop's timers fire up to 1 ms early, as its clock has ms steps: "the grid
        point after now" would send the same point again). A frame that is late (the loop
        was busy past the next grid point) is still sent, at once, but only the newest
        point due: a sender that fell behind by more than a period (a stalled send) skips
        the points it missed and sends one frame, not a burst."""
        k = math.floor(now * self.hz)  # the newest grid point due by now
        if self.hz == self._grid[0]:
            k = max(k, self._grid[1] + 1)
        else:  # a new rate: its first grid point after now
            k += 1
        self._grid = (self.hz, k)
        return k / self.hz

    async def receiver(self) -> None:
        while True:
            # The lock holder must keep talking: silent for its lease time, it loses the lock.
            deadline = self.entry.lease_timeout if self.lease is not None else None
            try:
                message = await asyncio.wait_for(self.ws.receive(), deadline)
            except TimeoutError:
                self.leave()
                await self.error(408, f"control lock released: no message for {deadline:g} s")
                continue
            if message["type"] == "websocket.disconnect":
                return
            status = await self.answer(message)
            if status is not None and status not in _EXCUSED and self.refusals.take() > 0:
                # It does not listen: a last error frame, then it is cut off (not read again).
                detail = (
                    f"connection closed: more than {REFUSAL_BURST} messages refused "
                    f"(and {REFUSAL_RATE:g}/s after)"
                )
                await self.error(429, detail)
                await self.ws.close(1008, "too many refused messages")
                return
            # One message per turn of the loop: queued messages are taken without a wait,
            # so a burst would otherwise be answered in one go while everyone else waits.
            await asyncio.sleep(0)

    async def answer(self, message: Mapping[str, Any]) -> int | None:
        """Apply one client message; None, or the status of the error frame it got."""
        try:
            self.handle(self.decode(message))
            return None
        except BadMessageError as exc:
            return await self.error(exc.status, exc.detail, **exc.extra)
        except LockHeldError as exc:
            return await self.error(409, str(exc), holder=exc.holder)
        except ValidationError as exc:
            return await self.error(422, _validation_items(exc))
        except StateError as exc:  # e.g. a head input under e-stop
            return await self.error(409, str(exc))
        except (ValueError, TypeError, TelesarError) as exc:
            return await self.error(422, str(exc))
        except Exception as exc:  # e.g. JSON nested too deep: an error frame, not a close
            return await self.error(400, f"message refused: {type(exc).__name__}")

    async def error(self, status: int, detail: Any, **extra: Any) -> int:
        await self.send(dumps({"type": "error", "status": status, "detail": detail, **extra}))
        return status

    def decode(self, message: Mapping[str, Any]) -> Any:
        if self.bucket is not None:
            wait = self.bucket.take()
            if wait > 0:
                raise BadMessageError(
                    429, f"too many messages: at most {self.bucket.rate:g}/s; this one was dropped"
                )
        text = message.get("text")
        if text is None:
            raise BadMessageError(400, "binary frames are not accepted: send JSON text")
        if len(text) > self.max_frame:
            raise BadMessageError(413, f"message too large: at most {self.max_frame} bytes")
        try:
            return loads_strict(text)
        except ValueError as exc:
            raise BadMessageError(400, f"not valid JSON: {exc}") from None

    def handle(self, msg: Any) -> None:
        if not isinstance(msg, dict) or not msg or set(msg) - _KEYS:
            raise BadMessageError(422, USAGE)
        hz = _rate(msg["hz"]) if "hz" in msg else None
        takeover = msg.get("takeover", False)
        release = msg.get("release", False)
        if not isinstance(takeover, bool) or not isinstance(release, bool):
            raise BadMessageError(422, "takeover and release must be true or false")
        if "head" in msg:
            if not isinstance(msg["head"], dict):
                raise BadMessageError(422, 'head: expected {"wxyz": [4]} or {"yaw": y, "pitch": p}')
            try:
                h = HeadUpdate.model_validate(msg["head"])
            except ValidationError as exc:
                raise BadMessageError(422, _validation_items(exc, "head")) from None
            self.entry.session.set_head(h.yaw, h.pitch, h.wxyz, h.baseline, h.seq)
            self.head_burst_until = asyncio.get_running_loop().time() + HEAD_BURST
            self.rate_changed.set()
        if "operator" in msg:
            goal = OperatorUpdate.model_validate(msg["operator"])
            self.drive(goal, takeover)
        elif takeover:
            raise BadMessageError(
                422, 'takeover goes with an operator goal: {"operator": {...}, "takeover": true}'
            )
        if "network" in msg:  # network settings (telesar.api.routes.network), under the control lock
            self.entry.driving.check(self.client, self.lease.token if self.lease is not None else None)
            self.entry.session.set_network(
                NetworkUpdate.model_validate(msg["network"]).model_dump(exclude_none=True)
            )
        if release and self.lease is not None:
            self.entry.driving.release(self.lease)
            self.lease = None
        if hz is not None:
            self.hz = hz
            self.rate_changed.set()

    def drive(self, goal: OperatorUpdate, takeover: bool) -> None:
        """Apply `goal` as the session's driver (taking the lock if needed)."""
        driving = self.entry.driving
        held = self.lease is not None and driving.owns(self.lease)
        token = self.lease.token if self.lease is not None else None
        lease = driving.acquire(self.client, "stream", takeover=takeover, token=token)
        try:
            self.entry.set_goal(goal)
        except BaseException:
            if not held:  # a refused goal does not leave us holding a lock we just took
                driving.release(lease)
            raise
        self.lease = lease

    def leave(self) -> None:
        if self.lease is not None:
            self.entry.driving.release(self.lease)  # the driver left: the master holds
            self.lease = None


@router.websocket("/api/sessions/{session_id}/stream")
async def stream(ws: WebSocket, session_id: str) -> None:
    """State frames of one session at `hz` frames per second."""
    manager = get_manager(ws)
    settings = get_settings(ws)
    await ws.accept()
    entry = manager.get(session_id)
    if entry is None:
        await ws.close(4404, f"unknown session {session_id!r}"[:120])
        return
    try:
        hz = _rate(ws.query_params.get("hz", DEFAULT_HZ))
        client = ws.query_params.get("client") or f"stream-{id(ws):x}"
        if not _CLIENT.match(client):
            raise ValueError(
                "client: 1-64 letters, digits, space or ._:@+- (starting with a letter or digit)"
            )
    except ValueError as exc:
        await ws.close(1008, str(exc)[:120])
        return
    s = _Stream(ws, manager, entry, hz, client, settings)
    head = ws.query_params.get("head", "off")
    s.head_mode = {"0": "off", "off": "off", "1": "1", "true": "1", "only": "only"}.get(head, "off")
    tasks = [asyncio.create_task(s.sender()), asyncio.create_task(s.receiver())]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for t in done:
            err = t.exception()
            if err is not None and not isinstance(err, _GONE):
                log.warning("stream of session %s ended by %r", session_id, err, exc_info=err)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        s.leave()
