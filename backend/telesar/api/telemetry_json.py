"""The JSON body of GET .../telemetry, built off the event loop in bounded pieces and
shared by the clients that ask for the same window at about the same time.

- Arrays are encoded by orjson (numpy-aware, ~15x the stdlib's speed; NaN and infinities
  as null) in chunks of at most CHUNK_VALUES numbers, the GIL handed over between chunks:
  one call never holds it for more than ~0.5 ms (the stdlib's `json.dumps` of one 1000x6
  signal held it 20 ms: the loop and the realtime runner waited).
- The last body of each session is kept with its key (window, rate, fields) and the tick
  it ends at: a request for the same key is answered with it while the session has not
  ticked since, or, for a realtime session, for MAX_AGE s (its window then ends at most
  MAX_AGE s in the past). A reset starts a new body.
"""

from __future__ import annotations

import threading
import time
import weakref
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import orjson

from telesar.api.manager import ManagedSession

#: Most numbers per orjson call.
CHUNK_VALUES = 16_384
#: Longest [s] a realtime session's body is reused for.
MAX_AGE = 0.2

_OPTIONS = orjson.OPT_SERIALIZE_NUMPY
#: Per session id: (the session, weakly; key, built at [s, monotonic], tick, total_ticks, body).
_cache: dict[str, tuple[weakref.ref[ManagedSession], Any, float, int, int, bytes]] = {}
_cache_lock = threading.Lock()


def encode_array(a: np.ndarray) -> bytes:
    """JSON of a 1-D or 2-D float array (rows as lists), non-finite numbers as null, in
    chunks of rows (the GIL is released between them)."""
    a = np.asarray(a)
    if a.dtype.kind != "f":
        a = a.astype(float)
    width = int(np.prod(a.shape[1:])) if a.ndim > 1 else 1
    step = max(1, CHUNK_VALUES // max(width, 1))
    parts = []
    for i in range(0, len(a), step):
        parts.append(orjson.dumps(np.ascontiguousarray(a[i : i + step]), option=_OPTIONS)[1:-1])
        time.sleep(0)  # let the loop and the runner in
    return b"[" + b",".join(p for p in parts if p) + b"]"


def encode_body(head: Mapping[str, Any], data: Mapping[str, np.ndarray]) -> bytes:
    """`{**head, "data": {name: array}}` as JSON bytes (arrays through `encode_array`)."""
    fields = [orjson.dumps(name) + b":" + encode_array(values) for name, values in data.items()]
    start = orjson.dumps(dict(head))[:-1]
    sep = b"," if len(start) > 1 else b""
    return start + sep + b'"data":{' + b",".join(fields) + b"}}"


def cached_body(entry: ManagedSession, key: Any, build: Callable[[], bytes]) -> bytes:
    """The body for `key` of `entry`: the kept one if still valid (see the module notes),
    else `build()` (then kept)."""
    session = entry.session
    # The live tick (a C runner's window may be ahead of session.tick); total - tick only
    # changes on a reset, so the Python values give it.
    tick, now = entry.handle.live_tick(), time.monotonic()
    total = tick + session.total_ticks - session.tick
    with _cache_lock:
        kept = _cache.get(entry.id)
    if kept is not None:
        ref, k, stamp, k_tick, k_total, body = kept
        same_run = tick - k_tick == total - k_total  # no reset in between
        fresh = tick == k_tick or (entry.clock == "realtime" and now - stamp <= MAX_AGE)
        if ref() is entry and k == key and same_run and fresh:
            return body
    body = build()
    with _cache_lock:
        for sid in [sid for sid, v in _cache.items() if v[0]() is None]:  # deleted sessions
            del _cache[sid]
        _cache[entry.id] = (weakref.ref(entry), key, now, tick, total, body)
    return body
