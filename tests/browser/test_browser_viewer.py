"""The 3D viewer of the default session (/viewer/default/, viser's client relayed by the
server) in a real headless Chromium with software WebGL: the arms are drawn, the GUI has
the law dropdown and the M/B/K inputs, and its uPlot charts receive data.

The viser client exposes `window.__viserSceneTree` (the scene nodes) and
`window.__viserMutable` (the canvas, the three.js objects by node name, requestRender).
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from browser_support import CHROMIUM, SKIP_REASON, image_stats

pytestmark = [pytest.mark.browser, pytest.mark.skipif(not CHROMIUM.exists(), reason=SKIP_REASON)]

#: Mouse-wheel steps that move the camera in on the arms (they are small in the default view).
ZOOM_STEPS = 6
#: Scene nodes that are the arms' bodies (one frame per MJCF body).
ARM_NODE = r"/(master|slave)_[^/]*$"

SCENE_READY = """(pattern) => {
  const tree = window.__viserSceneTree?.getState();
  const info = window.__viserTestpoints?.rendererInfo?.render;
  if (!tree || !info || !window.__viserMutable?.canvas) return false;
  const names = Object.keys(tree).filter((n) => new RegExp(pattern).test(n));
  return names.some((n) => n.includes("/master_")) && names.some((n) => n.includes("/slave_"))
    && info.triangles > 1000 && info.frame > 5;
}"""

#: uPlot data of every chart in the GUI, read from the uplot-react component's props.
UPLOT_DATA = """() => [...document.querySelectorAll('.uplot')].map((u) => {
  for (let el = u.parentElement, k = 0; el && k < 4; el = el.parentElement, k++) {
    const key = Object.keys(el).find((name) => name.startsWith('__reactFiber'));
    for (let f = key ? el[key] : null, d = 0; f && d < 10; f = f.return, d++) {
      const data = f.memoizedProps?.data;
      if (data && data[0] && data[0].length !== undefined) {
        const x = data[0];
        return {series: data.length, length: x.length, last: x.length ? Number(x[x.length - 1]) : null};
      }
    }
  }
  return null;
})"""


@pytest.fixture(scope="module")
def viewer(server: Any, browser_context: Any) -> Iterator[Any]:
    """The default session's viewer, loaded once for this module, the scene drawn."""
    page = browser_context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.js_errors = errors
    info = server.get("/api/sessions/default")
    page.goto(server.url + info["viewer_url"])
    page.wait_for_function(SCENE_READY, arg=ARM_NODE, timeout=90_000, polling=500)
    # The "software WebGL" toast covers the scene; it is not ours to judge.
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
    page.wait_for_timeout(1000)
    try:
        yield page
    finally:
        page.close()


def scene_clip(page: Any) -> dict[str, float]:
    """The part of the WebGL canvas left of the GUI panel (the panel floats over it)."""
    return page.evaluate("""() => {
      const c = window.__viserMutable.canvas.getBoundingClientRect();
      const label = [...document.querySelectorAll('label')].find((l) => l.textContent.trim() === 'law');
      let panel = label;
      while (panel && panel.getBoundingClientRect().height < 0.5 * c.height) panel = panel.parentElement;
      const right = panel ? Math.min(c.right, panel.getBoundingClientRect().left) : c.right;
      return {x: c.left, y: c.top, width: right - c.left, height: c.height};
    }""")


def set_arms_visible(page: Any, visible: bool) -> int:
    """Show or hide the arms' bodies and render; returns how many nodes were set.

    viser applies `overrideVisibility ?? visibility` of each scene-tree node every frame
    (what its scene-tree panel's eye toggle sets), so that is what is overridden here.
    """
    n = page.evaluate(
        """([pattern, visible]) => {
          const tree = window.__viserSceneTree.getState();
          const names = Object.keys(tree).filter((n) => new RegExp(pattern).test(n));
          for (const n of names) {
            if (visible) delete tree[n].overrideVisibility;
            else tree[n].overrideVisibility = false;
          }
          window.__viserMutable.requestRender();
          return names.length;
        }""",
        [ARM_NODE, visible],
    )
    page.wait_for_timeout(1500)  # a few software-rendered frames
    return int(n)


def settled(page: Any, clip: dict[str, float], timeout_ms: float = 30_000) -> bytes:
    """A screenshot once the view has stopped changing (two shots 0.5 s apart differ in
    < 0.1 % of pixels): software WebGL on a loaded machine renders late."""
    last = page.screenshot(clip=clip, timeout=60_000)
    waited = 0.0
    while waited < timeout_ms:
        page.wait_for_timeout(500)
        waited += 500
        shot = page.screenshot(clip=clip, timeout=60_000)
        if (np.abs(decode(shot) - decode(last)).sum(axis=2) > 30).mean() < 0.001:
            return shot
        last = shot
    return last


