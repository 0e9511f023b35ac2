"""The 3D console of one session: `SessionViewer` draws the twin in a viser server and keeps
its GUI in step with the session.

Threads: a frame thread (the only one that mutates the scene and pushes GUI state: the
viewer's own, or a `FrameClock` that a hub's viewers share) takes a
`Session.snapshot()` at `fps` and sends all pose updates of a frame in one
`server.atomic()` block; viser's event loop runs the callbacks, which only forward commands
to the session's validated inputs; a one-worker executor runs slow actions (reset, pause).
Session events (`Session.listeners`: changes made over REST or by a script) are recorded
and wake the frame thread, so they show in every viewer's GUI within a frame; each frame
also reconciles law, parameters and environment from the snapshot.

After a gizmo update the frame thread renders as soon as the session has ticked far enough
for the slave to respond (`RESPONSE_TICKS`), so a drag is answered within a few ms, not up
to a frame period later.

(long because one frame thread applies every panel of the viewer in one atomic frame: the
scene, the GUI, the plots, the head and the researcher panels of `telesar.viz.insight`, and
the control lock's hooks, `may_drive` and `take_control`, share one viewer's state)
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from telesar.errors import StateError, TelesarError
from telesar.sim.config import Environment
from telesar.sim.controls import Controls
from telesar.sim.session import Session
from telesar.sim.snapshot import Snapshot
from telesar.viz.frame_clock import FrameClock, Wake
from telesar.viz.gui import ControlPanel, send_markdown
from telesar.viz.head import HeadView
from telesar.viz.insight import Insight
from telesar.viz.liveness import Liveness
from telesar.viz.overlays import F_E_COLOR, F_O_COLOR, ForceArrow, Ghost
from telesar.viz.plots import Plots
from telesar.viz.scene import POSE_TOLERANCE, RESPONSE_TOLERANCE, PoseSender, WorldView
from telesar.viz.state import Synced, require_undriven
from telesar.viz.target import HandTarget

log = logging.getLogger(__name__)

#: Ticks from a goal's arrival until the slave has responded: the goal is drained at the
#: next tick (which moves the master), the slave sees the master's pose one tick later.
RESPONSE_TICKS = 3
#: Longest wait [s] for those ticks (a paused or manually stepped session does not tick).
RESPONSE_WAIT = 0.02
#: Shortest interval [s] between frames, however often something wakes the thread.
MIN_FRAME_INTERVAL = 0.002
#: Interval [s] at which geom alphas are re-read even without an environment change.
ALPHA_REFRESH = 1.0
#: Interval [s] at which the runner's stats are re-read for the status line.
STATS_INTERVAL = 0.25
#: How long [s] a rejected input stays in the status line.
REJECTION_SHOWN = 10.0
#: Interval [s] at which the frame thread checks that its clients get frames.
LIVENESS_INTERVAL = 1.0
#: Poll interval [s] while a response frame waits for its tick.
RESPONSE_POLL = 0.0002
#: Frames come this long [s] after the whole periods of the monotonic clock, at which the
#: state streams of the same rate take their snapshots.
FRAME_OFFSET = 0.002


@dataclass(frozen=True)
class ViewerOptions:
    """fps: scene frames [Hz] (>= 30); plot_hz: chart updates [Hz]; plot_seconds: chart
    window [s]; remote_offset: where the remote site stands beside the operator site [m].

    30 fps moves the twin smoothly (a drag is answered sooner than the frame clock anyway,
    see RESPONSE_TICKS); the charts, which replace a 6 s window per update, at 10 Hz cost
    a fraction of their 20 Hz price and scroll as readably."""

    fps: float = 30.0
    plot_hz: float = 10.0
    plot_seconds: float = 6.0
    remote_offset: tuple[float, float, float] = (0.0, -1.2, 0.0)


def _number(value: Any, key: str = "p99") -> float | None:
    """A stat as a number: itself, or `value[key]` of a summary dict (p50/p99/max)."""
    if isinstance(value, dict):
        value = value.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def format_status(
    snap: Snapshot, stats: dict[str, Any], paused: bool, estop: bool, rejection: str | None
) -> str:
    """The status line (markdown). Its first item is `t = <sim time> s` with ms resolution.

    `stats` is the runner's (`SessionRunner.stats()`): rtf, overruns, slipped_ticks,
    lateness_ms {p50, p99, max}; missing or None entries are left out.
    """
    parts = [f"t = {snap.t:.3f} s"]
    rtf = _number(stats.get("rtf", stats.get("realtime_factor")))
    parts.append("RTF –" if rtf is None else f"RTF {rtf:.2f}")
    overruns = _number(stats.get("overruns"))
    if overruns is not None:
        parts.append(f"overruns {overruns:.0f}")
    slipped = _number(stats.get("slipped_ticks"))
    if slipped:
        parts.append(f"slipped {slipped:.0f} ticks")
    late = _number(stats.get("lateness_ms"))
    if late is not None:
        parts.append(f"lateness p99 {late:.2f} ms")
    if snap.status == "estopped":
        state = "**E-STOP** (latched: Reset clears it)"
    elif estop:
        state = "**E-STOP** (paused)"
    else:
        state = "**paused**" if paused else f"**{snap.status}**"
    lines = [
        " · ".join(parts),
        f"{state} · law {snap.law}" + (" · torque saturated" if snap.saturated else ""),
    ]
    if snap.fault:
        lines.append(f"fault: {snap.fault}")
    if rejection:
        lines.append(f"rejected: {rejection}")
    return "  \n".join(lines)


def _env_dict(env: Environment) -> dict[str, Any]:
    return dataclasses.asdict(env)


class SessionViewer:
    """The scene, GUI and plots of one session in `server` (call `start`, then `stop`)."""

    def __init__(
        self,
        server: viser.ViserServer,
        session: Session,
        controls: Controls,
        options: ViewerOptions | None = None,
    ) -> None:
        self.server = server
        self.session = session
        self.controls = controls
        self.options = options = options or ViewerOptions()
        self.control: Synced[tuple[str, dict[str, list[float]]]] = Synced()
        self.environment: Synced[dict[str, Any]] = Synced()
        self._wake = Wake()
        self._stopping = False
        self._clock: FrameClock | None = None
        self._woken = False  # woken since the last frame (its wake flag already cleared)
        self._next_frame = self._next_check = self._last = 0.0  # [s, monotonic]
        self._respond_deadline: float | None = None
        self._lock = threading.Lock()
        self._respond_tick: int | None = None
        self._reset_seen = False
        self._rejection: tuple[str, float] | None = None
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="telesar-viewer-cmd")
        self._thread: threading.Thread | None = None
        self.frames = 0  # frames sent
        self._ticks = (0, 0)  # snapshot ticks of the last two frames
        #: (perf_counter [s] at snapshot, at flush, snapshot tick) of recent frames.
        self.frame_log: deque[tuple[float, float, int]] = deque(maxlen=4096)
        #: Stalls of this viewer's clients and frame thread (`telesar.viz.liveness`).
        self.liveness = Liveness(server, controls.live_tick)
        self._build()
        session.listeners.append(self._on_session_event)
        server.on_client_disconnect(self._on_disconnect)

    # -- building -------------------------------------------------------------------------------
    def _build(self) -> None:
        server, session, rig = self.server, self.session, self.session.rig
        op_world = rig.master.binding.world
        self.views: list[WorldView] = []
        for w in rig.worlds:
            if w is op_world and w is rig.remote:
                root, offset, label = (
                    "/dual",
                    (0.0, 0.0, 0.0),
                    "dual master: right arm = master, left = virtual slave",
                )
            elif w is op_world:
                root, offset, label = "/operator", (0.0, 0.0, 0.0), "operator site: master arm"
            else:
                root, offset, label = "/remote", self.options.remote_offset, "remote site: slave arm"
            self.views.append(WorldView(server, w.model, root, offset, label, key=w.scene))
        self.poses = PoseSender.of(server)
        self.op_view = next(v for v, w in zip(self.views, rig.worlds, strict=True) if w is op_world)
        self.remote_view = next(v for v, w in zip(self.views, rig.worlds, strict=True) if w is rig.remote)
        self._master_site = rig.master.binding.wrist_site
        self._slave_site = rig.slave.binding.wrist_site
        self.f_o = ForceArrow(server, f"{self.op_view.root}/F_o", F_O_COLOR)
        self.f_e = ForceArrow(server, f"{self.remote_view.root}/F_e", F_E_COLOR)
        telesar = rig.scenario == "telesar"
        self.ghost = Ghost(server, self.op_view.root) if telesar else None
        self.smoothed = server.scene.add_icosphere(
            f"{self.op_view.root}/smoothed_target", radius=0.012, color=(60, 160, 255), opacity=0.6
        )
        self.target = HandTarget(server, self.op_view.root, session, self, has_swivel=telesar)
        self.panel = ControlPanel(
            server,
            session,
            self,
            self.controls.pause,
            self._resume,
            self.controls.reset,
            lambda: bool(self.controls.paused),
        )
        self.plots = Plots(server, session, self.options.plot_seconds)
        self.insight = Insight(server, session, {"master": self.op_view, "slave": self.remote_view}, self)
        self.head_view = HeadView(server, session, self.remote_view)  # issue 9: frusta, eye images, eye view
        cam = server.initial_camera
        cam.up = (0.0, 0.0, 1.0)
        if telesar:
            cam.position, cam.look_at = (2.1, 1.0, 0.6), (0.3, -0.6, -0.35)
        else:
            cam.position, cam.look_at = (1.7, 1.1, 0.4), (0.25, 0.19, -0.3)
        snap = session.snapshot()
        self._alpha_time = -math.inf
        # The charts' updates of a hub's viewers spread over the frames of a plot period
        # (a round of the shared frame thread with every viewer's charts is a slow one).
        self._next_plot = time.monotonic() + (id(self) // 16 % 7) / (7 * self.options.plot_hz)
        self._stats_time = -math.inf
        self._stats_cache: dict[str, Any] = {}
        self._env_seen: Environment | None = None
        self._env_shown: tuple[Environment, dict[str, Any]] | None = None
        self._apply(snap, self._read_alpha(), False)

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self, clock: FrameClock | None = None) -> SessionViewer:
        """Start taking frames: on `clock`'s thread (shared with other viewers), or on a
        thread of its own."""
        if clock is not None:
            self._clock = clock
            clock.add(self)
        else:
            self._thread = threading.Thread(target=self._run, name="telesar-viewer", daemon=True)
            self._thread.start()
        return self

    @property
    def wake(self) -> Wake:
        """The flag that wakes this viewer's frame loop (`FrameClock` reads it)."""
        return self._wake

    def stop(self) -> None:
        """Stop the frame thread and unsubscribe (the server is stopped by its owner)."""
        self._stopping = True
        self._wake.set()
        if self._clock is not None:
            self._clock.remove(self)  # waits for a frame of this viewer under way
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with contextlib.suppress(ValueError):
            self.session.listeners.remove(self._on_session_event)
        self._executor.shutdown(wait=False, cancel_futures=True)

    # -- actions the GUI asks for (viser's event loop) ---------------------------------------
    def rejected(self, client: viser.ClientHandle | None, what: str, exc: Exception) -> None:
        text = f"{what}: {exc}"
        with self._lock:
            self._rejection = (text, time.monotonic())
        if client is not None:
            client.add_notification(f"{what} rejected", str(exc), auto_close_seconds=8.0, color="red")
        self.control.invalidate()
        self.environment.invalidate()
        self._wake.set()

    def submit(self, fn: Callable[[], object]) -> None:
        def run() -> None:
            try:
                fn()
            except Exception as exc:  # shown, never raised into viser
                self.rejected(None, getattr(fn, "__name__", "action"), exc)
            self._wake.set()

        self._executor.submit(run)

    def control_requested(self) -> None:
        self._wake.set()

    def environment_requested(self) -> None:
        self._wake.set()

    def goal_sent(self, tick: int) -> None:
        with self._lock:
            t = tick + RESPONSE_TICKS
            self._respond_tick = t if self._respond_tick is None else max(t, self._respond_tick)
        self._wake.set()

    def may_drive(self, client: viser.ClientHandle | None) -> None:
        """A viewer input is allowed: nobody holds the control lock, or this client does
        (StateError otherwise). Without lock-aware controls: only while nobody drives."""
        check = getattr(self.controls, "check", None)
        if callable(check):
            check(None if client is None else client.client_id)
        else:
            require_undriven(self.session)

    def take_control(self, client: viser.ClientHandle, take: bool) -> None:
        """The client's Take / Release control buttons."""
        try:
            if take:
                self.controls.take(client.client_id)  # type: ignore[attr-defined]
                client.add_notification("Control", "you drive this session", auto_close_seconds=4.0)
            else:
                self.controls.release(client.client_id)  # type: ignore[attr-defined]
        except AttributeError:
            self.rejected(client, "control lock", StateError("this viewer cannot take the control lock"))
        except TelesarError as exc:
            self.rejected(client, "control lock", exc)
        self._wake.set()

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        release = getattr(self.controls, "release", None)
        if callable(release):
            release(client.client_id)  # a viewer that leaves gives its lock back

    def _resume(self) -> None:
        self.panel.estop_latched = False
        self.controls.resume()

    # -- session events (any thread; must not block) ---------------------------------------------
    def _on_session_event(self, event: str, data: dict[str, Any]) -> None:
        tick = self.session.tick
        if event == "control":
            self.control.request((data["law"], {k: list(v) for k, v in data["params"].items()}), tick)
        elif event == "environment":
            self.environment.request(dict(data), tick)
        elif event == "operator":
            self.target.on_operator_event(data)
        elif event == "reset":
            self.control.drop_requests()
            self.environment.drop_requests()
            with self._lock:
                self._reset_seen = True
        self._wake.set()

    # -- frames -----------------------------------------------------------------------------------
    def _run(self) -> None:
        """The viewer's own frame thread (without a `FrameClock`)."""
        while not self._stopping:
            due = self.turn(time.monotonic())
            self._wake.wait(max(0.0, due - time.monotonic()))

    def turn(self, now: float) -> float:
        """One turn of the frame loop at `now` [s, monotonic]: a frame if one is due (its
        period has come, or something woke the viewer); returns when [s] the next turn is
        due. Its own thread or a hub's `FrameClock` calls this."""
        if now >= self._next_check:  # logs a client that gets no frames
            self._next_check = now + LIVENESS_INTERVAL
            try:
                self.liveness.check()
            except Exception:
                log.exception("viewer liveness check failed")
        if self._wake.is_set():
            self._wake.clear()
            self._woken = True
        if self._stopping or (not self._woken and now < self._next_frame):
            return min(self._next_frame, self._next_check)
        if now - self._last < MIN_FRAME_INTERVAL:
            return self._last + MIN_FRAME_INTERVAL
        if not self.server.get_clients():
            # Nobody is watching: skip the frame (a connecting client gets the scene
            # state viser keeps, then fresh frames).
            self._woken = False
            self._next_frame = self._grid_after(now)
            self.liveness.idle()
            return min(self._next_frame, self._next_check)
        with self._lock:
            respond = self._respond_tick
        if respond is not None and self.controls.live_tick() < respond:
            # A drag's response frame waits (up to RESPONSE_WAIT) for the slave to respond.
            if self._respond_deadline is None:
                self._respond_deadline = now + RESPONSE_WAIT
            if now < self._respond_deadline:
                return now + RESPONSE_POLL
        self._respond_deadline = None
        self._woken = False
        with self._lock:
            respond, self._respond_tick = self._respond_tick, None
        try:
            self.frame(respond)
        except Exception:
            log.exception("viewer frame failed")
        self._last = time.monotonic()
        self._next_frame = max(self._grid_after(now), self._last + MIN_FRAME_INTERVAL)
        return min(self._next_frame, self._next_check)

    def _grid_after(self, t: float) -> float:
        """The first frame time after `t` [s, monotonic] on the grid of whole frame periods
        plus FRAME_OFFSET: a state stream of the same rate takes its snapshot on the same
        grid (`telesar.api.routes.stream`), so the frame shows that one instead of taking
        another (`frame`'s `max_age`), and all viewers of a hub take turns together."""
        fps = self.options.fps
        return (math.floor((t - FRAME_OFFSET) * fps) + 1) / fps + FRAME_OFFSET

    def _read_alpha(self) -> list[np.ndarray]:
        return self.session.geom_alphas()  # the views are in `Rig.worlds` order

    def frame(self, min_tick: int | None = None) -> None:
        """Send one frame of the shared snapshot, taken at tick `min_tick` or later (the
        frame thread calls this at `fps`)."""
        t0 = time.perf_counter()
        fresh, ticks = min_tick, self._ticks
        if fresh is None and ticks[1] > ticks[0]:
            fresh = ticks[1] + 1  # ticking: never show a state twice (motion at fps)
        # A snapshot up to a frame old is shown: the one the state stream took (each one
        # taken pauses the session's ticks and costs ~0.3 ms of the GIL), unless the last
        # frame showed it; a drag's response frame asks for its tick (`min_tick`).
        snap = self.controls.snapshot(max_age=1.0 / self.options.fps, min_tick=fresh)
        self._ticks = (ticks[1], snap.tick)
        with self._lock:
            reset, self._reset_seen = self._reset_seen, False
        now = time.monotonic()
        alpha = None
        if reset or snap.environment != self._env_seen or now - self._alpha_time > ALPHA_REFRESH:
            alpha = self._read_alpha()
        plots = reset
        if now >= self._next_plot:
            self._next_plot = now + 1.0 / self.options.plot_hz
            plots = self.plots.pull() or plots
        self._apply(snap, alpha, plots, reset, response=min_tick is not None)
        self.server.flush()
        self.frames += 1
        self.liveness.frame_sent(snap.tick)
        self.frame_log.append((t0, time.perf_counter(), snap.tick))

    def _apply(
        self,
        snap: Snapshot,
        alpha: list[np.ndarray] | None,
        plots: bool,
        reset: bool = False,
        response: bool = False,
    ) -> None:
        """Push one frame; `response`: a drag's response frame (its poses to a finer
        tolerance, `telesar.viz.scene.RESPONSE_TOLERANCE`)."""
        env = self._env_dict(snap.environment)
        control = self.control.resolve((snap.law, snap.params), snap.tick)
        environment = self.environment.resolve(env, snap.tick)
        paused = bool(self.controls.paused)
        stats = self._stats()
        with self._lock:
            rej = self._rejection
        rejection = rej[0] if rej is not None and time.monotonic() - rej[1] < REJECTION_SHOWN else None
        if reset:
            self.target.sync_to(snap)
            self.plots.tail.clear()
        status = format_status(snap, stats, paused, self.panel.estop_latched, rejection)
        with self.server.atomic(), self.poses.batch():  # the frame's poses queued at once
            # The status (with the sim time) first: a client that reads a frame in order
            # knows the tick of the poses that follow.
            send_markdown(self.panel.status, status)  # every frame: the sim time changes
            if alpha is not None:
                for view, a in zip(self.views, alpha, strict=True):
                    view.refresh_alpha(a)
                self._env_seen, self._alpha_time = snap.environment, time.monotonic()
            for view in self.views:
                xpos, xquat = snap.bodies[view.key]
                view.set_poses(xpos, xquat, RESPONSE_TOLERANCE if response else POSE_TOLERANCE)
            self._overlays(snap)
            self.target.push()
            if control is not None:
                self.panel.show_control(*control)
            if environment is not None:
                self.panel.show_environment(environment)
            self.panel.show_run_state(paused, snap.status == "estopped")
            self.panel.network.show(snap)  # network readout (issue 10)
            if plots:
                self.plots.push()

    def _env_dict(self, env: Environment) -> dict[str, Any]:
        """`env` as a dict, converted only when it changed (`asdict` every frame costs)."""
        shown = self._env_shown
        if shown is None or shown[0] != env:
            self._env_shown = shown = (env, _env_dict(env))
        return dict(shown[1])

    def _stats(self) -> dict[str, Any]:
        """The runner's stats, refreshed every STATS_INTERVAL (they summarise ~1 s anyway)."""
        now = time.monotonic()
        if now - self._stats_time >= STATS_INTERVAL:
            try:
                self._stats_cache = dict(self.controls.stats())
            except Exception:
                self._stats_cache = {}
            self._stats_time = now
        return self._stats_cache

    def _overlays(self, snap: Snapshot) -> None:
        op, rem = self.op_view, self.remote_view
        op_bodies, rem_bodies = snap.bodies[op.key], snap.bodies[rem.key]
        # The grip and wrist points are computed only for an arrow that is drawn.
        self.f_o.update(lambda: op.site_pose(self._master_site, *op_bodies)[0], snap.F_o)
        self.f_e.update(lambda: rem.site_pose(self._slave_site, *rem_bodies)[0], snap.F_e)
        p = snap.target_position
        if np.abs(p - self.smoothed.position).max() > POSE_TOLERANCE:
            self.poses.send(self.smoothed, p)
        if self.ghost is not None:
            self.ghost.update(snap.operator_q)
        self.insight.update(snap)  # explanations, joint highlights, recordings
        self.head_view.update(snap.head)


def sim_time_of_status(text: str) -> float | None:
    """The sim time [s] in a status line made by `format_status` (for clients and tests)."""
    if not text.startswith("t = "):
        return None
    try:
        return float(text[4:].split(" ", 1)[0])
    except ValueError:
        return None
