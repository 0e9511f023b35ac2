"""The compiled engine: the session's 1 kHz tick in C on MuJoCo's C API.

Why C on MuJoCo's C API (not C++ on Pinocchio's headers): the `mujoco` wheel ships the
headers and `libmujoco.so`, so the library compiles in a fraction of a second with any C
compiler and depends on one ABI only, MuJoCo's, which is checked at import. A C++ build on
Pinocchio's headers costs 23-66 s of CPU and 1.3-2.5 GB of memory per translation unit,
needs Eigen headers the wheels do not ship, and ties the binary to one pin/Eigen/Boost
build. MuJoCo's algebra (mj_jacSite, mj_jacDot, mj_rne, mj_crb) agrees with Pinocchio to
~1e-14 on the same MJCF, which the cross-check tests hold to 1e-12.

The library is plain C loaded with ctypes: a ctypes call of a CDLL releases the GIL for its
whole duration, so one call steps many sessions for many ticks with the GIL released.

`load()` returns the library or raises `EngineUnavailableError` saying why (not built, e.g. no
C compiler at install; built against another MuJoCo than the one loaded).
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco

from telesar.engine import layout

if TYPE_CHECKING:
    from telesar.sim.session import Session

_LIB: ctypes.CDLL | None = None
_ERROR: str | None = None


class EngineUnavailableError(ImportError):
    """The compiled engine cannot be used here (the message says why and what to do)."""


#: Where `pip install -e .` (or a wheel) puts the compiled library.
LIB_DIR = os.path.dirname(os.path.abspath(__file__))


def _find() -> str:
    found = sorted(glob.glob(os.path.join(LIB_DIR, "_tsengine*.so")))
    if not found:
        raise EngineUnavailableError(
            "telesar's compiled engine is not built (no _tsengine*.so beside telesar/engine): "
            "`pip install -e .` builds it and needs a C compiler (e.g. Debian's gcc); "
            "without one use SessionConfig(engine='python')"
        )
    return found[-1]


def check_versions(header: int, library: int) -> None:
    """The MuJoCo version the engine was compiled with (mjVERSION_HEADER) must be the one of
    the loaded library (mj_version()): MuJoCo's structs change between versions."""
    if header != library:
        raise EngineUnavailableError(
            f"telesar's compiled engine was built against MuJoCo headers {header} but MuJoCo "
            f"library {library} is loaded (mujoco {mujoco.__version__}): rebuild it with `pip install -e .`"
        )


def _open() -> ctypes.CDLL:
    path = _find()
    lib = ctypes.CDLL(path)  # after `import mujoco`: libmujoco's SONAME is already loaded
    lib.ts_header_version.restype = ctypes.c_int
    lib.ts_library_version.restype = ctypes.c_int
    lib.ts_abi.restype = ctypes.c_int
    lib.ts_layout_check.restype = ctypes.c_int64
    lib.ts_layout_check.argtypes = [ctypes.c_int64]
    check_versions(lib.ts_header_version(), lib.ts_library_version())
    layout.check(lib)
    P, I64 = ctypes.c_void_p, ctypes.c_int64
    lib.ts_arm_algebra.restype = None
    lib.ts_arm_algebra.argtypes = [P, P, P, P, I64, P, P, P, P, P, P, P]
    lib.ts_run.restype = None
    lib.ts_run.argtypes = [P, I64]
    lib.ts_log3.argtypes = [P, P]
    lib.ts_exp3.argtypes = [P, P]
    lib.ts_step_worlds.restype = None
    lib.ts_step_worlds.argtypes = [P, P, I64, I64]
    lib.ts_save_data.restype = I64
    lib.ts_save_data.argtypes = [P, P, I64]
    lib.ts_load_data.restype = I64
    lib.ts_load_data.argtypes = [P, P, I64]
    return lib


def load() -> ctypes.CDLL:
    """The compiled library (cached), or EngineUnavailableError with the reason."""
    global _LIB, _ERROR
    if _LIB is not None:
        return _LIB
    if _ERROR is not None:
        raise EngineUnavailableError(_ERROR)
    try:
        _LIB = _open()
    except EngineUnavailableError as e:
        _ERROR = str(e)
        raise
    except OSError as e:
        _ERROR = f"telesar's compiled engine could not be loaded: {e}; rebuild it with `pip install -e .`"
        raise EngineUnavailableError(_ERROR) from e
    return _LIB


def available() -> bool:
    """True if the compiled engine loads here."""
    try:
        load()
    except EngineUnavailableError:
        return False
    return True


def unavailable_reason() -> str | None:
    """Why the compiled engine does not load (None if it does)."""
    try:
        load()
    except EngineUnavailableError as e:
        return str(e)
    return None


def step_compiled(sessions: Sequence[Session], n: int) -> list[BaseException | None]:
    """Advance each session by n ticks: the compiled ones' C ticks in one call per round
    with the GIL released, the Python-engine ones by `step(n)`. Inputs, faults and
    recordings are handled between the C calls exactly as `Session.step` does. Entry i of
    the result is the exception session i raised (its remaining ticks are skipped) or None:
    a failing session never keeps the others from stepping (the runner's `step_all`)."""
    from telesar.engine.compiled import step_many

    errors: list[BaseException | None] = [None] * len(sessions)
    compiled = [i for i, s in enumerate(sessions) if getattr(s, "_engine", None) is not None]
    with contextlib.ExitStack() as locks:
        for i in compiled:  # as Session.step: inputs wait for the tick boundary
            locks.enter_context(sessions[i].lock)
        sub: list[BaseException | None] = [None] * len(compiled)
        step_many([sessions[i] for i in compiled], n, sub)
        for i, err in zip(compiled, sub, strict=True):
            errors[i] = err
    done = set(compiled)
    for i, s in enumerate(sessions):
        if i not in done:
            try:
                s.step(n)
            except Exception as exc:  # isolated per session, as the runner's step_all
                errors[i] = exc
    return errors


__all__ = ["EngineUnavailableError", "available", "load", "step_compiled", "unavailable_reason"]