def decode(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)


def _differs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pixels of `a` unlike every pixel of `b` within one pixel (summed RGB difference >
    30): a camera that settles a pixel further between two shots moves every edge of the
    picture by one pixel, which is not a change of what is drawn."""
    best = np.full(a.shape[:2], np.inf)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            shifted = np.roll(np.roll(b, dy, axis=0), dx, axis=1)
            best = np.minimum(best, np.abs(a - shifted).sum(axis=2))
    return best > 30


def test_viewer_renders_the_arms(viewer: Any, server: Any, shots: Path) -> None:
    """The arms are drawn: with the session paused (nothing moves between the shots) and
    the camera moved in on them (in the default view they are small), hiding only their
    bodies changes a good part of the picture and showing them again restores it."""
    page = viewer
    viewer.screenshot(path=str(shots / "viewer.png"), timeout=60_000)
    clip = scene_clip(page)
    assert clip["width"] > 300 and clip["height"] > 300, clip
    server.post("/api/sessions/default/pause")
    try:
        page.mouse.move(clip["x"] + clip["width"] / 2, clip["y"] + clip["height"] / 2)
        for _ in range(ZOOM_STEPS):  # dolly towards the look-at point, between the two arms
            page.mouse.wheel(0, -200)
            page.wait_for_timeout(100)
        shown = settled(page, clip)
        # The dolly eases out slowly enough to pass `settled` now and then while it still
        # moves: the view counts as settled once two settled shots 2 s apart agree.
        for _ in range(10):
            page.wait_for_timeout(2000)
            check = settled(page, clip)
            if (np.abs(decode(check) - decode(shown)).sum(axis=2) > 30).mean() < 0.001:
                break
            shown = check
        (shots / "viewer-scene.png").write_bytes(shown)
        std, colours = image_stats(shown)
        assert std > 8 and colours > 30, f"the 3D view looks blank (grey std {std:.1f}, {colours} colours)"
        try:
            n = set_arms_visible(page, False)
            hidden = settled(page, clip)
            (shots / "viewer-arms-hidden.png").write_bytes(hidden)
        finally:
            set_arms_visible(page, True)
        again = settled(page, clip)
    finally:
        server.post("/api/sessions/default/resume")
    assert n >= 6, f"only {n} arm body nodes in the scene"
    changed = _differs(decode(shown), decode(hidden))
    restored = _differs(decode(shown), decode(again))
    print(
        f"arms cover {100 * changed.mean():.2f} % of the framed view; {100 * restored.mean():.2f} % differ after"
    )
    assert changed.mean() > 0.015, f"the arms cover only {100 * changed.mean():.2f} % of the framed view"
    assert restored.mean() < 0.2 * changed.mean(), "showing the arms again did not restore the picture"
    assert page.js_errors == []


def test_viewer_gui_has_law_dropdown_and_impedance_inputs(viewer: Any, server: Any) -> None:
    page = viewer
    labels = page.eval_on_selector_all("label", "ls => ls.map(l => l.textContent.trim())")
    control = server.get("/api/sessions/default/control")

    # The law dropdown shows the session's law and offers every law of the server.
    law = page.get_by_label("law", exact=True)
    assert law.input_value() == control["law"]
    law.click()
    for name in (entry["name"] for entry in server.get("/api/laws")):
        page.get_by_role("option", name=name, exact=True).wait_for(timeout=30_000)  # a loaded machine
    page.keyboard.press("Escape")

    # Target impedance inputs with SI units, showing the session's values.
    for name, unit in (("M", "kg"), ("B", "N s/m"), ("K", "N/m")):
        pattern = re.compile(rf"^{name}\b.*\[{re.escape(unit)}\]$")
        matches = [text for text in labels if pattern.match(text)]
        assert matches, f"no {name} [{unit}] input among the GUI labels {labels}"
        value = page.get_by_label(matches[0], exact=True).first.input_value()
        assert float(value) == pytest.approx(control["params"][name][0])


def test_viewer_plots_receive_data(viewer: Any, shots: Path) -> None:
    page = viewer
    page.wait_for_function(f"() => ({UPLOT_DATA})().some(p => p && p.length > 10)", timeout=30_000)
    page.locator(".uplot").last.scroll_into_view_if_needed()
    page.wait_for_timeout(500)
    page.screenshot(path=str(shots / "viewer-plots.png"))
    first = page.evaluate(UPLOT_DATA)
    page.wait_for_timeout(2000)
    later = page.evaluate(UPLOT_DATA)
    assert len(later) >= 2, later
    for a, b in zip(first, later, strict=True):
        assert a is not None and b is not None, (first, later)
        assert b["series"] >= 2 and b["length"] > 10, b
        assert b["last"] > a["last"], f"a chart's time axis did not advance: {a} -> {b}"
