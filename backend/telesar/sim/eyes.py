"""Server-side images of the robot's eyes: MuJoCo offscreen rendering of the remote scene
from the head's cameras `eye_left` / `eye_right`.

The OpenGL backend is chosen once per process: `MUJOCO_GL` if it names egl or osmesa,
otherwise EGL if a probe in a child process can make a context (a GPU, or Mesa's EGL),
else OSMesa (software). `RenderUnavailable` says what to install when neither works.

Rendering never touches a session's MjData: `EyeState.capture` copies what the picture
depends on (qpos, mocap poses, geom colours, camera and lens positions) under the session
lock in microseconds; one worker thread owns the GL context and renders that copy into its
own MjData of its own model copy. Callers await the returned future off the event loop.
"""

from __future__ import annotations

import copy
import io
import os
import subprocess
import sys
import threading
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from telesar.errors import StateError

Array = np.ndarray

#: Largest image [px] one eye may be rendered at (the offscreen buffer's size).
MAX_WIDTH, MAX_HEIGHT = 1280, 960
#: Model copies kept by a renderer (one per session rendered recently).
MAX_MODELS = 8
#: Renders a renderer queues at most (each ~0.1-0.4 s on a CPU); more are refused.
MAX_PENDING = 4
EYES = ("left", "right")
_PROBE = (
    "import os, sys; os.environ['MUJOCO_GL'] = sys.argv[1]; os.environ['PYOPENGL_PLATFORM'] = sys.argv[1]; "
    "import mujoco; from importlib import import_module; "
    "c = import_module('mujoco.' + sys.argv[1]).GLContext(16, 16); c.make_current(); c.free(); print('ok')"
)
_backend: str | None = None
_backend_lock = threading.Lock()


class RenderUnavailableError(StateError):
    """Neither EGL nor OSMesa can make an OpenGL context in this process."""


class RendererBusyError(StateError):
    """MAX_PENDING renders are queued already."""


