"""Viewer latency: from a gizmo update, sent as the browser sends it, to the first viewer
frame that shows the slave moved, with 1 and 8 viewers on loopback.

Setup: a `telesar` session paced at 1 kHz by the server's runner (the C runner with its loop
in a worker process, as `telesar serve` runs it; `--runner python` the reference), its `ViewerHub` viewer
(viser on 127.0.0.1), and N protocol clients in a separate process (the "browsers"). Client
0 drags the hand-target gizmo: a drag start, then one `TransformControlsUpdateMessage` every
`interval` (+ up to 50 % random jitter, so updates do not lock to the frame clock) that steps
the goal +-2 cm in y, then a drag end. Every client records its frames' arrival times.

What counts as "the frame that shows the slave moved": each frame carries the sim time of
its snapshot (the status line, ms resolution). The session notes the tick T at which the
goal arrived (its `operator` event). The goal is drained at the next tick, which moves the
master; the slave, which sees only the master's pose through the channel, moves one tick
later: every state from tick T + RESPONSE_TICKS on contains the slave's response. The
latency of a viewer is the arrival time of the first frame that carries slave body poses and
a sim time >= (T + RESPONSE_TICKS) ms, minus the send time. Samples: every (update, viewer).

This is the console's latency. How fast the slave then covers a visible distance is the
control law's business (impedance M = 6 kg, K = 19.6 N/m follows in ~1 s): the `physics`
entry gives, for context, the time until the slave's wrist has moved 1 mm after a 2 cm step
of the goal (stepped offline, no viewer).

Also reported per viewer count: the slowest viewer per update, p50 of where the time goes
(goal handed to the session, the viewer's snapshot of a responded tick, that frame flushed to
viser), frames sent per second, the frame build time, the server process's CPU share (the
session, runner, viewer and viser share one GIL) and the runner's stats. `--switch-interval`
sets `sys.setswitchinterval` in the server process (Python's default is 5 ms).

    python benchmarks/latency.py [--viewers 1 8] [--updates 80] [--fps 40] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import random
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import viser._messages as vm
import zstandard

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))
from viser_wire import SUBPROTOCOL, encode

from telesar.api.manager import worker_class
from telesar.config import Settings
from telesar.control.base import DT
from telesar.sim.config import SessionConfig
from telesar.sim.runner import Runner
from telesar.sim.session import Session
from telesar.viz.guard import RELAY_HEADER
from telesar.viz.hub import ViewerHub
from telesar.viz.viewer import RESPONSE_TICKS, SessionViewer, ViewerOptions, sim_time_of_status

TARGET = "/operator/hand_target"
SLAVE_PREFIX = "/remote/slave_"
STEP = 0.02  # goal step [m], alternating +-y


# -- the browsers (child process) ------------------------------------------------------------
def _camera() -> vm.ViewerCameraMessage:
    return vm.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.0, 0.0, 0.5), fov=1.0, near=0.01, far=100.0,
        image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0),
    )  # fmt: skip


async def _browsers(port: int, n: int, updates: int, interval: float, home: list[float],
                    wxyz: list[float], seed: int, secret: str | None = None) -> dict[str, Any]:  # fmt: skip
    from websockets.asyncio.client import connect

    url = f"ws://127.0.0.1:{port}"
    # The viser server admits only the relay's handshake (telesar.viz.guard): present its secret.
    headers = {RELAY_HEADER: secret} if secret else None
    conns = [
        await connect(url, subprotocols=[SUBPROTOCOL], max_size=None, compression=None,
                      additional_headers=headers)
        for _ in range(n)
    ]  # fmt: skip
    frames: list[list[tuple[float, bytes]]] = [[] for _ in range(n)]

    async def read(i: int) -> None:
        try:
            async for data in conns[i]:
                frames[i].append((time.perf_counter(), data))  # type: ignore[arg-type]
        except Exception:
            pass

    readers = [asyncio.create_task(read(i)) for i in range(n)]
    for ws in conns:
        await ws.send(encode(_camera()))
    await asyncio.sleep(1.0)  # initial scene replay, a steady frame stream
    rng = random.Random(seed)
    ws0 = conns[0]
    sends: list[tuple[float, list[float]]] = []
    await ws0.send(encode(vm.TransformControlsDragStartMessage(TARGET)))
    for k in range(updates):
        await asyncio.sleep(interval * (1.0 + 0.5 * rng.random()))
        p = [home[0] + 1e-5 * k, home[1] + (STEP if k % 2 == 0 else -STEP), home[2]]
        msg = encode(vm.TransformControlsUpdateMessage(TARGET, tuple(wxyz), tuple(p)))  # type: ignore[arg-type]
        t = time.perf_counter()
        await ws0.send(msg)
        sends.append((t, p))
    await asyncio.sleep(0.3)
    await ws0.send(encode(vm.TransformControlsDragEndMessage(TARGET)))
    for ws in conns:
        await ws.close()
    for r in readers:
        r.cancel()
    return {"sends": sends, "records": [_summarise(f) for f in frames]}


def _summarise(frames: list[tuple[float, bytes]]) -> list[tuple[float, float | None, bool]]:
    """(arrival [s], latest sim time seen [s], carries slave poses) per frame."""
    d = zstandard.ZstdDecompressor()
    out: list[tuple[float, float | None, bool]] = []
    sim_t: float | None = None
    for t, data in frames:
        raw, comp = int.from_bytes(data[:8], "little"), int.from_bytes(data[8:16], "little")
        payload = msgpack.unpackb(d.decompress(data[16 : 16 + comp], max_output_size=raw), raw=False)
        moved = False
        for m in payload["messages"]:
            kind = m.get("type")
            if kind in ("SetPositionMessage", "SetOrientationMessage") and m["name"].startswith(SLAVE_PREFIX):
                moved = True
            elif kind == "GuiUpdateMessage" and "_markdown" in m.get("updates", {}):
                sim_t = sim_time_of_status(m["updates"]["_markdown"]) or sim_t
        out.append((t, sim_t, moved))
    return out


def _browser_process(conn: Any, *args: Any) -> None:
    conn.send(asyncio.run(_browsers(*args)))
    conn.close()


# -- the server side (this process) ------------------------------------------------------------
@dataclass
class Arrival:
    time: float  # [s] perf_counter
    tick: int
    position: list[float]


class GoalLog:
    """The session's `operator` events: when each goal arrived, at which tick."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.arrivals: list[Arrival] = []
        self._lock = threading.Lock()
        session.listeners.append(self._on)

    def _on(self, event: str, data: dict[str, Any]) -> None:
        if event == "operator":
            with self._lock:
                self.arrivals.append(Arrival(time.perf_counter(), self.session.tick, list(data["position"])))

    def find(self, p: list[float]) -> Arrival | None:
        with self._lock:
            return next((a for a in self.arrivals if np.allclose(a.position, p, atol=1e-9)), None)


