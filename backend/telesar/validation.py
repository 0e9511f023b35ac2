"""The one check of numeric input: a finite float array of a given size or shape, or a
`ParameterError` naming the input (and what is allowed)."""

from __future__ import annotations

import math

import numpy as np

from telesar.errors import ParameterError

Array = np.ndarray


def finite_array(name: str, value: object, shape: int | tuple[int, ...], allowed: str | None = None) -> Array:
    """`value` as a float array: with an int `shape`, a flat vector of that many numbers
    (any nesting); with a tuple, exactly that shape. ParameterError naming `name` if it is
    not numbers, has the wrong size or shape, or is not finite."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, f"not a number or list of numbers: {value!r}", allowed) from None
    if isinstance(shape, int):
        a = a.reshape(-1)
        if a.size != shape:
            raise ParameterError(name, f"expected {shape} number(s), got {a.size}", allowed)
    elif a.shape != shape:
        raise ParameterError(name, f"shape {a.shape}", allowed or f"shape {shape}")
    values = a.ravel().tolist()
    # One sum: finite iff every entry is (unless finite entries overflow it).
    if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
        raise ParameterError(name, f"not finite: {a.tolist()}", allowed or "finite numbers")
    return a
