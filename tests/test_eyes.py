"""Server-side eye images (telesar.sim.eyes): the OpenGL backend choice and the stereo
geometry of the rendered pair, disparity = f b / Z within 1 px for two baselines."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from telesar.experiments.head import marker_disparity
from telesar.sim import eyes
from telesar.sim.session import Session


@pytest.fixture(scope="module")
def renderer() -> Iterator[eyes.EyeRenderer]:
    r = eyes.EyeRenderer()
    yield r
    r.close()


@pytest.mark.parametrize("baseline", [0.054, 0.074])
@pytest.mark.parametrize("depth", [0.4, 1.2])
def test_disparity_is_f_b_over_z(renderer: eyes.EyeRenderer, baseline: float, depth: float) -> None:
    s = Session()
    s.step(10)
    r = marker_disparity(s, baseline, depth, (320, 240), renderer)
    assert r["focal_px"] == pytest.approx(120 / np.tan(np.radians(22.5)))
    assert r["expected_px"] == pytest.approx(r["focal_px"] * baseline / depth)
    assert abs(r["error_px"]) <= 1.0, r


def test_left_and_right_see_the_scene_from_two_points(renderer: eyes.EyeRenderer) -> None:
    s = Session()
    s.set_head(yaw=-0.7, pitch=0.9)  # towards the slave's hand
    s.step(1200)
    state = s.eye_state()
    left, right = renderer.render(state, ("left", "right"), 160, 120)
    assert left.shape == (120, 160, 3) and left.std() > 5
    assert np.abs(left.astype(int) - right.astype(int)).mean() > 1
    # The render used its own copy: the session's data is untouched by it.
    assert s.rig.remote.data.qpos is not state.qpos


def test_no_backend_names_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(eyes, "_backend", None)
    monkeypatch.setattr(eyes, "_probe", lambda backend: False)
    with pytest.raises(eyes.RenderUnavailableError, match="libosmesa6"):
        eyes.gl_backend()


def test_backend_is_egl_or_osmesa() -> None:
    assert eyes.gl_backend() in ("egl", "osmesa")


def test_a_full_queue_is_refused(renderer: eyes.EyeRenderer, monkeypatch: pytest.MonkeyPatch) -> None:
    import threading

    gate = threading.Event()
    monkeypatch.setattr(renderer, "_render", lambda *a: gate.wait(10) and [])
    s = Session()
    state = s.eye_state()
    futures = [renderer.submit(state, ("left",), 32, 24) for _ in range(eyes.MAX_PENDING)]
    with pytest.raises(eyes.RendererBusyError):
        renderer.submit(state, ("left",), 32, 24)
    gate.set()
    for f in futures:
        f.result(timeout=10)
    renderer.submit(state, ("left",), 32, 24).result(timeout=10)  # room again
