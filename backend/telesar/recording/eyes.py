"""Eye images in a recording (issue 9): a thread that renders both eyes of a recording
session at a chosen rate and writes them as JPEG on `/telesar/eyes/left` and
`/telesar/eyes/right` (Foxglove's CompressedImage layout, JSON with base64 data).

The state is copied under the session lock; rendering (~0.1 s on a CPU) runs unlocked on
the shared eye renderer; the two messages are written under the lock again, because the
recorder is written by the ticking thread too. It stops by itself when the recording it
was started for ends.
"""

from __future__ import annotations

import base64
import logging
import threading
from typing import Any

from telesar.control.base import DT
from telesar.sim import eyes

log = logging.getLogger("telesar.recording")

#: Highest rate [Hz] eye images may be recorded at (a CPU renders ~10 eye pairs/s at most).
MAX_HZ = 10.0


class EyeRecording:
    """Records `session`'s eyes at `hz` [Hz] (wall clock) at width x height px per eye."""

    def __init__(self, session: Any, hz: float, width: int = 320, height: int = 240) -> None:
        if not 0 < hz <= MAX_HZ:
            raise ValueError(f"eyes_hz: {hz!r} (allowed: 0 < eyes_hz <= {MAX_HZ:g} Hz)")
        self.session, self.hz, self.width, self.height = session, hz, width, height
        self.recorder = session.recorder
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="telesar-eye-recording", daemon=True)

    def start(self) -> EyeRecording:
        eyes.gl_backend()  # RenderUnavailableError now rather than silently in the thread
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)

    def _run(self) -> None:
        s = self.session
        renderer = eyes.shared_renderer()
        while not self._stop.wait(1.0 / self.hz):
            if s.recorder is not self.recorder:
                return  # that recording has ended
            tick = s.total_ticks
            state = s.eye_state()
            try:
                images = renderer.render(state, ("left", "right"), self.width, self.height)
            except Exception:  # logged, never raised into the session
                log.exception("eye recording: rendering failed")
                return
            payloads = [_image(tick, eye, img) for eye, img in zip(("left", "right"), images, strict=True)]
            with s.lock:
                if s.recorder is not self.recorder:
                    return
                for eye, payload in zip(("left", "right"), payloads, strict=True):
                    self.recorder.write(f"/telesar/eyes/{eye}", tick, payload)
            self.frames += 1


def _image(tick: int, eye: str, img: Any) -> dict[str, Any]:
    ns = round(tick * DT * 1e9)
    return {
        "tick": tick,
        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
        "frame_id": f"eye_{eye}",
        "format": "jpeg",
        "data": base64.b64encode(eyes.encode([img], "jpeg")).decode(),
    }
