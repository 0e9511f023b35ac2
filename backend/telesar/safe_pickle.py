"""A pickle reader for saved session states that admits only the classes of telesar, numpy
and a few builtin containers (a state blob read from a recording is untrusted input)."""

from __future__ import annotations

import io
import pickle
from typing import Any

from telesar.errors import StateError


class _Unpickler(pickle.Unpickler):
    SAFE = ("telesar.", "numpy", "collections", "copyreg", "_codecs")

    def find_class(self, module: str, name: str) -> Any:
        if module.startswith(self.SAFE) or (
            module == "builtins" and name in ("set", "frozenset", "slice", "complex")
        ):
            return super().find_class(module, name)
        raise StateError(f"the saved state holds a {module}.{name}, which it may not")


def loads(data: bytes) -> Any:
    """Unpickle `data`, refusing any class outside telesar, numpy and safe builtins."""
    return _Unpickler(io.BytesIO(data)).load()
