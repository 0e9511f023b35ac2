"""The safety layer: it applies to every law, between the controller and the motors.

Per arm, on the commanded torques:
- virtual walls: a spring-damper that pushes back `WALL_MARGIN` before each hard stop,
  reaching the motor limit at the stop;
- speed limits: a damping torque on the excess speed beyond each joint's limit (the
  slave's limits come from its 1.2 m/s tip speed);
- saturation at the motor limits (Tables 3 and 5).
Watchdogs (checked every tick) return a reason to safe-stop the session:
- torque pinned at saturation for longer than `SATURATION_TIME`;
- kinetic energy above `ENERGY_LIMIT` (an arm running away);
- (`StateGuard`, over the whole rig) a simulation state that became non-finite (the
  last finite one is restored) and a joint faster than `UNSTABLE_SPEED`;
- (`commands_finite`) a non-finite torque command.
A safe-stopped arm gets `safe_torque`: torques off, damping on, gravity compensated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from telesar.arms.model import ArmModel
from telesar.control.base import Measurement
from telesar.sim.rig import Rig, Side

Array = np.ndarray

#: Distance [rad] before a hard stop where the virtual wall starts.
WALL_MARGIN = np.radians(5.0)
#: Excess speed [rad/s] at which the speed-limit damping reaches the motor limit.
SPEED_SOFTNESS = 0.5
#: Time [s] a joint may stay pinned at its torque limit before the watchdog trips.
SATURATION_TIME = 1.0
#: Kinetic energy [J] above which an arm counts as running away: ~6x that of the slave's
#: 7.3 kg moving as a whole at its 1.2 m/s tip speed.
ENERGY_LIMIT = 30.0
#: Joint speed [rad/s] above which the state counts as unstable: ~10x the slave's
#: 1.2 m/s tip speed over its 0.57 m reach.
UNSTABLE_SPEED = 20.0
#: Damping [N m s/rad] per joint in the safe stop (torques off, damping on), scaled by
#: each joint's torque limit so small wrist motors do not saturate.
SAFE_DAMPING = 0.05

_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


@dataclass(frozen=True)
class JointLimits:
    """Position range [rad] (joints without a real stop get +-inf), speed limit [rad/s]
    and torque limit [N m] of each joint."""

    q_min: Array
    q_max: Array
    speed: Array
    tau: Array


def tip_speed_limits(arm: ArmModel, q: Array, tip_speed: float, frame: str, min_lever: float = 0.05) -> Array:
    """Per-joint speed [rad/s] at which that joint alone moves `frame` at `tip_speed` [m/s],
    from the frame's distance to each joint axis at pose q (at least `min_lever` [m])."""
    J = arm.site_jacobian(q, frame)
    lever = np.maximum(np.linalg.norm(J[:3], axis=0), min_lever)
    return tip_speed / lever


def limits_for(arm: ArmModel, speed: Array) -> JointLimits:
    """Limits of an arm; full-turn joints (range >= 359 deg) have no virtual wall."""
    span = arm.q_max - arm.q_min
    full = span >= np.radians(359.0)
    return JointLimits(
        q_min=np.where(full, -np.inf, arm.q_min),
        q_max=np.where(full, np.inf, arm.q_max),
        speed=np.asarray(speed, dtype=float),
        tau=arm.tau_max.copy(),
    )


