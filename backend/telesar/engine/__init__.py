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

Modules: `library` (loading and checks), `layout` (ctypes mirrors of the C structs),
`nominal` (the controllers' own arm models, the algebra for the Pinocchio cross-checks),
`compiled` (one session's C state and its sync with the Session's objects), `batch` (the
Python side of a batch around the C call), `state_io` (the whole state as bytes); the C
sources are in csrc/ (ts_tick.c the tick, ts_algebra.c the arm algebra, ts_kernels.c the
adapters to the sensor, swivel, operator and safety kernels, ts_head.c the slave head's
rate command and runaway check).
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import TYPE_CHECKING

from telesar.engine.library import (
    LIB_DIR,
    EngineUnavailableError,
    available,
    check_versions,
    load,
    unavailable_reason,
)

if TYPE_CHECKING:
    from telesar.sim.session import Session


def step_compiled(sessions: Sequence[Session], n: int) -> list[BaseException | None]:
    """Advance each session by n ticks: the compiled ones' C ticks in one call per round
    with the GIL released, the Python-engine ones by `step(n)`. Inputs, faults and
    recordings are handled between the C calls exactly as `Session.step` does. Entry i of
    the result is the exception session i raised (its remaining ticks are skipped) or None:
    a failing session never keeps the others from stepping (the runner's `step_all`)."""
    from telesar.engine.batch import step_many

    errors: list[BaseException | None] = [None] * len(sessions)
    # The head's rate command and runaway check are in the C tick (csrc/ts_head.c), so a
    # batch runs over head command boundaries.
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


__all__ = [
    "LIB_DIR",
    "EngineUnavailableError",
    "available",
    "check_versions",
    "load",
    "step_compiled",
    "unavailable_reason",
]
