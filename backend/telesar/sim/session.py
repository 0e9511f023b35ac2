"""A session: one simulated master-slave system, ticking at 1 kHz.

It owns the worlds (`Rig`), both controllers, the channel, the sensors, the operator model,
the safety layer and the telemetry. Inputs (operator goal, law and parameters,
environment, e-stop) are validated when they are given and applied under the session
lock, i.e. between two ticks, so a change is atomic; every applied input is logged with
the tick it took effect at (`InputJournal`), which makes a run replayable. A tick does no
I/O and is deterministic for a given seed.

Status, most severe first: `estopped` (latched until reset), `faulted` (a watchdog tripped;
until reset), `paused` (the runner does not step it), `aligning` (the slave walks to the
master before tracking), `running`. Estopped and faulted arms get damping-only torques.
Frames and signs of what a snapshot reports: `telesar.sim.snapshot`.

(long because the tick, the public inputs and the read surface share the session lock and
the state it guards; every other concept has its own module: config, snapshot, journal,
watchdog, inputs, rig, safety, telemetry)
"""

from __future__ import annotations

import copy
import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from telesar.arms.rotation import mat_to_quat, quat_to_mat
from telesar.control import passivity as passivity_tools
from telesar.control import registry
from telesar.control.base import DT, ChannelFrame, ControlLaw, Measurement, SideController
from telesar.control.task import TaskPose, TaskState
from telesar.errors import ParameterError, StateError, UnreachableError
from telesar.kinematics import swivel as swivel_ik
from telesar.kinematics.accelerometer import ElbowAccelerometer
from telesar.sim import recorded
from telesar.sim.align import Aligner
from telesar.sim.channel import Channel
from telesar.sim.config import ENGINES, Environment, SessionConfig, config_to_dict
from telesar.sim.eyes import EyeState
from telesar.sim.head import PERIOD as HEAD_PERIOD
from telesar.sim.head import Head, validate_input
from telesar.sim.inputs import environment_with, goal_speed, hand_position, swivel_angle, unit_quaternion
from telesar.sim.journal import InputJournal, R, Recorder
from telesar.sim.network import NetworkSettings, update_settings
from telesar.sim.operator import Operator
from telesar.sim.rig import Rig, Side, build_rig
from telesar.sim.safety import (
    SafetyLayer,
    StateGuard,
    commands_finite,
    limits_for,
    safe_torque,
    tip_speed_limits,
)
from telesar.sim.script import OperatorScript
from telesar.sim.snapshot import ArmSnapshot, Derived, Live, Snapshot
from telesar.sim.telemetry import SessionRow, Telemetry, session_fields
from telesar.sim.watchdog import OperatorWatchdog
from telesar.validation import finite_array

Array = np.ndarray

#: Duration [s] over which a law or parameter change is blended in (bumpless switching).
BLEND_TIME = 0.1
#: Tip speeds [m/s] that set the joint speed limits: the slave's 1.2 m/s (section 3.3);
#: the master follows a human hand, up to ~2 m/s.
SLAVE_TIP_SPEED = 1.2
MASTER_TIP_SPEED = 2.0
#: Extra joint damping of the master, per N m of torque limit [s/rad], once the operator
#: watchdog has frozen the target and the inputs still do not come back.
HOLD_DAMPING = 0.02
STATUSES = ("running", "aligning", "paused", "faulted", "estopped")

