"""JSON without NaN: non-finite numbers become null, and request bodies with NaN or
Infinity literals are rejected (Python's json accepts them by default)."""

from __future__ import annotations

import json
import math
from typing import Any

import msgspec
import numpy as np
from starlette.responses import JSONResponse

#: Exact types `sanitize` returns as they are (checked first: most leaves are these).
_PLAIN = frozenset({int, str, bool, type(None)})


def sanitize(obj: Any) -> Any:
    """`obj` with numpy values as Python ones and non-finite floats as None."""
    if type(obj) in _PLAIN:
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): sanitize(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [sanitize(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return array(obj)
    if isinstance(obj, np.generic):
        return sanitize(obj.item())
    return obj


def array(a: np.ndarray) -> list[Any]:
    """A float array as nested lists, non-finite entries as None."""
    a = np.asarray(a)
    out = a.tolist()
    if a.dtype.kind != "f":
        return out
    # A vector (most of a state body) is finite when its sum is: one C loop over the list
    # instead of two numpy calls; a sum that overflows takes the exact path below.
    if a.ndim == 1 and math.isfinite(sum(out)):
        return out
    bad = ~np.isfinite(a)
    if bad.any():
        obj = a.astype(object)
        obj[bad] = None
        return list(obj.tolist())
    return out


#: msgspec writes JSON ~5x faster than json and writes non-finite floats as null.
_encoder = msgspec.json.Encoder()


def dumpb(obj: Any) -> bytes:
    """Compact UTF-8 JSON of `obj` (sanitized if needed); never emits NaN or Infinity."""
    try:
        return _encoder.encode(obj)
    except (TypeError, ValueError, OverflowError):  # numpy scalars, odd keys: the json path
        return json.dumps(sanitize(obj), allow_nan=False, separators=(",", ":")).encode()


def dumps(obj: Any) -> str:
    """`dumpb` as text."""
    return dumpb(obj).decode()


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON; numbers must be finite")


def loads_strict(data: str | bytes) -> Any:
    """json.loads that rejects NaN, Infinity and -Infinity (raises json.JSONDecodeError)."""
    try:
        text = data.decode("utf-8") if isinstance(data, bytes | bytearray) else data
    except UnicodeDecodeError as exc:
        raise json.JSONDecodeError(f"not UTF-8: {exc.reason}", "", exc.start) from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except ValueError as exc:
        if isinstance(exc, json.JSONDecodeError):
            raise
        raise json.JSONDecodeError(str(exc), text, 0) from None


class SafeJSONResponse(JSONResponse):
    """JSONResponse that writes non-finite floats as null instead of failing."""

    def render(self, content: Any) -> bytes:
        return dumps(content).encode("utf-8")
