"""Giving a deleted session's memory back to the OS.

A deleted session is a web of reference cycles (session <-> runner handle, control lock
<-> entry, listeners): only Python's cyclic collector frees it, and its full collections
are rare, so ~10 MB per created-and-deleted session piled up. `release()` runs one after a
delete (cheap: the manager freezes the long-lived heap, `gc.freeze`, so a collection costs
~1-5 ms instead of 50-200 ms of GIL).
Then glibc keeps the freed memory in its per-thread arenas (+35 MB over the first 10
cycles here): `malloc_trim(0)` returns the free pages.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
from functools import lru_cache
from typing import Any

log = logging.getLogger("telesar.api")


@lru_cache(maxsize=1)
def _libc() -> Any:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name) if name else None
    except OSError:
        return None


def release() -> None:
    """After a delete: free the session's cycles and give the pages back."""
    gc.collect()
    trim()


def trim() -> bool:
    """Return free heap pages to the OS (glibc only; ctypes releases the GIL meanwhile).
    True if it ran."""
    libc = _libc()
    fn = getattr(libc, "malloc_trim", None) if libc is not None else None
    if fn is None:
        return False
    fn(0)
    return True


def rss_bytes() -> int:
    """Resident set size of this process [bytes] (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096
    except (OSError, ValueError, IndexError):
        return 0