class SafetyLayer:
    """Shapes one arm's torques and watches for runaway. Stateful (saturation timer)."""

    def __init__(self, arm: ArmModel, limits: JointLimits, q_home: Array, dt: float = 0.001) -> None:
        self.arm = arm
        self.limits = limits
        self.dt = dt
        lim = limits
        self.k_wall = lim.tau / WALL_MARGIN  # full torque at the stop [N m/rad]
        # Critically damped against each joint's own inertia at home [N m s/rad].
        self.d_wall = 2.0 * np.sqrt(self.k_wall * np.diag(arm.mass_matrix(q_home)))
        self.d_speed = lim.tau / SPEED_SOFTNESS  # [N m s/rad]
        self._tick = 0
        self.pinned = np.zeros(arm.nv, dtype=int)
        self.saturated = False

    def reset(self) -> None:
        self.pinned[:] = 0
        self.saturated = False
        self._tick = 0

    def _prepare(self) -> None:
        """Per-joint constants as Python floats: the 1 kHz path loops over 6-7 joints,
        which costs less in scalar code than a dozen numpy calls on tiny arrays."""
        lim = self.limits
        self._joints = list(
            zip(
                (lim.q_min + WALL_MARGIN).tolist(),
                (lim.q_max - WALL_MARGIN).tolist(),
                lim.speed.tolist(),
                lim.tau.tolist(),
                self.k_wall.tolist(),
                self.d_wall.tolist(),
                self.d_speed.tolist(),
                strict=True,
            )
        )

    def shape(self, q: Array, qd: Array, tau: Array) -> Array:
        """Torques after the virtual walls, the speed limits and saturation [N m]."""
        if not hasattr(self, "_joints"):
            self._prepare()
        out: list[float] = []
        pinned = self.pinned
        saturated = False
        for i, (qi, vi, ti, (lo, hi, vmax, tmax, k, d, dv)) in enumerate(
            zip(q.tolist(), qd.tolist(), tau.tolist(), self._joints, strict=True)
        ):
            # The watchdog looks at the law's own command: pinned beyond the limit means
            # the law asks for what the motors cannot give (unreachable goal, instability).
            pinned[i] = pinned[i] + 1 if (ti >= tmax or ti <= -tmax) else 0
            if qi < lo:  # inside the lower virtual wall
                ti += -k * (qi - lo) - d * min(vi, 0.0)
            elif qi > hi:
                ti -= k * (qi - hi) + d * max(vi, 0.0)
            if vi > vmax:
                ti -= dv * (vi - vmax)
            elif vi < -vmax:
                ti -= dv * (vi + vmax)
            if ti >= tmax:
                ti, saturated = tmax, True
            elif ti <= -tmax:
                ti, saturated = -tmax, True
            out.append(ti)
        self.saturated = saturated
        return np.array(out)

    def check(self, q: Array, qd: Array) -> str | None:
        """A reason to safe-stop, or None."""
        worst = int(np.argmax(self.pinned))
        if self.pinned[worst] * self.dt > SATURATION_TIME:
            name = self.arm.joint_names[worst]
            return f"{self.arm.spec.name} {name}: torque pinned at its {self.limits.tau[worst]:g} N m limit for > {SATURATION_TIME:g} s"
        self._tick += 1
        if self._tick % 10:  # the energy needs M(q): every 10 ms is enough
            return None
        energy = 0.5 * float(qd @ self.arm.mass_matrix(q) @ qd)
        if energy > ENERGY_LIMIT:
            return f"{self.arm.spec.name}: kinetic energy {energy:.1f} J > {ENERGY_LIMIT:g} J"
        return None


def commands_finite(tau_m: Array, tau_s: Array) -> bool:
    """Both arms' torque commands are finite."""
    # One sum per arm: it is finite iff every torque is (short of 1e308 N m).
    return math.isfinite(sum(tau_m.tolist()) + sum(tau_s.tolist()))


def safe_torque(side: Side, m: Measurement) -> Array:
    """Torques off, damping on: tau = -c tau_max qd, plus gravity (the master's net of its
    wire) so the arm comes to rest instead of falling [N m]."""
    tau = -SAFE_DAMPING * side.model.tau_max * m.qd + side.model.gravity(m.q)
    if side.wire is not None:
        tau -= m.task.J_full[:3].T @ side.wire[:3]
    return tau


class StateGuard:
    """Watches a rig's simulation state after each step: a non-finite state (or MuJoCo's
    bad-acceleration warning) restores the last finite one; a joint faster than
    `UNSTABLE_SPEED` is a runaway. Call `reset` after the worlds are reset."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.reset()

    def reset(self) -> None:
        # Per world: the MjData arrays and the bad-qacc warning counter (live views into
        # the MjData), and the last finite state.
        self._watch = [
            (w, w.data.qpos, w.data.qvel, w.data.warning[_BADQACC], w.data.qpos.copy(), w.data.qvel.copy())
            for w in self.rig.worlds
        ]

    def check(self) -> list[str]:
        """Reasons to safe-stop (empty: the state is sound)."""
        reasons: list[str] = []
        for w, qpos, qvel, warn, good_q, good_v in self._watch:
            # One sum: finite iff every entry is.
            if warn.number > 0 or not math.isfinite(sum(qpos.tolist()) + sum(qvel.tolist())):
                qpos[:], qvel[:] = good_q, 0.0
                warn.number = 0
                mujoco.mj_forward(w.model, w.data)
                reasons.append(f"{w.scene}: simulation became non-finite; restored the last finite state")
            else:
                good_q[:] = qpos
                good_v[:] = qvel
        for side in (self.rig.master, self.rig.slave):
            speed = side.binding.qd_view().tolist()
            top = max(map(abs, speed))
            if top > UNSTABLE_SPEED:
                j = side.model.joint_names[int(np.argmax(np.abs(speed)))]
                reasons.append(
                    f"{side.spec.name} {j}: joint speed {top:.1f} rad/s > {UNSTABLE_SPEED:g} rad/s"
                )
        return reasons
