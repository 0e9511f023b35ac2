"""The robot head in the 3D viewer (issue 9): its two camera frusta on the eyes, the eyes'
images on them when asked (server-rendered, `telesar.sim.eyes`), and a "look through the
robot's eyes" mode that puts every client's camera at the left eye.

MuJoCo cameras look along their -z with +y up; viser's frusta and client cameras follow
OpenCV (+z forward, +y down): the same frame turned 180 deg about x.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import numpy as np
import viser

from telesar.sim import eyes
from telesar.sim.head import HeadSnapshot
from telesar.viz.gui import set_value
from telesar.viz.scene import POSE_TOLERANCE, WorldView

log = logging.getLogger(__name__)

#: MuJoCo camera -> OpenCV camera: 180 deg about the camera's x axis.
_MJ_TO_CV = np.array([0.0, 1.0, 0.0, 0.0])
#: Size [m] of the drawn frusta, and the eye images' size [px] and refresh period [s].
FRUSTUM_SCALE = 0.08
IMAGE_SIZE = (160, 120)
IMAGE_PERIOD = 0.5
#: The image aspect of the frusta (4:3, NTSC / VGA).
ASPECT = 4.0 / 3.0


def opencv_wxyz(mujoco_wxyz: np.ndarray) -> np.ndarray:
    """A MuJoCo camera's orientation as an OpenCV camera's (w, x, y, z)."""
    # quat_mul(q, _MJ_TO_CV) written out: on one pair the numpy calls cost ~20x this.
    w, x, y, z = np.asarray(mujoco_wxyz, dtype=float).tolist()
    return np.array([-x, w, z, -y])


class HeadView:
    """Frusta, eye images and the eye-view mode of one session's head in `view`'s scene."""

    def __init__(self, server: viser.ViserServer, session: Any, view: WorldView) -> None:
        self.server, self.session, self.view = server, session, view
        self._wake = threading.Event()
        self._stop = False
        self._last: HeadSnapshot | None = None
        self._thread: threading.Thread | None = None
        head = session.head
        if head is None:  # a scene without a head (dual master): nothing to show
            return
        fov = float(np.radians(head.fovy))
        self.frusta = {
            eye: server.scene.add_camera_frustum(
                f"{view.root}/eye_{eye}",
                fov=fov,
                aspect=ASPECT,
                scale=FRUSTUM_SCALE,
                color=(255, 170, 40) if eye == "left" else (40, 170, 255),
                thickness=0.002,
            )
            for eye in ("left", "right")
        }
        gui = server.gui
        with gui.add_folder("Robot head", order=5) as self.folder:
            self.images = gui.add_checkbox("eye images on the frusta", False)
            self.through = gui.add_checkbox("look through the robot's eyes", False)
        self.images.on_update(lambda _: self._wake.set())
        self._thread = threading.Thread(target=self._image_loop, name="telesar-viewer-eyes", daemon=True)
        self._thread.start()

    def link(self, session_id: str) -> None:
        """Add the link to the session's HMD page (the viewer page is /viewer/{id}/)."""
        if self._thread is None:
            return
        with self.folder:
            self.server.gui.add_markdown(
                f"HMD page (phone + cardboard): [/hmd/?session={session_id}](../../hmd/?session={session_id})"
            )

    def update(self, head: HeadSnapshot | None) -> None:
        """Move the frusta to the eyes (call inside the frame's `server.atomic()`)."""
        if head is None or self._thread is None:
            return
        offset = self.view.offset
        last = self._last
        moved = last is None or not (
            _near(last.left.position, head.left.position)
            and _near(last.left.wxyz, head.left.wxyz)
            and _near(last.right.position, head.right.position)
        )
        if moved:  # a still head sends nothing
            self._last = head  # the poses shown (a creep below the tolerance adds up)
            for eye, pose in (("left", head.left), ("right", head.right)):
                self.view.poses.send(self.frusta[eye], pose.position, opencv_wxyz(pose.wxyz))
        if self.through.value:
            pos = head.left.position + offset
            wxyz = opencv_wxyz(head.left.wxyz)
            fov = float(np.radians(head.fovy))
            for client in self.server.get_clients().values():
                with client.atomic():
                    client.camera.position = pos
                    client.camera.wxyz = wxyz
                    client.camera.fov = fov

    def _image_loop(self) -> None:
        """Render the eyes every IMAGE_PERIOD while asked to and someone watches."""
        renderer: eyes.EyeRenderer | None = None
        while not self._stop:
            self._wake.wait(IMAGE_PERIOD)
            self._wake.clear()
            if self._stop:
                break
            if not self.images.value:
                for f in self.frusta.values():
                    if f.image is not None:
                        f.image = None
                continue
            if not self.server.get_clients():
                continue
            try:
                renderer = renderer or eyes.shared_renderer()
                state = self.session.eye_state()
                left, right = renderer.render(state, ("left", "right"), *IMAGE_SIZE)
            except Exception as exc:  # shown once, never raised into viser
                log.warning("viewer eye images: %s", exc)
                set_value(self.images, False)
                continue
            self.frusta["left"].image = left
            self.frusta["right"].image = right

    def stop(self) -> None:
        self._stop = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5)


def _near(a: np.ndarray, b: np.ndarray) -> bool:
    """Within the viewer's pose tolerance (`telesar.viz.scene.POSE_TOLERANCE`)."""
    return bool(np.abs(a - b).max() <= POSE_TOLERANCE)
