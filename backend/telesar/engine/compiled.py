"""The compiled engine of one session: its C state, built from the Session's objects
(long because it mirrors every piece of a Session's tick state into the C struct and back).

The Python objects of a Session (operator, sensors, safety layers, channel, aligner,
controllers, telemetry) stay the state that every reader and every input sees. Before each
C batch `sync_in` copies them into the C struct; after it `sync_out` writes the C state
back, so `snapshot()`, telemetry, recordings and inputs work unchanged, and a session can
switch engines between two ticks. The plant worlds are the Session's own MjData objects
(C gets their pointers); the controllers use their own nominal MjModel/MjData per arm,
built from the arm's MJCF (the file Pinocchio reads), never the plant's.

The slave head's rate command (every head period, after the tick's due inputs) and its
runaway check are in the C tick (csrc/ts_head.c, as sim/head.py `Head`), so a batch runs
over head command boundaries; the e-stop's immediate brake is an input (Python, between
batches), and `sync_in` / `sync_out` carry the head's target, rate and brake.

What stays in Python, at batch boundaries and exactly as `Session._tick` does it: inputs
scheduled for a tick (playback), the operator watchdog (freeze / damp transitions), writing
recorded states every `record_every` ticks, and formatting and reporting a fault. A batch
ends where one of these is due; a tick that trips a fault ends it too. A batch runs the
Python tick instead when the C tick would not compute what Python would: a controller
class it does not know (a future law) or a torque overridden on a controller object, or
safety limits changed in sim/safety.py (the C kernel has them as constants).

Copying all of it each batch costs ~15 us, so `sync_in` skips it when nothing but flags
changed since `sync_out` (the objects an input or a Python tick rebinds are the marks).

Noise: Python draws each batch's F/T and accelerometer noise from the session's rng, in the
order the Python tick draws it (master F/T 6, slave F/T 6, accelerometer 1, per tick), into
a buffer the C tick consumes; a batch that ends early rewinds the rng to what it used.

Channel: a ring of frames with one send index per tick; by default each side receives the
frame sent `delay_ticks` earlier (the first frame until the line has filled), as
sim/channel.py does. The ring can instead take, per tick and direction, the send index to
deliver from a buffer Python fills per batch (`CompiledEngine.set_delivery`: a jitter/loss
model), the index clamped to the frames still in the ring.

Network model (E7: jitter, loss, send rate, bursts, per-direction settings, live changes):
when the Python channel is not on its fixed delay line (`Channel.legacy` False), the C tick
runs its ring path (csrc/ts_network.c): a ring of `network.RING` frames per direction at
their send ticks, per tick the send tick each link's schedule delivers and the packet flags
(`_Direction.plan`, a pure function of the seed and the settings history), and the frame
delivered last held aside, so a frame held longer than the ring under heavy loss is still
delivered exactly. `sync_out` writes the channel's tick and counters back at once and the
frames lazily (`Channel._pull`: only when Python next reads them, e.g. a Python batch). On
the fixed delay line too, the C tick keeps the channel's tick and counters (the energy
telemetry rows' ages and losses are these).

Passivity (control/passivity.py): the tool, its meters, observers, wave memory and the
position-force command are a block of the C struct (csrc/ts_passivity.c runs them in the
tick: frames carry the sender's energy and wave variable, the ports sit in the law code);
`_passivity_in` / `_passivity_out` copy them both ways, and C writes the energy telemetry
rows too.
"""

from __future__ import annotations

import ctypes
import pickle
from collections.abc import Callable
from dataclasses import replace
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from telesar.control.base import DT, ChannelFrame
from telesar.control.force_feedback import ForceFeedbackMaster
from telesar.control.impedance import ImpedanceSide
from telesar.control.passivity import Meter
from telesar.control.position import PositionServoSlave
from telesar.control.symmetric import SymmetricMaster
from telesar.control.task import ArcTask, TaskPose, WristTask
from telesar.engine import arena, layout
from telesar.engine.library import load
from telesar.engine.nominal import NominalArm, set_payload
from telesar.kinematics import swivel as swivel_ik
from telesar.sim import head as head_mod
from telesar.sim import safety as safety_mod
from telesar.sim.channel import LinkStats
from telesar.sim.network import RING
from telesar.sim.snapshot import ArmSnapshot, Derived, Live, Snapshot

if TYPE_CHECKING:
    from telesar.sim.rig import Side
    from telesar.sim.session import Session

Array = np.ndarray
#: A channel model: (first send index, ticks) -> (ticks, 2) send indices to deliver.
Delivery = Callable[[int, int], Array]


def _np(field: Any) -> Array:
    """A numpy view of a ctypes array field (shares its memory)."""
    return np.ctypeslib.as_array(field)


def _views(struct: ctypes.Structure) -> dict[str, Array]:
    """numpy views of every numeric array field of a ctypes struct (made once: making a
    view costs microseconds, using one nanoseconds)."""
    out = {}
    fields: list[tuple[str, Any]] = list(struct._fields_)  # type: ignore[arg-type]
    for name, typ in fields:
        if issubclass(typ, ctypes.Array) and typ._type_ in (ctypes.c_double, ctypes.c_int64):
            out[name] = _np(getattr(struct, name))
    return out


