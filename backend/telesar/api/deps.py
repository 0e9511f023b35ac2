"""FastAPI dependencies: the settings, the session manager, a session by id, and a
session whose control lock the caller may write through (`Driven`)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, HTTPException, Path
from starlette.requests import HTTPConnection

from telesar.api.manager import ManagedSession, SessionManager
from telesar.config import Settings


def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.settings


def get_manager(conn: HTTPConnection) -> SessionManager:
    """The session manager (of an HTTP request or a WebSocket)."""
    return conn.app.state.manager


def not_found(manager: SessionManager, session_id: str) -> HTTPException:
    ids = ", ".join(sorted(manager.sessions)) or "none"
    return HTTPException(404, f"unknown session {session_id!r}; sessions: {ids}")


def get_entry(
    session_id: Annotated[str, Path(description="session id (GET /api/sessions)")],
    manager: Annotated[SessionManager, Depends(get_manager)],
) -> ManagedSession:
    entry = manager.get(session_id)
    if entry is None:
        raise not_found(manager, session_id)
    return entry


Manager = Annotated[SessionManager, Depends(get_manager)]
Entry = Annotated[ManagedSession, Depends(get_entry)]

ClientHeader = Annotated[
    str | None,
    Header(description="the calling client's name, as given to POST .../lock", max_length=256),
]
LeaseHeader = Annotated[str | None, Header(description="the lease returned by POST .../lock", max_length=256)]


def get_driven(
    entry: Entry, x_telesar_client: ClientHeader = None, x_telesar_lease: LeaseHeader = None
) -> ManagedSession:
    """The session, if the caller may change it: nobody holds its control lock, or the
    caller does (409 naming the holder otherwise; see `telesar.api.driving`)."""
    entry.driving.check(x_telesar_client, x_telesar_lease)
    return entry


Driven = Annotated[ManagedSession, Depends(get_driven)]
