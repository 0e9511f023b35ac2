"""The slave's stereo head (section 4.3, Fig. 24): operator head input, a position
controller with the motors' limits, its safety layer and the eyes' poses.

The operator's head orientation (the HMD, measured by the ADL1 linkage) is given as a unit
quaternion (w, x, y, z) of the head in the slave's shoulder frame (x forward, y left,
z up; identity = looking straight ahead, level) or as yaw / pitch [rad]: yaw positive to
the left (about +z), pitch positive **down** (about +y). The head has pan and tilt only:
the roll of a quaternion is dropped, so when the operator rolls the head the robot's
image stays level with the remote site (the horizon does not tilt).

Targets outside the joint ranges (less 3 deg at each end) are clamped to them (the head
stops at its limits and the state says `clamped`). The servo itself is in the MJCF
(`intvelocity` actuators: a set-point integrated from a rate command, kept in that usable
range, a PD law of 600 N m/rad and 6 N m s/rad with gravity feed-forward, the torque
saturated at 2.0 N m), so every engine that steps the world runs it, the compiled one
too. This module gives the rate command at a fixed 100 Hz (at the start of each tick whose
`total_ticks` is a multiple of `PERIOD` = 10, after that tick's due inputs, whatever the
stepping calls, so a run and its replay do not depend on how ticks are batched): towards
the target, at most SPEED_LIMIT, changing by at most ACCEL_LIMIT, braking in time and never
past the target within the period. An e-stop sets the rate to 0 at once, a fault at the
next period boundary (<= 10 ms): the set-point stops and the head holds still there (a
brake); inputs are refused until reset. After every tick a joint faster than
RUNAWAY_SPEED faults the session (`check`).

This class is the reference: the compiled tick (engine/csrc/ts_head.c) runs the same
command and check with the same floating-point operations in the same order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from telesar.errors import ParameterError, StateError
from telesar.sim.world import World

Array = np.ndarray

JOINTS = ("head_pan_joint", "head_tilt_joint")
CAMERAS = ("eye_left", "eye_right")
LENSES = ("head_lens_left", "head_lens_right")
#: The screw's range [m]: the adult interpupillary distance.
BASELINE_MIN, BASELINE_MAX = 0.054, 0.074
DEFAULT_BASELINE = 0.064
#: Speed limit [rad/s] (the actuators' ctrlrange) and set-point acceleration [rad/s^2].
SPEED_LIMIT = 4.0
ACCEL_LIMIT = 60.0
#: The usable range ends this far [rad] before each hard stop (the actuators' actrange).
WALL_MARGIN = math.radians(3.0)
#: Joint speed [rad/s] that counts as a runaway (the session faults).
RUNAWAY_SPEED = 2.5 * SPEED_LIMIT
#: Period [ticks of 1 ms] of the rate command: 100 Hz, at multiples of `total_ticks`.
PERIOD = 10
#: Input ranges accepted from the operator [rad] (before clamping to the joints).
YAW_MAX = math.pi
PITCH_MAX = math.pi / 2


@dataclass(frozen=True)
class EyePose:
    """A camera's optical centre [m] and orientation (w, x, y, z) in the slave's shoulder
    frame. Camera axes as MuJoCo / OpenGL: it looks along its -z, +y is up, +x right."""

    position: Array
    wxyz: Array


@dataclass(frozen=True)
class HeadSnapshot:
    """q, qd [rad, rad/s] (pan, tilt); target: the operator's clamped input [rad];
    setpoint: the controller's set-point [rad]; tau [N m]; baseline [m]; eyes; seq: the
    sequence number of the last applied input (echoed for latency measurements)."""

    q: Array
    qd: Array
    target: Array
    setpoint: Array
    tau: Array
    clamped: bool
    baseline: float
    fovy: float  # [deg]
    left: EyePose
    right: EyePose
    seq: int
    holding: bool  # e-stop / fault brake


def runaway_reason(joint: int, speed: float) -> str:
    """The fault reason of a runaway head: `joint` 0 pan, 1 tilt, at `speed` [rad/s]."""
    return f"head {JOINTS[joint]}: joint speed {speed:.1f} rad/s > {RUNAWAY_SPEED:g} rad/s"


def yaw_pitch_from_wxyz(wxyz: Array) -> tuple[float, float, float]:
    """(yaw, pitch, roll) [rad] of a unit quaternion: R = Rz(yaw) Ry(pitch) Rx(roll), pitch
    positive down. Only yaw and pitch are actuated."""
    w, x, y, z = (float(v) for v in wxyz)
    # The head's forward axis (R's first column) gives yaw and pitch; roll from the rest.
    fx, fy, fz = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)
    yaw = math.atan2(fy, fx)
    pitch = math.atan2(-fz, math.hypot(fx, fy))
    roll = math.atan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    return yaw, pitch, roll


def wxyz_from_yaw_pitch(yaw: float, pitch: float, roll: float = 0.0) -> Array:
    """The quaternion of Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return np.array(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ]
    )


