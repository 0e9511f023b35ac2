"""The HMD page (/hmd/?session=ID) in headless Chromium with software WebGL: two non-blank
eye views side by side, rendered by three.js from the remote scene's geoms and the slave
head's eye poses; a DeviceOrientation event or a mouse drag turns the robot head (its state
on the server changes) and the views change with it. WebXR: Chromium has no headset here,
so an emulated one (IWER, Meta's Immersive Web Emulation Runtime, vendored in
vendor/iwer/) provides `navigator.xr`; the page enters immersive-vr, draws both eyes from
the headset's pose and the headset's turn turns the robot head."""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from browser_support import CHROMIUM, SKIP_REASON, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not CHROMIUM.exists(), reason=SKIP_REASON)]


#: The WebXR emulator (npm `iwer` 2.5.0, build/iwer.min.js, MIT: vendor/iwer/LICENSE).
IWER = Path(__file__).parent / "vendor" / "iwer" / "iwer.min.js"
#: Where the head looks when the page opens [rad].
START = {"yaw": -0.5, "pitch": 0.7}


def _halves(png: bytes) -> tuple[np.ndarray, np.ndarray]:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)
    w = img.shape[1] // 2
    return img[:, :w], img[:, w : 2 * w]


def _non_blank(img: np.ndarray) -> bool:
    colours = np.unique(img.reshape(-1, 3) // 8, axis=0)
    return float(img.mean(axis=2).std()) > 8 and len(colours) > 20


def _open_hmd(server: Any, browser_context: Any, init_scripts: tuple[str, ...] = ()) -> tuple[Any, str]:
    """A session whose head looks at START and the HMD page on it (ready and drawn)."""
    sid = server.post("/api/sessions", {})["id"]
    # Looking down at the table and the slave's hand (straight ahead there is only floor).
    server.request("PUT", f"/api/sessions/{sid}/head", START)
    wait_until(
        lambda: np.allclose(_head(server, sid)["q"], [START["yaw"], START["pitch"]], atol=1e-3),
        20,
        "the head",
    )
    page = browser_context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.js_errors = errors
    for script in init_scripts:
        page.add_init_script(script=script)
    page.set_viewport_size({"width": 960, "height": 540})
    page.goto(f"{server.url}/hmd/?session={sid}")
    page.wait_for_function(
        "() => window.__hmd && window.__hmd.ready && window.__hmd.frames > 5", timeout=90_000
    )
    return page, sid


@pytest.fixture()
def hmd(server: Any, browser_context: Any) -> Iterator[tuple[Any, str]]:
    page, sid = _open_hmd(server, browser_context)
    try:
        yield page, sid
    finally:
        page.close()
        server.delete(f"/api/sessions/{sid}")


def _canvas_png(page: Any) -> bytes:
    """The canvas without the HUD and buttons over it."""
    page.add_style_tag(content="#hud, #buttons, #message { visibility: hidden !important; }")
    return page.locator("#eyes").screenshot()


def _head(server: Any, sid: str) -> dict[str, Any]:
    return server.get(f"/api/sessions/{sid}/head")


def _view_at_pan(page: Any, pan: float) -> bytes:
    """The canvas once the page's head state shows pan [rad] (within 0.01) and a frame drew it."""
    page.wait_for_function(
        "(q) => { const h = window.__hmd.head; return h && Math.abs(h.q[0] - q) < 0.01; }",
        arg=pan,
        timeout=30_000,
    )
    page.wait_for_timeout(300)
    return _canvas_png(page)


def test_two_eye_views_turn_with_device_orientation(hmd: tuple[Any, str], server: Any, shots: Path) -> None:
    page, sid = hmd
    before = _canvas_png(page)
    (shots / "hmd_before.png").write_bytes(before)
    left, right = _halves(before)
    assert _non_blank(left) and _non_blank(right)
    assert np.abs(left - right).mean() > 0.5  # two viewpoints, not one picture twice
    # The phone upright (beta = 90) looks ahead; turning it by alpha = -40 deg turns the
    # head 40 deg right; beta = 50 tilts it 40 deg down.
    page.evaluate(
        """() => {
          const fire = (a, b, g) => window.dispatchEvent(
            new DeviceOrientationEvent('deviceorientation', {alpha: a, beta: b, gamma: g, absolute: false}));
          fire(0, 90, 0);
          setTimeout(() => fire(-40, 50, 0), 50);
        }"""
    )
    want = [math.radians(-40.0), math.radians(40.0)]
    head = wait_until(
        lambda: (
            (h := _head(server, sid))
            and abs(h["q"][0] - want[0]) < 0.01
            and abs(h["q"][1] - want[1]) < 0.01
            and h
        ),
        30,
        "the robot head to follow the phone",
    )
    assert head["target"] == pytest.approx(want, abs=1e-6)
    after = _view_at_pan(page, want[0])
    (shots / "hmd_after.png").write_bytes(after)
    l2, r2 = _halves(after)
    assert _non_blank(l2) and _non_blank(r2)
    assert np.abs(l2 - left).mean() > 5 and np.abs(r2 - right).mean() > 5
    assert page.evaluate("() => window.__hmd.source") == "orientation"
    assert page.evaluate("() => document.getElementById('latency').textContent") != "–"
    assert not page.js_errors


def test_mouse_drag_turns_the_head(hmd: tuple[Any, str], server: Any) -> None:
    page, sid = hmd
    before = _canvas_png(page)
    box = page.locator("#eyes").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x - 80, y + 40, steps=8)  # 80 px left, 40 px down: 20 deg left, 10 deg down
    page.mouse.up()
    want = [START["yaw"] + math.radians(20.0), START["pitch"] + math.radians(10.0)]
    wait_until(
        lambda: (
            (h := _head(server, sid)) and abs(h["q"][0] - want[0]) < 0.01 and abs(h["q"][1] - want[1]) < 0.01
        ),
        30,
        "the robot head to follow the drag",
    )
    after = _view_at_pan(page, want[0])
    l1, _ = _halves(before)
    l2, r2 = _halves(after)
    assert _non_blank(l2) and _non_blank(r2) and np.abs(l2 - l1).mean() > 5
    assert not page.js_errors