_PI = math.pi
_TWO_PI = 2.0 * math.pi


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
        self.rig.check_environment(self.env)
        self.operator = Operator(self.rig.master.binding, config.hand, config.smoothing_hz, DT)
        self.accelerometer = ElbowAccelerometer(
            rng=self.rng, noise_std=config.accel_noise, bias=config.accel_bias
        )
        # -- network and passivity (telesar.sim.network, telesar.control.passivity) --
        self.channel = Channel(
            config.channel_delay_ticks,
            config.seed,
            None if config.network is None else NetworkSettings.from_dict(config.network),
        )
        self.passivity = passivity_tools.Passivity(
            self.law.name, passivity_tools.validate(self.law.name, config.passivity or {})
        )
        self.energy_telemetry = Telemetry(ENERGY_FIELDS, max(1, int(config.telemetry_seconds / DT)))
        # --
        self.telemetry = Telemetry(session_fields(self.rig), max(1, int(config.telemetry_seconds / DT)))
        self._row = SessionRow(self.telemetry, self.rig)
        self.safety = tuple(
            self._safety_layer(side, speed)
            for side, speed in ((self.rig.master, MASTER_TIP_SPEED), (self.rig.slave, SLAVE_TIP_SPEED))
        )
        self.guard = StateGuard(self.rig)
        self.aligner = Aligner()
        self._goal_quat: tuple[Array, Array] | None = None  # (goal_R, its quaternion)
        self._params_kept: tuple[dict[str, Array], dict[str, list[float]]] | None = None
        self._env_kept: tuple[tuple[Any, ...], Environment] | None = None  # (fields, a copy)
        self.listeners: list[Callable[[str, dict[str, Any]], None]] = []
        self.total_ticks = 0
        self.journal = InputJournal()
        self.paused = False  # set by the runner
        self.watchdog = OperatorWatchdog(config.operator_timeout, DT)
        self.head = Head.attach(self.rig.remote)  # issue 9: the stereo head, if the scene has one
        self._reset_state()
        # -- engine (issue 7): the compiled tick's C state, built from the objects above.
        self._engine: Any = _make_engine(self)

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
        self._script: OperatorScript | None = None
        self.channel.reset()
        self.operator.reset(self._home_swivel())
        for side in (self.rig.master, self.rig.slave):
            side.ft.reset()
        for layer in self.safety:
            layer.reset()
        self.telemetry.clear()
        self.controllers = self._make_controllers(self.law, self.params)
        self.passivity.reset()
        self.passivity.attach(self.controllers)
        self.energy_telemetry.clear()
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
        self.guard.reset()
        self.watchdog.reset(self.total_ticks)
        self.rig.apply_environment(self.env)
        self._hold_at_rest()
        if self.head is not None:
            self.head.reset()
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

    # -- what the journal and the watchdog hold --------------------------------------------------
    @property
    def inputs(self) -> list[dict[str, Any]]:
        """The newest applied inputs (at most `MAX_INPUT_LOG`): {"tick", "kind", "data"}
        (`InputJournal`)."""
        return list(self.journal.entries)

    @property
    def recorder(self) -> Recorder | None:
        """The recorder of the recording in progress, or None."""
        return self.journal.recorder

    @property
    def driver(self) -> str | None:
        """Who drives the operator (holds the control lock), if anyone."""
        return self.watchdog.driver

    @property
    def operator_state(self) -> str:
        """The operator watchdog's state: active, frozen or damped."""
        return self.watchdog.state

    def _log(self, kind: str, data: dict[str, Any]) -> None:
        """Log an applied input (call with the lock held)."""
        self.journal.log(self.total_ticks, kind, data)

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
        speed = goal_speed(max_speed, ramp_time)
        # (The compiled engine's C hand target has the fixed MAX_TARGET_SPEED cap: while a
        # slower goal is in force its batches take the Python tick, `CompiledEngine.supported`.)
        p, q, sw = hand_position(position), unit_quaternion(wxyz), swivel_angle(swivel)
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
        self.watchdog.input(self.total_ticks)

    def set_control(self, law: str | None = None, params: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Switch law and/or change parameters; validated first (ParameterError /
        UnknownNameError: nothing changes), then applied and blended in over BLEND_TIME; a
        law switch also re-aligns the slave. Parameters not given keep their value (or the
        new law's default)."""
        new_law = registry.load(law) if law is not None and law != self.law.name else self.law
        base = self.params if new_law is self.law else None
        new_params = new_law.validate(params, base)
        tool = passivity_tools.validate(new_law.name, {}, self.passivity.settings)  # wave needs P-F
        out = {"law": new_law.name, "params": {k: v.tolist() for k, v in new_params.items()}}
        with self.lock:
            switched = new_law is not self.law
            self._blend_from = self.controllers
            for c in self.controllers:
                c.port = None  # the blended-out pair is not metered
            self._blend_left = round(BLEND_TIME / DT)
            self.law, self.params = new_law, new_params
            self.controllers = self._make_controllers(new_law, new_params)
            if switched:
                self.passivity.configure(new_law.name, tool)
            self.passivity.attach(self.controllers)
            if switched:
                self._start_alignment()
            self._log("control", out)
        self._emit("control", out)
        return out

    def set_environment(self, **changes: Any) -> Environment:
        """Change remote-site options (fields of `Environment`)."""
        env = environment_with(self.env, changes)
        self.rig.check_environment(env)
        env.wall_x = float(env.wall_x)
        with self.lock:
            self.env = env
            self.rig.apply_environment(env)
            self._log("environment", env.__dict__.copy())
        self._emit("environment", env.__dict__.copy())
        return env

    def set_operator_target(
        self, position: Array, wxyz: Array, velocity: Array, angular_velocity: Array, swivel: float = 0.0
    ) -> None:
        """Drive the operator target directly (scripts): pose, velocity [m/s], angular
        velocity [rad/s], swivel [rad]. No smoothing; the per-tick jump cap still applies
        through the safety layer's speed limits."""
        p, q = hand_position(position), unit_quaternion(wxyz)
        v = finite_array("velocity", velocity, 3)
        w = finite_array("angular_velocity", angular_velocity, 3)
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

    def set_operator_script(self, rows: Array | None) -> None:
        """Drive the operator target along `rows` (n, telesar.sim.script.WIDTH): row i is the
        target of the i-th next tick, as `Operator.set_target` sets it (telesar.sim.script);
        after the last row the target stays there. Not logged as inputs. None: no script."""
        with self.lock:
            self._script = None if rows is None else OperatorScript(self.total_ticks, rows)

    def estop(self, source: str = "api") -> None:
        """Emergency stop: latched until `reset`; torques to damping only."""
        with self.lock:
            if not self.estopped:
                self.estopped = True
                self._command_head()  # the head brakes now, not at its next period
                self._log("estop", {"source": source})
                self.journal.event(self.total_ticks, "estop", source)
        self._emit("estop", {"source": source})

    def attach_driver(self, name: str) -> None:
        """A client now drives the operator (the operator watchdog watches its inputs)."""
        with self.lock:
            self.watchdog.attach(name, self.total_ticks)
        self._emit("driver", {"driver": name})

    def detach_driver(self) -> None:
        """The driving client left: the master holds at once (target frozen)."""
        with self.lock:
            if not self.watchdog.detach():
                return
            self._freeze_operator()
        self._emit("driver", {"driver": None})

    def _freeze_operator(self) -> None:
        """Hold the target where it is; damping follows after another timeout."""
        self.watchdog.freeze(self.total_ticks)
        self._operator_frozen()

    def _operator_frozen(self) -> None:
        self.operator.freeze()
        self._log("freeze", {})
        self._emit("operator_state", {"state": "frozen"})

    def _operator_damped(self) -> None:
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
        elif kind == "network":
            self.set_network(data)
        elif kind == "passivity":
            self.set_passivity(data)
        elif kind == "reset":
            self.reset()
        elif kind == "head":
            self.set_head(**{k: v for k, v in data.items() if k in ("yaw", "pitch", "baseline", "seq")})
        elif kind == "freeze":
            with self.lock:
                if self.watchdog.state == "active":
                    self._freeze_operator()
        elif kind == "damp":
            with self.lock:
                if self.watchdog.state != "damped":
                    self.watchdog.damp()
                    self._operator_damped()
        else:
            raise ParameterError(
                "kind",
                f"unknown input kind {kind!r}",
                "goal, target, control, environment, estop, reset, freeze, damp, network, passivity, head",
            )

    # -- the head (issue 9: telesar.sim.head) ---------------------------------------------------
    def set_head(
        self,
        yaw: object = None,
        pitch: object = None,
        wxyz: object = None,
        baseline: object = None,
        seq: object = None,
    ) -> dict[str, Any]:
        """The operator's head orientation (wxyz, or yaw / pitch [rad]; roll is dropped) and/or
        the camera baseline [m]; refused (StateError) under e-stop or fault."""
        if self.head is None:
            raise StateError(f"scenario {self.rig.scenario!r} has no robot head")
        data = validate_input(yaw, pitch, wxyz, baseline, seq)
        with self.lock:
            self.head.apply(data, self.estopped or self.fault is not None)
            self._log("head", data)
        self._emit("head", data)
        return data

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
            # The master's pose is finite (`StateGuard`): the unchecked entry of `solve`.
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
            self._advance(n)

    # -- the head (issue 9): its servo is in the MJCF, so either engine steps it; its rate
    # command is part of the tick (`_tick`, the compiled tick: engine/csrc/ts_head.c), set
    # at the ticks whose total_ticks is a multiple of HEAD_PERIOD, after their due inputs.
    def _command_head(self) -> None:
        """Set the head servo's rate for the next period (call with the lock held): at a
        command boundary, and at once on an e-stop (the brake)."""
        if self.head is not None:
            self.head.command(HEAD_PERIOD, self.estopped or self.fault is not None, DT)

    def _advance(self, n: int) -> None:
        # -- engine dispatch (issue 7): the compiled engine runs the same tick in C.
        if self._engine is not None:
            from telesar.engine.batch import step_many

            step_many([self], n)
            return
        for _ in range(n):
            self._tick()

    def schedule(self, inputs: list[dict[str, Any]]) -> None:
        """Apply logged inputs ({"tick", "kind", "data"}) when `total_ticks` reaches their
        tick: a recording played back in real time shows the recorded run."""
        with self.lock:
            self.journal.schedule(inputs)

    def _tick(self) -> None:
        for msg in self.journal.due(self.total_ticks):
            self.apply_input(msg["kind"], msg["data"])
        rig = self.rig
        ms, ss = rig.master, rig.slave
        for state in self.watchdog.check(self.total_ticks):
            if state == "frozen":
                self._operator_frozen()
            else:
                self._operator_damped()
        if self.total_ticks % HEAD_PERIOD == 0:
            self._command_head()
        if self._script is not None:
            self._script.apply(self.operator, self.total_ticks)
        self.operator.advance()
        mm, sm = self._measure(ms), self._measure(ss)
        self._update_swivel(mm)
        mt, st = mm.task, sm.task
        from_master = ChannelFrame(TaskPose(mt.x, mt.R), mt.xd, mm.f_ext, self.theta3, self.theta3d)
        from_slave = ChannelFrame(TaskPose(st.x, st.R), st.xd, sm.f_ext)
        from_master, from_slave = self.passivity.outgoing(from_master, from_slave)
        to_master, to_slave = self.channel.exchange(from_master, from_slave)
        engaged = not (self.aligner.active or self.estopped or self.fault is not None)
        to_master, to_slave = self.passivity.incoming(mm, sm, to_master, to_slave, engaged)
        if self.aligner.active:
            # Align before tracking: the slave walks to the master; the master is decoupled
            # (it sees itself, with no force), so the operator is not pulled.
            to_slave = self.aligner.slave_frame(to_slave)
            to_master = ChannelFrame(from_master.pose, from_master.xd, -mm.f_ext)
        if self.estopped or self.fault is not None:
            tau_m, tau_s = safe_torque(ms, mm), safe_torque(ss, sm)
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
            if self.watchdog.state == "damped":
                tau_m = tau_m - HOLD_DAMPING * ms.model.tau_max * mm.qd
            if not commands_finite(tau_m, tau_s):
                self._trip("non-finite torque command")
                tau_m, tau_s = safe_torque(ms, mm), safe_torque(ss, sm)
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
        for broken in self.guard.check():
            self._trip(broken)
        runaway = None if self.head is None else self.head.check()
        if runaway:
            self._trip(runaway)
        if self.fault is None and not self.estopped:
            for layer, m in ((sm_layer, mm), (ss_layer, sm)):
                reason = layer.check(m.q, m.qd)
                if reason:
                    self._trip(reason)
        self.tick += 1
        self.total_ticks += 1
        self._row.write(
            self.tick * DT, mm, sm, self.tau_m, self.tau_s, self.operator, self.theta3, self.phi_measured
        )
        self.passivity.close_tick()
        self._record_energy()
        if self.journal.recorder is not None and self.total_ticks % self.config.record_every == 0:
            self.journal.state(self.total_ticks, self.record_sample())

    def _trip(self, reason: str) -> None:
        if self.fault is None:
            self.fault = reason
            self.journal.event(self.total_ticks, "fault", reason)
            self._emit("fault", {"reason": reason})

    def require_not_faulted(self) -> None:
        """StateError if a watchdog has faulted the session (stepping it is pointless until
        reset)."""
        if self.status == "faulted":
            raise StateError(f"session is faulted: {self.fault}")

    # The old name, which sim/runner.py still calls (its owner renames the call).
    require_manual = require_not_faulted

    # -- recording -----------------------------------------------------------------------------
    def record_state(self) -> dict[str, Any]:
        """The state as a recording stores it (JSON-ready; `telesar.sim.recorded`)."""
        return recorded.sample(self, bodies=False).payload()

    def record_sample(self) -> recorded.StateSample:
        """The raw numbers of the state a recording stores now (copies, cheap: the recorder
        encodes them off the stepping thread; call with the lock held)."""
        return recorded.sample(self)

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

    def start_recording(self, open_recorder: Callable[[dict[str, Any]], R]) -> R:
        """Start recording: `open_recorder(header)` opens the recorder (an MCAP file written
        by a thread of its own: `telesar.recording.queued.start_recording`) with the header
        {"session": the configuration, "start_tick", "law", "snapshot": the state captured
        now, a `telesar.sim.state_io.SavedState` whose `encode()` gives the `save_state()`
        blob}; it then gets the state now and every input and state from here, so `telesar
        replay` re-runs just the recording from the snapshot. StateError (and
        `open_recorder` is not called) if the session records already.

        Under the lock only copies are made (the state's raw arrays and bytes; issue 12:
        no request holds a session lock for long): `open_recorder` must do no I/O and leave
        the snapshot's encoding to its writer."""
        from telesar.sim import state_io

        with self.lock:
            self.journal.check_recordable()
            header = {
                "session": config_to_dict(self.config),
                "start_tick": self.total_ticks,
                "law": self.law.name,
                "snapshot": state_io.capture(self),
            }
            rec = open_recorder(header)
            return self.journal.attach(rec, self.total_ticks, self.record_sample())

    @property
    def recording_path(self) -> str | None:
        """Where the recording in progress goes, or None."""
        rec = self.journal.recorder
        return None if rec is None or getattr(rec, "closed", False) else str(rec.path)

    def stop_recording(self) -> Recorder | None:
        """Stop and close the recording in progress; returns its recorder (or None)."""
        with self.lock:
            rec = self.journal.detach()
        if rec is not None:
            rec.close()
        return rec

    # -- outputs (each takes the lock: callers never need it) ---------------------------------
    def control_state(self) -> dict[str, Any]:
        """The law and parameters in effect: {"law", "params": {name: list}}."""
        with self.lock:
            return {"law": self.law.name, "params": {k: v.tolist() for k, v in self.params.items()}}

    def operator_goal(self) -> dict[str, Any]:
        """The operator's goal (from REST, a stream or the viewer): position [m] and wxyz in
        the operator's shoulder frame, swivel [rad]."""
        with self.lock:
            op = self.operator
            return {
                "position": np.asarray(op.goal_p, float).tolist(),
                "wxyz": mat_to_quat(op.goal_R).tolist(),
                "swivel": float(op.goal_swivel),
            }

    def telemetry_window(self, rows: int | None = None, stride: int = 1) -> dict[str, Array]:
        """The most recent `rows` telemetry rows (all stored if None), oldest first; every
        `stride`-th of them, ending at the newest (only those are copied)."""
        with self.lock:
            return self.telemetry.window(rows, stride)

    def telemetry_since(self, seen: int, most: int) -> tuple[int, dict[str, Array] | None]:
        """Telemetry rows written after the first `seen` (at most the newest `most`):
        (rows written so far, the new rows or None). A count below `seen` means the
        session was reset; the rows are then those since the reset."""
        with self.lock:
            tl = self.telemetry
            count = tl.count
            new = min(count - (seen if count >= seen else 0), tl.capacity, most)
            return count, tl.window(new) if new > 0 else None

    def geom_alphas(self) -> list[Array]:
        """Each world's geom opacities (`Rig.worlds` order; the environment changes them)."""
        with self.lock:
            return [w.model.geom_rgba[:, 3].copy() for w in self.rig.worlds]

    def eye_state(self) -> EyeState:
        """A copy of what the robot's eye images depend on (`telesar.sim.eyes`), to render
        off the lock; also the remote scene's geom colours (rgba) as of now."""
        with self.lock:
            w = self.rig.remote
            return EyeState.capture(w.model, w.data)

    def snapshot(self) -> Snapshot:
        """A consistent copy of the state (call from any thread)."""
        with self.lock:
            return self.build_snapshot(self.live())

    def live(self) -> Live:
        """What the ticks changed, copied from the Python objects (with the lock held)."""
        rig = self.rig
        return Live(
            tick=self.tick,
            total_ticks=self.total_ticks,
            q=(rig.master.binding.q(), rig.slave.binding.q()),
            qd=(rig.master.binding.qd(), rig.slave.binding.qd()),
            tau=(self.tau_m.copy(), self.tau_s.copy()),
            ft=(rig.master.ft.filter.y.copy(), rig.slave.ft.filter.y.copy()),
            op_p=self.operator.p.copy(),
            op_rot=self.operator.R.copy(),
            op_v=self.operator.v.copy(),
            swivel=float(self.operator.swivel),
            theta3=self.theta3,
            operator_q=None if self.operator_q is None else self.operator_q.copy(),
            saturated=self.saturated,
            aligning=self.aligner.active,
            bodies={w.scene: (w.data.xpos.copy(), w.data.xquat.copy()) for w in rig.worlds},
            head=None if self.head is None else self.head.snapshot(),
        )

    def _params_lists(self) -> dict[str, list[float]]:
        """The law's parameters as lists, kept while `self.params` is the same dict (a law
        or parameter change replaces it; readers take ~30 snapshots a second)."""
        kept = self._params_kept
        if kept is None or kept[0] is not self.params:
            kept = self._params_kept = (self.params, {k: v.tolist() for k, v in self.params.items()})
        return dict(kept[1])

    def _environment(self) -> Environment:
        """A copy of the environment, the same one while its fields are (snapshots are
        read-only; `copy.copy` of it cost a sixth of building one)."""
        fields = tuple(vars(self.env).values())
        kept = self._env_kept
        if kept is None or kept[0] != fields:
            kept = self._env_kept = (fields, copy.copy(self.env))
        return kept[1]

    def _goal_wxyz(self, goal_R: Array) -> Array:
        """mat_to_quat of the operator's goal orientation, kept while it is the same array
        (an input replaces it; readers take ~30 snapshots a second)."""
        kept = self._goal_quat
        if kept is None or kept[0] is not goal_R:
            kept = self._goal_quat = (goal_R, mat_to_quat(goal_R))
        return kept[1].copy()

    def derive(self, v: Live) -> Derived:
        """The arms' wrist poses, the tracking error and the target quaternion of `v`."""
        rig = self.rig
        arms, states = [], []
        for i, side in enumerate((rig.master, rig.slave)):
            q, qd = v.q[i], v.qd[i]
            wrist = side.model.wrist_arrays(q, qd)  # one forward pass: the pose and the task state
            states.append(side.task.pose_of(q, wrist))
            arms.append(ArmSnapshot(q, qd, v.tau[i], wrist[0], mat_to_quat(wrist[1])))
        error = rig.master.task_error(states[0], states[1])
        return Derived(arms[0], arms[1], error, mat_to_quat(v.op_rot), -v.ft[1])

    def build_snapshot(self, v: Live, derived: Derived | None = None) -> Snapshot:
        """The snapshot of `v` (and `derived`, `derive(v)` unless given) and the settings in
        force. Takes no lock: a runner calls it after copying `v` under its own (a setting
        changed in between shows one frame early)."""
        d = self.derive(v) if derived is None else derived
        if self.estopped:
            status = "estopped"
        elif self.fault is not None:
            status = "faulted"
        elif self.paused:
            status = "paused"
        else:
            status = "aligning" if v.aligning else "running"
        op = self.operator
        return Snapshot(
            t=v.tick * DT,
            tick=v.tick,
            status=status,
            fault=self.fault,
            law=self.law.name,
            params=self._params_lists(),
            master=d.master,
            slave=d.slave,
            F_o=v.ft[0],
            F_e=d.F_e,
            tracking_error=d.tracking_error,
            target_position=v.op_p,
            target_wxyz=d.target_wxyz,
            swivel=v.swivel,
            theta3=v.theta3,
            operator_q=v.operator_q,
            environment=self._environment(),
            bodies=v.bodies,
            saturated=v.saturated,
            operator_state=self.watchdog.state,
            driver=self.watchdog.driver,
            recording=self.recording_path,
            total_ticks=v.total_ticks,
            goal_position=op.goal_p.copy(),
            goal_wxyz=self._goal_wxyz(op.goal_R),
            goal_swivel=float(op.goal_swivel),
            network={"settings": self.channel.network.as_dict(), **(v.network or self.channel.stats())},
            passivity={**self.passivity.settings.as_dict(), **self.passivity.meter.as_dict()},
            head=v.head,
            target_speed=math.hypot(*v.op_v.tolist()),
        )

    # -- network and passivity (inputs, state, telemetry) ------------------------------------------
    def set_network(self, data: Mapping[str, Any]) -> dict[str, Any]:
        """Change the network (`telesar.sim.network.update_settings`: top-level fields for
        both directions, `to_slave` / `to_master` for one); applied to the frames sent from
        the next tick. ParameterError naming the field: nothing changes."""
        new = update_settings(self.channel.network, dict(data))
        out = new.as_dict()
        with self.lock:
            self.channel.set_network(new)
            self._log("network", out)
        self._emit("network", out)
        return out

    def set_passivity(self, data: Mapping[str, Any]) -> dict[str, Any]:
        """Select the passivity tool ("none", "meter", "tdpa", "wave") and the wave
        impedance; the meters restart from zero."""
        new = passivity_tools.validate(self.law.name, dict(data), self.passivity.settings)
        out = new.as_dict()
        with self.lock:
            self.passivity.configure(self.law.name, new)
            self.passivity.attach(self.controllers)
            self._log("passivity", out)
        self._emit("passivity", out)
        return out

    def network_state(self) -> dict[str, Any]:
        """Settings, and per direction the delay applied this tick [ms], packets sent, lost."""
        with self.lock:
            return {"settings": self.channel.network.as_dict(), **self.channel.stats()}

    def passivity_state(self) -> dict[str, Any]:
        """The tool, the wave impedance and the energy meters [J]."""
        with self.lock:
            return {**self.passivity.settings.as_dict(), **self.passivity.meter.as_dict()}

    def telemetry_with_energy(self, rows: int | None = None, stride: int = 1) -> dict[str, Array]:
        """`telemetry_window(rows, stride)` and the same rows of the network and energy
        telemetry (ENERGY_FIELDS), read under one lock."""
        with self.lock:
            main = self.telemetry_window(rows, stride)
            if self.energy_telemetry.count == self.telemetry.count:
                return {**main, **self.energy_telemetry.window(rows, stride)}
            # The two rings' rows are not one to one (both engines write both, so this is
            # a guard, not a case): NaN.
            n = len(main["t"])
            return {**main, **{k: np.full((n, 1), np.nan) for k in ENERGY_FIELDS}}

    def _record_energy(self) -> None:
        mt = self.passivity.meter
        ts, tm = self.channel.link_stats()
        tl = self.energy_telemetry
        tl.row[:] = (
            self.tick * DT,
            mt.e_in,
            mt.e_out,
            mt.generated,
            mt.w_m,
            mt.w_s,
            ts.age,
            tm.age,
            ts.lost,
            tm.lost,
        )
        tl.commit()


#: Telemetry of the network and the energy meters (one column each): t [s]; energy in at the
#: master port, out at the slave port, generated by the network [J]; the passivity
#: observers at master and slave [J]; the delay applied [ms] and the packets lost so far,
#: per direction.
ENERGY_FIELDS = dict.fromkeys(
    (
        "t_energy",
        "E_in_m",
        "E_out_s",
        "E_generated",
        "W_m",
        "W_s",
        "delay_to_slave_ms",
        "delay_to_master_ms",
        "lost_to_slave",
        "lost_to_master",
    ),
    1,
)


# -- engine selection (issue 7) ---------------------------------------------------------------
def _make_engine(session: Session) -> Any:
    """The compiled engine of a session (None for engine="python"); a clear error if the
    compiled engine was asked for and cannot load here."""
    name = session.config.engine
    if name not in ENGINES:
        raise ParameterError("engine", f"{name!r} is not an engine", " or ".join(ENGINES))
    if name == "python":
        return None
    from telesar.engine.library import EngineUnavailableError, unavailable_reason

    reason = unavailable_reason()
    if reason is not None:
        raise ParameterError("engine", reason, "python") from EngineUnavailableError(reason)
    return compiled_engine(session)


def compiled_engine(session: Session) -> Any:
    """A compiled engine over a session's objects (whatever its own engine: tests mirror a
    Python-engine session's state with one)."""
    from telesar.engine.compiled import CompiledEngine

    return CompiledEngine(session, hold_damping=HOLD_DAMPING, blend_time=BLEND_TIME)