class CompiledEngine:
    """The C state of one Session and its synchronisation with the Session's objects."""

    def __init__(self, session: Session, hold_damping: float, blend_time: float) -> None:
        """`hold_damping` [s/rad] and `blend_time` [s]: the session's HOLD_DAMPING and
        BLEND_TIME (passed in: this module does not import the session's)."""
        self.lib = load()
        self.session = session
        rig = session.rig
        self.state = st = arena.struct(layout.SessionState)  # shared with a worker process
        self.ptr = ctypes.cast(ctypes.pointer(st), ctypes.c_void_p)
        self.nominal = [NominalArm(rig.master.model), NominalArm(rig.slave.model)]
        self.sv = _views(st)
        self.arms = (st.arm[0], st.arm[1])  # indexing st.arm makes a new wrapper each time
        self.av = [_views(st.arm[0]), _views(st.arm[1])]
        self._ctrl_src: tuple[Any, ...] | None = None
        self._blend_src: tuple[Any, ...] | None = None
        self._marks_out: tuple[Any, ...] | None = None  # `_marks` as sync_out left them
        for i, (side, layer) in enumerate(zip((rig.master, rig.slave), session.safety, strict=True)):
            self._fill_arm(st.arm[i], side, layer, self.nominal[i])
        st.nworlds = len(rig.worlds)
        if st.nworlds > 2:
            raise ValueError("the compiled engine steps at most two worlds")
        for w, world in enumerate(rig.worlds):
            if world.model.nq > layout.NQ or world.model.nv > layout.NQ:
                raise ValueError(f"{world.scene}: nq/nv above the engine's {layout.NQ}")
            st.wm[w], st.wd[w] = world.model._address, world.data._address
        op = session.operator
        st.op_omega, st.op_dt = op.omega, op.dt
        st.op_K, st.op_B, st.op_Kr, st.op_Br = op.hand.K, op.hand.B, op.hand.K_rot, op.hand.B_rot
        st.telesar = int(rig.scenario == "telesar")
        if st.telesar:
            g = swivel_ik.ArmGeometry.from_mjcf()
            sg = st.swivel
            sg.L1, sg.L2 = g.L1, g.L2
            _np(sg.Q0)[:] = g.Q0.ravel()
            _np(sg.q_min)[:], _np(sg.q_max)[:], _np(sg.q_home)[:] = g.q_min, g.q_max, g.q_home
        st.dt = DT
        st.hold_damping = hold_damping
        st.safe_damping = safety_mod.SAFE_DAMPING
        st.unstable_speed = safety_mod.UNSTABLE_SPEED
        st.blend_ticks = round(blend_time / DT)
        self._fill_head()
        # channel ring: the delay line plus the frame of this tick
        st.delay = session.channel.delay_ticks
        st.ring_cap = st.delay + 2
        self.ring = arena.zeros((2, st.ring_cap, layout.FRAME))
        st.ring = self.ring.ctypes.data
        self._deque_tail: tuple[Any, Any] | None = None  # the last frames sync_out appended
        self._deque_span = (0, 0)  # send indices [first, end) the Python channel holds
        self.delivery: Delivery | None = None
        self._deliver = np.zeros((0, 2), dtype=np.int64)
        self._bind_telemetry()
        self._bind_energy_telemetry()
        self._net_init()
        # Views of the struct used every batch, sliced once.
        sv, av = self.sv, self.av
        self._good_views = [  # StateGuard's last finite state per world
            (
                sv["good_q"][w * layout.NQ : w * layout.NQ + world.model.nq],
                sv["good_v"][w * layout.NQ : w * layout.NQ + world.model.nv],
            )
            for w, world in enumerate(rig.worlds)
        ]
        self._tau_views = [av[i]["tau"][: st.arm[i].nv] for i in range(2)]
        self._pinned_views = [av[i]["pinned"][: st.arm[i].nv] for i in range(2)]
        self._op_R33 = sv["op_R"].reshape(3, 3)
        self._sides = (rig.master, rig.slave)
        self._one = (ctypes.c_void_p * 1)(self.ptr.value)  # ts_run's argument for this session alone
        self.noise = np.zeros(0)
        self._noise_buf = np.zeros(0)
        self.per_tick_noise = 0

    # -- construction ----------------------------------------------------------------------
    def _bind_telemetry(self) -> None:
        """C writes telemetry rows straight into the ring buffer's array."""
        tl = self.session.telemetry
        buf = tl._buf
        if not (buf.flags.c_contiguous and buf.dtype == np.float64):
            raise ValueError("telemetry buffer must be a C-contiguous float64 array")
        buf = tl._buf = arena.shared(buf)  # a worker process writes the rows
        if self._row_width() != buf.shape[1]:
            raise ValueError(f"telemetry width {buf.shape[1]} != the engine's row {self._row_width()}")
        self._tel_buf = buf  # kept alive while C holds its address
        st = self.state
        st.tel_buf, st.tel_capacity, st.tel_width = buf.ctypes.data, buf.shape[0], buf.shape[1]

    def _fill_head(self) -> None:
        """The slave head's addresses and limits (sim/head.py); its controller state is
        synchronised with the Session's `Head` every batch."""
        st, head = self.state, self.session.head
        st.head_period = head_mod.PERIOD
        st.head_speed, st.head_accel = head_mod.SPEED_LIMIT, head_mod.ACCEL_LIMIT
        st.head_runaway = head_mod.RUNAWAY_SPEED
        st.has_head = int(head is not None)
        if head is None:
            return
        st.head_world = next(w for w, world in enumerate(self.session.rig.worlds) if world is head.world)
        sv = self.sv
        sv["head_dof"][:], sv["head_act"][:], sv["head_actadr"][:] = head.dof_adr, head.act_ids, head.act_adr

    def _fill_arm(self, a: layout.Arm, side: Side, layer: safety_mod.SafetyLayer, nom: NominalArm) -> None:
        nom.fill(a)
        task, n = side.task, side.model.nv
        if isinstance(task, WristTask):
            a.task_kind, a.dim = 0, 6
            a.nact = len(task.active)
            _np(a.active)[: a.nact] = task.active
            a.all_active = int(task._all_active)
            a.has_offset = int(task._offset)
            _np(a.offset)[:] = task.offset
        elif isinstance(task, ArcTask):
            a.task_kind, a.dim, a.nact, a.all_active = 1, 1, 1, 1
            a.active[0] = task.joint
            a.arc_joint, a.arc_gain = task.joint, task.gain
        else:
            raise ValueError(f"the compiled engine has no task {type(task).__name__}")
        ctx = side.ctx
        a.has_wire = int(ctx.wire_force is not None)
        if ctx.wire_force is not None:
            _np(a.wire_force)[:] = ctx.wire_force
        a.pd_joint = -1 if ctx.pd_joint is None else ctx.pd_joint
        b = side.binding
        a.pm, a.pd = b.world.model._address, b.world.data._address
        _np(a.qpos_adr)[:n] = b.qpos_adr
        _np(a.dof_adr)[:n] = b.dof_adr
        _np(a.act_id)[:n] = b.act_ids
        a.ft_force_adr, a.ft_torque_adr = int(b.ft_force_adr), int(b.ft_torque_adr)
        a.ft_site, a.wrist_site, a.ft_body = int(b.ft_site), int(b.wrist_site), int(b.ft_body)
        a.wire_body = int(np.asarray(b.wire_body).reshape(-1)[0])
        a.calib_mass = b.calibration.mass
        _np(a.calib_com)[:] = b.calibration.com_local
        _np(a.gravity)[:] = b.gravity
        if side.wire is not None:
            _np(a.wire_wrench)[:] = side.wire
        _np(a.enc_res)[:n] = side.encoders.resolution
        a.ft_alpha = side.ft.filter.alpha
        lim = layer.limits
        _np(a.s_lo)[:n] = lim.q_min + safety_mod.WALL_MARGIN
        _np(a.s_hi)[:n] = lim.q_max - safety_mod.WALL_MARGIN
        _np(a.s_vmax)[:n] = lim.speed
        _np(a.s_k)[:n] = layer.k_wall
        _np(a.s_d)[:n] = layer.d_wall
        _np(a.s_dv)[:n] = layer.d_speed
        _np(a.tau_max)[:n] = lim.tau

    def _row_width(self) -> int:
        a, b = self.state.arm[0], self.state.arm[1]
        x_task = (1 if a.dim == 1 else 3) + (1 if b.dim == 1 else 3)
        return 1 + 3 * a.nv + 3 * b.nv + 12 + 24 + a.dim + b.dim + x_task + a.dim + 6 + 3

    # -- Python objects -> C -----------------------------------------------------------------
    def supported(self) -> str | None:
        """Why the next batch cannot run compiled (then Python ticks it), or None."""
        if (safety_mod.SATURATION_TIME, safety_mod.ENERGY_LIMIT) != _KERNEL_SAFETY:
            return "sim/safety.py's limits differ from the C kernel's (ts_safety.h)"
        reason = self._passivity_supported()
        if reason is not None:
            return reason
        for c in self.session.controllers + (self.session._blend_from or ()):
            if type(c) not in _CONTROLLERS:
                return f"the compiled engine has no controller {type(c).__name__}"
            if "torque" in vars(c):  # a torque replaced on the object (a test's fault injection)
                return "a controller's torque is overridden in Python"
        return None

    def _marks(self) -> tuple[Any, ...]:
        """Objects that every change of the Session's tick state outside `sync_out` rebinds:
        an input (goal, target, freeze: the operator's arrays; control: the controllers and
        the aligner's start; environment; reset: the watchdog's arrays) or a Python tick
        (the torques, the F/T readings)."""
        s = self.session
        op, m, sl = s.operator, s.rig.master.ft, s.rig.slave.ft
        return (  # the operator's first (_OPERATOR_MARKS), the rest after
            op.goal_p,
            op.p,
            op.v,
            op.w,
            op.R,
            s.controllers,
            s._blend_from,
            s.env,
            s.guard._watch,
            s.aligner._x0,
            s.tau_m,
            m.last_true,
            sl.last_true,
            m._noise,
            sl._noise,
        ) + self._passivity_marks()

    def sync_in(self, full: bool = False) -> None:
        """Copy the Session's state into the C struct: all of it unless nothing but the
        flags below changed since `sync_out` wrote it (see `_marks`)."""
        s, st = self.session, self.state
        st.estopped, st.faulted = int(s.estopped), int(s.fault is not None)
        st.damped = int(s.operator_state == "damped")
        st.op_engaged = int(s.operator.engaged)
        if s.head is not None:  # set by inputs, the e-stop's brake and Python ticks
            self._head_in(s.head)
        if s.telemetry._buf is not self._tel_buf:
            self._bind_telemetry()
        self._network_in()
        marks = self._marks_out
        if not full and marks is not None and s.total_ticks == st.total_ticks and s.tick == st.tick:
            now = self._marks()
            if all(a is b for a, b in zip(now[_OPERATOR_MARKS:], marks[_OPERATOR_MARKS:], strict=True)):
                if not all(a is b for a, b in zip(now, marks, strict=True)):
                    self._operator_in()  # only the operator changed (a goal or scripted target)
                    self._marks_out = self._marks()
                self._script_in()
                return
        self._marks_out = None
        rig = s.rig
        st.tick, st.total_ticks = s.tick, s.total_ticks
        for i, side in enumerate((rig.master, rig.slave)):
            a, av, ft, layer = self.arms[i], self.av[i], side.ft, s.safety[i]
            av["ft_y"][:] = ft.filter.y
            a.ft_primed = int(ft.filter.primed)
            av["ft_last_true"][:] = ft.last_true
            av["ft_noise"][:] = ft.noise
            a.ft_noisy = int(ft._noisy)
            self._pinned_views[i][:] = layer.pinned
            a.saturated, a.s_tick = int(layer.saturated), layer._tick
        mass = rig.weight_mass if (s.env.forearm_weight and rig.weight_body >= 0) else 0.0
        if self.arms[1].payload_mass != mass:
            set_payload(self.arms[1], mass)
        if s.controllers is not self._ctrl_src:
            self._ctrl(st.ctrl, s.controllers)
            self._ctrl_src = s.controllers
        st.blending = int(s._blend_from is not None)
        if s._blend_from is not None and s._blend_from is not self._blend_src:
            self._ctrl(st.blend_from, s._blend_from)
            self._blend_src = s._blend_from
        st.blend_left = s._blend_left
        for (*_, gq, gv), (vq, vv) in zip(s.guard._watch, self._good_views, strict=True):
            vq[:] = gq
            vv[:] = gv
        self._operator_in()
        acc = s.accelerometer
        st.acc_g, st.acc_bias, st.acc_noise = acc.g, acc.bias, acc.noise_std
        st.has_theta3 = int(s.theta3 is not None)
        st.theta3 = s.theta3 if s.theta3 is not None else 0.0
        st.has_theta3_prev = int(s._theta3_prev is not None)
        st.theta3_prev = s._theta3_prev if s._theta3_prev is not None else 0.0
        st.theta3d, st.phi_measured = s.theta3d, s.phi_measured
        st.has_operator_q = int(s._operator_q is not None)
        if s._operator_q is not None:
            self.sv["operator_q"][:] = s._operator_q
        al = s.aligner
        st.align_active, st.align_duration, st.align_elapsed = int(al.active), al.duration, al.elapsed
        if al._x0 is not None:
            self.sv["align_x0"][: len(al._x0)] = al._x0
        st.align_has_R0 = int(al._R0 is not None)
        if al._R0 is not None:
            self.sv["align_R0"][:] = al._R0.ravel()
        st.tel_count = s.telemetry.count
        self._channel_in()
        self._passivity_in()
        st.saturated = int(s.saturated)
        self._script_in()

    def _script_in(self) -> None:
        """Point the C tick at the session's operator script from this tick on (sim/script.py)."""
        st, script = self.state, self.session._script
        i = 0 if script is None else st.total_ticks - script.first
        if script is None or not 0 <= i < len(script.rows):
            st.script, st.script_rows = None, 0
            return
        script.rows = rows = arena.shared(script.rows)
        st.script = rows.ctypes.data + i * rows.strides[0]
        st.script_rows = len(script.rows) - i

    def _script_out(self) -> None:
        """After a batch that ran scripted targets: the goal at the target, as set_target
        leaves it; a script whose ticks are all done is dropped."""
        s, st = self.session, self.state
        op = s.operator
        op.goal_p, op.goal_R, op.goal_swivel = op.p.copy(), op.R.copy(), op.swivel
        op.scripted = True
        if s._script is not None and st.total_ticks >= s._script.end:
            s._script = None

    def _head_in(self, head: head_mod.Head) -> None:
        st, sv = self.state, self.sv
        sv["head_target"][:] = head.target
        sv["head_velocity"][:] = head.velocity
        st.head_holding = int(head.hold is not None)
        if head.hold is not None:
            sv["head_hold"][:] = head.hold

    def _operator_in(self) -> None:
        op, st, sv = self.session.operator, self.state, self.sv
        sv["op_goal_p"][:] = op.goal_p
        sv["op_goal_R"][:] = op.goal_R.ravel()
        st.op_goal_swivel = op.goal_swivel
        sv["op_p"][:], sv["op_R"][:] = op.p, op.R.ravel()
        sv["op_v"][:], sv["op_w"][:] = op.v, op.w
        st.op_swivel, st.op_swivel_rate = op.swivel, op.swivel_rate
        sv["op_wrench"][:] = op.wrench
        st.op_scripted, st.op_engaged = int(op.scripted), int(op.engaged)
        st.op_max_speed = op.max_speed

    def _ctrl(self, out: Any, controllers: tuple[Any, Any]) -> None:
        for i, c in enumerate(controllers):
            o = out[i]
            o.law = _CONTROLLERS[type(c)]
            for name in ("M", "B", "K", "Kp", "Kv"):
                if name in c.params:
                    v = c.selected(name)
                    _np(getattr(o, name))[: len(v)] = v
            o.Kf = float(c.params["Kf"][0]) if "Kf" in c.params else 0.0
            kp3, kd3 = c._roll_gains if c._roll_gains is not None else (0.0, 0.0)
            o.Kp3, o.Kd3 = kp3, kd3

    def _channel_in(self) -> None:
        """Take the Python channel's frames unless they are the ones sync_out left there."""
        st, ch = self.state, self.session.channel
        if not ch.legacy:  # the network model's ring: `_network_in`
            return
        dq_s, dq_m = ch._to_slave, ch._to_master
        tail = (dq_s[-1], dq_m[-1]) if dq_s and dq_m else None
        if self._deque_tail is not None and tail is not None and tail[0] is self._deque_tail[0]:
            return
        if self._deque_tail is None and tail is None and st.sent == 0:
            return
        # Foreign frames (a reset, another engine): the line as Python holds it.
        st.sent = len(dq_s)
        for i, (fs, fm) in enumerate(zip(dq_s, dq_m, strict=True)):
            self._frame_in(self.ring[0, i % st.ring_cap], fs)
            self._frame_in(self.ring[1, i % st.ring_cap], fm)
        self._deque_tail = tail
        self._deque_span = (0, st.sent)

    @staticmethod
    def _frame_in(f: Array, frame: ChannelFrame) -> None:
        L = layout
        f[:] = 0.0
        x = np.asarray(frame.pose.x)
        f[L.F_X : L.F_X + len(x)] = x
        if frame.pose.R is not None:
            f[L.F_R : L.F_R + 9] = np.asarray(frame.pose.R).ravel()
            f[L.F_HAS_R] = 1.0
        f[L.F_XD : L.F_XD + len(frame.xd)] = frame.xd
        f[L.F_FORCE : L.F_FORCE + len(frame.force)] = frame.force
        if frame.theta3 is not None:
            f[L.F_TH3], f[L.F_HAS_TH3] = frame.theta3, 1.0
        f[L.F_TH3D] = frame.theta3d or 0.0
        if frame.energy is not None:  # passivity: TDPA's energy, the wave variable
            f[L.F_ENERGY], f[L.F_HAS_ENERGY] = frame.energy, 1.0
        if frame.wave is not None:
            f[L.F_WAVE : L.F_WAVE + len(frame.wave)] = frame.wave
            f[L.F_HAS_WAVE] = 1.0

    # -- C -> Python objects -----------------------------------------------------------------
    def sync_out(self) -> None:
        s, st = self.session, self.state
        s.tick, s.total_ticks = st.tick, st.total_ticks
        for i, side in enumerate(self._sides):
            a, av, ft, layer = self.arms[i], self.av[i], side.ft, s.safety[i]
            ft.filter.y[:] = av["ft_y"]
            ft.filter.primed = bool(a.ft_primed)
            ft.last_true = av["ft_last_true"].copy()
            layer.pinned[:] = self._pinned_views[i]
            layer.saturated, layer._tick = bool(a.saturated), a.s_tick
        s.tau_m = self._tau_views[0].copy()
        s.tau_s = self._tau_views[1].copy()
        s.saturated = bool(st.saturated)
        s._blend_left = st.blend_left
        if not st.blending:
            s._blend_from = None
        for (*_, gq, gv), (vq, vv) in zip(s.guard._watch, self._good_views, strict=True):
            gq[:] = vq
            gv[:] = vv
        op, sv = s.operator, self.sv
        op.p, op.R = sv["op_p"].copy(), self._op_R33.copy()
        op.v, op.w = sv["op_v"].copy(), sv["op_w"].copy()
        op.swivel, op.swivel_rate = st.op_swivel, st.op_swivel_rate
        op.wrench = sv["op_wrench"].copy()
        if st.script and st.ticks_done:
            self._script_out()
        s.theta3 = st.theta3 if st.has_theta3 else None
        s._theta3_prev = st.theta3_prev if st.has_theta3_prev else None
        s.theta3d, s.phi_measured = st.theta3d, st.phi_measured
        if st.has_operator_q:
            q = sv["operator_q"].copy()
            s._operator_q = tuple(q.tolist())
            s.operator_q = q
        al = s.aligner
        al.active, al.elapsed = bool(st.align_active), st.align_elapsed
        if s.head is not None:
            h = s.head
            h.target, h.velocity = sv["head_target"].copy(), sv["head_velocity"].copy()
            h.hold = sv["head_hold"].copy() if st.head_holding else None
        tel = s.telemetry
        tel.count = count = st.tel_count
        if count:
            tel._row[:] = tel._buf[(count - 1) % tel.capacity]
        self._network_out()
        self._passivity_out()
        self._marks_out = self._marks()

    def _channel_out(self) -> None:
        """Mirror the C line into the Python channel (what Channel would hold now): the
        frames of send index [sent - min(sent, delay), sent), updated in place."""
        st, ch = self.state, self.session.channel
        dq_s, dq_m = ch._to_slave, ch._to_master
        if st.delay == 0:  # Channel holds nothing between two ticks
            dq_s.clear()
            dq_m.clear()
            self._deque_tail = None
            return
        first, end = st.sent - min(st.sent, st.delay), st.sent
        lo, hi = self._deque_span
        ours = self._deque_tail is not None and bool(dq_s) and dq_s[-1] is self._deque_tail[0]
        if not ours or first >= hi or first < lo:  # nothing to keep: the line anew
            dq_s.clear()
            dq_m.clear()
            lo = hi = first
        while lo < first:
            dq_s.popleft()
            dq_m.popleft()
            lo += 1
        ring, cap = self.ring, st.ring_cap
        for k in range(hi, end):
            dq_s.append(self._frame_out(ring[0, k % cap], self.arms[0]))
            dq_m.append(self._frame_out(ring[1, k % cap], self.arms[1]))
        self._deque_span = (first, end)
        self._deque_tail = (dq_s[-1], dq_m[-1]) if dq_s else None

    @staticmethod
    def _frame_out(f: Array, a: layout.Arm) -> ChannelFrame:
        L = layout
        nx = 1 if a.task_kind == 1 else 3
        R = f[L.F_R : L.F_R + 9].reshape(3, 3).copy() if f[L.F_HAS_R] else None
        th3 = float(f[L.F_TH3]) if f[L.F_HAS_TH3] else None
        return ChannelFrame(
            TaskPose(f[L.F_X : L.F_X + nx].copy(), R),
            f[L.F_XD : L.F_XD + a.dim].copy(),
            f[L.F_FORCE : L.F_FORCE + a.dim].copy(),
            th3,
            float(f[L.F_TH3D]),
            float(f[L.F_ENERGY]) if f[L.F_HAS_ENERGY] else None,
            f[L.F_WAVE : L.F_WAVE + a.dim].copy() if f[L.F_HAS_WAVE] else None,
        )

    # -- passivity (control/passivity.py, csrc/ts_passivity.c) ----------------------------
    def _bind_energy_telemetry(self) -> None:
        """C writes the energy telemetry rows (sim/session.py ENERGY_FIELDS: t, the meters,
        the channel's ages and losses) into its buffer."""
        tl = self.session.energy_telemetry
        buf = tl._buf
        if not (buf.flags.c_contiguous and buf.dtype == np.float64) or tuple(tl.fields) != _ENERGY_FIELDS:
            raise ValueError(
                f"energy telemetry must be a C-contiguous float64 array of the fields {_ENERGY_FIELDS}"
            )
        buf = tl._buf = arena.shared(buf)
        self._energy_buf = buf  # kept alive while C holds its address
        st = self.state
        st.pa_tel_buf, st.pa_tel_capacity, st.pa_tel_width = buf.ctypes.data, buf.shape[0], buf.shape[1]

    def _passivity_marks(self) -> tuple[Any, ...]:
        """What a change of the tool rebinds (configure, reset: a new meter)."""
        p = self.session.passivity
        return (p.meter, p.settings, self.session.energy_telemetry._buf)

    def _passivity_supported(self) -> str | None:
        s = self.session
        p = s.passivity
        if p.settings.tool not in _TOOLS:
            return f"the compiled engine has no passivity tool {p.settings.tool!r}"
        for c, own in zip(s.controllers, (p._master_port, p._slave_port), strict=True):
            if c.port is not None and c.port != own:
                return "a controller's passivity port is not the session's tool"
        if any(c.port is not None for c in s._blend_from or ()):
            return "a blended-out controller has a passivity port"
        return None

    def _passivity_in(self) -> None:
        """The tool, its meters, observers, wave memory and command into the C struct."""
        s, st, sv = self.session, self.state, self.sv
        p, mt = s.passivity, s.passivity.meter
        st.pa_tool, st.pa_pf, st.pa_wave_b = _TOOLS[p.settings.tool], int(p.position_force), p.settings.wave_b
        sv["pa_port"][:] = [int(c.port is not None) for c in s.controllers]
        st.pa_engaged = int(p._engaged)
        st.pa_e_in, st.pa_e_out, st.pa_generated = mt.e_in, mt.e_out, mt.generated
        st.pa_in_m, st.pa_out_m, st.pa_in_s, st.pa_out_s = mt.in_m, mt.out_m, mt.in_s, mt.out_s
        st.pa_w_m, st.pa_w_s, st.pa_dissipated = mt.w_m, mt.w_s, mt.dissipated
        st.pa_recv_m, st.pa_recv_s = p._recv_m, p._recv_s
        st.pa_has_wave_m, st.pa_has_wave_s = int(p._wave_m is not None), int(p._wave_s is not None)
        if p._wave_m is not None:
            sv["pa_wave_m"][: len(p._wave_m)] = p._wave_m
        if p._wave_s is not None:
            sv["pa_wave_s"][: len(p._wave_s)] = p._wave_s
        cmd = p._cmd
        st.pa_has_cmd = int(cmd is not None)
        if cmd is not None:
            sv["pa_cmd_x"][: len(cmd.x)] = cmd.x
            st.pa_cmd_has_R = int(cmd.R is not None)
            if cmd.R is not None:
                sv["pa_cmd_R"][:] = np.asarray(cmd.R).ravel()
        st.pa_has_drift = int(p._drift is not None)
        if p._drift is not None:
            sv["pa_drift"][: len(p._drift)] = p._drift
        if s.energy_telemetry._buf is not self._energy_buf:
            self._bind_energy_telemetry()
        st.pa_tel_count = s.energy_telemetry.count

    def _passivity_out(self) -> None:
        """The C tool's state back into the session's `Passivity` (its meter in place: the
        object is one of `_marks`) and the energy telemetry's row count."""
        s, st, sv = self.session, self.state, self.sv
        tl = s.energy_telemetry
        tl.count = count = st.pa_tel_count
        if count:
            tl._row[:] = tl._buf[(count - 1) % tl.capacity]
        p = s.passivity
        if not p.active:  # C leaves a tool that is off as it is
            return
        _meter_out(st, p.meter)
        p._recv_m, p._recv_s = st.pa_recv_m, st.pa_recv_s
        dm, ds = int(self.arms[0].dim), int(self.arms[1].dim)
        p._wave_m = sv["pa_wave_m"][:dm].copy() if st.pa_has_wave_m else None
        p._wave_s = sv["pa_wave_s"][:dm].copy() if st.pa_has_wave_s else None
        if st.pa_has_cmd:
            nx = 1 if self.arms[1].task_kind == 1 else 3
            R = sv["pa_cmd_R"].reshape(3, 3).copy() if st.pa_cmd_has_R else None
            p._cmd = TaskPose(sv["pa_cmd_x"][:nx].copy(), R)
        else:
            p._cmd = None
        p._drift = sv["pa_drift"][:ds].copy() if st.pa_has_drift else None
        p._engaged = bool(st.pa_engaged)

    # -- channel delivery ------------------------------------------------------------------
    def set_delivery(self, delivery: Delivery | None, max_delay: int) -> None:
        """Deliver, instead of the fixed delay, the frames a model chooses (jitter, loss):
        `delivery(first, n)` returns an int64 array (n, 2) of send indices, per tick from
        the tick with send index `first` (send index = the session's `tick` when the frame
        was sent), to the slave then to the master; an index is clamped to the frames sent
        and to the last `max_delay + 1` of them. None restores the fixed delay. The Python
        channel's mirror of the line keeps the fixed delay's frames. (On the fixed delay line
        only: the network model delivers through its own plan, `_net_plan`.)"""
        st = self.state
        cap = max(st.delay, max_delay) + 2
        if cap > st.ring_cap:  # keep the frames in flight at their send indices
            ring = arena.zeros((2, cap, layout.FRAME))
            for k in range(max(0, st.sent - st.ring_cap), st.sent):
                ring[:, k % cap] = self.ring[:, k % st.ring_cap]
            self.ring, st.ring, st.ring_cap = ring, ring.ctypes.data, cap
        self.delivery = delivery
        if delivery is None:
            st.deliver = None

    def _fill_delivery(self, n: int) -> None:
        if self.state.net_on:
            self._net_plan(n)
            return
        if self.delivery is None:
            self.state.deliver = None  # not a network model's plan left from before
            return
        st = self.state
        d = arena.shared(np.ascontiguousarray(self.delivery(st.sent, n), dtype=np.int64).reshape(n, 2))
        self._deliver = d
        st.deliver = d.ctypes.data

    # -- network model (see the module docstring) ------------------------------------------
    def _net_init(self) -> None:
        if layout.NET_RING != RING:
            raise ValueError(f"the engine's network ring {layout.NET_RING} != network.RING {RING}")
        st = self.state
        st.net_held_tick[0] = st.net_held_tick[1] = -1
        self._net_mark: tuple[int, ...] | None = None  # the channel as C last matched it
        self._net_refs: tuple[Any, ...] = ()  # the ring lists of that mark (kept alive)
        self._pull_from = 0  # send tick from which the Python rings lack C's frames
        self._last_at = 0  # ring index of the zero-delay line's last frames
        self._net_buf = self._net_codes = np.zeros((0, 2), dtype=np.int64)  # `_net_plan`'s
        self._net_ptrs = (0, 0)

    def _net_marks(self) -> tuple[int, ...]:
        ch = self.session.channel
        r0, r1 = ch._dirs[0].ring, ch._dirs[1].ring
        return (int(ch.legacy), ch.tick, ch.delay_ticks, id(r0), id(r1))

    def _network_in(self) -> None:
        """The Python channel's state into C where it changed since C left it (a Python
        tick, a live `set_network` leaving the fixed delay line, a reset, a restore)."""
        st, ch = self.state, self.session.channel
        mark = self._net_marks()
        if mark != self._net_mark:
            self._net_load(
                incremental=bool(st.net_on) and self._net_mark is not None and mark[3:] == self._net_mark[3:]
            )
            self._net_mark = self._net_marks()
            self._net_refs = (ch._dirs[0].ring, ch._dirs[1].ring)
        if ch._pull is None:  # the Python rings hold every frame sent so far
            self._pull_from = st.net_tick

    def _net_load(self, incremental: bool) -> None:
        st, ch = self.state, self.session.channel
        t = ch.tick
        for d, dirn in enumerate(ch._dirs):
            stats = dirn.stats
            st.net_sent[d], st.net_lost[d], st.net_age[d] = stats.sent, stats.lost, stats.age
        if ch.legacy:  # the fixed delay line (`_channel_in`), maybe anew after a reset
            if st.net_on or st.delay != ch.delay_ticks:
                st.net_on, st.deliver, st.delay = 0, None, ch.delay_ticks
                if st.ring_cap < st.delay + 2:
                    self._net_ring(st.delay + 2)
                self._deque_tail, st.sent = None, -1  # `_channel_in` takes the line as Python holds it
            st.net_tick = t
            self._channel_in()
            return
        first = st.net_tick if incremental and t >= st.net_tick else -1
        if not st.net_on:
            self._net_ring(RING)
            st.net_on, first = 1, -1
        for d, dirn in enumerate(ch._dirs):
            # Frames a later tick may deliver: newer than the one delivered last (the
            # schedule never goes back), and not older than the ring.
            lo = max(first, dirn._held_tick + 1, t - RING, 0)
            ring = dirn.ring
            for k in range(lo, t):
                f = ring[k % RING]
                if f is not None:
                    self._frame_in(self.ring[d, k % RING], f)
            st.net_held_tick[d] = dirn._held_tick
            if dirn._held is not None:
                self._frame_in(self.sv["net_held"][d * layout.FRAME : (d + 1) * layout.FRAME], dirn._held)
        st.net_tick = st.sent = t

    def _net_ring(self, cap: int) -> None:
        """A ring of `cap` frames per direction, keeping the frames of the last sent."""
        st = self.state
        ring = arena.zeros((2, cap, layout.FRAME))
        for k in range(max(0, st.sent - min(cap, st.ring_cap)), max(0, st.sent)):
            ring[:, k % cap] = self.ring[:, k % st.ring_cap]
        self.ring, st.ring, st.ring_cap = ring, ring.ctypes.data, cap

    def _net_plan(self, n: int) -> None:
        """The batch's delivery: per tick and direction the send tick of the frame delivered
        and the packet flags, as `_Direction.deliver` would use them."""
        st, ch = self.state, self.session.channel
        if len(self._net_buf) < n:  # rows 0..n-1 of buffers kept (a pointer costs ~1 us)
            self._net_buf = arena.empty((max(n, 2 * len(self._net_buf)), 2), np.int64)
            self._net_codes = arena.empty(self._net_buf.shape, np.int64)
            self._net_ptrs = (self._net_buf.ctypes.data, self._net_codes.ctypes.data)
        buf, codes, t = self._net_buf, self._net_codes, st.net_tick
        for d, dirn in enumerate(ch._dirs):
            buf[:n, d], codes[:n, d] = dirn.plan(t, n)
        st.deliver, st.net_code = self._net_ptrs

    def _network_out(self) -> None:
        """The channel's tick and counters now; the frames when Python next reads them
        (`Channel._pull`)."""
        st, ch = self.state, self.session.channel
        ch.tick = st.net_tick
        sv = self.sv
        for stats, sent, lost, age in zip(
            (ch._dirs[0].stats, ch._dirs[1].stats),
            sv["net_sent"].tolist(),
            sv["net_lost"].tolist(),
            sv["net_age"].tolist(),
            strict=True,
        ):
            stats.sent, stats.lost, stats.age = sent, lost, age
        if st.net_on:
            ch._pull = self._net_pull
        else:
            self._channel_out()
            if st.delay == 0 and st.sent > 0:  # `Channel._last`, if a network comes on
                self._last_at = (st.sent - 1) % st.ring_cap  # (a full sync_in rewinds `sent`)
                ch._pull = self._net_pull
        self._net_mark = self._net_marks()
        self._net_refs = (ch._dirs[0].ring, ch._dirs[1].ring)

    def _net_pull(self) -> None:
        """Write the frames C holds into the Python channel: on the ring, those a later tick
        may deliver (sent since the last pull, newer than the one delivered last) and the
        frame delivered last; on the zero-delay line, the last frames sent."""
        st, ch = self.state, self.session.channel
        if not st.net_on:
            i = self._last_at
            ch._last = (
                self._frame_out(self.ring[0, i], self.arms[0]),
                self._frame_out(self.ring[1, i], self.arms[1]),
            )
            return
        t, held = st.net_tick, self.sv["net_held"]
        for d, dirn in enumerate(ch._dirs):
            a, h = self.arms[d], int(st.net_held_tick[d])
            for k in range(max(self._pull_from, h + 1, t - RING, 0), t):
                dirn.ring[k % RING] = self._frame_out(self.ring[d, k % RING], a)
            dirn._held_tick = h
            if h >= 0:
                dirn._held = self._frame_out(held[d * layout.FRAME : (d + 1) * layout.FRAME], a)
        self._pull_from = t

    def network_state(self) -> bytes:
        """The Python channel without the frames C holds (the ring, the frame held, the
        fixed delay line: `network_restore` and `sync_out` bring them back from C): its
        settings and link histories, tick, counters and schedule caches."""
        ch = self.session.channel
        skip = ("_pull", "_last", "_to_slave", "_to_master", "_dirs")
        dirs = []
        for dirn in ch._dirs:
            part = {k: v for k, v in dirn.__dict__.items() if k not in ("ring", "_held", "link")}
            link = {k: v for k, v in dirn.link.__dict__.items() if k != "_blocks"}  # a cache of draws
            dirs.append((part, link))
        return pickle.dumps(({k: v for k, v in ch.__dict__.items() if k not in skip}, dirs))

    def network_restore(self, blob: bytes) -> None:
        """Put a `network_state` into the Python channel (before `sync_out`), after the C
        struct and ring were restored; the ring's size is in the struct."""
        from telesar import safe_pickle  # admits only telesar and numpy classes

        ch, st = self.session.channel, self.state
        state, dirs = safe_pickle.loads(blob)
        ch.__dict__.update(state)
        ch._pull = ch._last = None
        ch._to_slave.clear()
        ch._to_master.clear()
        for dirn, (part, link) in zip(ch._dirs, dirs, strict=True):
            dirn.__dict__.update(part)
            dirn.link.__dict__.update(link)
            dirn.link._blocks = {}
            dirn.ring, dirn._held = [None] * RING, None
        self._pull_from = 0
        self._net_mark = None
        self._bind_energy_telemetry()
        st.net_code = None

    # -- noise ----------------------------------------------------------------------------
    def draw_noise(self, n: int) -> None:
        st = self.state
        per = (
            6 * self.arms[0].ft_noisy
            + 6 * self.arms[1].ft_noisy
            + int(bool(st.telesar) and st.acc_noise > 0.0)
        )
        self.per_tick_noise = per
        self._rng_before = None
        st.noise_pos, st.noise_len = 0, per * n
        if per == 0:
            return
        rng = self.session.rng
        self._rng_before = rng.bit_generator.state
        if len(self._noise_buf) < per * n:  # kept and grown (in the region, for a worker process)
            self._noise_buf = arena.empty(max(per * n, 2 * len(self._noise_buf)))
        self.noise = rng.standard_normal(out=self._noise_buf[: per * n])
        st.noise = self.noise.ctypes.data

    def rewind_noise(self, done: int) -> None:
        """The batch ran `done` ticks of those drawn for: leave the rng where they left it."""
        if self._rng_before is None or done * self.per_tick_noise == self.state.noise_len:
            return
        rng = self.session.rng
        rng.bit_generator.state = self._rng_before
        if done:
            rng.standard_normal(done * self.per_tick_noise)

    # -- faults -----------------------------------------------------------------------------
    def trip_reason(self) -> str | None:
        st, s = self.state, self.session
        code = st.trip
        if code == layout.TRIP_NONE:
            return None
        sides = (s.rig.master, s.rig.slave)
        if code == layout.TRIP_TORQUE:
            return "non-finite torque command"
        if code == layout.TRIP_HEAD:
            return head_mod.runaway_reason(st.trip_joint, st.trip_value)
        if code == layout.TRIP_NONFINITE:
            return f"{s.rig.worlds[st.trip_arm].scene}: simulation became non-finite; restored the last finite state"
        if code == layout.TRIP_SPEED:
            side = sides[st.trip_arm]
            j = side.model.joint_names[st.trip_joint]
            return (
                f"{side.spec.name} {j}: joint speed {st.trip_value:.1f} rad/s > {st.unstable_speed:g} rad/s"
            )
        layer = s.safety[st.trip_arm]
        if code == layout.TRIP_PINNED:
            name = layer.arm.joint_names[st.trip_joint]
            return (
                f"{layer.arm.spec.name} {name}: torque pinned at its {layer.limits.tau[st.trip_joint]:g} "
                f"N m limit for > {safety_mod.SATURATION_TIME:g} s"
            )
        return f"{layer.arm.spec.name}: kinetic energy {st.trip_value:.1f} J > {safety_mod.ENERGY_LIMIT:g} J"


