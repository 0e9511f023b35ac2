"""E6: telexistence vision (section 4.3, Fig. 24). The operator looks from the slave's hand
to the wall and back while the arm holds; the robot head follows through its position
controller. Metrics: head tracking RMS [deg], head lag [ms], and a stereo check: a marker
at a known depth Z in front of the head gives a disparity f b / Z [px] in the
server-rendered left / right pair, for two baselines."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from telesar.control.base import DT
from telesar.experiments.result import ExperimentResult, Series
from telesar.sim import eyes
from telesar.sim.head import BASELINE_MAX, BASELINE_MIN
from telesar.sim.session import Session, SessionConfig

Array = np.ndarray

#: Rate [Hz] of the operator's head input: a browser's DeviceOrientation / HMD pose rate.
INPUT_HZ = 60.0
#: The script [s]: dwell on the hand, turn to the wall, dwell, turn back, dwell.
DWELL, TURN = 0.5, 0.6
#: Stereo check: depths [m] of the marker, baselines [m], image size [px].
DEPTHS = (0.5, 1.0)
BASELINES = (BASELINE_MIN, BASELINE_MAX)
STEREO_SIZE = (320, 240)
#: Half side [m] of the marker square (about 14 px across at 1 m in 240 px).
MARKER_HALF = 0.025
#: Red threshold of the marker's pixels (it is drawn unlit, pure red).
_RED = (200, 60)


def _aim(s: Session, point: Array) -> tuple[float, float]:
    """(yaw, pitch) [rad] that point the head's forward axis from its tilt axis at `point`."""
    m, d = s.rig.remote.model, s.rig.remote.data
    pivot = d.xpos[m.body("head_tilt").id]
    v = point - pivot
    return math.atan2(v[1], v[0]), math.atan2(-v[2], math.hypot(v[0], v[1]))


def _smooth(a: float) -> float:
    """Minimum-jerk blend 0..1."""
    a = min(1.0, max(0.0, a))
    return a * a * a * (10 - 15 * a + 6 * a * a)


def head_motion(s: Session) -> tuple[Array, Array, Array]:
    """Run the scripted look (hand -> wall -> hand) on session `s`; returns t [s], the
    operator's input (yaw, pitch) [rad] per tick, and the head's q [rad] per tick."""
    hand = s.rig.slave.binding.wrist_pose()[0]
    m, d = s.rig.remote.model, s.rig.remote.data
    wall = d.xpos[m.body("wall").id] + np.array([-0.01, 0.0, 0.15])  # face, upper half
    a, b = np.array(_aim(s, hand)), np.array(_aim(s, wall))
    s.set_head(yaw=float(a[0]), pitch=float(a[1]))  # the operator looks at the hand first
    s.step(1000)
    total = 3 * DWELL + 2 * TURN
    n = round(total / DT)
    every = max(1, round(1.0 / (INPUT_HZ * DT)))
    t = np.arange(n) * DT
    cmd, q = np.zeros((n, 2)), np.zeros((n, 2))
    held = a
    for k in range(n):
        tk = t[k]
        if tk < DWELL:
            want = a
        elif tk < DWELL + TURN:
            want = a + (b - a) * _smooth((tk - DWELL) / TURN)
        elif tk < 2 * DWELL + TURN:
            want = b
        elif tk < 2 * DWELL + 2 * TURN:
            want = b + (a - b) * _smooth((tk - 2 * DWELL - TURN) / TURN)
        else:
            want = a
        if k % every == 0:
            held = want
            s.set_head(yaw=float(held[0]), pitch=float(held[1]))
        cmd[k] = want  # what the operator's head does (the input samples it)
        s.step(1)
        assert s.head is not None
        q[k] = s.head.q()
    return t, cmd, q


def lag_ms(t: Array, cmd: Array, q: Array, max_lag: float = 0.3) -> float:
    """The delay [ms] that best aligns q(t) with cmd(t - lag) (least squares, 1 ms steps)."""
    best, best_err = 0, math.inf
    for k in range(round(max_lag / DT) + 1):
        e = q[k:] - cmd[: len(cmd) - k]
        err = float(np.mean(np.sum(e * e, axis=1)))
        if err < best_err:
            best, best_err = k, err
    return best * DT * 1000.0


