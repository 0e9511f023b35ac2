"""CPU cost in the server's Python of one viewer frame and one state stream frame, and the
server CPU share of 16 sessions x (viewer at 30 fps + stream at 30 Hz) computed from them.

In-process, no runner: N `telesar` sessions (compiled engine when built), each with its
`SessionViewer` on its own viser server (127.0.0.1) and `--viewers` protocol clients per
session in a child process (the "browsers": they only count what they receive). Frames
are paced at 30 Hz of wall time; between frames every session's operator goal moves along
a +-5 cm, 0.5 Hz path in y (as a driving script's would; `--still`: an idle twin) and the
session is stepped by 33 ticks (1/30 s, outside the measurement), so each frame shows the
twin moving and takes a fresh snapshot, as at 30 fps in real time.

- viewer frame [us]: process CPU (every thread: the frame thread's build, viser's
  per-client encoding and sending on its event loop) from `SessionViewer.frame()` until
  the frames have gone out, per session. `build_us` is the frame thread's share alone.
- stream frame [us]: `Session.snapshot()`, the state body (`state_dict`) and its JSON
  text, as the stream's `_frame` makes it (the WebSocket send is not included).
- `server_cpu_16x30`: 16 x 30 x (viewer + stream) us per second, as a share of one core.

Also per N: cProfile's top functions of the viewer and stream frames with `--profile`.
`--per-client-encoding` leaves viser's own producer in place (each viewer's copy of a
frame encoded again, as before `telesar.viz.wire`) for comparison at `--viewers` > 1.

    python benchmarks/frames.py [--sessions 1 4] [--viewers 1] [--frames 60] [--json]
        [--profile] [--still] [--per-client-encoding]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import cProfile
import io
import json
import math
import multiprocessing as mp
import os
import pstats
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))
from viser_wire import SUBPROTOCOL, camera_message, encode

from telesar.api.manager import ManagedSession
from telesar.api.routes.stream import _frame
from telesar.api.schemas import SessionCreate
from telesar.sim.config import SessionConfig
from telesar.sim.runner import Runner
from telesar.sim.session import Session
from telesar.viz.viewer import SessionViewer, ViewerOptions

#: Ticks stepped between frames (1/30 s at 1 kHz).
TICKS_PER_FRAME = 33
#: The operator goal's path: +-MOVE_AMPLITUDE [m] in y at MOVE_HZ [Hz] (`--still`: none).
MOVE_AMPLITUDE, MOVE_HZ = 0.05, 0.5
#: Wait [s] after a frame for viser to encode and send it (its event loop is a thread).
SEND_WAIT = 0.004
SESSIONS_TARGET, RATE = 16, 30.0
SHARED_ENCODING = True  # --per-client-encoding: False


# -- the browsers (child process) ------------------------------------------------------------
async def _browsers(ports: list[int], per: int, counts: Any, ready: Any, stop: Any) -> None:
    from websockets.asyncio.client import connect

    async def one(i: int, port: int) -> None:
        async with connect(
            f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None, compression=None
        ) as ws:  # type: ignore[list-item]
            await ws.send(encode(camera_message((2.0, 0.0, 0.5))))
            async for data in ws:
                counts[i] += len(data)

    tasks = [asyncio.create_task(one(i, p)) for i, p in enumerate(p for p in ports for _ in range(per))]
    ready.set()
    while not stop.is_set():
        await asyncio.sleep(0.05)
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)


def _browser_process(ports: list[int], per: int, counts: Any, ready: Any, stop: Any) -> None:
    asyncio.run(_browsers(ports, per, counts, ready, stop))


# -- the server side -------------------------------------------------------------------------
class Rig:
    """N sessions, their viewers and stream entries."""

    def __init__(self, n: int, fps: float, moving: bool) -> None:
        if SHARED_ENCODING:
            with contextlib.suppress(ImportError):  # a tree from before telesar.viz.wire
                from telesar.viz import wire

                wire.install()
        self.runner = Runner()
        self.sessions = [Session(SessionConfig(scenario="telesar")) for _ in range(n)]
        self.handles = [self.runner.add(s, clock="manual") for s in self.sessions]
        for s in self.sessions:
            s.step(500)
        snaps = [s.snapshot() for s in self.sessions]
        self.homes = [(sn.target_position.copy(), sn.target_wxyz.copy(), sn.swivel) for sn in snaps]
        self.moving = moving
        self.servers = [viser.ViserServer(host="127.0.0.1", port=0, verbose=False) for _ in range(n)]
        self.viewers = [
            SessionViewer(srv, s, h, ViewerOptions(fps=fps))
            for srv, s, h in zip(self.servers, self.sessions, self.handles, strict=True)
        ]
        self.entries = [
            ManagedSession(f"s{i}", s, h, None, SessionCreate(clock="manual"))
            for i, (s, h) in enumerate(zip(self.sessions, self.handles, strict=True))
        ]
        self.engine = self.sessions[0].config.engine

    def step(self, k: int) -> None:
        """Frame k: move every operator goal along its path, then step 1/30 s."""
        for s, home in zip(self.sessions, self.homes, strict=True):
            if self.moving:
                y = MOVE_AMPLITUDE * math.sin(2.0 * math.pi * MOVE_HZ * k / RATE)
                s.set_operator_goal(home[0] + np.array([0.0, y, 0.0]), home[1], home[2])
            s.step(TICKS_PER_FRAME)

    def close(self) -> None:
        for v in self.viewers:
            v.stop()
            v.head_view.stop()
        for srv in self.servers:
            srv.stop()


@contextlib.contextmanager
def _profiling(prof: cProfile.Profile | None) -> Any:
    if prof is None:
        yield
        return
    prof.enable()
    try:
        yield
    finally:
        prof.disable()


def _top(prof: cProfile.Profile, n: int = 22) -> str:
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(n)
    return s.getvalue()


def measure(n: int, per: int, frames: int, fps: float, profile: bool, moving: bool) -> dict[str, Any]:
    rig = Rig(n, fps, moving)
    ctx = mp.get_context("spawn")
    counts = ctx.Array("q", n * per)
    ready, stop = ctx.Event(), ctx.Event()
    ports = [srv.get_port() for srv in rig.servers]
    proc = ctx.Process(target=_browser_process, args=(ports, per, counts, ready, stop), daemon=True)
    proc.start()
    try:
        ready.wait(30)
        deadline = time.monotonic() + 30
        while any(len(srv.get_clients()) < per for srv in rig.servers) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # the initial scene has gone out
        for v in rig.viewers:  # warm up: first frames send every pose
            rig.step(0)
            v.frame()
        time.sleep(0.2)
        total: list[float] = []
        build: list[float] = []
        stream: list[float] = []
        vprof, sprof = (cProfile.Profile(), cProfile.Profile()) if profile else (None, None)
        bytes0 = sum(counts[:])
        next_at = time.perf_counter()
        for k in range(frames):
            # Paced at RATE in wall time, as the viewers' and streams' clocks are (the
            # plots' own rate is in wall time too).
            next_at += 1.0 / RATE
            time.sleep(max(0.0, next_at - time.perf_counter()))
            rig.step(k)
            for e in rig.entries:
                e.handle.invalidate()  # a fresh snapshot for the viewer, as in real time
            c0, b = time.process_time(), 0.0
            with _profiling(vprof):
                for v in rig.viewers:
                    t = time.thread_time()
                    v.frame()
                    b += time.thread_time() - t
            time.sleep(SEND_WAIT * n)
            total.append((time.process_time() - c0) / n)
            build.append(b / n)
            for e in rig.entries:
                e.handle.invalidate()  # the stream's own snapshot (another phase than the viewer's)
            t = time.thread_time()
            with _profiling(sprof):
                for e in rig.entries:
                    e.frame = None
                    _frame(e)
            stream.append((time.thread_time() - t) / n)
        received = (sum(counts[:]) - bytes0) / (frames * n * per)
        out: dict[str, Any] = {
            "viewer_frame_us": round(1e6 * statistics.median(total), 1),
            "viewer_build_us": round(1e6 * statistics.median(build), 1),
            "stream_frame_us": round(1e6 * statistics.median(stream), 1),
            "bytes_per_viewer_frame": round(received),
        }
        if vprof is not None and sprof is not None:
            out["profile"] = f"viewer frames:\n{_top(vprof)}\nstream frames:\n{_top(sprof)}"
        return out
    finally:
        stop.set()
        proc.join(10)
        if proc.is_alive():
            proc.kill()
        rig.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, nargs="+", default=[1, 4], help="session counts N")
    ap.add_argument("--viewers", type=int, default=1, help="viewers per session")
    ap.add_argument("--frames", type=int, default=60, help="frames measured per N")
    ap.add_argument("--fps", type=float, default=ViewerOptions().fps, help="the viewers' option (plots pace)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--profile", action="store_true", help="print cProfile's top functions")
    ap.add_argument("--still", action="store_true", help="no operator motion (an idle twin)")
    ap.add_argument("--per-client-encoding", action="store_true", help="viser's producer: no shared encoding")
    args = ap.parse_args(argv)
    global SHARED_ENCODING
    SHARED_ENCODING = not args.per_client_encoding
    by_n = {
        str(n): measure(n, args.viewers, args.frames, args.fps, args.profile, not args.still)
        for n in args.sessions
    }
    ref = by_n[str(max(args.sessions))]
    per_s = RATE * (ref["viewer_frame_us"] + ref["stream_frame_us"])
    out: dict[str, Any] = {
        "viewers_per_session": args.viewers,
        "moving": not args.still,
        "shared_encoding": SHARED_ENCODING,
        "viewer_frame_us": ref["viewer_frame_us"],
        "stream_frame_us": ref["stream_frame_us"],
        "server_cpu_16x30": round(SESSIONS_TARGET * per_s * 1e-6, 3),
        "by_sessions": {k: {kk: vv for kk, vv in v.items() if kk != "profile"} for k, v in by_n.items()},
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in by_n.items():
            print(f"N={k}: {json.dumps({kk: vv for kk, vv in v.items() if kk != 'profile'})}")
            if "profile" in v:
                print(v["profile"])
        print(json.dumps({k: v for k, v in out.items() if k != "by_sessions"}))
    return 0


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        sys.exit(main())