def _meter_out(st: layout.SessionState, mt: Meter) -> Meter:
    """The C struct's meters [J] into `mt` (returned)."""
    mt.e_in, mt.e_out, mt.generated = st.pa_e_in, st.pa_e_out, st.pa_generated
    mt.in_m, mt.out_m, mt.in_s, mt.out_s = st.pa_in_m, st.pa_out_m, st.pa_in_s, st.pa_out_s
    mt.w_m, mt.w_s, mt.dissipated = st.pa_w_m, st.pa_w_s, st.pa_dissipated
    return mt


#: The passivity tools as the C tick knows them (csrc/ts_passivity.h TS_PA_*).
_TOOLS = {"none": 0, "meter": 1, "tdpa": 2, "wave": 3}
#: sim/session.py ENERGY_FIELDS, the row ts_pa_close_tick writes.
_ENERGY_FIELDS = (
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
)


#: How many of `CompiledEngine._marks` are the operator's.
_OPERATOR_MARKS = 5

#: SATURATION_TIME [s] and ENERGY_LIMIT [J] as the C safety kernel has them (ts_safety.h).
_KERNEL_SAFETY = (1.0, 30.0)

_CONTROLLERS: dict[type, int] = {
    ImpedanceSide: layout.LAW_IDS["impedance"],
    SymmetricMaster: layout.LAW_IDS["symmetric"],
    PositionServoSlave: layout.LAW_IDS["symmetric"],  # the servo slave of both classical laws
    ForceFeedbackMaster: layout.LAW_IDS["force_feedback"],
}