def check_angle(name: str, value: object, limit: float) -> float:
    """A finite angle [rad] with |value| <= limit, or ParameterError naming the range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(
            name, f"{value!r} is not a finite number", f"-{limit:.4f} <= {name} <= {limit:.4f} rad"
        )
    if abs(value) > limit:
        raise ParameterError(name, f"{value:g} rad", f"-{limit:.4f} <= {name} <= {limit:.4f} rad")
    return float(value)


def check_baseline(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(
            "baseline", f"{value!r} is not a finite number", f"{BASELINE_MIN} <= baseline <= {BASELINE_MAX} m"
        )
    if not BASELINE_MIN - 1e-12 <= value <= BASELINE_MAX + 1e-12:
        raise ParameterError("baseline", f"{value:g} m", f"{BASELINE_MIN} <= baseline <= {BASELINE_MAX} m")
    return float(value)


class Head:
    """The head in a world: addresses by name (never by position in qpos), controller state."""

    def __init__(self, world: World) -> None:
        m = world.model
        self.world = world
        self.joint_ids = [m.joint(j).id for j in JOINTS]
        self.qpos_adr = [int(m.jnt_qposadr[j]) for j in self.joint_ids]
        self.dof_adr = [int(m.jnt_dofadr[j]) for j in self.joint_ids]
        act_of_joint = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)}
        self.act_ids = [int(act_of_joint[j]) for j in self.joint_ids]
        self.q_min = np.array([m.jnt_range[j][0] for j in self.joint_ids])
        self.q_max = np.array([m.jnt_range[j][1] for j in self.joint_ids])
        self.tau_max = np.array([m.actuator_forcerange[a][1] for a in self.act_ids])
        self.act_adr = [int(m.actuator_actadr[a]) for a in self.act_ids]  # the set-points
        self.cam_ids = [m.camera(c).id for c in CAMERAS]
        self.lens_ids = [m.geom(g).id for g in LENSES]
        self.fovy = float(m.cam_fovy[self.cam_ids[0]])
        self.baseline = DEFAULT_BASELINE
        self.reset()

    @staticmethod
    def attach(world: World) -> Head | None:
        """The head of `world`, or None if its scene has none (the dual-master scene)."""
        if mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_JOINT, JOINTS[0]) < 0:
            return None
        return Head(world)

    def reset(self) -> None:
        """Controller state back to the joints' current pose (call after the world reset)."""
        d = self.world.data
        q = self.q()
        d.act[self.act_adr] = q  # the set-points start where the joints are
        d.ctrl[self.act_ids] = 0.0
        self.target = q.copy()
        self.velocity = np.zeros(2)
        self.clamped = False
        self.seq = 0
        self.hold: Array | None = None
        self.set_baseline(self.baseline)

    def state(self) -> dict[str, Any]:
        """The controller's state, JSON-ready (a session's saved state carries it; the
        servo's set-points and rates are in the world's MjData)."""
        return {
            "target": self.target.tolist(),
            "velocity": self.velocity.tolist(),
            "clamped": self.clamped,
            "seq": self.seq,
            "hold": None if self.hold is None else self.hold.tolist(),
            "baseline": self.baseline,
        }

    def set_state(self, saved: dict[str, Any]) -> None:
        """Restore `state()` (the cameras move to the saved baseline)."""
        self.target = np.array(saved["target"], float)
        self.velocity = np.array(saved["velocity"], float)
        self.clamped = bool(saved["clamped"])
        self.seq = int(saved["seq"])
        self.hold = None if saved["hold"] is None else np.array(saved["hold"], float)
        self.set_baseline(float(saved["baseline"]))

    # -- reads (of the world's data, or of `d`: a copy of its arrays with the same names) ----
    def q(self, d: Any = None) -> Array:
        return (d or self.world.data).qpos[self.qpos_adr].copy()

    def qd(self, d: Any = None) -> Array:
        return (d or self.world.data).qvel[self.dof_adr].copy()

    def setpoint(self, d: Any = None) -> Array:
        """The servos' set-points [rad] (MuJoCo's actuator activations)."""
        return (d or self.world.data).act[self.act_adr].copy()

    def tau(self, d: Any = None) -> Array:
        """The motors' joint torques [N m], gravity feed-forward included."""
        return (d or self.world.data).qfrc_actuator[self.dof_adr].copy()

    def eyes(self, d: Any = None) -> tuple[EyePose, EyePose]:
        """Both eyes' poses from the last kinematics of the world (shoulder frame)."""
        d = d or self.world.data
        out = []
        for c in self.cam_ids:
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, d.cam_xmat[c])
            out.append(EyePose(d.cam_xpos[c].copy(), q))
        return out[0], out[1]

    # -- inputs (validated; call with the session lock held) ------------------------------------
    def apply(self, data: dict[str, object], halted: bool) -> None:
        """Apply a validated input (`validate_input`): yaw/pitch, baseline, seq."""
        if halted or self.hold is not None:
            raise StateError("the head is held (e-stop or fault): head inputs are refused until reset")
        if data.get("baseline") is not None:
            self.set_baseline(float(data["baseline"]))  # type: ignore[arg-type]
        if data.get("yaw") is not None:
            self.set_target(float(data["yaw"]), float(data["pitch"]))  # type: ignore[arg-type]
        if data.get("seq") is not None:
            self.seq = int(data["seq"])  # type: ignore[call-overload]

    def set_target(self, yaw: float, pitch: float) -> Array:
        """Aim at (yaw, pitch) [rad] (pan = yaw, tilt = pitch), clamped to the usable range:
        the joint range less WALL_MARGIN at each end, where the virtual walls start."""
        raw = np.array([yaw, pitch])
        self.target = np.clip(raw, self.q_min + WALL_MARGIN, self.q_max - WALL_MARGIN)
        self.clamped = bool(np.any(self.target != raw))
        return self.target

    def set_baseline(self, baseline: float) -> None:
        """Turn the screw: cameras and lenses at y = +-baseline/2 [m] in the head frame."""
        m = self.world.model
        self.baseline = check_baseline(baseline)
        for sign, cam, lens in zip((1.0, -1.0), self.cam_ids, self.lens_ids, strict=True):
            m.cam_pos[cam][1] = sign * self.baseline / 2
            m.geom_pos[lens][1] = sign * self.baseline / 2

    # -- the rate command (every HEAD_PERIOD ticks) ---------------------------------------------
    def command(self, ticks: int, halted: bool, dt: float) -> Array:
        """Write the set-points' rates [rad/s] for the next `ticks` ticks of `dt` [s];
        `halted`: e-stop or fault (rate 0: the head holds still)."""
        d = self.world.data
        if halted:
            if self.hold is None:  # the brake takes the set-point the stop came at
                self.hold = self.setpoint()
                self.target = self.hold.copy()
            self.velocity[:] = 0.0
        else:
            self.hold = None
            horizon = max(1, ticks) * dt
            sp = d.act[self.act_adr]
            for i in range(2):
                e = float(self.target[i] - sp[i])
                v = float(self.velocity[i])
                # As fast as allowed, slow enough to stop at the target, never past it here.
                want = math.copysign(
                    min(SPEED_LIMIT, math.sqrt(2 * ACCEL_LIMIT * abs(e)), abs(e) / horizon), e
                )
                dv = ACCEL_LIMIT * horizon
                self.velocity[i] = max(v - dv, min(v + dv, want))
        d.ctrl[self.act_ids] = self.velocity
        return self.velocity

    def check(self) -> str | None:
        """A reason to fault the session (a runaway head), or None (after each tick)."""
        speed = [abs(v) for v in self.world.data.qvel[self.dof_adr].tolist()]
        top = max(speed)  # the first of the fastest, as the C kernel ts_runaway picks it
        if top > RUNAWAY_SPEED:
            return runaway_reason(speed.index(top), top)
        return None

    def snapshot(
        self, target: Array | None = None, holding: bool | None = None, d: Any = None
    ) -> HeadSnapshot:
        """A copy of the head's state; `target`, `holding` and a copy `d` of the world's
        data given by a compiled engine whose window is open (its C state is ahead of this
        object's)."""
        left, right = self.eyes(d)
        return HeadSnapshot(
            q=self.q(d),
            qd=self.qd(d),
            target=self.target.copy() if target is None else target,
            setpoint=self.setpoint(d),
            tau=self.tau(d),
            clamped=self.clamped,
            baseline=self.baseline,
            fovy=self.fovy,
            left=left,
            right=right,
            seq=self.seq,
            holding=self.hold is not None if holding is None else holding,
        )