def test_console_links_to_the_hmd_page(server: Any, new_page: Any) -> None:
    new_page.goto(server.url + "/")
    new_page.wait_for_selector("body[data-ready]", timeout=60_000)
    link = new_page.locator("#sessions-body tr[data-id='default'] a[data-action='hmd']")
    link.wait_for(timeout=30_000)
    assert link.get_attribute("href") == "hmd/?session=default"


def test_webxr_immersive_session_draws_both_eyes_from_the_headset(server: Any, browser_context: Any) -> None:
    # A stereo headset (IPD 63 mm) at the XR origin, level, looking along -z.
    device = (
        "window.__xrDevice = new IWER.XRDevice(IWER.metaQuest3, {stereoEnabled: true, ipd: 0.063});"
        "window.__xrDevice.installRuntime({forceInstall: true});"
    )
    page, sid = _open_hmd(server, browser_context, (IWER.read_text(), device))
    try:
        page.locator("#xr").click()  # shown once isSessionSupported('immersive-vr') said yes
        page.wait_for_function("() => window.__hmd.xr && window.__hmd.xrFrames > 10", timeout=60_000)
        views = page.evaluate("() => window.__hmd.xrViews()")
        assert len(views) == 2  # both eyes drawn
        left, right = (np.asarray(v["position"]) for v in views)
        # The eyes are the headset's IPD apart, at the robot head (remote frame: y left, z up).
        assert np.linalg.norm(left - right) == pytest.approx(0.063, abs=1e-6)
        assert left[1] > right[1]

        def eyes_at_head() -> bool:
            # The page's last head frame and a later state read agree once the head stops
            # (it may still be settling from its start pose; on a busy machine frames lag).
            now = page.evaluate("() => window.__hmd.xrViews()")
            a, b = (np.asarray(v["position"]) for v in now)
            head = _head(server, sid)
            centre = (np.asarray(head["left"]["position"]) + np.asarray(head["right"]["position"])) / 2
            return bool(np.linalg.norm((a + b) / 2 - centre) < 0.01)

        wait_until(eyes_at_head, 30, "the XR eyes at the robot head's eyes")
        # Level and straight ahead: both eyes look along the remote +x; the robot head follows.
        for v in views:
            assert v["forward"] == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)
        wait_until(
            lambda: np.allclose(_head(server, sid)["target"], [0.0, 0.0], atol=1e-6), 30, "head to 0, 0"
        )
        # Turn the headset 30 deg left (about XR +y): the eyes and the robot head turn with it.
        page.evaluate(
            "(a) => window.__xrDevice.quaternion.set(0, Math.sin(a / 2), 0, Math.cos(a / 2))",
            math.radians(30),
        )
        want = math.radians(30.0)
        wait_until(
            lambda: abs(_head(server, sid)["q"][0] - want) < 0.01, 30, "the robot head to follow the headset"
        )
        page.wait_for_timeout(300)
        for v in page.evaluate("() => window.__hmd.xrViews()"):
            assert v["forward"] == pytest.approx([math.cos(want), math.sin(want), 0.0], abs=1e-6)
        assert page.evaluate("() => window.__hmd.source") == "webxr"
        assert not page.js_errors
    finally:
        page.close()
        server.delete(f"/api/sessions/{sid}")
