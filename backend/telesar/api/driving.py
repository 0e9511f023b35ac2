"""The control lock: one driver per session, the others watch.

A client takes the lock (POST /api/sessions/{id}/lock {"client": NAME}) to move the
operator target or change the session (PUT operator, control, environment; POST step,
pause, resume, reset, recording start/stop; DELETE the session). While someone holds it, those writes from anyone else get 409
naming the holder; while nobody holds it they are allowed (scripts keep working). A
write is the holder's only when it carries the lease (`X-Telesar-Lease`), a secret only
the holder has: the holder's name (shown in 409s and GET .../lock) grants nothing, and a
lock is renewed only with its lease. Taking a held lock needs {"takeover": true}. E-stop,
reads and the stream's frames need no lock. A 3D viewer may take the lock too
(kind "viewer", its button "Take control"; released when it disconnects).

A REST lease expires after `timeout` [s] (the session's operator_timeout x
`Settings.lease_factor`) without a write from its holder. A state-stream client takes the
lock implicitly with its first {"operator": ...} message and keeps it while connected.
Taking the lock attaches the holder as the session's driver (`Session.attach_driver`:
its operator watchdog watches the holder's inputs); releasing it, its expiry or the
stream holder's disconnect detaches it (`Session.detach_driver`: the master holds).
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from telesar.errors import StateError

Kind = Literal["rest", "stream", "viewer"]

#: Pattern of a client name.
CLIENT_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9 ._:@+-]{0,63}$"


class LockHeldError(StateError):
    """Somebody else drives the session (HTTP 409)."""

    def __init__(self, session_id: str, holder: str, what: str = "") -> None:
        self.holder = holder
        super().__init__(
            f"session {session_id!r} is driven by {holder!r}{what}; take the control lock "
            'with takeover (POST .../lock {"client": ..., "takeover": true}) or wait for it '
            "to be released"
        )


@dataclass
class Lease:
    client: str
    kind: Kind
    token: str = field(default_factory=lambda: secrets.token_urlsafe(18))
    since: float = field(default_factory=time.time)  # Unix time [s]
    seen: float = field(default_factory=time.monotonic)  # the holder's last write


class ControlLock:
    """The lock of one session. Every change of holder is passed to `on_change` (the new
    holder's name, or None when nobody holds it): the manager mirrors it into the session
    as its driver. `on_change` is called with the lock's mutex held."""

    def __init__(self, session_id: str, timeout: float, on_change: Callable[[str | None], None]) -> None:
        self.session_id = session_id
        self.timeout = timeout  # REST lease expiry [s]
        self._on_change = on_change
        self._holder: Lease | None = None
        self._mutex = threading.Lock()

    # -- the session's driver ----------------------------------------------------------------
    def _attach(self, name: str) -> None:
        self._on_change(name)

    def _detach(self) -> None:
        self._on_change(None)

    # -- queries --------------------------------------------------------------------------------
    @property
    def holder(self) -> Lease | None:
        self.expire()
        return self._holder

    def describe(self, lease: Lease | None = None, with_token: bool = False) -> dict[str, Any]:
        h = lease if lease is not None else self.holder
        out: dict[str, Any] = {
            "session": self.session_id,
            "holder": None if h is None else h.client,
            "kind": None if h is None else h.kind,
            "since": None if h is None else h.since,
            "expires_in": None,
        }
        if h is not None and h.kind == "rest":
            out["expires_in"] = round(max(0.0, self.timeout - (time.monotonic() - h.seen)), 3)
        if with_token and h is not None:
            out["lease"] = h.token
        return out

    @staticmethod
    def _is(h: Lease, client: str | None, token: str | None) -> bool:
        """The caller is `h`'s holder: it has the lease (a name is not a credential)."""
        return bool(token) and secrets.compare_digest(str(token).encode(), h.token.encode())

    # -- changes --------------------------------------------------------------------------------
    def acquire(
        self, client: str, kind: Kind = "rest", takeover: bool = False, token: str | None = None
    ) -> Lease:
        """Take (or renew) the lock for `client`; LockHeldError if someone else holds it."""
        self.expire()
        with self._mutex:
            h = self._holder
            # Renewing needs the lease itself, never just the same name.
            mine = h is not None and self._is(h, client, token) and h.kind == kind
            if h is not None and mine:
                h.seen = time.monotonic()
                if h.client != client:
                    h.client = client
                    self._attach(client)
                return h
            if h is not None and not takeover:
                raise LockHeldError(self.session_id, h.client)
            lease = Lease(client, kind)
            self._holder = lease
            self._attach(client)
            return lease

    def release(self, lease: Lease) -> bool:
        """Give `lease` back (no-op if it no longer holds the lock)."""
        with self._mutex:
            if self._holder is not lease:
                return False
            self._holder = None
            self._detach()
            return True

    def release_by(self, client: str | None, token: str | None) -> bool:
        """Release for a REST caller: True if it held the lock, False if nobody did;
        LockHeldError if someone else does."""
        self.expire()
        with self._mutex:
            h = self._holder
            if h is None:
                return False
            if not self._is(h, client, token):
                raise LockHeldError(self.session_id, h.client, " (only the holder releases the lock)")
            self._holder = None
            self._detach()
            return True

    def check(self, client: str | None, token: str | None) -> None:
        """A lock-guarded write: allowed if nobody holds the lock or the caller does (its
        lease is then renewed); LockHeldError otherwise."""
        h = self.holder
        if h is None:
            return
        if not self._is(h, client, token):
            raise LockHeldError(self.session_id, h.client)
        h.seen = time.monotonic()

    def owns(self, lease: Lease) -> bool:
        return self._holder is lease

    def expire(self) -> bool:
        """Drop a REST lease idle for longer than `timeout`; True if one was dropped."""
        h = self._holder
        if h is None or h.kind != "rest" or time.monotonic() - h.seen <= self.timeout:
            return False
        with self._mutex:
            if self._holder is h:
                self._holder = None
                self._detach()
                return True
        return False
