"""A small viser protocol client, for tests and benchmarks (no browser). Test support: on
the path through pytest's `pythonpath` setting (benchmarks add tests/support themselves).

It speaks the wire protocol of viser 1.1.1 the way the browser does: a websocket with
subprotocol `viser-v<version>`; client messages are msgpack of the message dataclasses'
`as_serializable_dict()`; server frames are an 8-byte raw length, an 8-byte compressed
length, zstd-compressed msgpack `{"messages", "timestampSec", "binaryBufferLengths"}`, then
8-byte-aligned raw buffers that `{"__binary_index", "dtype"}` placeholders refer to. A
connection becomes a client (its GUI and gizmo messages are acted on) only after it sends
a `ViewerCameraMessage`, which `connect` does.

`ViserClient` mirrors the scene tree (name -> node: type, props, position, wxyz, visible)
and the GUI (uuid -> component: type, props, value) from the messages it receives.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
import viser
import viser._messages as vm
import zstandard
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

Array = np.ndarray

SUBPROTOCOL = f"viser-v{viser.__version__}"


def decode_frame(
    frame: bytes, decompressor: zstandard.ZstdDecompressor | None = None
) -> list[dict[str, Any]]:
    """The messages of one server frame, with binary placeholders replaced by numpy arrays."""
    raw_len = int.from_bytes(frame[0:8], "little")
    comp_len = int.from_bytes(frame[8:16], "little")
    d = decompressor or zstandard.ZstdDecompressor()
    payload = msgpack.unpackb(d.decompress(frame[16 : 16 + comp_len], max_output_size=raw_len), raw=False)
    offset = 16 + comp_len
    buffers: list[memoryview] = []
    view = memoryview(frame)
    for n in payload.get("binaryBufferLengths", ()):
        offset += (8 - offset % 8) % 8
        buffers.append(view[offset : offset + n])
        offset += n

    def fill(obj: Any) -> Any:
        if isinstance(obj, dict):
            if "__binary_index" in obj and "dtype" in obj:
                return np.frombuffer(buffers[obj["__binary_index"]], dtype=np.dtype(obj["dtype"])).copy()
            return {k: fill(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [fill(v) for v in obj]
        return obj

    return [fill(m) for m in payload["messages"]]


def encode(message: vm.Message) -> bytes:
    """A client message as the browser sends it."""
    return msgpack.packb(message.as_serializable_dict(), use_bin_type=True)


def camera_message(position: tuple[float, float, float] = (2.0, 0.0, 0.5)) -> vm.ViewerCameraMessage:
    """The camera message a browser sends first: it makes a connection a viser client."""
    return vm.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=position,
        fov=1.0,
        near=0.01,
        far=100.0,
        image_height=480,
        image_width=640,
        look_at=(0.0, 0.0, 0.0),
        up_direction=(0.0, 0.0, 1.0),
    )


@dataclass
class Node:
    type: str
    props: dict[str, Any]
    position: tuple[float, ...] = (0.0, 0.0, 0.0)
    wxyz: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
    visible: bool = True


@dataclass
class Gui:
    type: str
    props: dict[str, Any]
    value: Any = None
    container: str = "root"


@dataclass
class Frame:
    """One received server frame: arrival time [s, perf_counter] and its messages."""

    time: float
    messages: list[dict[str, Any]] = field(default_factory=list)


class ViserClient:
    """A connected viser client with a mirror of the scene and GUI."""

    def __init__(self, url: str, camera: bool = True, keep_frames: bool = False) -> None:
        self.ws: ClientConnection = connect(
            url, subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None, compression=None
        )
        self.nodes: dict[str, Node] = {}
        self.gui: dict[str, Gui] = {}
        self.keep_frames = keep_frames
        self.frames: list[Frame] = []
        self.notifications: list[dict[str, Any]] = []
        self.on_frame: Callable[[Frame], None] | None = None
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._receive, name="viser-client", daemon=True)
        self._thread.start()
        if camera:
            self.send(camera_message((2.0, 0.0, 0.5)))

    @classmethod
    def to_port(cls, port: int, host: str = "127.0.0.1", **kw: Any) -> ViserClient:
        return cls(f"ws://{host}:{port}", **kw)

    def close(self) -> None:
        self._closed = True
        self.ws.close()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> ViserClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, message: vm.Message) -> None:
        self.ws.send(encode(message))

    # -- receiving ------------------------------------------------------------------------------
    def _receive(self) -> None:
        d = zstandard.ZstdDecompressor()
        try:
            while True:
                data = self.ws.recv()
                t = time.perf_counter()
                if not isinstance(data, bytes):
                    continue
                frame = Frame(t, decode_frame(data, d))
                with self._cond:
                    for m in frame.messages:
                        self._apply(m)
                    if self.keep_frames:
                        self.frames.append(frame)
                    self._cond.notify_all()
                if self.on_frame is not None:
                    self.on_frame(frame)
        except ConnectionClosed:
            pass  # the server stopped or we closed
        finally:
            with self._cond:
                self._closed = True
                self._cond.notify_all()

    def _apply(self, m: dict[str, Any]) -> None:
        kind = m.get("type", "")
        name, uuid = str(m.get("name", "")), str(m.get("uuid", ""))
        if kind == "SetPositionMessage" and name in self.nodes:
            self.nodes[name].position = tuple(m["position"])
        elif kind == "SetOrientationMessage" and name in self.nodes:
            self.nodes[name].wxyz = tuple(m["wxyz"])
        elif kind == "SetSceneNodeVisibilityMessage" and name in self.nodes:
            self.nodes[name].visible = bool(m["visible"])
        elif kind == "SceneNodeUpdateMessage" and name in self.nodes:
            self.nodes[name].props.update(m["updates"])
        elif kind == "RemoveSceneNodeMessage":
            self.nodes.pop(name, None)
        elif kind == "GuiUpdateMessage" and uuid in self.gui:
            updates = dict(m["updates"])
            if "value" in updates:
                self.gui[uuid].value = updates.pop("value")
            self.gui[uuid].props.update(updates)
        elif kind == "NotificationShowMessage":
            self.notifications.append(dict(m.get("props", {})))
        elif kind == "GuiRemoveMessage":
            self.gui.pop(uuid, None)
        elif kind.startswith("Gui") and uuid and "props" in m:
            self.gui[uuid] = Gui(kind, dict(m["props"]), m.get("value"), m.get("container_uuid", "root"))
        elif name and "props" in m:
            self.nodes[name] = Node(kind, dict(m["props"]))

    # -- queries --------------------------------------------------------------------------------
    def wait_for(self, predicate: Callable[[ViserClient], Any], timeout: float = 5.0) -> Any:
        """Wait until predicate(self) is truthy (evaluated under the state lock); returns it."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                result = predicate(self)
                if result:
                    return result
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    raise TimeoutError(f"condition not met within {timeout} s")
                self._cond.wait(left)

    def gui_by_label(self, label: str) -> tuple[str, Gui] | None:
        """The first GUI component whose label is `label` (uuid, component)."""
        with self._cond:
            for uuid, g in self.gui.items():
                if g.props.get("label") == label:
                    return uuid, g
        return None

    def gui_value(self, label: str) -> Any:
        found = self.gui_by_label(label)
        return None if found is None else found[1].value

    # -- acting like a browser ------------------------------------------------------------------
    def set_gui(self, label: str, value: Any) -> None:
        """Change a GUI input as a user would (the browser sends a GuiUpdateMessage)."""
        found = self.gui_by_label(label)
        if found is None:
            raise KeyError(f"no GUI input labelled {label!r}")
        uuid, g = found
        g.value = value
        self.send(vm.GuiUpdateMessage(uuid, {"value": value}))

    def click(self, label: str) -> None:
        found = self.gui_by_label(label)
        if found is None:
            raise KeyError(f"no button labelled {label!r}")
        self.send(vm.GuiUpdateMessage(found[0], {"value": True}))

    def drag_gizmo(
        self,
        name: str,
        position: tuple[float, float, float] | Array,
        wxyz: tuple[float, float, float, float] | Array,
        start: bool = True,
        end: bool = True,
    ) -> None:
        """Move a transform-control gizmo as the browser does: drag start, an update,
        drag end (owner "" = the server's shared scene)."""
        p = tuple(float(v) for v in position)
        q = tuple(float(v) for v in wxyz)
        if start:
            self.send(vm.TransformControlsDragStartMessage(name))
        self.send(vm.TransformControlsUpdateMessage(name, q, p))  # type: ignore[arg-type]
        if end:
            self.send(vm.TransformControlsDragEndMessage(name))
