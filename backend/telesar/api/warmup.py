"""Route state built before the first request.

FastAPI builds an included router's routes (their dependency trees, request and response
validators) the first time a request is matched against that router: ~0.2 s of CPU for
this application, on the event loop, paid by whichever request first walks past a router
nobody has used yet. A state stream (its router comes late) was that request in a flood
case, and every e-stop waited behind it. `warm_routes` walks every route once with a path
no route has, so that work is done at startup (in a thread, before the port opens)."""

from __future__ import annotations

from starlette.routing import BaseRoute
from starlette.types import Scope

#: A path that matches no route: the walk visits every router and builds each.
_NOWHERE = "/api/-warm-up-/-"


def warm_routes(routes: list[BaseRoute]) -> int:
    """Match an HTTP and a WebSocket request for `_NOWHERE` against each of `routes` (an
    app's `app.router.routes`): every included router builds its routes now. Returns the
    number of routes walked."""
    scopes: list[Scope] = [
        {"type": kind, "path": _NOWHERE, "root_path": "", "method": "GET", "headers": [], "query_string": b""}
        for kind in ("http", "websocket")
    ]
    for route in routes:
        for scope in scopes:
            route.matches(scope)
    return len(routes)