def validate_input(
    yaw: object = None,
    pitch: object = None,
    wxyz: object = None,
    baseline: object = None,
    seq: object = None,
) -> dict[str, object]:
    """A head input as logged: {yaw, pitch [rad] (None: keep), roll [rad] (dropped),
    baseline [m] (None: keep), seq}. ParameterError names the field and its range."""
    out: dict[str, object] = {"yaw": None, "pitch": None, "roll": 0.0, "baseline": None, "seq": None}
    if wxyz is not None or yaw is not None or pitch is not None:
        out["yaw"], out["pitch"], out["roll"] = head_input(yaw, pitch, wxyz)
    if baseline is not None:
        out["baseline"] = check_baseline(baseline)
    if seq is not None:
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2**53:
            raise ParameterError("seq", f"{seq!r}", "an integer 0 <= seq < 2^53")
        out["seq"] = seq
    if out["yaw"] is None and out["baseline"] is None and out["seq"] is None:
        raise ParameterError("wxyz", "nothing to do", "wxyz, or yaw and pitch, and/or baseline")
    return out


def head_input(yaw: object = None, pitch: object = None, wxyz: object = None) -> tuple[float, float, float]:
    """Validate an operator head input: a quaternion (w, x, y, z) or yaw and pitch [rad].
    Returns (yaw, pitch, dropped roll) [rad]."""
    if wxyz is not None:
        if yaw is not None or pitch is not None:
            raise ParameterError("wxyz", "give either wxyz or yaw/pitch, not both", "wxyz, or yaw and pitch")
        try:
            q = np.asarray(wxyz, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ParameterError(
                "wxyz", f"not a list of 4 numbers: {wxyz!r}", "a unit quaternion (w, x, y, z)"
            ) from None
        if q.size != 4 or not np.all(np.isfinite(q)):
            raise ParameterError(
                "wxyz", f"expected 4 finite numbers, got {q.tolist()}", "a unit quaternion (w, x, y, z)"
            )
        n = float(np.linalg.norm(q))
        if not 0.5 < n < 2.0:  # far from unit: a wrong field, not rounding
            raise ParameterError(
                "wxyz", f"|wxyz| = {n:g}", "a unit quaternion (0.5 < |wxyz| < 2, normalised here)"
            )
        return yaw_pitch_from_wxyz(q / n)
    if yaw is None or pitch is None:
        raise ParameterError(
            "yaw", "give wxyz, or both yaw and pitch", "-pi <= yaw <= pi, -pi/2 <= pitch <= pi/2 rad"
        )
    return check_angle("yaw", yaw, YAW_MAX), check_angle("pitch", pitch, PITCH_MAX), 0.0
