"""A session: one simulated master-slave system, ticking at 1 kHz.

It owns the worlds, both controllers, the channel, the sensors, the operator model, the
safety layer and the telemetry. Inputs (operator goal, law and parameters, environment,
e-stop) are validated when they are given and applied under the session lock, i.e. between
two ticks, so a change is atomic; every applied input is logged with the tick it took
effect at, which makes a run replayable. A tick does no I/O and is deterministic for a
given seed.

Status, most severe first: `estopped` (latched until reset), `faulted` (a watchdog tripped;
until reset), `paused` (the runner does not step it), `aligning` (the slave walks to the
master before tracking), `running`. Estopped and faulted arms get damping-only torques.

Frames and signs of what a snapshot reports:
- master pose: the grip (master_wrist site) in the operator's shoulder frame; slave pose:
  the wrist (slave_wrist site) in the slave's shoulder frame. x forward, y left, z up [m].
- F_o: the wrench the operator's hand applies to the master grip, as the grip's F/T
  sensor measures it (filtered), operator shoulder-frame axes, about the grip point.
- F_e: the wrench the slave applies to its environment (the negative of what acts on
  the slave's hand), slave shoulder-frame axes, about the wrist point. Steady contact
  under the impedance law gives F_o = F_e (eq 5).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin

from telesar.arms.rotation import mat_to_quat, quat_to_mat
from telesar.control import registry
from telesar.control.base import DT, ChannelFrame, ControlLaw, Measurement, SideController
from telesar.control.task import TaskPose, TaskState
from telesar.errors import ParameterError, StateError, UnreachableError
from telesar.kinematics import swivel as swivel_ik
from telesar.kinematics.accelerometer import ElbowAccelerometer
from telesar.sim.align import Aligner
from telesar.sim.channel import Channel
from telesar.sim.operator import HandImpedance, Operator
from telesar.sim.rig import Rig, Side, build_rig
from telesar.sim.safety import SafetyLayer, limits_for, tip_speed_limits
from telesar.sim.telemetry import Telemetry

Array = np.ndarray

#: Duration [s] over which a law or parameter change is blended in (bumpless switching).
BLEND_TIME = 0.1
#: Joint speed [rad/s] above which the state counts as unstable: ~10x the slave's
#: 1.2 m/s tip speed over its 0.57 m reach.
UNSTABLE_SPEED = 20.0
#: Damping [N m s/rad] per joint in the safe stop (torques off, damping on), scaled by
#: each joint's torque limit so small wrist motors do not saturate.
SAFE_DAMPING = 0.05

#: Largest distance [m] of the operator's hand goal from the shoulder: the operator's (and
#: the slave's) reach L1 + L2 = 0.57 m, less 2 cm so the arms never reach full extension.
REACH = 0.55
#: Tip speeds [m/s] that set the joint speed limits: the slave's 1.2 m/s (section 3.3);
#: the master follows a human hand, up to ~2 m/s.
SLAVE_TIP_SPEED = 1.2
MASTER_TIP_SPEED = 2.0
#: Extra joint damping of the master, per N m of torque limit [s/rad], once the operator
#: watchdog has frozen the target and the inputs still do not come back.
HOLD_DAMPING = 0.02
#: The newest inputs a session keeps in `inputs` (for tests and debugging; ~0.75 KB an
#: entry). A recording starts from a state snapshot, so it needs no older ones.
MAX_INPUT_LOG = 10_000
STATUSES = ("running", "aligning", "paused", "faulted", "estopped")

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


@dataclass
class Environment:
    """Remote-site options: the wall (on/off, `wall_x`: x [m] of its face in the slave's
    shoulder frame; dual_master: the virtual slave's task frame), the 0.5 kg forearm weight
    and the handshake partner (telesar only)."""

    wall: bool = True
    wall_x: float = 0.49
    forearm_weight: bool = False
    partner: bool = False


@dataclass
class SessionConfig:
    """Everything that defines a session; `seed` makes the noise reproducible."""

    scenario: str = "telesar"
    law: str = "impedance"
    params: dict[str, Any] | None = None
    seed: int = 0
    axes: str = "all"
    environment: Environment = field(default_factory=Environment)
    ft_cutoff_hz: float = 100.0
    ft_noise: tuple[float, float] = (0.0, 0.0)  # std [N], [N m]
    accel_noise: float = 0.0  # std [m/s^2]
    accel_bias: float = 0.0  # [m/s^2]
    channel_delay_ticks: int = 0
    hand: HandImpedance = field(default_factory=HandImpedance)
    smoothing_hz: float = 3.0
    telemetry_seconds: float = 10.0
    operator_timeout: float = 1.0  # [s] without operator input before the master holds
    record_every: int = 10  # ticks between recorded states (10 = 100 Hz)


@dataclass(frozen=True)
class ArmSnapshot:
    q: Array  # [rad]
    qd: Array  # [rad/s]
    tau: Array  # applied joint torques [N m]
    position: Array  # wrist position [m], own shoulder frame
    wxyz: Array  # wrist orientation, unit quaternion


@dataclass(frozen=True)
class Snapshot:
    """A consistent copy of the session state after a tick."""

    t: float
    tick: int
    status: str
    fault: str | None
    law: str
    params: dict[str, list[float]]
    master: ArmSnapshot
    slave: ArmSnapshot
    F_o: Array
    F_e: Array
    tracking_error: Array  # task error X_m - X_s (position [m], rotation vector [rad])
    target_position: Array
    target_wxyz: Array
    swivel: float  # the operator's swivel [rad]
    theta3: float | None  # the operator's shoulder roll from the swivel IK [rad]
    operator_q: Array | None  # the operator's arm (swivel IK), for the ghost
    environment: Environment
    bodies: dict[str, tuple[Array, Array]]  # world scene -> (xpos (nbody,3), xquat (nbody,4))
    saturated: bool
    operator_state: str = "active"  # active | frozen | damped (operator watchdog)
    driver: str | None = None  # who holds the control lock, if anyone
    recording: str | None = None  # path of the recording in progress
    total_ticks: int = 0  # ticks since creation (never reset)
    goal_position: Array | None = None  # the operator's intended hand position [m]
    goal_wxyz: Array | None = None
    goal_swivel: float = 0.0  # [rad]


def _telemetry_fields(rig: Rig) -> dict[str, int]:
    nm, ns = rig.master.model.nv, rig.slave.model.nv
    dm, ds = rig.master.task.dim, rig.slave.task.dim
    return {
        "t": 1,
        "q_m": nm,
        "qd_m": nm,
        "tau_m": nm,
        "q_s": ns,
        "qd_s": ns,
        "tau_s": ns,
        "x_m": 6,
        "x_s": 6,
        "F_o": 6,
        "F_e": 6,
        "F_o_true": 6,
        "F_e_true": 6,
        "f_task_m": dm,
        "f_task_s": ds,
        "x_task_m": dm if dm == 1 else 3,
        "x_task_s": ds if ds == 1 else 3,
        "error": dm,
        "target": 6,
        "swivel": 1,
        "theta3": 1,
        "phi_measured": 1,
    }


class Session:
    """One master-slave system. Thread-safe: inputs may come from any thread and take the
    session lock, as do `step` and `snapshot`."""

    def __init__(self, config: SessionConfig | None = None) -> None:
        self.config = config = replace(config) if config else SessionConfig()
        if not (math.isfinite(config.operator_timeout) and config.operator_timeout > 0):
            raise ParameterError("operator_timeout", f"{config.operator_timeout!r} s", "> 0 s")
        self.lock = threading.RLock()
        self.rng = np.random.default_rng(config.seed)
        self._rng_state = self.rng.bit_generator.state
        self.law: ControlLaw = registry.load(config.law)
        self.params = self.law.validate(config.params)
        self.rig: Rig = build_rig(
            config.scenario, config.axes, self.rng, config.ft_cutoff_hz, config.ft_noise
        )
        self.env = replace(config.environment)
        self._check_environment(self.env)
        self.operator = Operator(self.rig.master.binding, config.hand, config.smoothing_hz, DT)
        self.accelerometer = ElbowAccelerometer(
            rng=self.rng, noise_std=config.accel_noise, bias=config.accel_bias
        )
        self.channel = Channel(config.channel_delay_ticks)
        self.telemetry = Telemetry(_telemetry_fields(self.rig), int(config.telemetry_seconds / DT))
        # `_record` writes "t", then q_m..target as one block, then the three scalars.
        names = list(self.telemetry.fields)
        if names[:2] != ["t", "q_m"] or names[-4:] != ["target", "swivel", "theta3", "phi_measured"]:
            raise AssertionError(f"telemetry layout changed: {names}")
        self._row_block = self.telemetry.row[
            self.telemetry.slot("q_m").start : self.telemetry.slot("target").stop
        ]
        self.safety = tuple(
            self._safety_layer(side, speed)
            for side, speed in ((self.rig.master, MASTER_TIP_SPEED), (self.rig.slave, SLAVE_TIP_SPEED))
        )
        self.aligner = Aligner()
        self.listeners: list[Callable[[str, dict[str, Any]], None]] = []
        self.total_ticks = 0
        # The newest applied inputs (tick, kind, data); bounded: the log does not grow with
        # the session's age (a recording starts from a snapshot, `save_state`).
        self.inputs: deque[dict[str, Any]] = deque(maxlen=MAX_INPUT_LOG)
        self.recorder: Any = None  # telesar.recording.writer.McapRecorder while recording
        self.paused = False  # set by the runner
        self._scheduled: list[dict[str, Any]] = []  # inputs to apply at given ticks (playback)
        self.driver: str | None = None
        self._driver_seen = 0  # total_ticks of the driver's last input
        self.operator_state = "active"
        self._reset_state()

    def _safety_layer(self, side: Side, tip_speed: float) -> SafetyLayer:
        frame = (
            "slave_tip"
            if side.spec.name == "slave" and side.spec.robot == "telesar_slave"
            else side.spec.wrist_site
        )
        speed = tip_speed_limits(side.model, side.home_q, tip_speed, frame, min_lever=0.1)
        return SafetyLayer(side.model, limits_for(side.model, speed), side.home_q)

    # -- state ----------------------------------------------------------------------------
    def _reset_state(self) -> None:
        for w in self.rig.worlds:
            w.reset()
        self.rng.bit_generator.state = self._rng_state
        self.tick = 0
        self.fault: str | None = None
        self.estopped = False
        self.channel.reset()
        self.operator.reset(self._home_swivel())
        for side in (self.rig.master, self.rig.slave):
            side.ft.reset()
        for layer in self.safety:
            layer.reset()
        self.telemetry.clear()
        self.controllers = self._make_controllers(self.law, self.params)
        self._blend_from: tuple[SideController, SideController] | None = None
        self._blend_left = 0
        self.tau_m = np.zeros(self.rig.master.model.nv)
        self.tau_s = np.zeros(self.rig.slave.model.nv)
        self.saturated = False
        self.theta3: float | None = None
        self._theta3_prev: float | None = None
        self.theta3d = 0.0
        self.phi_measured = 0.0
        self.operator_q: Array | None = None
        self._operator_q: tuple[float, ...] | None = None  # operator_q as floats (IK reference)
        self._good = [(w.data.qpos.copy(), w.data.qvel.copy()) for w in self.rig.worlds]
        # What `_check_state` watches per world: the MjData arrays and the bad-qacc warning
        # counter (live views into the MjData), and the last finite state.
        self._watch = [
            (w, w.data.qpos, w.data.qvel, w.data.warning[_BADQACC], good[0], good[1])
            for w, good in zip(self.rig.worlds, self._good, strict=True)
        ]
        self.operator_state = "active"
        self._driver_seen = self.total_ticks
        self._apply_environment()
        self._hold_at_rest()
        self._start_alignment()

    def _hold_at_rest(self) -> None:
        """Start as a real arm does, servoed against gravity (the master net of its wire),
        so that the first sensor readings are those of an arm at rest."""
        for side in (self.rig.master, self.rig.slave):
            q = side.binding.q()
            tau = side.model.gravity(q)
            if side.wire is not None:
                J = side.model.site_jacobian(q, side.spec.wrist_site)
                tau -= J[:3].T @ side.wire[:3]
                side.binding.apply_wrench(side.binding.wire_body, side.wire)
            side.binding.apply_torque(tau)
        for w in self.rig.worlds:
            mujoco.mj_forward(w.model, w.data)

    def _start_alignment(self) -> None:
        m, s = self.rig.master, self.rig.slave
        qm, qs = m.binding.q(), s.binding.q()
        tm = m.task.state(m.model, qm, np.zeros_like(qm))
        ts = s.task.state(s.model, qs, np.zeros_like(qs))
        self.aligner.start(TaskPose(ts.x, ts.R), TaskPose(tm.x, tm.R))

    @property
    def status(self) -> str:
        if self.estopped:
            return "estopped"
        if self.fault is not None:
            return "faulted"
        if self.paused:
            return "paused"
        if self.aligner.active:
            return "aligning"
        return "running"

    def _home_swivel(self) -> float:
        """The swivel [rad] of the slave's home pose, where the operator's elbow starts."""
        if self.rig.scenario != "telesar":
            return 0.0
        P, _, E = swivel_ik.forward(self.rig.slave.home_q)
        return swivel_ik.swivel_angle(P, E)

    @property
    def t(self) -> float:
        return self.tick * DT

    def _make_controllers(
        self, law: ControlLaw, params: Mapping[str, Array]
    ) -> tuple[SideController, SideController]:
        m, s = self.rig.master, self.rig.slave
        return law.master(m.model, m.task, params, m.ctx), law.slave(s.model, s.task, params, s.ctx)

    def _log(self, kind: str, data: dict[str, Any]) -> None:
        """Log an applied input (call with the lock held)."""
        entry = {"tick": self.total_ticks, "kind": kind, "data": data}
        self.inputs.append(entry)
        if self.recorder is not None:
            self.recorder.write("/telesar/input", self.total_ticks, entry)

    def _emit(self, event: str, data: dict[str, Any]) -> None:
        """Tell the listeners. Some calls come under the session lock (watchdog, faults):
        listeners only enqueue (viewer) or record, so that is safe."""
        for listener in list(self.listeners):
            listener(event, data)

    # -- inputs (validated, then applied between two ticks) -----------------------------------
    def set_operator_goal(
        self,
        position: Array,
        wxyz: Array,
        swivel: float = 0.0,
        max_speed: float | None = None,
        ramp_time: float | None = None,
    ) -> None:
        """The operator's intended hand pose in the operator's shoulder frame: position [m]
        (|p| <= REACH = 0.55 m, the operator's reach), orientation as a quaternion
        (w, x, y, z) (normalised here), swivel [rad] (|swivel| <= pi). Smoothed into the 1 kHz
        loop, at most MAX_TARGET_SPEED, or `max_speed` [m/s], or the speed that covers the
        distance from the target in `ramp_time` [s] (research: a large jump made gentle)."""
        speed = _goal_speed(max_speed, ramp_time)
        p = _finite_vector("position", position, 3)
        # max |p_i| first: the norm of finite but huge entries would overflow.
        reach = float(np.abs(p).max())
        reach = reach if reach > REACH else float(np.linalg.norm(p))
        if reach > REACH:
            raise ParameterError(
                "position",
                f"|position| = {reach:.3f} m is beyond the operator's reach",
                f"|position| <= {REACH} m from the shoulder",
            )
        q = _unit_quaternion(wxyz)
        sw = float(_finite_vector("swivel", [swivel], 1)[0])
        if abs(sw) > np.pi:
            raise ParameterError("swivel", f"{sw:g} rad", "-pi <= swivel <= pi rad")
        data: dict[str, Any] = {"position": p.tolist(), "wxyz": q.tolist(), "swivel": sw}
        with self.lock:
            if ramp_time is not None:  # the speed that covers the distance in ramp_time
                speed = max(float(np.linalg.norm(p - self.operator.p)) / ramp_time, 1e-4)
            if speed is not None:
                data["max_speed"] = speed  # logged: a replay moves the same way
            self.operator.set_goal(p, quat_to_mat(q), sw, speed)
            self._operator_input()
            self._log("goal", data)
        self._emit("operator", data)

    def _operator_input(self) -> None:
        self._driver_seen = self.total_ticks
        self.operator_state = "active"

    def set_control(self, law: str | None = None, params: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Switch law and/or change parameters; validated first (ParameterError /
        UnknownNameError: nothing changes), then applied and blended in over BLEND_TIME; a
        law switch also re-aligns the slave. Parameters not given keep their value (or the
        new law's default)."""
        new_law = registry.load(law) if law is not None and law != self.law.name else self.law
        base = self.params if new_law is self.law else None
        new_params = new_law.validate(params, base)
        out = {"law": new_law.name, "params": {k: v.tolist() for k, v in new_params.items()}}
        with self.lock:
            switched = new_law is not self.law
            self._blend_from = self.controllers
            self._blend_left = round(BLEND_TIME / DT)
            self.law, self.params = new_law, new_params
            self.controllers = self._make_controllers(new_law, new_params)
            if switched:
                self._start_alignment()
            self._log("control", out)
        self._emit("control", out)
        return out

    def _check_environment(self, env: Environment) -> None:
        for key in ("wall", "forearm_weight", "partner"):
            if not isinstance(getattr(env, key), bool):
                raise ParameterError(key, f"{getattr(env, key)!r} is not a boolean", "true or false")
        if isinstance(env.wall_x, bool) or not isinstance(env.wall_x, (int, float)):
            raise ParameterError("wall_x", f"{env.wall_x!r} is not a number", "0.2 <= wall_x <= 0.9 m")
        if not np.isfinite(env.wall_x) or not 0.2 <= env.wall_x <= 0.9:
            raise ParameterError("wall_x", f"{env.wall_x!r} m", "0.2 <= wall_x <= 0.9 m")
        if env.partner and self.rig.partner_mocap < 0:
            raise ParameterError("partner", "this scenario has no handshake partner", "false")

    def set_environment(self, **changes: Any) -> Environment:
        """Change remote-site options (fields of `Environment`)."""
        env = replace(self.env)
        for key, value in changes.items():
            if value is None:
                continue
            if key not in Environment.__dataclass_fields__:
                raise ParameterError(
                    key, "unknown environment option", ", ".join(Environment.__dataclass_fields__)
                )
            setattr(env, key, value)
        self._check_environment(env)
        env.wall_x = float(env.wall_x)
        with self.lock:
            self.env = env
            self._apply_environment()
            self._log("environment", env.__dict__.copy())
        self._emit("environment", env.__dict__.copy())
        return env

    def set_operator_target(
        self, position: Array, wxyz: Array, velocity: Array, angular_velocity: Array, swivel: float = 0.0
    ) -> None:
        """Drive the operator target directly (scripts): pose, velocity [m/s], angular
        velocity [rad/s], swivel [rad]. No smoothing; the per-tick jump cap still applies
        through the safety layer's speed limits."""
        p = _finite_vector("position", position, 3)
        if float(np.abs(p).max()) > REACH or float(np.linalg.norm(p)) > REACH:
            raise ParameterError("position", "beyond the operator's reach", f"|position| <= {REACH} m")
        q = _unit_quaternion(wxyz)
        v = _finite_vector("velocity", velocity, 3)
        w = _finite_vector("angular_velocity", angular_velocity, 3)
        data = {
            "position": p.tolist(),
            "wxyz": q.tolist(),
            "velocity": v.tolist(),
            "angular_velocity": w.tolist(),
            "swivel": float(swivel),
        }
        with self.lock:
            self.operator.set_target(p, quat_to_mat(q), v, w, float(swivel))
            self._operator_input()
            self._log("target", data)

    def estop(self, source: str = "api") -> None:
        """Emergency stop: latched until `reset`; torques to damping only."""
        with self.lock:
            if not self.estopped:
                self.estopped = True
                self._log("estop", {"source": source})
                self._record_event("estop", source)
        self._emit("estop", {"source": source})

    def attach_driver(self, name: str) -> None:
        """A client now drives the operator (the operator watchdog watches its inputs)."""
        with self.lock:
            self.driver = name
            self._operator_input()
        self._emit("driver", {"driver": name})

    def detach_driver(self) -> None:
        """The driving client left: the master holds at once (target frozen)."""
        with self.lock:
            if self.driver is None:
                return
            self.driver = None
            self._freeze_operator()
        self._emit("driver", {"driver": None})

    def _freeze_operator(self) -> None:
        """Hold the target where it is; damping follows after another timeout."""
        self.operator.freeze()
        self.operator_state = "frozen"
        self._driver_seen = min(
            self._driver_seen, self.total_ticks - round(self.config.operator_timeout / DT)
        )
        self._log("freeze", {})
        self._emit("operator_state", {"state": "frozen"})

    def _damp_operator(self) -> None:
        self.operator_state = "damped"
        self._log("damp", {})
        self._emit("operator_state", {"state": "damped"})

    def apply_input(self, kind: str, data: dict[str, Any]) -> None:
        """Apply a logged input again (replay)."""
        if kind == "goal":
            self.set_operator_goal(data["position"], data["wxyz"], data["swivel"], data.get("max_speed"))
        elif kind == "target":
            self.set_operator_target(
                data["position"], data["wxyz"], data["velocity"], data["angular_velocity"], data["swivel"]
            )
        elif kind == "control":
            self.set_control(data["law"], data["params"])
        elif kind == "environment":
            self.set_environment(**data)
        elif kind == "estop":
            self.estop(data.get("source", "replay"))
        elif kind == "reset":
            self.reset()
        elif kind == "freeze":
            with self.lock:
                if self.operator_state == "active":
                    self._freeze_operator()
        elif kind == "damp":
            with self.lock:
                if self.operator_state != "damped":
                    self._damp_operator()
        else:
            raise ParameterError(
                "kind",
                f"unknown input kind {kind!r}",
                "goal, target, control, environment, estop, reset, freeze, damp",
            )

    def _apply_environment(self) -> None:
        rig, env = self.rig, self.env
        m, d = rig.remote.model, rig.remote.data
        if rig.wall_mocap >= 0:
            pos = d.mocap_pos[rig.wall_mocap]
            # The wall face is 10 mm in front of its body origin; x is in the slave's task frame.
            offset = rig.slave.task.offset[0] if hasattr(rig.slave.task, "offset") else 0.0
            base_x = rig.slave.binding.world.model.body_pos[0][0]
            pos[0] = (env.wall_x + 0.01 + base_x - offset) if env.wall else 5.0
            m.geom_rgba[rig.wall_geom, 3] = 0.6 if env.wall else 0.0
        if rig.partner_mocap >= 0 and rig.partner_home is not None:
            # Removed = parked 5 m to the side (not below: the floor plane would catch it).
            d.mocap_pos[rig.partner_mocap] = (
                rig.partner_home if env.partner else rig.partner_home + np.array([0.0, -5.0, 0.0])
            )
            pg = m.geom("partner_hand").id
            m.geom_rgba[pg, 3] = 1.0 if env.partner else 0.0
            m.geom_rgba[m.geom("partner_arm").id, 3] = 1.0 if env.partner else 0.0
        if rig.weight_body >= 0:
            mass = rig.weight_mass if env.forearm_weight else 0.0
            r, h = 0.055, 0.04
            m.body_mass[rig.weight_body] = mass
            m.body_inertia[rig.weight_body] = [
                mass * (3 * r * r + h * h) / 12,
                mass * (3 * r * r + h * h) / 12,
                0.5 * mass * r * r,
            ]
            m.geom_rgba[rig.weight_geom, 3] = 1.0 if env.forearm_weight else 0.0
            # The controllers' model knows the weight (section 4.3, third experiment).
            rig.slave.model.set_payload("forearm_weight", mass)

    def reset(self) -> None:
        """Back to the home pose, time 0, faults and e-stop cleared, noise reseeded; law,
        parameters and environment are kept."""
        with self.lock:
            self._log("reset", {})
            self._reset_state()
        self._emit("reset", {})

    # -- the tick --------------------------------------------------------------------------
    def _measure(self, side: Side) -> Measurement:
        q, qd = side.encoders.read()
        s: TaskState = side.task.state(side.model, q, qd)
        return Measurement(q, qd, s, side.task.force(s, side.ft.read()))

    def _update_swivel(self, m: Measurement) -> None:
        """Master side: the elbow accelerometer and the swivel IK give the operator's theta3."""
        if self.rig.scenario != "telesar":
            return
        a = self.accelerometer.read(self.operator.swivel)
        self.phi_measured = self.accelerometer.swivel(a)
        R = m.task.R
        if R is None:
            raise StateError("the telesar master's task has no orientation")
        try:
            # The master's pose is finite (`_check_state`): the unchecked entry of `solve`.
            q, _ = swivel_ik.solve_unchecked(
                m.task.x, R, self.phi_measured, q_ref=self._operator_q, check_limits=False
            )
        except UnreachableError:
            return  # keep the last theta3
        self._operator_q = q
        self.operator_q = np.array(q)
        theta3 = q[2]
        if self._theta3_prev is not None:
            raw = ((theta3 - self._theta3_prev + _PI) % _TWO_PI - _PI) / DT
            self.theta3d += 0.1 * (raw - self.theta3d)  # ~16 Hz low-pass of the difference
        self._theta3_prev = theta3
        self.theta3 = theta3

    def step(self, n: int = 1) -> None:
        """Advance n ticks of 1 ms."""
        with self.lock:
            for _ in range(n):
                self._tick()

    def schedule(self, inputs: list[dict[str, Any]]) -> None:
        """Apply logged inputs ({"tick", "kind", "data"}) when `total_ticks` reaches their
        tick: a recording played back in real time shows the recorded run."""
        with self.lock:
            self._scheduled = sorted([*self._scheduled, *inputs], key=lambda m: int(m["tick"]), reverse=True)

    def _tick(self) -> None:
        while self._scheduled and int(self._scheduled[-1]["tick"]) <= self.total_ticks:
            msg = self._scheduled.pop()
            self.apply_input(msg["kind"], msg["data"])
        rig = self.rig
        ms, ss = rig.master, rig.slave
        self._watch_operator()
        self.operator.advance()
        mm, sm = self._measure(ms), self._measure(ss)
        self._update_swivel(mm)
        mt, st = mm.task, sm.task
        from_master = ChannelFrame(TaskPose(mt.x, mt.R), mt.xd, mm.f_ext, self.theta3, self.theta3d)
        from_slave = ChannelFrame(TaskPose(st.x, st.R), st.xd, sm.f_ext)
        to_master, to_slave = self.channel.exchange(from_master, from_slave)
        if self.aligner.active:
            # Align before tracking: the slave walks to the master; the master is decoupled
            # (it sees itself, with no force), so the operator is not pulled.
            to_slave = self.aligner.slave_frame(to_slave)
            to_master = ChannelFrame(from_master.pose, from_master.xd, -mm.f_ext)
        if self.estopped or self.fault is not None:
            tau_m, tau_s = self._safe_torque(ms, mm), self._safe_torque(ss, sm)
        else:
            cm, cs = self.controllers
            tau_m, tau_s = cm.torque(mm, to_master), cs.torque(sm, to_slave)
            if self._blend_from is not None:
                a = 1.0 - self._blend_left / round(BLEND_TIME / DT)
                om, os_ = self._blend_from
                tau_m = a * tau_m + (1 - a) * om.torque(mm, to_master)
                tau_s = a * tau_s + (1 - a) * os_.torque(sm, to_slave)
                self._blend_left -= 1
                if self._blend_left <= 0:
                    self._blend_from = None
            if self.operator_state == "damped":
                tau_m = tau_m - HOLD_DAMPING * ms.model.tau_max * mm.qd
            # One sum per arm: it is finite iff every torque is (short of 1e308 N m).
            if not math.isfinite(sum(tau_m.tolist()) + sum(tau_s.tolist())):
                self._trip("non-finite torque command")
                tau_m, tau_s = self._safe_torque(ms, mm), self._safe_torque(ss, sm)
        # The safety layer: virtual walls before the hard stops, speed limits, saturation at
        # the motor limits (Tables 3 and 5).
        sm_layer, ss_layer = self.safety
        self.tau_m = sm_layer.shape(mm.q, mm.qd, tau_m)
        self.tau_s = ss_layer.shape(sm.q, sm.qd, tau_s)
        self.saturated = sm_layer.saturated or ss_layer.saturated
        ms.binding.apply_torque(self.tau_m)
        ss.binding.apply_torque(self.tau_s)
        self.operator.apply()
        for side in (ms, ss):
            if side.wire is not None:
                side.binding.apply_wrench(side.binding.wire_body, side.wire)
        for w in rig.worlds:
            w.step()
        self._check_state()
        if self.fault is None and not self.estopped:
            for layer, m in ((sm_layer, mm), (ss_layer, sm)):
                reason = layer.check(m.q, m.qd)
                if reason:
                    self._trip(reason)
        self.tick += 1
        self.total_ticks += 1
        self._record(mm, sm)
        rec = self.recorder
        if rec is not None and self.total_ticks % self.config.record_every == 0:
            rec.write("/telesar/state", self.total_ticks, self.record_state())

    def _watch_operator(self) -> None:
        """Operator watchdog: with a driver attached, no input for `operator_timeout`
        freezes the target; twice that adds damping on the master. Never drifts."""
        if self.driver is None and self.operator_state == "active":
            return
        idle = (self.total_ticks - self._driver_seen) * DT
        timeout = self.config.operator_timeout
        if self.operator_state == "active" and idle > timeout:
            self._freeze_operator()
        if self.operator_state == "frozen" and idle > 2 * timeout:
            self._damp_operator()

    def _safe_torque(self, side: Side, m: Measurement) -> Array:
        """Torques off, damping on: tau = -c tau_max qd, plus gravity (the master's net of
        its wire) so the arm comes to rest instead of falling."""
        tau = -SAFE_DAMPING * side.model.tau_max * m.qd + side.model.gravity(m.q)
        if side.wire is not None:
            tau -= m.task.J_full[:3].T @ side.wire[:3]
        return tau

    def _check_state(self) -> None:
        for w, qpos, qvel, warn, good_q, good_v in self._watch:
            # One sum: finite iff every entry is.
            if warn.number > 0 or not math.isfinite(sum(qpos.tolist()) + sum(qvel.tolist())):
                qpos[:], qvel[:] = good_q, 0.0
                warn.number = 0
                mujoco.mj_forward(w.model, w.data)
                self._trip(f"{w.scene}: simulation became non-finite; restored the last finite state")
            else:
                good_q[:] = qpos
                good_v[:] = qvel

        for side in (self.rig.master, self.rig.slave):
            speed = side.binding.qd_view().tolist()
            top = max(map(abs, speed))
            if top > UNSTABLE_SPEED:
                j = side.model.joint_names[int(np.argmax(np.abs(speed)))]
                self._trip(f"{side.spec.name} {j}: joint speed {top:.1f} rad/s > {UNSTABLE_SPEED:g} rad/s")

    def _trip(self, reason: str) -> None:
        if self.fault is None:
            self.fault = reason
            self._record_event("fault", reason)
            self._emit("fault", {"reason": reason})

    def _record_event(self, kind: str, reason: str) -> None:
        """Write a status event to the recording in progress, if any."""
        if self.recorder is not None:
            self.recorder.write(
                "/telesar/event", self.total_ticks, {"tick": self.total_ticks, "kind": kind, "reason": reason}
            )

    def _record(self, mm: Measurement, sm: Measurement) -> None:
        rig, op, row = self.rig, self.operator, self.telemetry.row
        ms, ss = rig.master, rig.slave
        bm, bs = ms.binding, ss.binding
        dm, ds = bm.world.data, bs.world.data
        i, j = bm.wrist_site, bs.wrist_site
        row[0] = self.tick * DT
        # The signals from q_m to target, in `_telemetry_fields` order, in one copy; the
        # wrists x_m, x_s as MuJoCo has them (position, rotation vector).
        np.concatenate(
            (
                mm.q,
                mm.qd,
                self.tau_m,
                sm.q,
                sm.qd,
                self.tau_s,
                dm.site_xpos[i],
                pin.log3(dm.site_xmat[i].reshape(3, 3)),
                ds.site_xpos[j],
                pin.log3(ds.site_xmat[j].reshape(3, 3)),
                ms.ft.filter.y,
                -ss.ft.filter.y,
                op.wrench,
                -ss.ft.last_true,
                mm.f_ext,
                sm.f_ext,
                mm.task.x,
                sm.task.x,
                _task_error(ms, mm.task, sm.task),
                op.p,
                pin.log3(op.R),
            ),
            out=self._row_block,
        )
        row[-3] = op.swivel
        row[-2] = np.nan if self.theta3 is None else self.theta3
        row[-1] = self.phi_measured
        self.telemetry.commit()

    def require_manual(self) -> None:
        if self.status == "faulted":
            raise StateError(f"session is faulted: {self.fault}")

    # -- recording -----------------------------------------------------------------------------
    def record_state(self) -> dict[str, Any]:
        """The state as a recording stores it (JSON-ready)."""
        row = self.telemetry.window(1)
        out: dict[str, Any] = {"tick": self.total_ticks, "t": self.t, "status": self.status}
        for key in ("q_m", "qd_m", "tau_m", "q_s", "qd_s", "tau_s", "x_m", "x_s", "F_o", "F_e"):
            out[key] = row[key][0].tolist() if len(row["t"]) else []
        return out

    # -- state snapshots (research: telesar.sim.state_io) --------------------------------------
    def save_state(self) -> bytes:
        """The complete state as a versioned blob (`telesar.sim.state_io`)."""
        from telesar.sim import state_io

        with self.lock:
            return state_io.save(self)

    def restore_state(self, blob: bytes) -> None:
        """Continue from a `save_state` blob of a session with the same configuration."""
        from telesar.sim import state_io

        with self.lock:
            state_io.restore(self, blob)

    def start_recording(self, path: str, **options: Any) -> Any:
        """Start recording to an MCAP file at `path`; returns the recorder. The file gets
        the configuration, the versions and a snapshot of the complete state, then every
        input and the states as they come, so `telesar replay` re-runs just the recording.
        `options` go to the recorder (limits: `telesar.recording.writer.McapRecorder`)."""
        from telesar.recording.writer import McapRecorder

        with self.lock:
            if self.recorder is not None and not self.recorder.closed:
                raise StateError(f"already recording to {self.recorder.path}")
            rec = McapRecorder(
                path,
                {
                    "session": config_to_dict(self.config),
                    "start_tick": self.total_ticks,
                    "law": self.law.name,
                },
                snapshot=self.save_state(),
                rig=self.rig,
                **options,
            )
            rec.write("/telesar/state", self.total_ticks, self.record_state())
            self.recorder = rec
            return rec

    def stop_recording(self) -> Any:
        """Stop and close the recording in progress; returns its recorder (or None)."""
        with self.lock:
            rec, self.recorder = self.recorder, None
        if rec is not None:
            rec.close()
        return rec

    # -- outputs ------------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """A consistent copy of the state (call from any thread)."""
        with self.lock:
            rig = self.rig
            arms = []
            for side, tau in ((rig.master, self.tau_m), (rig.slave, self.tau_s)):
                q, qd = side.binding.q(), side.binding.qd()
                w = side.model.wrist(q, qd)
                arms.append(ArmSnapshot(q, qd, tau.copy(), w.p, mat_to_quat(w.R)))
            mstate = rig.master.task.state(rig.master.model, arms[0].q, arms[0].qd)
            sstate = rig.slave.task.state(rig.slave.model, arms[1].q, arms[1].qd)
            bodies = {w.scene: (w.data.xpos.copy(), w.data.xquat.copy()) for w in rig.worlds}
            return Snapshot(
                t=self.t,
                tick=self.tick,
                status=self.status,
                fault=self.fault,
                law=self.law.name,
                params={k: v.tolist() for k, v in self.params.items()},
                master=arms[0],
                slave=arms[1],
                F_o=rig.master.ft.filter.y.copy(),
                F_e=-rig.slave.ft.filter.y.copy(),
                tracking_error=_task_error(rig.master, mstate, sstate),
                target_position=self.operator.p.copy(),
                target_wxyz=mat_to_quat(self.operator.R),
                swivel=float(self.operator.swivel),
                theta3=self.theta3,
                operator_q=None if self.operator_q is None else self.operator_q.copy(),
                environment=replace(self.env),
                bodies=bodies,
                saturated=self.saturated,
                operator_state=self.operator_state,
                driver=self.driver,
                recording=None if self.recorder is None or self.recorder.closed else str(self.recorder.path),
                total_ticks=self.total_ticks,
                goal_position=self.operator.goal_p.copy(),
                goal_wxyz=mat_to_quat(self.operator.goal_R),
                goal_swivel=float(self.operator.goal_swivel),
            )


def _goal_speed(max_speed: float | None, ramp_time: float | None) -> float | None:
    """Validate a goal's optional speed [m/s] or ramp time [s] (at most one of them)."""
    from telesar.sim.operator import MAX_TARGET_SPEED

    if max_speed is not None and ramp_time is not None:
        raise ParameterError("max_speed", "given with ramp_time", "one of max_speed or ramp_time")
    if max_speed is not None:
        v = float(_finite_vector("max_speed", [max_speed], 1)[0])
        if not 0.0 < v <= MAX_TARGET_SPEED:
            raise ParameterError("max_speed", f"{v:g} m/s", f"0 < max_speed <= {MAX_TARGET_SPEED} m/s")
        return v
    if ramp_time is not None:
        r = float(_finite_vector("ramp_time", [ramp_time], 1)[0])
        if not 0.0 < r <= 60.0:
            raise ParameterError("ramp_time", f"{r:g} s", "0 < ramp_time <= 60 s")
    return None


def _task_error(side: Side, a: TaskState, b: TaskState) -> Array:
    return side.task.error(a, TaskPose(b.x, b.R))


def _unit_quaternion(wxyz: object) -> Array:
    """A finite, non-zero quaternion (w, x, y, z), normalised without overflow."""
    q = _finite_vector("wxyz", wxyz, 4)
    scale = float(np.abs(q).max())
    if scale <= 1.0 and abs(float(q.dot(q)) - 1.0) < 1e-12:
        return q  # already unit: kept bit for bit (a replay feeds back what was logged)
    if scale < 1e-12:
        raise ParameterError("wxyz", "zero quaternion", "a non-zero quaternion (w, x, y, z)")
    q = q / scale
    return q / np.linalg.norm(q)


def _finite_vector(name: str, value: object, size: int) -> Array:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ParameterError(name, f"not a list of {size} numbers: {value!r}") from None
    if arr.size != size:
        raise ParameterError(name, f"expected {size} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, f"not finite: {arr.tolist()}", "finite numbers")
    return arr


def config_to_dict(config: SessionConfig) -> dict[str, Any]:
    """A JSON-ready description of a session configuration."""
    out = asdict(config)
    out["params"] = (
        None
        if config.params is None
        else {k: np.asarray(v, float).tolist() for k, v in config.params.items()}
    )
    out["ft_noise"] = list(config.ft_noise)
    return out


def config_from_dict(data: Mapping[str, Any]) -> SessionConfig:
    """The inverse of `config_to_dict`."""
    d = dict(data)
    d["environment"] = Environment(**d.get("environment", {}))
    d["hand"] = HandImpedance(**d.get("hand", {}))
    d["ft_noise"] = tuple(d.get("ft_noise", (0.0, 0.0)))
    known = SessionConfig.__dataclass_fields__
    return SessionConfig(**{k: v for k, v in d.items() if k in known})