#: The plant data a snapshot reads, per world: copied into buffers kept for the next copy
#: (read through indices), and `xpos`/`xquat` (the snapshot's bodies) into new arrays.
_KEPT = ("qpos", "qvel", "act", "qfrc_actuator", "cam_xpos", "cam_xmat")
_FRESH = ("xpos", "xquat")


class LiveCopy:
    """`Session.live()` of the state C left while a runner's window is open (the Python
    objects lag behind it), and what `Session.derive` computes of it, without changing
    either side: the C struct and the plant data it steps are copied, and the wrists'
    forward kinematics, the quaternions, the tracking error and the head's readings derived
    from the copy, in one GIL-free call that holds the runner's slot only for the `memcpy`s
    (`ts_snapshot_take`, csrc/ts_snapshot.c); here only views of its output are made."""

    def __init__(self, e: CompiledEngine) -> None:
        self.e = e
        s = e.session
        rig = s.rig
        self.shadow = type(e.state)()
        sh = self.shadow  # the network model's counters in the copy, per direction
        self._net_counts = (_np(sh.net_sent), _np(sh.net_lost), _np(sh.net_age))
        src = [ctypes.addressof(e.state)]
        dst = [ctypes.addressof(self.shadow)]
        size = [ctypes.sizeof(e.state)]
        self.kept: list[SimpleNamespace] = []
        self._fresh: list[tuple[int, np.ndarray]] = []  # (region, array of the live data)
        for w in rig.worlds:
            copies = {}
            for name in _KEPT + _FRESH:
                a = getattr(w.data, name)
                if name in _FRESH:
                    self._fresh.append((len(src), a))
                else:
                    copies[name] = np.empty_like(a)
                src.append(a.ctypes.data)
                dst.append(copies[name].ctypes.data if name in copies else 0)
                size.append(a.nbytes)
            self.kept.append(SimpleNamespace(**copies))
        n = len(src)
        self.n = n
        self.src = (ctypes.c_void_p * n)(*src)
        self.dst = (ctypes.c_void_p * n)(*dst)
        self.size = (ctypes.c_int64 * n)(*size)
        qpos = [w.data.qpos.ctypes.data for w in rig.worlds]
        spec = self.spec = layout.SnapSpec()
        spec.shadow = ctypes.addressof(self.shadow)
        # Forward kinematics on scratch data of each arm's nominal model (locked joints at
        # their angles): the tick's own nominal data is never touched by a reader.
        self._fk = []
        for i, (side, nominal) in enumerate(zip((rig.master, rig.slave), e.nominal, strict=True)):
            fk = mujoco.MjData(nominal.model)
            fk.qpos[:] = nominal.data.qpos
            self._fk.append(fk)
            spec.fk[i] = fk._address
            spec.arm_world[i] = qpos.index(side.binding._qpos.ctypes.data)
        for k, kept in enumerate(self.kept):
            for name in _KEPT:
                getattr(spec, name)[k] = getattr(kept, name).ctypes.data
        self.head = s.head
        if s.head is not None:
            h = s.head
            spec.has_head = 1
            spec.head_world = next(k for k, w in enumerate(rig.worlds) if w is h.world)
            spec.head_qpos[:], spec.head_dof[:] = h.qpos_adr, h.dof_adr
            spec.head_act[:], spec.head_cam[:] = h.act_adr, h.cam_ids
        self._spec_ref = ctypes.byref(spec)
        self._nv = (int(e.state.arm[0].nv), int(e.state.arm[1].nv))
        # One buffer per take: the snapshot's numbers (SN_SIZE), then the fresh arrays (the
        # bodies' poses); its views are cut with slices made here (a take runs at every
        # stream's rate, and making these per take was a third of its Python).
        L = layout
        self._cut = []
        for i, nv in enumerate(self._nv):
            b = L.SN_ARM_STRIDE * i
            self._cut.append(
                tuple(slice(b + o, b + o + m) for o, m in ((L.SN_Q, nv), (L.SN_QD, nv), (L.SN_TAU, nv)))
                + (slice(b + L.SN_P, b + L.SN_P + 3), slice(b + L.SN_WXYZ, b + L.SN_WXYZ + 4))
                + (slice(b + L.SN_FT, b + L.SN_FT + 6),)
            )
        self._fresh_at: list[tuple[int, slice, tuple[int, ...]]] = []  # (region, slice, shape)
        at = L.SN_SIZE
        for k, a in self._fresh:
            assert a.dtype == np.float64  # xpos, xquat
            self._fresh_at.append((k, slice(at, at + a.size), a.shape))
            at += a.size
        self._size = at
        self._scenes = [w.scene for w in rig.worlds]

    def take(self, copy: Any) -> tuple[Live, Derived] | None:
        """Copy and derive; `copy(n, src, dst, size, spec, out)` is the runner's
        `ts_snapshot_take` for this session's slot. None if the copy is not what
        `Session.live()` would give (a fault C has not reported yet, a scripted goal): the
        caller closes the window."""
        L = layout
        buf = np.empty(self._size)
        base = buf.ctypes.data
        fresh = []
        for k, sl, shape in self._fresh_at:
            self.dst[k] = base + 8 * sl.start
            fresh.append(buf[sl].reshape(shape))
        out = buf[: L.SN_SIZE]
        copy(self.n, self.src, self.dst, self.size, self._spec_ref, base)
        if out[L.SN_TRIP] or out[L.SN_SCRIPT]:
            return None
        s = self.e.session
        (q0, qd0, tau0, p0, w0, ft0), (q1, qd1, tau1, p1, w1, ft1) = (
            tuple(out[c] for c in cut) for cut in self._cut
        )
        arms = (ArmSnapshot(q0, qd0, tau0, p0, w0), ArmSnapshot(q1, qd1, tau1, p1, w1))
        operator_q: np.ndarray | None
        if out[L.SN_HAS_OPERATOR_Q]:
            operator_q = out[L.SN_OPERATOR_Q : L.SN_OPERATOR_Q + 7]
        else:
            operator_q = None if s.operator_q is None else s.operator_q.copy()
        live = Live(
            int(out[L.SN_TICK]),
            int(out[L.SN_TOTAL_TICKS]),
            (q0, q1),
            (qd0, qd1),
            (tau0, tau1),
            (ft0, ft1),
            out[L.SN_OP_P : L.SN_OP_P + 3],
            out[L.SN_OP_R : L.SN_OP_R + 9].reshape(3, 3),
            out[L.SN_OP_V : L.SN_OP_V + 3],
            float(out[L.SN_SWIVEL]),
            float(out[L.SN_THETA3]) if out[L.SN_HAS_THETA3] else None,
            operator_q,
            bool(out[L.SN_SATURATED]),
            bool(out[L.SN_ALIGNING]),
            {scene: (fresh[2 * k], fresh[2 * k + 1]) for k, scene in enumerate(self._scenes)},
            None if self.head is None else self._head(out),
            self._network(),
        )
        dim = int(out[L.SN_ERROR_DIM])
        derived = Derived(
            arms[0],
            arms[1],
            out[L.SN_ERROR : L.SN_ERROR + dim],
            out[L.SN_OP_WXYZ : L.SN_OP_WXYZ + 4],
            out[L.SN_FE : L.SN_FE + 6],
        )
        return live, derived

    def _network(self) -> dict[str, dict[str, float]]:
        """The network model's counters of the copied state (`Channel.stats()`)."""
        sent, lost, age = (a.tolist() for a in self._net_counts)
        return {
            "to_slave": LinkStats(sent[0], lost[0], age[0]).as_dict(),
            "to_master": LinkStats(sent[1], lost[1], age[1]).as_dict(),
        }

    def overlay(self, snap: Snapshot) -> Snapshot:
        """`snap` (built from the copy by `Session.build_snapshot`, which reads the passivity
        meters from the Python object, as of the window's start) with the tool's meters of
        the copy (the channel's counters come in `Live.network`)."""
        p = self.e.session.passivity
        meters = _meter_out(self.shadow, Meter()).as_dict() if p.active else p.meter.as_dict()
        return replace(snap, passivity={**p.settings.as_dict(), **meters})

    def _head(self, out: np.ndarray) -> head_mod.HeadSnapshot:
        h = self.head
        assert h is not None
        el, er = layout.SN_EYE_L, layout.SN_EYE_R
        return head_mod.HeadSnapshot(
            q=out[layout.SN_HEAD_Q : layout.SN_HEAD_Q + 2],
            qd=out[layout.SN_HEAD_QD : layout.SN_HEAD_QD + 2],
            target=out[layout.SN_HEAD_TARGET : layout.SN_HEAD_TARGET + 2],
            setpoint=out[layout.SN_HEAD_SP : layout.SN_HEAD_SP + 2],
            tau=out[layout.SN_HEAD_TAU : layout.SN_HEAD_TAU + 2],
            clamped=h.clamped,
            baseline=h.baseline,
            fovy=h.fovy,
            left=head_mod.EyePose(out[el : el + 3], out[el + 3 : el + 7]),
            right=head_mod.EyePose(out[er : er + 3], out[er + 3 : er + 7]),
            seq=h.seq,
            holding=bool(out[layout.SN_HEAD_HOLDING]),
        )
