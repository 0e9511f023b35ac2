"""Passivity tools for a delayed master-slave loop: energy meters, the two-port
time-domain passivity approach (TDPA) and wave variables.

The network is everything between the two arms' local dynamics: the channel and the
coupling the law builds from what came through it. Its two ports, per architecture (task
space of the rig: forces [N, N m], velocities [m/s, rad/s], shoulder-frame axes):

- position-position laws (symmetric, impedance): at each arm, velocity v = the arm's task
  velocity Xd, force F = minus the coupling force the law applies to that arm (symmetric:
  the servo force on the arm, -F_tm on the master and F_ts on the slave; impedance: the
  coupling -B (Xd - Xd_other) - K (X - X_other) on the target mass). F v is the power the
  arm puts *into* the network.
- position-force (force_feedback): master port: v = Xd_m, F = F_m, the force reflected to
  the master (the slave's F_e as received, or the wave decoder's output), before the
  master's local gain K_f; slave port: v = Xd_sd, the rate of the slave's commanded pose,
  F = -F_e (F_e: the force the slave applies to its environment).

Energy in at the master port E_in = sum F_m . v_m dt, out at the slave port
E_out = -sum F_s . v_s dt; the network holds E_in - E_out, and a passive network never
returns more than it got: E_in - E_out >= 0 at all times. `generated` = max over the run
of -(E_in - E_out) [J] is what the network (the channel and its coupling) generated.

Tools (`TOOLS`): "none" (nothing added: the law's own arithmetic), "meter" (the meters
only), "tdpa" (Ryu, Artigas and Preusche 2010: each side sends the energy that has flowed
into the network at its port; a passivity observer at each port compares the energy the
network has put out there with the energy received from the other side, W = E_in_other -
E_out_here, and a passivity controller dissipates so that W >= 0: an adaptive damper on the
force at impedance-causality ports, on the commanded velocity at the position-force slave
port; the delay may vary, only the received energy matters), "wave" (Niemeyer and
Slotine: position-force only; the master sends u = (b Xd_m + F_m) / sqrt(2 b), the slave
returns v = (b Xd_sd - F_s) / sqrt(2 b), with F_s = F_e; passive for any constant delay).
Wave variables computed at tick t travel in the frame of tick t + 1 (the decoder needs the
wave received at t): 1 ms more delay each way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from telesar.control.base import DT, ChannelFrame, Measurement, SideController
from telesar.control.task import TaskPose
from telesar.errors import ParameterError

Array = np.ndarray

TOOLS = ("none", "meter", "tdpa", "wave")
#: Laws whose channel carries a force back (position-force): wave variables apply.
POSITION_FORCE = ("force_feedback",)
#: Velocities [m/s] below which a damper cannot take energy out (|v|^2 below this squared).
_V_EPS2 = 1e-18


@dataclass(frozen=True)
class PassivitySettings:
    """The session's tool and the wave impedance b [N s/m] (translation; rotation uses
    b x 0.01 m^2, the laws' radius of gyration)."""

    tool: str = "none"
    wave_b: float = 20.0

    def as_dict(self) -> dict[str, Any]:
        return {"tool": self.tool, "wave_b": self.wave_b}


def validate(law: str, data: dict[str, Any], base: PassivitySettings | None = None) -> PassivitySettings:
    """Settings from a request; ParameterError naming the field and what is allowed."""
    base = base or PassivitySettings()
    unknown = [k for k in data if k not in ("tool", "wave_b")]
    if unknown:
        raise ParameterError(unknown[0], "unknown passivity setting", "tool, wave_b")
    tool = data.get("tool", base.tool)
    if tool not in TOOLS:
        raise ParameterError("tool", f"unknown tool {tool!r}", ", ".join(TOOLS))
    if tool == "wave" and law not in POSITION_FORCE:
        raise ParameterError(
            "tool", f"wave variables need a position-force law, not {law!r}", ", ".join(POSITION_FORCE)
        )
    b = data.get("wave_b", base.wave_b)
    if isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or not 0.1 <= b <= 2000:
        raise ParameterError("wave_b", f"{b!r}", "0.1 <= wave_b <= 2000 N s/m")
    return PassivitySettings(str(tool), float(b))


class Meter:
    """Energy flows [J] at the two ports since the tool was switched on."""

    def __init__(self) -> None:
        self.e_in = 0.0  # sum F_m v_m dt: into the network at the master port
        self.e_out = 0.0  # -sum F_s v_s dt: out of the network at the slave port
        self.generated = 0.0  # max of -(e_in - e_out)
        # Per port, the positive parts (TDPA): energy into the network, energy out of it.
        self.in_m = self.out_m = self.in_s = self.out_s = 0.0
        self.w_m = self.w_s = 0.0  # passivity observers: received in - local out [J]
        self.dissipated = 0.0  # taken out by the passivity controllers [J]

    def add(self, master: bool, p_in: float) -> None:
        """Power p_in [W] into the network at a port over one tick."""
        e = p_in * DT
        if master:
            self.e_in += e
            if e > 0:
                self.in_m += e
            else:
                self.out_m -= e
        else:
            self.e_out -= e
            if e > 0:
                self.in_s += e
            else:
                self.out_s -= e

    def close_tick(self) -> None:
        self.generated = max(self.generated, self.e_out - self.e_in)

    def as_dict(self) -> dict[str, float]:
        return {
            "energy_in_master_J": self.e_in,
            "energy_out_slave_J": self.e_out,
            "energy_network_J": self.e_in - self.e_out,
            "energy_generated_J": self.generated,
            "observer_master_J": self.w_m,
            "observer_slave_J": self.w_s,
            "dissipated_J": self.dissipated,
        }


