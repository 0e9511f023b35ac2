"""A frame is encoded once for all the viewers of a session (`telesar.viz.wire`), and every
viewer still mirrors the twin."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from viser_wire import ViserClient

from telesar.viz import wire
from telesar.viz.scene import POSE_TOLERANCE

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
            # A body is re-sent once it moved by more than POSE_TOLERANCE (its last pose shown).
            tol = POSE_TOLERANCE * (1 + 1e-6)
            shown = np.allclose(node.position, xpos[b], atol=tol, rtol=0)
            if not (shown and np.allclose(node.wxyz, xquat[b], atol=tol, rtol=0)):
                return False
    return True


def test_viewers_of_a_session_share_each_frames_encoding(twin: Twin) -> None:
    clients = [twin.client() for _ in range(3)]
    cache = wire.cache_of(twin.viewer.server._websock_server._broadcast_buffer)
    home = twin.session.snapshot().target_position
    clients[0].drag_gizmo("/operator/hand_target", home + np.array([0.0, 0.05, 0.0]), (1.0, 0.0, 0.0, 0.0))
    twin.events.wait("operator")
    # Frames from this test only, each read by every client before the next (the frame
    # thread's own, on a busy machine, can reach one client merged with the next one).
    clock = twin.hub._clock
    assert clock is not None
    clock.remove(twin.viewer)
    try:
        shared0, encoded0 = cache.shared, cache.encoded
        for _ in range(5):
            twin.session.step(40)  # the twin moves; each viewer frame carries new poses
            twin.viewer.frame()
            for c in clients:
                c.wait_for(lambda c: _bodies_shown(c, twin))
        shared, encoded = cache.shared - shared0, cache.encoded - encoded0
    finally:
        clock.add(twin.viewer)
    # Three clients read the same frames: most windows went out from the cache (a client
    # whose producer woke while another's was still in viser's windowing delay can get a
    # frame merged with what followed it, e.g. the drag's echo: a window of its own).
    assert shared >= 5 and shared > encoded, (shared, encoded)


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
    """viser servers encode on their event loop's thread (one per server without
    `telesar.viz.shared_loop`); a zstd compressor used by two threads at once crashed the process, so every thread has its own, and frames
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


def test_hot_messages_serialize_as_viser_does() -> None:
    """The direct builds of the per-frame message types equal viser's reflective
    serialization (so the client decodes the same frames); others go through viser's."""
    import viser._messages as vm

    position = vm.SetPositionMessage("/a/b", (np.float64(1.0), 2.0, 3))
    position.owner = "7"
    gui_arrays = vm.GuiUpdateMessage("u2", {"data": (np.arange(3.0), np.ones(3))})
    messages = [
        position,
        vm.SetOrientationMessage("/a/b", (1.0, 0.0, np.float32(0.5), 0.0)),
        vm.SetSceneNodeVisibilityMessage("/a", np.bool_(True)),
        vm.GuiUpdateMessage("u1", {"_markdown": "t = 1.000 s", "disabled": False, "value": 3}),
        gui_arrays,
    ]
    for m in messages:
        ours: list[memoryview] = []
        theirs: list[memoryview] = []
        got, want = wire.serializable(m, ours), m.as_serializable_dict(theirs)
        assert got == want and list(got) == list(want)
        assert [bytes(b) for b in ours] == [bytes(b) for b in theirs]
    assert len(theirs) == 2  # the arrays of the last one went out as binary buffers


def test_a_frames_poses_pushed_at_once_leave_the_buffer_as_one_by_one() -> None:
    """`push_scene_updates` leaves viser's persistent buffer as queueing each message
    does: one message per node and type, the newest, owner-stamped, in push order."""
    import viser
    import viser._messages as vm

    wire.install()

    def state(server: viser.ViserServer) -> list[tuple[str, str, str, object]]:
        buf = server._websock_server._broadcast_buffer
        assert set(buf.id_from_redundancy_key.values()) <= set(buf.message_from_id)
        for (kind, name), ids in buf.ids_from_entity_state_key.items():
            assert all(i in buf.message_from_id for i in ids)
            if kind == "scene":
                assert all(buf.message_from_id[i].name == name for i in ids)
        return [
            (type(m).__name__, m.name, m.owner, getattr(m, "position", getattr(m, "wxyz", None)))
            for m in buf.message_from_id.values()
            if isinstance(m, vm.SetPositionMessage | vm.SetOrientationMessage) and m.name.startswith("/w/")
        ]

    def frames(k: int) -> list[vm.Message]:
        out: list[vm.Message] = []
        for node in ("/w/a", "/w/b"):
            out.append(vm.SetPositionMessage(node, (float(k), 0.0, 0.0)))
            out.append(vm.SetOrientationMessage(node, (1.0, 0.0, 0.0, float(k))))
        return out

    servers = [viser.ViserServer(host="127.0.0.1", port=0, verbose=False) for _ in range(2)]
    try:
        for srv in servers:
            srv.scene.add_frame("/w/a")
            srv.scene.add_frame("/w/b")
        for k in range(3):
            wire.push_scene_updates(servers[0].scene, frames(k))
            for m in frames(k):
                servers[1].scene._queue_scene_message(m)
        assert state(servers[0]) == state(servers[1])
        assert len(state(servers[0])) == 4 and state(servers[0])[0][3] == (2.0, 0.0, 0.0)
    finally:
        for srv in servers:
            srv.stop()


def test_telemetry_columns_are_the_windows_columns() -> None:
    from telesar.sim.telemetry import Telemetry

    tl = Telemetry({"t": 1, "a": 3, "b": 2}, 10)
    for i in range(23):  # wrapped around twice
        tl.set("t", i)
        tl.set("a", [i, 2 * i, 3 * i])
        tl.set("b", [-i, i])
        tl.commit()
        for rows in (1, 5, 10, 12):
            w = tl.window(rows)
            assert np.array_equal(tl.columns(rows, ("t", "b")), np.concatenate([w["t"], w["b"]], axis=1))
