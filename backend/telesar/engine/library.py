"""Loading the compiled engine's library: find it, open it with ctypes after `import mujoco`,
check that it was built against the loaded MuJoCo and with this package's struct layout,
and declare its functions' signatures. `load()` raises `EngineUnavailableError` saying
why it cannot (not built, e.g. no C compiler at install; another MuJoCo)."""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco

from telesar.engine import layout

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