def _probe(backend: str) -> bool:
    """Whether `backend` makes a GL context, tried in a child process (a failing driver can
    abort the process that loads it)."""
    try:
        out = subprocess.run(
            [sys.executable, "-c", _PROBE, backend], capture_output=True, text=True, timeout=60, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and out.stdout.strip() == "ok"


def gl_backend() -> str:
    """The OpenGL backend of this process, 'egl' or 'osmesa' (chosen once, see module doc)."""
    global _backend
    with _backend_lock:
        if _backend is not None:
            return _backend
        wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
        candidates = [wanted] if wanted in ("egl", "osmesa") else ["egl", "osmesa"]
        platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
        if "OpenGL" in sys.modules and platform:
            candidates = [c for c in candidates if c == platform]  # PyOpenGL is bound already
        for c in candidates:
            if _probe(c):
                os.environ["PYOPENGL_PLATFORM"] = c
                _backend = c
                return c
        tried = ", ".join(candidates) or "none (PyOpenGL is already bound to " + platform + ")"
        raise RenderUnavailableError(
            f"offscreen rendering is unavailable: no OpenGL context from {tried}. Install Mesa's "
            "OSMesa (Debian: libosmesa6) or a GPU driver with EGL, or set MUJOCO_GL=egl|osmesa"
        )


def _gl_context(width: int, height: int) -> Any:
    backend = gl_backend()
    if backend == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    return GLContext(width, height)


@dataclass(frozen=True)
class Marker:
    """An extra flat square drawn into the picture (stereo checks): centre [m] in the world,
    orientation (w, x, y, z) (its face normal is its local z), half side [m], rgba."""

    position: Sequence[float]
    wxyz: Sequence[float]
    half: float
    rgba: Sequence[float] = (1.0, 0.0, 0.0, 1.0)


@dataclass
class EyeState:
    """What a picture of the remote scene depends on, copied from a live model and data."""

    model: mujoco.MjModel  # the live model (identity key; read only here)
    qpos: Array
    mocap_pos: Array
    mocap_quat: Array
    geom_rgba: Array
    geom_pos: Array
    cam_pos: Array
    markers: list[Marker] = field(default_factory=list)

    @staticmethod
    def capture(model: mujoco.MjModel, data: mujoco.MjData) -> EyeState:
        """Copy the state (call with the session lock held: microseconds)."""
        return EyeState(
            model,
            data.qpos.copy(),
            data.mocap_pos.copy(),
            data.mocap_quat.copy(),
            model.geom_rgba.copy(),
            model.geom_pos.copy(),
            model.cam_pos.copy(),
        )


@dataclass
class _Scene:
    model: mujoco.MjModel
    data: mujoco.MjData
    context: mujoco.MjrContext
    scene: mujoco.MjvScene
    option: mujoco.MjvOption


def focal_px(fovy_deg: float, height: int) -> float:
    """Focal length [px] of a camera of vertical field of view `fovy_deg` in an image
    `height` px tall (square pixels): f = (H / 2) / tan(fovy / 2)."""
    return 0.5 * height / float(np.tan(np.radians(fovy_deg) / 2))


class EyeRenderer:
    """Renders eye images on one worker thread that owns the GL context. `close()` frees it."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="telesar-eyes")
        self._gl: Any = None
        self._scenes: OrderedDict[int, tuple[mujoco.MjModel, _Scene]] = OrderedDict()
        self._closed = False
        self._pending = 0
        self._pending_lock = threading.Lock()

    def submit(self, state: EyeState, eyes: Sequence[str], width: int, height: int) -> Future[list[Array]]:
        """Render `eyes` ('left' / 'right') of `state` at width x height px: RGB uint8 arrays,
        top row first."""
        if self._closed:
            raise StateError("the eye renderer is closed")
        if not (1 <= width <= MAX_WIDTH and 1 <= height <= MAX_HEIGHT):
            raise ValueError(f"image size {width}x{height} outside 1..{MAX_WIDTH} x 1..{MAX_HEIGHT} px")
        with self._pending_lock:
            if self._pending >= MAX_PENDING:
                raise RendererBusyError(
                    f"the eye renderer is busy ({MAX_PENDING} images queued): retry shortly"
                )
            self._pending += 1
        future = self._pool.submit(self._render, state, tuple(eyes), width, height)
        future.add_done_callback(self._done)
        return future

    def _done(self, _: Future[list[Array]]) -> None:
        with self._pending_lock:
            self._pending -= 1

    def render(self, state: EyeState, eyes: Sequence[str], width: int, height: int) -> list[Array]:
        """`submit` and wait (scripts, experiments, tests)."""
        return self.submit(state, eyes, width, height).result()

    def close(self) -> None:
        """Free the GL resources (on the worker thread that made them) and stop it."""
        if self._closed:
            return
        self._closed = True
        self._pool.submit(self._free).result()
        self._pool.shutdown(wait=True)

    # -- the worker thread -------------------------------------------------------------------------
    def _free(self) -> None:
        for _, sc in self._scenes.values():
            sc.context.free()
        self._scenes.clear()
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def _scene(self, live: mujoco.MjModel) -> _Scene:
        key = id(live)
        hit = self._scenes.get(key)
        if hit is not None and hit[0] is live:
            self._scenes.move_to_end(key)
            return hit[1]
        if self._gl is None:
            self._gl = _gl_context(MAX_WIDTH, MAX_HEIGHT)
        self._gl.make_current()
        model = copy.deepcopy(live)
        model.vis.global_.offwidth, model.vis.global_.offheight = MAX_WIDTH, MAX_HEIGHT
        context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
        sc = _Scene(
            model, mujoco.MjData(model), context, mujoco.MjvScene(model, maxgeom=2000), mujoco.MjvOption()
        )
        self._scenes[key] = (live, sc)
        while len(self._scenes) > MAX_MODELS:
            _, (_, old) = self._scenes.popitem(last=False)
            old.context.free()
        return sc

    def _render(self, state: EyeState, eyes: tuple[str, ...], width: int, height: int) -> list[Array]:
        sc = self._scene(state.model)
        self._gl.make_current()
        m, d = sc.model, sc.data
        m.geom_rgba[:] = state.geom_rgba
        m.geom_pos[:] = state.geom_pos
        m.cam_pos[:] = state.cam_pos
        d.qpos[:] = state.qpos
        d.mocap_pos[:] = state.mocap_pos
        d.mocap_quat[:] = state.mocap_quat
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        rect = mujoco.MjrRect(0, 0, width, height)
        out = []
        for eye in eyes:
            cam.fixedcamid = m.camera(f"eye_{eye}").id
            mujoco.mjv_updateScene(m, d, sc.option, None, cam, mujoco.mjtCatBit.mjCAT_ALL, sc.scene)
            for marker in state.markers:
                _add_marker(sc.scene, marker)
            mujoco.mjr_render(rect, sc.scene, sc.context)
            rgb = np.empty((height, width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(rgb, None, rect, sc.context)
            out.append(np.flipud(rgb))
        return out


def _add_marker(scene: mujoco.MjvScene, marker: Marker) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(marker.wxyz, dtype=float))
    mujoco.mjv_initGeom(
        g,
        mujoco.mjtGeom.mjGEOM_BOX,
        np.array([marker.half, marker.half, 1e-4]),
        np.asarray(marker.position, dtype=float),
        mat,
        np.asarray(marker.rgba, dtype=np.float32),
    )
    g.emission, g.specular = 1.0, 0.0  # flat colour, no highlight: the same in both eyes
    scene.ngeom += 1


def encode(images: Sequence[Array], fmt: str, quality: int = 85) -> bytes:
    """Images side by side (left first) as one JPEG or PNG."""
    from PIL import Image

    rgb = images[0] if len(images) == 1 else np.concatenate(list(images), axis=1)
    buf = io.BytesIO()
    img = Image.fromarray(np.ascontiguousarray(rgb))
    if fmt == "png":
        img.save(buf, format="PNG", compress_level=1)
    else:
        img.save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


_shared: EyeRenderer | None = None
_shared_lock = threading.Lock()


def shared_renderer() -> EyeRenderer:
    """The process's renderer (made on first use; `close_shared` frees it)."""
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = EyeRenderer()
        return _shared


def close_shared() -> None:
    global _shared
    with _shared_lock:
        r, _shared = _shared, None
    if r is not None:
        r.close()
