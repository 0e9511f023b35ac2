"""Memory a worker process shares with the server (csrc/ts_arena.h), for the C state of
sessions that a worker process steps (telesar.engine.crunner, `isolation="process"`).

`install()` maps one shared region (reserved, backed page by page as it is written) and
routes MuJoCo's allocations to it, so every mjModel / mjData made afterwards (the plant
worlds, the nominal arms) is shared. The engine's own buffers come from `struct`, `zeros`,
`empty` and `shared`, which use the region once it is installed and ordinary memory before
(a process that never installs it, e.g. the tests of one engine, is unchanged). The region
is mapped before any worker process is forked, so its addresses are the same in all of
them: the pointers in a session's C struct mean the same everywhere.
"""

from __future__ import annotations

import ctypes
import threading
import weakref
from typing import Any, TypeVar

import numpy as np

from telesar.engine.library import load

#: Bytes reserved for the region (virtual: only the pages written are backed). A session
#: uses ~15 MB of it (its worlds, nominal arms, telemetry and network ring).
SIZE = 16 << 30
#: What `ts_arena_session_shared` codes mean: the first buffer of a session not shared.
UNSHARED = {
    1: "the session struct",
    2: "a plant world's mjModel / mjData",
    3: "a nominal arm's mjModel / mjData",
    4: "the channel ring",
    5: "the telemetry buffer",
    6: "the energy telemetry buffer",
    7: "the noise buffer",
    8: "the delivery plan",
    9: "the operator script",
}

T = TypeVar("T", bound=ctypes.Structure)
_lock = threading.Lock()
_state: dict[str, Any] = {"on": False, "error": None}
_P, _I64 = ctypes.c_void_p, ctypes.c_int64
_READY: set[int] = set()  # libraries whose arena functions have their signatures


def _lib() -> ctypes.CDLL:
    lib = load()
    if id(lib) not in _READY:
        sig: dict[str, tuple[Any, list[Any]]] = {
            "ts_arena_open": (_I64, [_I64]),
            "ts_arena_base": (_I64, []),
            "ts_arena_size": (_I64, []),
            "ts_arena_used": (_I64, []),
            "ts_arena_top": (_I64, []),
            "ts_arena_alloc": (_P, [_I64]),
            "ts_arena_free": (None, [_P]),
            "ts_arena_contains": (_I64, [_P]),
            "ts_arena_hook_mujoco": (_I64, []),
            "ts_arena_session_shared": (_I64, [_P]),
        }
        for name, (res, args) in sig.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args
        _READY.add(id(lib))
    return lib


def install(size: int = SIZE) -> str | None:
    """Map the region and hook MuJoCo's allocator (once per process); returns None, or why
    it could not (then workers run as threads)."""
    with _lock:
        if _state["on"]:
            return None
        if _state["error"] is not None:
            return str(_state["error"])
        lib = _lib()
        err = int(lib.ts_arena_open(size))
        if err < 0:
            _state["error"] = f"could not map {size >> 20} MiB of shared memory (errno {-err})"
        elif lib.ts_arena_hook_mujoco() != 0:
            _state["error"] = "MuJoCo's allocator is already hooked by another library"
        else:
            _state["on"] = True
        return None if _state["on"] else str(_state["error"])


def active() -> bool:
    """Whether the region is installed (new engine buffers are shared)."""
    return bool(_state["on"])


def contains(address: int | None) -> bool:
    return bool(address) and bool(_lib().ts_arena_contains(address))


def usage() -> dict[str, int]:
    """Bytes in live blocks, the region's high-water mark and its size."""
    lib = _lib()
    return {
        "used": int(lib.ts_arena_used()),
        "top": int(lib.ts_arena_top()),
        "size": int(lib.ts_arena_size()),
    }


def _block(nbytes: int) -> tuple[int, Any]:
    """A zeroed block of the region and an object that frees it when collected."""
    lib = _lib()
    addr = lib.ts_arena_alloc(max(nbytes, 1))
    if not addr:
        raise MemoryError(f"the shared worker memory ({usage()['size'] >> 20} MiB) is full")
    owner = (ctypes.c_char * max(nbytes, 1)).from_address(addr)
    weakref.finalize(owner, lib.ts_arena_free, addr)
    return addr, owner


def struct(cls: type[T]) -> T:
    """A zeroed `cls()`, in the region if it is installed."""
    if not active():
        return cls()
    addr, owner = _block(ctypes.sizeof(cls))
    obj = cls.from_address(addr)
    obj._arena_owner = owner  # frees the block with the struct
    return obj


def zeros(shape: int | tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
    """`np.zeros`, in the region if it is installed."""
    if not active():
        return np.zeros(shape, dtype)
    dt = np.dtype(dtype)
    n = int(np.prod(shape)) * dt.itemsize
    _, owner = _block(n)
    return np.frombuffer(owner, dt, count=n // dt.itemsize).reshape(shape)


empty = zeros  # a block is zeroed anyway


def shared(a: np.ndarray) -> np.ndarray:
    """`a` if the region is not installed or `a` is a C-contiguous array in it, else a
    C-contiguous copy in the region."""
    if not active() or (a.flags.c_contiguous and contains(a.ctypes.data if a.size else None)):
        return a
    out = zeros(a.shape, a.dtype)
    out[...] = a
    return out


def unshared(session_ptr: int) -> str | None:
    """What the C tick of the session at `session_ptr` would read outside the region (a
    worker process would see the server's memory as it was at the fork), or None."""
    code = int(_lib().ts_arena_session_shared(session_ptr))
    return None if code == 0 else UNSHARED.get(code, f"buffer {code}")
