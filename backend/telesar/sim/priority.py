"""Scheduling priority of a stepping thread, as high as the OS permits.

On Linux `sched_setscheduler(0, ...)` and `setpriority(PRIO_PROCESS, tid, ...)` apply to
the calling thread only, so a runner thread can be real-time while the event loop and the
viewers stay at normal priority. A real-time thread preempts normal ones (a CPU hog at
normal priority cannot delay a tick); the kernel's real-time throttling (by default 95 %
of each second) still leaves the other threads of a saturated core some time.
"""

from __future__ import annotations

import os
import threading
from typing import Literal

Policy = Literal["fifo", "rr", "nice", "normal"]
ServerPolicy = Literal["rr", "nice", "normal"]
POLICIES: tuple[str, ...] = ("fifo", "rr", "nice", "normal")

#: Real-time priority (1-99) asked for with "fifo" / "rr": above the default 0 of normal
#: threads, below the kernel's own real-time threads (50 and up).
RT_PRIORITY = 10
#: Nice value asked for with "nice", or as the fallback when real time is not permitted.
NICE = -10
#: Real-time priority of the server's other threads with `raise_server_priority("rr")`:
#: below the stepping threads, above every normal process.
SERVER_RT_PRIORITY = 5


def raise_priority(
    policy: Policy = "fifo", rt_priority: int = RT_PRIORITY, nice: int = NICE, tid: int = 0
) -> str:
    """Raise the calling thread's priority (or thread / process `tid`'s: a worker process);
    returns what was granted, e.g. "SCHED_FIFO 10", "nice -10", or "normal (not
    permitted)" / "normal (not requested)".

    "fifo" / "rr": real-time policy, falling back to the nice value; "nice": the nice
    value only; "normal": leave it."""
    if policy not in POLICIES:
        raise ValueError(f"priority policy must be one of {POLICIES}, got {policy!r}")
    if policy == "normal":
        return "normal (not requested)"
    if policy in ("fifo", "rr") and hasattr(os, "sched_setscheduler"):
        name, value = ("SCHED_FIFO", os.SCHED_FIFO) if policy == "fifo" else ("SCHED_RR", os.SCHED_RR)
        value |= getattr(os, "SCHED_RESET_ON_FORK", 0)  # a forked child starts normal
        try:
            os.sched_setscheduler(tid, value, os.sched_param(rt_priority))
            return f"{name} {rt_priority}"
        except (OSError, ValueError):
            pass  # not permitted (no CAP_SYS_NICE / RLIMIT_RTPRIO): try nice
    if hasattr(os, "setpriority"):
        try:
            os.setpriority(os.PRIO_PROCESS, tid or threading.get_native_id(), nice)
            return f"nice {nice}"
        except (OSError, ValueError):
            pass
    return "normal (not permitted)"


def raise_server_priority(policy: ServerPolicy = "nice", nice: int = NICE) -> str:
    """Raise the calling thread's priority before the server starts its other threads
    (they inherit it), so that a thread holding the GIL is not preempted by other
    processes while a stepping thread waits for it; returns what was granted.

    "rr": SCHED_RR at `SERVER_RT_PRIORITY`, with SCHED_RESET_ON_FORK so that child
    processes start normal (falls back to the nice value); it also means a CPU-bound
    request (a long manual step) takes a core from normal processes, up to the kernel's
    real-time throttling (95 %). "nice": the nice value only. "normal": leave it."""
    if policy == "normal":
        return "normal (not requested)"
    if policy == "rr" and hasattr(os, "sched_setscheduler"):
        flags = getattr(os, "SCHED_RESET_ON_FORK", 0)
        try:
            os.sched_setscheduler(0, os.SCHED_RR | flags, os.sched_param(SERVER_RT_PRIORITY))
            return f"SCHED_RR {SERVER_RT_PRIORITY}"
        except (OSError, ValueError):
            pass
    return raise_priority("nice", nice=nice)
