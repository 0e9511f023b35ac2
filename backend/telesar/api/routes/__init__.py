"""The HTTP and WebSocket routes, one module per resource. A route is thin: it takes what
it needs from `telesar.api.deps`, validates with `telesar.api.schemas`, and calls the
manager or the domain. Routes never import one another; only `telesar.api.app` imports them."""