def _percentiles(samples: list[float]) -> dict[str, float | int | None]:
    if not samples:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    a = 1e3 * np.asarray(samples)
    return {"n": len(a), "p50_ms": round(float(np.percentile(a, 50)), 2),
            "p99_ms": round(float(np.percentile(a, 99)), 2), "max_ms": round(float(a.max()), 2)}  # fmt: skip


def _frame_build(frames: list[tuple[float, float, int]], sends: list[Any]) -> dict[str, float] | None:
    """Snapshot-to-flush time of the viewer's frames during the run: p50, p99 [ms]."""
    if not sends:
        return None
    t0, t1 = sends[0][0], sends[-1][0]
    d = [1e3 * (b - a) for a, b, _ in frames if t0 <= a <= t1]
    if not d:
        return None
    return {"p50": round(float(np.percentile(d, 50)), 2), "p99": round(float(np.percentile(d, 99)), 2)}


def _p50(x: list[float]) -> float | None:
    return round(1e3 * float(np.median(x)), 2) if x else None


def measure(port: int, session: Session, viewer: SessionViewer, runner_stats: Any, n: int,
            updates: int, interval: float, seed: int, secret: str | None = None) -> dict[str, Any]:  # fmt: skip
    log = GoalLog(session)
    snap = session.snapshot()
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    args = (
        port,
        n,
        updates,
        interval,
        snap.target_position.tolist(),
        snap.target_wxyz.tolist(),
        seed,
        secret,
    )
    proc = ctx.Process(target=_browser_process, args=(child, *args), daemon=True)
    cpu0, wall0, frames0 = time.process_time(), time.perf_counter(), viewer.frames
    proc.start()
    if not parent.poll(60 + updates * interval * 2):
        proc.kill()
        raise RuntimeError("browser process did not finish")
    result = parent.recv()
    cpu = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
    fps_sent = (viewer.frames - frames0) / (time.perf_counter() - wall0)
    proc.join(5)
    session.listeners.remove(log._on)
    stats = runner_stats()

    frames = list(viewer.frame_log)
    samples: list[float] = []
    slowest: list[float] = []
    arrive: list[float] = []  # send -> goal handed to the session
    ready: list[float] = []  # -> the viewer's snapshot of a responded tick
    flushed: list[float] = []  # -> that frame flushed to viser
    missing = 0
    for t_send, p in result["sends"]:
        arrival = log.find(p)
        if arrival is None:
            missing += 1
            continue
        due = (arrival.tick + RESPONSE_TICKS) * DT - 0.5 * DT
        frame = next((f for f in frames if f[0] > arrival.time and f[2] * DT >= due), None)
        arrive.append(arrival.time - t_send)
        if frame is not None:
            ready.append(frame[0] - t_send)
            flushed.append(frame[1] - t_send)
        per_viewer = []
        for records in result["records"]:
            hit = next((t for t, sim_t, moved in records
                        if t > t_send and moved and sim_t is not None and sim_t >= due), None)  # fmt: skip
            if hit is None:
                missing += 1
            else:
                per_viewer.append(hit - t_send)
        samples += per_viewer
        if len(per_viewer) == n:
            slowest.append(max(per_viewer))
    duration = max(rec[-1][0] - rec[0][0] for rec in result["records"] if rec)
    fps = [sum(1 for _, _, moved in rec if moved) / max(duration, 1e-9) for rec in result["records"]]
    lateness = stats.get("lateness_ms") or {}
    return {
        **_percentiles(samples),
        "slowest_viewer": _percentiles(slowest),
        "updates": len(result["sends"]),
        "missing": missing,
        "breakdown_p50_ms": {
            "goal_in_session": _p50(arrive),
            "responded_snapshot": _p50(ready),
            "frame_flushed": _p50(flushed),
        },
        "frames_with_slave_poses_per_s": round(float(np.mean(fps)), 1),
        "frames_sent_per_s": round(fps_sent, 1),
        "frame_build_ms": _frame_build(frames, result["sends"]),
        "server_process_cpu": round(cpu, 2),
        "runner": {"rtf": stats.get("rtf"), "overruns": stats.get("overruns"),
                   "slipped_ticks": stats.get("slipped_ticks"), "lateness_p99_ms": lateness.get("p99")},
    }  # fmt: skip


