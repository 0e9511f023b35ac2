"""One event loop thread for every viser server of the process (`install`).

viser 1.1.1 runs each `ViserServer` on an event loop of its own, in a thread of its own.
With a server per session, 16 sessions' viewers were 16 loop threads, each woken for every
frame of its session to encode and send it; with the frame threads and the state streams'
event loop they queued for the interpreter's lock, and the streams fell behind although
the machine had idle CPU. Here every server's `_background_worker` gets, instead of a new
loop, a `LoopProxy` of one shared loop: its coroutines (the websocket server, the
producers, the GUI callbacks) run there, and its thread only waits for its server to stop.

The proxy forwards every call to the shared loop except running, stopping and closing it:
a server's run ends when its own coroutine does (`stop()` sets its stop event), and the
shared loop runs until the process ends. Futures, tasks and handles are the shared
loop's own. Code that compares loops must use `real_loop`.
"""

from __future__ import annotations

import asyncio
import threading
import types
from collections.abc import Awaitable
from typing import Any, TypeVar

T = TypeVar("T")

_lock = threading.Lock()
_shared: asyncio.AbstractEventLoop | None = None
_installed = False


def shared_loop() -> asyncio.AbstractEventLoop:
    """The process's viser loop (started on first use, in a daemon thread)."""
    global _shared
    with _lock:
        if _shared is None or _shared.is_closed():
            loop = asyncio.new_event_loop()
            threading.Thread(target=loop.run_forever, name="telesar-viser-loop", daemon=True).start()
            _shared = loop
        return _shared


class LoopProxy(asyncio.AbstractEventLoop):
    """`real` as one viser server's own loop (see the module notes)."""

    def __init__(self, real: asyncio.AbstractEventLoop) -> None:
        self.real = real

    def run_until_complete(self, future: Awaitable[T]) -> T:  # type: ignore[override]
        """Run `future` (a coroutine) on the shared loop; returns its result when done."""
        return asyncio.run_coroutine_threadsafe(future, self.real).result()  # type: ignore[arg-type]

    def run_forever(self) -> None:
        raise RuntimeError("the shared viser loop runs on its own thread")

    def stop(self) -> None:  # the server's run has ended; the shared loop goes on
        pass

    def close(self) -> None:
        pass

    def is_running(self) -> bool:
        return self.real.is_running()

    def is_closed(self) -> bool:
        return self.real.is_closed()


def _forward(name: str) -> Any:
    def method(self: LoopProxy, *args: Any, **kwargs: Any) -> Any:
        return getattr(self.real, name)(*args, **kwargs)

    method.__name__ = name
    return method


for _name in dir(asyncio.AbstractEventLoop):
    if not _name.startswith("_") and _name not in LoopProxy.__dict__:
        setattr(LoopProxy, _name, _forward(_name))


def real_loop(loop: asyncio.AbstractEventLoop) -> asyncio.AbstractEventLoop:
    """The loop that runs `loop`'s callbacks (itself, or a proxy's shared loop)."""
    return loop.real if isinstance(loop, LoopProxy) else loop


class _AsyncioForViser(types.ModuleType):
    """The `asyncio` module as viser's `_infra` sees it: `new_event_loop` gives a proxy of
    the shared loop (only `_background_worker` calls it there)."""

    def __getattr__(self, name: str) -> Any:
        return getattr(asyncio, name)

    @staticmethod
    def new_event_loop() -> asyncio.AbstractEventLoop:
        return LoopProxy(shared_loop())  # type: ignore[abstract]  # its methods are set below the class


def install() -> None:
    """Run every viser server started from now on on the shared loop (idempotent)."""
    global _installed
    if _installed:
        return
    import viser
    from viser.infra import _infra

    if viser.__version__ != "1.1.1" or getattr(_infra, "asyncio", None) is not asyncio:
        return  # another viser: its own loops (the patch is made for 1.1.1's worker)
    _infra.asyncio = _AsyncioForViser("asyncio")
    _installed = True
