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

Two more savings per frame, both in viser 1.1.1's own formats: the messages of a frame's
hot types (poses, visibility, text-only GUI updates) are serialized by a direct dict build
(`serializable`) instead of viser's reflective `as_serializable_dict` (~6 us a message),
and a frame's pose messages are put into the broadcast buffer under one lock with one
event-loop wake-up (`push_scene_updates`) instead of one of each per message.

Everything runs on the viser server's event loop thread, so the cache needs no lock (the
compressor is per thread: one process runs a viser server per session).
`timestampSec` in a shared frame is the time of its first encoding.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Any

from telesar.viz import liveness, wake

#: Encoded windows kept per buffer (a client more frames behind encodes its own).
CACHE_WINDOWS = 8

_installed = False


def encode_window(outgoing: Any) -> bytes:
    """A window of messages in viser 1.1.1's wire format (see `_message_producer`): 8-byte
    msgpack length, 8-byte compressed length, zstd msgpack, 8-byte-aligned raw buffers."""
    import msgspec
    from viser.infra._infra import _append_aligned_buffers

    binary_buffers: list[memoryview] = []
    serialized = tuple(serializable(m, binary_buffers) for m in outgoing)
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


#: The wire types of plain GUI update values (serialized as they are).
_PLAIN = (str, bool, int, float, type(None))
_fast: dict[type, Any] = {}


def _fast_serializers() -> dict[type, Any]:
    """Direct dict builders of the hot message types, equal to `as_serializable_dict`
    (field order included; tests/viz/test_viz_wire.py compares them), or None to fall
    back for one message (a GUI update carrying arrays)."""
    if _fast:
        return _fast
    import viser._messages as vm

    def floats(v: Any) -> tuple[float, ...]:
        return tuple(map(float, v))

    def gui_update(m: Any) -> dict[str, Any] | None:
        updates = m.updates
        for v in updates.values():
            if type(v) not in _PLAIN:
                return None
        return {"uuid": m.uuid, "updates": dict(updates), "type": "GuiUpdateMessage"}

    _fast.update(
        {
            vm.SetPositionMessage: lambda m: {
                "name": m.name,
                "position": floats(m.position),
                "owner": m.owner,
                "type": "SetPositionMessage",
            },
            vm.SetOrientationMessage: lambda m: {
                "name": m.name,
                "wxyz": floats(m.wxyz),
                "owner": m.owner,
                "type": "SetOrientationMessage",
            },
            vm.SetSceneNodeVisibilityMessage: lambda m: {
                "name": m.name,
                "visible": bool(m.visible),
                "owner": m.owner,
                "type": "SetSceneNodeVisibilityMessage",
            },
            vm.GuiUpdateMessage: gui_update,
        }
    )
    return _fast


def serializable(message: Any, binary_buffers: list[memoryview]) -> dict[str, Any]:
    """`message.as_serializable_dict(binary_buffers)`, built directly for the hot types."""
    fast = _fast_serializers().get(type(message))
    if fast is not None:
        out = fast(message)
        if out is not None:
            return out
    return message.as_serializable_dict(binary_buffers)


def push_scene_updates(scene: Any, messages: list[Any]) -> None:
    """Queue name-keyed scene update messages (`SetPositionMessage`, `SetOrientationMessage`:
    viser's "update_simple" kind) of `scene` (a `SceneApi`), as `_queue_scene_message`
    would one by one: stamped with the scene's owner, replacing the node's previous
    message of the same type in the persistent buffer (late joiners get the newest pose),
    and consumers woken once. Falls back to one by one for another viser, a recording
    serializer (it must see each message) or a closed buffer (viser warns there)."""
    queue = scene._queue_scene_message
    iface: Any = getattr(scene, "_websock_interface", None)
    buffer = iface.get_message_buffer() if _installed and iface is not None else None
    if iface is None or buffer is None or buffer.done or not hasattr(buffer, "ids_from_entity_state_key"):
        for m in messages:
            queue(m)
        return
    owner = scene._owner_id
    with iface._record_lock:  # viser's order: the record lock before the buffer's
        if iface._record_handles:
            for m in messages:
                queue(m)
            return
        by_id, key_ids, entity_ids = (
            buffer.message_from_id,
            buffer.id_from_redundancy_key,
            buffer.ids_from_entity_state_key,
        )
        with buffer.buffer_lock:
            for m in messages:
                m.owner = owner
                key = m.redundancy_key()
                mid = buffer.message_counter
                by_id[mid] = m
                buffer.message_counter = mid + 1
                entity = ("scene", m.name)  # `entity_state_key()` of an update_simple scene message
                ids = entity_ids.get(entity)
                if ids is None:
                    ids = entity_ids[entity] = set()
                ids.add(mid)
                old = key_ids.get(key)
                if old is not None:
                    buffer.pop_message_locked(old)
                key_ids[key] = mid
            buffer.message_event.set()
            if buffer.atomic_counter == 0:
                wake.request(buffer, flush=False)


_local = threading.local()


def _zstd() -> Any:
    """This thread's compressor: a ZstdCompressor must not be used by two threads at once
    (viser servers encode on their event loop's thread, one per server unless
    `telesar.viz.shared_loop` is installed; one shared compressor crashed the process
    with several sessions' viewers)."""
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
    """viser's `_message_producer` with the encoding shared through `cache_of(buffer)`,
    a wake-up no other thread can lose (`telesar.viz.wake`) and, for the broadcast
    buffer, the client's deliveries recorded (`telesar.viz.liveness`)."""
    wake.harden(buffer)  # on the loop, before the generator first waits
    windows = buffer.window_generator(client_id, backlog_done_message=backlog_done_message)
    cache = cache_of(buffer)
    record = liveness.Delivery(time.monotonic()) if buffer.persistent_messages else None
    if record is not None:
        liveness.deliveries(buffer)[client_id] = record
    try:
        while not buffer.done:
            try:
                outgoing = await windows.__anext__()
            except StopAsyncIteration:
                break
            await websocket.send(cache.frame(outgoing))
            if record is not None:
                record.last = time.monotonic()
                record.windows += 1
    finally:
        if record is not None:
            liveness.deliveries(buffer).pop(client_id, None)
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