def physics_context(step: float = STEP, threshold: float = 1e-3) -> dict[str, float | None]:
    """Offline: ms from a goal step until the slave's wrist has moved `threshold` [m]."""
    s = Session(SessionConfig())
    s.step(1000)
    snap = s.snapshot()
    p0 = snap.slave.position.copy()
    s.set_operator_goal(snap.target_position + np.array([0.0, step, 0.0]), snap.target_wxyz, snap.swivel)
    for k in range(1, 3001):
        s.step(1)
        if np.linalg.norm(s.snapshot().slave.position - p0) >= threshold:
            return {"goal_step_m": step, "slave_moves_1mm_after_ms": float(k)}
    return {"goal_step_m": step, "slave_moves_1mm_after_ms": None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--viewers", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--updates", type=int, default=80, help="gizmo updates per viewer count")
    ap.add_argument("--interval", type=float, default=0.1, help="mean gap between updates is 1.25x this [s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fps", type=float, default=ViewerOptions().fps, help="viewer frame rate [Hz]")
    ap.add_argument("--plot-hz", type=float, default=ViewerOptions().plot_hz, help="chart updates [Hz]")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--switch-interval", type=float, default=None,
                    help="sys.setswitchinterval [s] for the server process (default: Python's 0.005)")  # fmt: skip
    ap.add_argument("--runner", choices=["c", "python"], default="c",
                    help="the server's C runner (default) or the Python reference runner")  # fmt: skip
    ap.add_argument("--isolation", choices=["process", "thread"], default="process",
                    help="the C runner's loop in a worker process (the server's default) or a thread")  # fmt: skip
    args = ap.parse_args(argv)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)

    # The stepping worker the server would make; before the session: its memory may be shared.
    settings = Settings(runner_core=args.runner, runner_isolation=args.isolation)
    runner = worker_class(settings)()
    session = Session(SessionConfig(scenario="telesar"))
    handle = runner.add(session)
    runner.start()
    hub = ViewerHub(options=ViewerOptions(fps=args.fps, plot_hz=args.plot_hz))
    out: dict[str, Any] = {"scenario": "telesar", "response_ticks": RESPONSE_TICKS,
                           "runner": "python" if isinstance(runner, Runner) else "c", "isolation": getattr(runner, "isolation", "thread"),
                           "switch_interval_s": sys.getswitchinterval(), "viewers": {}}  # fmt: skip
    try:
        port = hub.open("bench", session, handle)
        viewer = hub.viewer("bench")
        assert viewer is not None
        out["fps"], out["plot_hz"] = viewer.options.fps, viewer.options.plot_hz
        time.sleep(1.0)  # settle
        for n in args.viewers:
            out["viewers"][str(n)] = measure(port, session, viewer, handle.stats, n, args.updates,
                                             args.interval, args.seed + n, hub.relay_secret("bench"))  # fmt: skip
    finally:
        hub.stop_all()
        runner.stop()
    out["physics"] = physics_context()
    if args.json:
        print(json.dumps(out))
    else:
        for n, r in out["viewers"].items():
            print(f"{n} viewer(s): p50 {r['p50_ms']} ms, p99 {r['p99_ms']} ms, max {r['max_ms']} ms "
                  f"(slowest viewer p99 {r['slowest_viewer']['p99_ms']} ms; {r['n']} samples, "
                  f"{r['missing']} missing; {r['frames_sent_per_s']} frames/s sent, "
                  f"build {r['frame_build_ms']} ms; server CPU {r['server_process_cpu']}; "
                  f"p50 breakdown {r['breakdown_p50_ms']}; runner {r['runner']})")  # fmt: skip
        print(f"physics: {out['physics']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
