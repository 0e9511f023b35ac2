"""One encoding of a frame for all the viewers of a session.

viser 1.1.1 sends each client's windows of the shared (broadcast) message buffer from its
own producer task (`viser.infra._infra._message_producer`), which serializes, msgpacks and
zstd-compresses every window again for every client: with 8 viewers a frame is encoded 8
times on viser's event loop, in series before the last viewer gets it. `install()` puts in
a producer that writes the same wire format but keeps the last few encoded windows per
buffer, keyed by the identity of their messages: a window another client already got (the
same message objects in the same order, the common case: every viewer of a session reads
the same frames) is sent as the same bytes. A window that differs (a late joiner's
backlog, a slow client's merged frames) is encoded as before.

Everything runs on the viser server's event loop thread, so the cache needs no lock (the
compressor is per thread: one process runs a viser server per session).
`timestampSec` in a shared frame is the time of its first encoding.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Any

#: Encoded windows kept per buffer (a client more frames behind encodes its own).
CACHE_WINDOWS = 8

_installed = False


def encode_window(outgoing: Any) -> bytes:
    """A window of messages in viser 1.1.1's wire format (see `_message_producer`): 8-byte
    msgpack length, 8-byte compressed length, zstd msgpack, 8-byte-aligned raw buffers."""
    import msgspec
    from viser.infra._infra import _append_aligned_buffers

    binary_buffers: list[memoryview] = []
    serialized = tuple(m.as_serializable_dict(binary_buffers) for m in outgoing)
    inner = msgspec.msgpack.encode(
        {
            "messages": serialized,
            "timestampSec": time.perf_counter(),
            "binaryBufferLengths": tuple(b.nbytes for b in binary_buffers),
        }
    )
    compressed = _zstd().compress(inner)
    parts: list[bytes | memoryview] = [
        len(inner).to_bytes(8, "little"),
        len(compressed).to_bytes(8, "little"),
        compressed,
    ]
    _append_aligned_buffers(parts, binary_buffers, 16 + len(compressed))
    return b"".join(parts)


_local = threading.local()


def _zstd() -> Any:
    """This thread's compressor: a ZstdCompressor must not be used by two threads at once
    (each session's viser server encodes on its own event loop thread; one shared
    compressor crashed the process with several sessions' viewers)."""
    comp = getattr(_local, "compressor", None)
    if comp is None:
        import zstandard

        comp = _local.compressor = zstandard.ZstdCompressor(level=1)  # viser's level
    return comp


class WindowCache:
    """The last CACHE_WINDOWS encoded windows of one message buffer."""

    def __init__(self) -> None:
        self._windows: OrderedDict[tuple[int, ...], tuple[tuple[Any, ...], bytes]] = OrderedDict()
        self.encoded = 0  # windows encoded
        self.shared = 0  # windows sent from the cache

    def frame(self, outgoing: Any) -> bytes:
        """The wire bytes of `outgoing` (a sequence of viser messages)."""
        messages = tuple(outgoing)
        key = tuple(map(id, messages))
        hit = self._windows.get(key)
        # The cache holds the messages, so their ids are not reused while the entry lives;
        # the identity check is the guard anyway.
        if hit is not None and all(a is b for a, b in zip(hit[0], messages, strict=True)):
            self.shared += 1
            return hit[1]
        data = encode_window(messages)
        self.encoded += 1
        self._windows[key] = (messages, data)
        while len(self._windows) > CACHE_WINDOWS:
            self._windows.popitem(last=False)
        return data


def cache_of(buffer: Any) -> WindowCache:
    """The window cache of a viser message buffer (made on first use)."""
    cache = getattr(buffer, "_telesar_windows", None)
    if cache is None:
        cache = WindowCache()
        buffer._telesar_windows = cache
    return cache


async def _shared_producer(
    websocket: Any, buffer: Any, client_id: int, backlog_done_message: Any = None
) -> None:
    """viser's `_message_producer` with the encoding shared through `cache_of(buffer)`."""
    windows = buffer.window_generator(client_id, backlog_done_message=backlog_done_message)
    cache = cache_of(buffer)
    try:
        while not buffer.done:
            try:
                outgoing = await windows.__anext__()
            except StopAsyncIteration:
                break
            await websocket.send(cache.frame(outgoing))
    finally:
        # As viser's producer: close the generator now so its cursor and flush waiter go.
        await windows.aclose()


def install() -> None:
    """Use the shared-encoding producer for every viser server of this process
    (idempotent). viser's ws handler looks the producer up in its module when a client
    connects, so servers started before also use it for later connections."""
    global _installed
    if _installed:
        return
    import viser
    from viser.infra import _infra

    if viser.__version__ != "1.1.1" or not hasattr(_infra, "_message_producer"):
        return  # the wire format above is viser 1.1.1's: leave another version alone
    _infra._message_producer = _shared_producer
    _installed = True