def _dot(a: Array, b: Array) -> float:
    return float(np.dot(a, b))


def _shift(pose: TaskPose, d: Array) -> TaskPose:
    """The pose moved by a task vector d (position, then rotation vector, world axes)."""
    if pose.R is None:
        return TaskPose(pose.x + d, None)
    return TaskPose(pose.x + d[:3], pin.exp3(d[3:]).dot(pose.R))


def _diff(a: TaskPose, b: TaskPose) -> Array:
    """Task vector from b to a."""
    if a.R is None or b.R is None:
        return a.x - b.x
    out = np.empty(6)
    out[:3] = a.x - b.x
    out[3:] = pin.log3(a.R.dot(b.R.T))
    return out


class Passivity:
    """One session's passivity tool (see the module docstring)."""

    def __init__(self, law: str, settings: PassivitySettings | None = None) -> None:
        self.settings = settings or PassivitySettings()
        self.law = law
        self.reset()

    @property
    def active(self) -> bool:
        return self.settings.tool != "none"

    @property
    def position_force(self) -> bool:
        return self.law in POSITION_FORCE

    def configure(self, law: str, settings: PassivitySettings) -> None:
        self.law, self.settings = law, settings
        self.reset()

    def reset(self) -> None:
        self.meter = Meter()
        self._recv_m = 0.0  # energy into the network at the other port, as received [J]
        self._recv_s = 0.0
        self._wave_m: Array | None = None  # wave to send next tick
        self._wave_s: Array | None = None
        self._cmd: TaskPose | None = None  # position-force: the slave's commanded pose
        self._drift: Array | None = None  # TDPA: displacement the slave controller removed
        self._engaged = False

    def attach(self, controllers: tuple[SideController, SideController]) -> None:
        """Give position-position controllers their ports (none for position-force)."""
        on = self.active and not self.position_force
        controllers[0].port = self._master_port if on else None
        controllers[1].port = self._slave_port if on else None

    # -- frames ---------------------------------------------------------------------------------
    def outgoing(self, m: ChannelFrame, s: ChannelFrame) -> tuple[ChannelFrame, ChannelFrame]:
        """Stamp the frames about to be sent with the energy and wave variables."""
        tool = self.settings.tool
        if tool == "tdpa":
            mt = self.meter
            m = ChannelFrame(m.pose, m.xd, m.force, m.theta3, m.theta3d, energy=mt.in_m)
            s = ChannelFrame(s.pose, s.xd, s.force, s.theta3, s.theta3d, energy=mt.in_s)
        elif tool == "wave":
            m = ChannelFrame(m.pose, m.xd, m.force, m.theta3, m.theta3d, wave=self._wave_m)
            s = ChannelFrame(s.pose, s.xd, s.force, s.theta3, s.theta3d, wave=self._wave_s)
        return m, s

    def incoming(
        self, mm: Measurement, sm: Measurement, to_master: ChannelFrame, to_slave: ChannelFrame, engaged: bool
    ) -> tuple[ChannelFrame, ChannelFrame]:
        """Decode what arrived. `engaged` False (aligning, stopped): no flows are counted
        and the tool restarts from the delivered frames when it is engaged again."""
        if not self.active:
            return to_master, to_slave
        if not engaged:
            if self._engaged:
                self.reset()
            return to_master, to_slave
        self._engaged = True
        if self.settings.tool == "tdpa":
            # The master's inflow arrives at the slave, the slave's at the master.
            self._recv_m = to_slave.energy if to_slave.energy is not None else self._recv_m
            self._recv_s = to_master.energy if to_master.energy is not None else self._recv_s
        if not self.position_force:
            return to_master, to_slave
        if self.settings.tool == "wave":
            return self._wave(mm, sm, to_master, to_slave)
        return self._position_force(mm, sm, to_master, to_slave)

    def close_tick(self) -> None:
        if self._engaged:
            self.meter.close_tick()

    # -- position-position: impedance-causality ports in the controllers --------------------------
    def _port(self, m: Measurement, f: Array, master: bool) -> Array:
        """f: the coupling force on the arm. Meter it; TDPA: limit the energy put out."""
        if not self._engaged:
            return f
        v = m.task.xd
        p_out = _dot(f, v)  # power the network puts into the arm [W]
        mt = self.meter
        if self.settings.tool == "tdpa":
            out, recv = (mt.out_m, self._recv_s) if master else (mt.out_s, self._recv_m)
            allow = max(recv - out, 0.0) / DT  # largest power the port may put out [W]
            vv = _dot(v, v)
            if p_out > allow and vv > _V_EPS2:
                alpha = (p_out - allow) / vv  # adaptive damping [N s/m]
                f = f - alpha * v
                mt.dissipated += (p_out - allow) * DT
                p_out = allow
            w = recv - out - max(p_out, 0.0) * DT
            if master:
                mt.w_m = w
            else:
                mt.w_s = w
        mt.add(master, -p_out)
        return f

    def _master_port(self, m: Measurement, f: Array) -> Array:
        return self._port(m, f, True)

    def _slave_port(self, m: Measurement, f: Array) -> Array:
        return self._port(m, f, False)

    # -- position-force ----------------------------------------------------------------------------
    def _position_force(
        self, mm: Measurement, sm: Measurement, to_master: ChannelFrame, to_slave: ChannelFrame
    ) -> tuple[ChannelFrame, ChannelFrame]:
        """Meter (and TDPA) the direct position-force channel: the slave commanded to the
        master's delivered pose (less what TDPA removed), the master fed the delivered F_e."""
        mt = self.meter
        tdpa = self.settings.tool == "tdpa"
        f_m = -to_master.force  # F_e of the slave, as received
        v_m = mm.task.xd
        p_in_m = _dot(f_m, v_m)
        if tdpa and -p_in_m > 0:
            allow = max(self._recv_s - mt.out_m, 0.0) / DT
            vv = _dot(v_m, v_m)
            if -p_in_m > allow and vv > _V_EPS2:
                # Impedance-type controller: more resistance along the master's motion.
                alpha = (-p_in_m - allow) / vv
                f_m = f_m + alpha * v_m
                mt.dissipated += (-p_in_m - allow) * DT
                p_in_m = -allow
        if tdpa:
            mt.w_m = self._recv_s - mt.out_m - max(-p_in_m, 0.0) * DT
        mt.add(True, p_in_m)
        # Slave port: the commanded pose's step this tick, against F_e.
        f_e = -sm.f_ext
        if self._drift is None:
            self._drift = np.zeros_like(to_slave.xd)
        raw = _shift(to_slave.pose, -self._drift)
        prev = self._cmd if self._cmd is not None else raw
        step = _diff(raw, prev)
        p_out_s = _dot(f_e, step) / DT
        if tdpa:
            allow = max(self._recv_m - mt.out_s, 0.0) / DT
            ff = _dot(f_e, f_e)
            if p_out_s > allow and ff > 1e-18:
                # Admittance-type controller: hold the command back along F_e.
                beta = (p_out_s - allow) * DT / ff
                self._drift = self._drift + beta * f_e
                step = step - beta * f_e
                mt.dissipated += (p_out_s - allow) * DT
                p_out_s = allow
            mt.w_s = self._recv_m - mt.out_s - max(p_out_s, 0.0) * DT
        mt.add(False, -p_out_s)
        cmd = _shift(prev, step)
        self._cmd = cmd
        to_slave = ChannelFrame(cmd, to_slave.xd, to_slave.force, to_slave.theta3, to_slave.theta3d)
        to_master = ChannelFrame(to_master.pose, to_master.xd, -f_m, to_master.theta3, to_master.theta3d)
        return to_master, to_slave

    def _wave(
        self, mm: Measurement, sm: Measurement, to_master: ChannelFrame, to_slave: ChannelFrame
    ) -> tuple[ChannelFrame, ChannelFrame]:
        """Wave transform of the position-force channel (module docstring)."""
        dim = len(mm.task.xd)
        b = np.full(dim, self.settings.wave_b)
        if dim == 6:
            b[3:] *= 0.01
        r = np.sqrt(2.0 * b)
        mt = self.meter
        # Master: F_m = b Xd_m - sqrt(2b) v_received; u = sqrt(2b) Xd_m - v_received.
        v_recv = to_master.wave if to_master.wave is not None else np.zeros(dim)
        v_m = mm.task.xd
        f_m = b * v_m - r * v_recv
        self._wave_m = r * v_m - v_recv
        mt.add(True, _dot(f_m, v_m))
        # Slave: Xd_sd = (sqrt(2b) u - F_s) / b; v = u - sqrt(2/b) F_s; the command integrates Xd_sd.
        u_recv = to_slave.wave if to_slave.wave is not None else np.zeros(dim)
        f_s = -sm.f_ext  # F_e
        xd_sd = (r * u_recv - f_s) / b
        self._wave_s = u_recv - np.sqrt(2.0 / b) * f_s
        mt.add(False, -_dot(f_s, xd_sd))
        if self._cmd is None:
            self._cmd = to_slave.pose
        self._cmd = _shift(self._cmd, xd_sd * DT)
        to_slave = ChannelFrame(self._cmd, xd_sd, to_slave.force, to_slave.theta3, to_slave.theta3d)
        to_master = ChannelFrame(to_master.pose, to_master.xd, -f_m, to_master.theta3, to_master.theta3d)
        return to_master, to_slave
