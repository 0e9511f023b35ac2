"""Robot head figures (issue 9): server-side eye rendering cost and the HMD page's
motion-to-photon latency.

- `render_ms`: MuJoCo offscreen rendering of one eye of the remote scene (EGL or OSMesa, as
  `telesar.sim.eyes` chooses), 320x240 and 640x480, p50 over `--renders` frames after one
  warm-up frame; the readback from the GPU/OSMesa buffer is included, encoding is not.
- `motion_to_photon_*`: a real `telesar serve` on 127.0.0.1 and the HMD page
  (/hmd/?session=ID) in Debian's headless Chromium (software WebGL). Each trial turns the
  operator's head by `--step` degrees of yaw inside the page (`window.__hmd.lookAt`, the
  same function DeviceOrientation and mouse drag call; the page sends it on the stream at
  once) and measures, on the page's clock (performance.now), from that call to the moment
  the browser can show the first drawn frame of a head state that (a) answers that input
  (its echoed `seq`) and (b) has turned by at least one pixel of the eye view (fovy / view
  height). "Can show": the page waits for the GPU after each draw (`__hmd.probe`: a
  one-pixel readback returns when the GPU has finished it), and a draw made outside an
  animation frame counts from the next animation frame (the commit that hands the canvas
  to the compositor), whichever is later. Not counted: the compositor's own draw of the
  page and the display's scan-out. The span covers the input message to the server, the
  head's rate command (every 10 ms), its motors turning by a pixel (`robot_motion_ms`: the
  same in a simulated session), the head message back, the page's draw on the GPU.
  `breakdown_p50_ms`: the same trials' medians of when the first message answering the
  input arrived (`echo`), the moved message that was drawn arrived (`received`), its draw
  was submitted (`submitted`), the GPU finished it (`gpu_done`), the browser could show it
  (`shown`, = motion-to-photon).

    python benchmarks/head.py [--trials 40] [--renders 10] [--step 3] [--trace] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from _server import Server, free_port

# The browser tests' Chromium and its flags (root, no GPU, no network): one definition.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "browser"))
from browser_support import CHROMIUM, CHROMIUM_ARGS

VIEW = {"width": 960, "height": 540}
#: Where the head looks between trials [rad]: down at the table and the slave's hand.
BASE = (-0.5, 0.7)

TRIAL_JS = """async ({yaw, pitch, threshold, timeout}) => {
  const h = window.__hmd;
  const q0 = h.head.q.slice();
  const t0 = performance.now();
  h.lookAt(yaw, pitch, "benchmark");
  const seq = h.seq;
  return await new Promise((resolve) => {
    const check = () => {
      for (const f of h.log) {
        if (f.start <= t0 || f.seq < seq) continue;
        if (Math.max(Math.abs(f.q[0] - q0[0]), Math.abs(f.q[1] - q0[1])) < threshold) continue;
        if (f.shown === null) break; // drawn, not yet committed: the next animation frame
        const echo = h.echo && h.echo.seq >= seq ? h.echo.at - t0 : null;
        resolve({shown: f.shown - t0, echo, received: f.received - t0, submitted: f.t - t0,
                 gpu_done: f.done - t0});
        return;
      }
      if (performance.now() - t0 > timeout) resolve(null);
      else requestAnimationFrame(check);
    };
    requestAnimationFrame(check);
  });
}"""
BREAKDOWN = ("echo", "received", "submitted", "gpu_done", "shown")


def render_ms(renders: int) -> dict[str, Any]:
    from telesar.sim import eyes
    from telesar.sim.session import Session

    s = Session()
    s.set_head(yaw=BASE[0], pitch=BASE[1])
    s.step(1000)
    state = s.eye_state()
    r = eyes.EyeRenderer()
    out: dict[str, Any] = {"backend": eyes.gl_backend()}
    try:
        for w, h in ((320, 240), (640, 480)):
            r.render(state, ("left",), w, h)  # warm-up: context, textures
            times = []
            for _ in range(renders):
                t = time.perf_counter()
                r.render(state, ("left",), w, h)
                times.append((time.perf_counter() - t) * 1000)
            out[f"{w}x{h}"] = round(float(np.percentile(times, 50)), 2)
            out[f"{w}x{h}_p99"] = round(float(np.percentile(times, 99)), 2)
    finally:
        r.close()
    return out


def motion_to_photon(trials: int, step_deg: float, trace: bool = False) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    workdir = Path(tempfile.mkdtemp(prefix="telesar-bench-head-"))
    # One session and no viser viewer: the server does what an HMD session needs, no more.
    server = Server(
        free_port(),
        {
            "TELESAR_DATA_DIR": str(workdir / "data"),
            "TELESAR_LOG_LEVEL": "warning",
            "TELESAR_DEFAULT_SESSION": "false",
            "TELESAR_VIEWER": "false",
        },
        workdir / "server.log",
    )
    url = server.url
    try:

        async def up() -> None:
            async with httpx.AsyncClient(base_url=url, timeout=10) as client:
                await server.wait_up(client)

        asyncio.run(up())
        sid = httpx.post(url + "/api/sessions", json={}, timeout=30).json()["id"]
        httpx.put(f"{url}/api/sessions/{sid}/head", json={"yaw": BASE[0], "pitch": BASE[1]}, timeout=30)
        time.sleep(1.0)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEW)
            page.goto(f"{url}/hmd/?session={sid}", timeout=90_000)
            page.wait_for_function(
                "() => window.__hmd && window.__hmd.ready && window.__hmd.calibrated", timeout=90_000
            )
            page.evaluate("() => { window.__hmd.probe = true; }")
            page.wait_for_timeout(1000)
            fovy = float(page.evaluate("() => window.__hmd.head.fovy"))
            threshold = float(np.radians(fovy / VIEW["height"]))  # one pixel of the eye view
            rows, missed = [], 0
            step = float(np.radians(step_deg))
            for k in range(trials):
                yaw = BASE[0] + (step if k % 2 == 0 else 0.0)
                r = page.evaluate(
                    TRIAL_JS, {"yaw": yaw, "pitch": BASE[1], "threshold": threshold, "timeout": 2000}
                )
                if r is None:
                    missed += 1
                else:
                    rows.append(r)
                page.wait_for_timeout(250)  # the head settles
            scale = float(page.evaluate("() => window.__hmd.scale"))
            browser.close()
    finally:
        server.stop()
    p = np.asarray([r["shown"] for r in rows])

    def p50(key: str) -> float | None:
        v = [r[key] for r in rows if r[key] is not None]
        return round(float(np.percentile(v, 50)), 1) if v else None

    return {
        "motion_to_photon_p50_ms": round(float(np.percentile(p, 50)), 1) if p.size else None,
        "motion_to_photon_p99_ms": round(float(np.percentile(p, 99)), 1) if p.size else None,
        "motion_to_photon_max_ms": round(float(p.max()), 1) if p.size else None,
        "breakdown_p50_ms": {key: p50(key) for key in BREAKDOWN},
        "robot_motion_ms": robot_motion_ms(threshold),
        "trials": trials,
        "missed": missed,
        "pixel_threshold_deg": round(fovy / VIEW["height"], 4),
        "step_deg": step_deg,
        "view_px": [VIEW["width"], VIEW["height"]],
        "resolution_scale": round(scale, 3),
        **(
            {"trace": [{k: None if v is None else round(v, 1) for k, v in r.items()} for r in rows]}
            if trace
            else {}
        ),
    }


def robot_motion_ms(threshold: float) -> dict[str, float]:
    """Simulated time [ms] from a head input to the head having turned by `threshold` [rad]
    (the robot's own share of motion-to-photon): mean and max over the input's ten
    phases within the head's 10 ms command period."""
    from telesar.sim.session import Session

    s = Session()
    s.set_head(yaw=BASE[0], pitch=BASE[1])
    s.step(1500)
    head = s.head
    assert head is not None
    ticks = []
    for phase in range(10):
        s.step(200 - s.total_ticks % 10 + phase)  # the head at rest, the input at this phase
        q0 = head.q()
        s.set_head(yaw=BASE[0] + (0.05 if phase % 2 == 0 else 0.0), pitch=BASE[1])
        n = 0
        while np.max(np.abs(head.q() - q0)) < threshold and n < 1000:
            s.step(1)
            n += 1
        ticks.append(n)
    return {"mean": round(float(np.mean(ticks)), 1), "max": float(max(ticks))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=40, help="head turns measured in the browser")
    ap.add_argument("--renders", type=int, default=10, help="server renders per image size")
    ap.add_argument("--step", type=float, default=3.0, help="yaw step of each turn [deg]")
    ap.add_argument("--trace", action="store_true", help="also give every trial's breakdown [ms]")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    out: dict[str, Any] = {"render_ms": render_ms(args.renders)}
    out.update(motion_to_photon(args.trials, args.step, args.trace))
    out["goal_p99_ms"] = 50.0
    out["cpu_count"] = os.cpu_count()
    if args.json:
        print(json.dumps(out))
    else:
        for key, value in out.items():
            print(f"{key:28s} {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