def marker_disparity(
    s: Session,
    baseline: float,
    depth: float,
    size: tuple[int, int] = STEREO_SIZE,
    renderer: eyes.EyeRenderer | None = None,
) -> dict[str, float]:
    """Render both eyes of `s` with a red square `depth` [m] straight ahead of the eyes'
    midpoint (facing them) and measure its disparity x_left - x_right [px] against the
    pinhole model f b / Z. The head is put to its zero pose (looking ahead, level)."""
    s.set_head(yaw=0.0, pitch=0.0, baseline=baseline)
    for _ in range(200):  # settle
        s.step(10)
        if s.head is not None and float(np.abs(s.head.q()).max()) < 1e-5:
            break
    snap = s.snapshot().head
    assert snap is not None
    w, h = size
    mid = 0.5 * (snap.left.position + snap.right.position)
    state = s.eye_state()
    # Facing the cameras: the square's normal (local z) along the head's forward x.
    state.markers = [
        eyes.Marker(
            mid + np.array([depth, 0.0, 0.0]), (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0), MARKER_HALF
        )
    ]
    r = renderer or eyes.shared_renderer()
    left, right = r.render(state, ("left", "right"), w, h)
    xl, xr = _centroid_x(left), _centroid_x(right)
    f = eyes.focal_px(snap.fovy, h)
    expected = f * snap.baseline / depth
    measured = xl - xr
    return {
        "baseline_m": snap.baseline,
        "depth_m": depth,
        "focal_px": f,
        "expected_px": expected,
        "measured_px": measured,
        "error_px": measured - expected,
    }


def _centroid_x(img: Array) -> float:
    mask = (img[..., 0] >= _RED[0]) & (img[..., 1] <= _RED[1]) & (img[..., 2] <= _RED[1])
    xs = np.nonzero(mask)[1]
    if xs.size == 0:
        raise RuntimeError("the stereo marker is not in the image")
    return float(xs.mean()) + 0.5  # pixel centres


def e6() -> ExperimentResult:
    """The operator looks from the hand to the wall and back; the head follows (Fig. 24)."""
    renderer = eyes.EyeRenderer()
    try:
        return _e6(renderer)
    finally:
        renderer.close()


def _e6(renderer: eyes.EyeRenderer) -> ExperimentResult:
    s = Session(SessionConfig())
    # Making the GL context and the scene's render context takes ~0.5 s: a throwaway 1 px
    # image has the renderer's thread make them while the head moves here.
    warm = renderer.submit(s.eye_state(), ("left",), 1, 1)
    s.step(200)  # the slave aligned, at rest
    t, cmd, q = head_motion(s)
    err = np.degrees(np.linalg.norm(cmd - q, axis=1))
    metrics: dict[str, Any] = {
        "head_tracking_rms_deg": round(float(np.sqrt(np.mean(err * err))), 3),
        "head_tracking_max_deg": round(float(err.max()), 3),
        "head_lag_ms": lag_ms(t, cmd, q),
    }
    units = {
        "head_tracking_rms_deg": "deg",
        "head_tracking_max_deg": "deg",
        "head_lag_ms": "ms",
        "stereo_max_error_px": "px",
        "stereo_disparity_px": "px",
        "stereo_expected_px": "px",
    }
    stereo_note = ""
    try:
        warm.result()
        rows = [marker_disparity(s, b, z, renderer=renderer) for b in BASELINES for z in DEPTHS]
        key = [f"b{r['baseline_m'] * 1000:.0f}mm_z{r['depth_m']:g}m" for r in rows]
        metrics["stereo_disparity_px"] = {
            k: round(r["measured_px"], 3) for k, r in zip(key, rows, strict=True)
        }
        metrics["stereo_expected_px"] = {
            k: round(r["expected_px"], 3) for k, r in zip(key, rows, strict=True)
        }
        metrics["stereo_max_error_px"] = round(max(abs(r["error_px"]) for r in rows), 3)
    except eyes.RenderUnavailableError as exc:
        stereo_note = f" Stereo check not run: {exc}."
    step = round(0.02 / DT)
    signals = {
        "yaw_input": np.degrees(cmd[::step, 0]).round(3).tolist(),
        "yaw_head": np.degrees(q[::step, 0]).round(3).tolist(),
        "pitch_input": np.degrees(cmd[::step, 1]).round(3).tolist(),
        "pitch_head": np.degrees(q[::step, 1]).round(3).tolist(),
    }
    return ExperimentResult(
        experiment="E6",
        title="The stereo robot head follows the operator's look; stereo disparity of its eyes",
        source="Fig. 24",
        metrics=metrics,
        units=units,
        protocol=f"operator head input at {INPUT_HZ:g} Hz, minimum-jerk turns of {TURN} s between the slave's "
        f"wrist and the wall, {DWELL} s dwells; tracking error = |input - head| (pan, tilt), lag = the shift "
        f"that best aligns the head with the input; stereo: a {2 * MARKER_HALF * 1000:.0f} mm red square at "
        f"Z = {', '.join(f'{z:g}' for z in DEPTHS)} m straight ahead, baselines "
        f"{', '.join(f'{b * 1000:g}' for b in BASELINES)} mm, {STEREO_SIZE[0]}x{STEREO_SIZE[1]} px, disparity = "
        "centroid x_left - x_right against f b / Z." + stereo_note,
        paper_notes={
            "head": "two CCD cameras on two DC motors; a screw sets the camera distance to the operator's "
            "eyes; the HMD's orientation (ADL1) drives the head (no figures given)"
        },
        series={
            "head": Series(
                t=t[::step].round(3).tolist(),
                signals=signals,
                units=dict.fromkeys(signals, "deg"),
            )
        },
    )
