"""A frame is encoded once for all the viewers of a session (`telesar.viz.wire`), and every
viewer still mirrors the twin."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from viser_wire import ViserClient

from telesar.viz import wire

if TYPE_CHECKING:  # the fixture's class (tests/viz/conftest.py), for annotations only
    from conftest import Twin


def _bodies_shown(c: ViserClient, twin: Twin) -> bool:
    snap = twin.session.snapshot()
    for view in twin.viewer.views:
        xpos, xquat = snap.bodies[view.key]
        for b, handle in view.frames.items():
            node = c.nodes.get(handle.name)
            if node is None or not view._shown[b]:
                continue
            if not (
                np.allclose(node.position, xpos[b], atol=1e-6) and np.allclose(node.wxyz, xquat[b], atol=1e-6)
            ):
                return False
    return True


def test_viewers_of_a_session_share_each_frames_encoding(twin: Twin) -> None:
    clients = [twin.client() for _ in range(3)]
    cache = wire.cache_of(twin.viewer.server._websock_server._broadcast_buffer)
    shared0 = cache.shared
    home = twin.session.snapshot().target_position
    clients[0].drag_gizmo("/operator/hand_target", home + np.array([0.0, 0.05, 0.0]), (1.0, 0.0, 0.0, 0.0))
    twin.events.wait("operator")
    for _ in range(5):
        twin.session.step(40)  # the twin moves; each viewer frame carries new poses
        for c in clients:
            c.wait_for(lambda c: _bodies_shown(c, twin))
    # Three clients read the same frames: most windows went out from the cache.
    assert cache.shared - shared0 >= 5
    assert cache.shared > cache.encoded


def test_window_cache_tells_windows_apart_by_their_messages() -> None:
    import viser._messages as vm

    cache = wire.WindowCache()
    a = vm.SetPositionMessage("/a", (1.0, 2.0, 3.0))
    b = vm.SetPositionMessage("/b", (4.0, 5.0, 6.0))
    one = cache.frame([a, b])
    assert cache.frame([a, b]) is one and cache.shared == 1
    other = cache.frame([b, a])  # another order is another window
    assert other != one and cache.encoded == 2
    c = vm.SetPositionMessage("/a", (1.0, 2.0, 3.0))  # equal content, another message
    cache.frame([c, b])
    assert cache.encoded == 3
    for i in range(wire.CACHE_WINDOWS + 1):  # old windows are dropped
        cache.frame([vm.SetPositionMessage(f"/n{i}", (0.0, 0.0, float(i)))])
    cache.frame([a, b])
    assert cache.encoded == 4 + wire.CACHE_WINDOWS + 1


def test_each_thread_compresses_with_its_own_compressor() -> None:
    """Each session's viser server encodes on its own thread; a zstd compressor used by
    two threads at once crashed the process, so every thread has its own, and frames
    encoded concurrently all decompress to what was compressed."""
    import threading

    import zstandard

    from telesar.viz import wire

    got: dict[str, object] = {}
    payload = bytes(range(256)) * 2000
    bad: list[str] = []

    def work(name: str) -> None:
        comp = wire._zstd()
        got[name] = comp
        assert wire._zstd() is comp  # the same one for the same thread
        dec = zstandard.ZstdDecompressor()
        for i in range(100):
            data = payload + name.encode() + bytes([i])
            if dec.decompress(wire._zstd().compress(data)) != data:
                bad.append(name)

    threads = [threading.Thread(target=work, args=(f"t{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len({id(c) for c in got.values()}) == 4 and not bad
