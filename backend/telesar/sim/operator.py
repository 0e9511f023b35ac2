"""The operator model: an intended hand pose and elbow swivel, and the hand that holds the
master's grip through a spatial spring-damper (the hand impedance).

The intended pose (`goal`) arrives at any rate (the gizmo sends ~20 Hz); a critically
damped 2nd-order filter turns it into a smooth 1 kHz target (`target`, with velocity), so
the master does not jerk. Scripts can also drive the target directly, sample by sample.
The hand wrench applied to the grip is what the grip's F/T sensor measures as F_o.
Poses are in the operator's shoulder frame (x forward, y left, z up) [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from telesar.sim.world import ArmBinding

Array = np.ndarray
_SITE = mujoco.mjtObj.mjOBJ_SITE


@dataclass(frozen=True)
class HandImpedance:
    """Stiffness and damping of the operator's grasp and arm, as seen at the grip.

    Human arm endpoint stiffness is a few hundred N/m at rest (Mussa-Ivaldi et al. 1985);
    300 N/m with 25 N s/m gives a damping ratio ~0.5 on a 1-2 kg apparent mass. Rotational
    values are those of a relaxed wrist (~8 N m/rad).
    """

    K: float = 300.0  # [N/m]
    B: float = 25.0  # [N s/m]
    K_rot: float = 8.0  # [N m/rad]
    B_rot: float = 0.4  # [N m s/rad]


#: The fastest the operator target may move [m/s] and turn [rad/s]: a cap on how far it
#: may jump in one tick (1.5 mm, 3 mrad), a little above the slave's 1.2 m/s tip speed.
MAX_TARGET_SPEED = 1.5
MAX_TARGET_RATE = 3.0


def _cap(step: list[float], limit: float) -> tuple[list[float], bool]:
    """Scale a 3-vector step down to at most `limit` in norm."""
    n = math.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
    if n <= limit:
        return step, False
    f = limit / n
    return [x * f for x in step], True


class Operator:
    """Intended hand pose and swivel, smoothed into a target, coupled to the master grip."""

    def __init__(
        self,
        master: ArmBinding,
        hand: HandImpedance | None = None,
        smoothing_hz: float = 3.0,
        dt: float = 0.001,
    ) -> None:
        self.master = master
        self.hand = hand or HandImpedance()
        self.omega = 2.0 * np.pi * smoothing_hz  # [rad/s] of the critically damped filter
        self.dt = dt
        self.engaged = True  # the hand holds the grip
        self._vel = np.zeros(6)
        self.wrench = np.zeros(6)  # last hand wrench on the grip [N, N m], world axes
        self.reset()

    def reset(self, swivel: float = 0.0) -> None:
        """Target = the grip's current pose, at rest, with the given swivel [rad]."""
        p, R = self.master.wrist_pose()
        self.goal_p, self.goal_R, self.goal_swivel = p.copy(), R.copy(), swivel
        self.p, self.R, self.swivel = p.copy(), R.copy(), swivel
        self.v = np.zeros(3)
        self.w = np.zeros(3)
        self.swivel_rate = 0.0
        self.scripted = False
        self.max_speed = MAX_TARGET_SPEED  # [m/s] cap of the target's speed toward the goal

    def set_goal(self, p: Array, R: Array, swivel: float, max_speed: float | None = None) -> None:
        """New intended pose [m, rotation] and swivel [rad]; the filter takes it from here,
        the target moving at most `max_speed` [m/s] (default and ceiling MAX_TARGET_SPEED)."""
        self.goal_p, self.goal_R, self.goal_swivel = np.array(p, float), np.array(R, float), float(swivel)
        self.max_speed = MAX_TARGET_SPEED if max_speed is None else min(float(max_speed), MAX_TARGET_SPEED)
        self.scripted = False

    def set_target(
        self, p: Array, R: Array, v: Array, w: Array, swivel: float, swivel_rate: float = 0.0
    ) -> None:
        """Drive the target directly (scripted motion): pose, velocity [m/s], angular
        velocity [rad/s], swivel [rad] and its rate [rad/s]."""
        self.p, self.R, self.v, self.w = (
            np.array(p, float),
            np.array(R, float),
            np.array(v, float),
            np.array(w, float),
        )
        self.swivel, self.swivel_rate = float(swivel), float(swivel_rate)
        self.goal_p, self.goal_R, self.goal_swivel = self.p.copy(), self.R.copy(), self.swivel
        self.scripted = True

    def freeze(self) -> None:
        """Hold where the grip is now, at rest (operator watchdog): target and goal become
        the grip's current pose."""
        p, R = self.master.wrist_pose()
        self.p, self.R = p, R
        self.goal_p, self.goal_R, self.goal_swivel = p.copy(), R.copy(), self.swivel
        self.v = np.zeros(3)
        self.w = np.zeros(3)
        self.swivel_rate = 0.0
        self.scripted = False

    def advance(self) -> None:
        """One tick of the smoothing filter (skipped when scripted)."""
        if self.scripted:
            return
        dt, wn = self.dt, self.omega
        k, c = wn * wn, 2.0 * wn
        # Position and rotation filters on Python floats (3-vectors: numpy costs more).
        v = [
            vi + (k * (gi - pi) - c * vi) * dt
            for gi, pi, vi in zip(self.goal_p.tolist(), self.p.tolist(), self.v.tolist(), strict=True)
        ]
        step, capped = _cap([vi * dt for vi in v], self.max_speed * dt)
        if capped:
            v = [x / dt for x in step]
        self.v = np.array(v)
        self.p = np.array([pi + si for pi, si in zip(self.p.tolist(), step, strict=True)])
        err = pin.log3(np.dot(self.goal_R, self.R.T)).tolist()
        w = [wi + (k * ei - c * wi) * dt for ei, wi in zip(err, self.w.tolist(), strict=True)]
        turn, capped = _cap([wi * dt for wi in w], MAX_TARGET_RATE * dt)
        if capped:
            w = [x / dt for x in turn]
        self.w = np.array(w)
        self.R = np.dot(pin.exp3(np.array([wi * dt for wi in w])), self.R)
        sa = k * (self.goal_swivel - self.swivel) - c * self.swivel_rate
        self.swivel_rate += sa * dt
        self.swivel += self.swivel_rate * dt

    def apply(self) -> Array:
        """Compute the hand wrench on the grip from the grip's pose and velocity, apply it,
        and return it ([N, N m], world axes, about the grip point)."""
        b = self.master
        if not self.engaged:
            self.wrench = np.zeros(6)
        else:
            d, i, vel = b.world.data, b.wrist_site, self._vel
            mujoco.mj_objectVelocity(b.world.model, d, _SITE, i, vel, 0)
            wg0, wg1, wg2, vg0, vg1, vg2 = vel.tolist()  # (angular, linear) of the grip
            p0, p1, p2 = d.site_xpos[i].tolist()
            tp0, tp1, tp2 = self.p.tolist()
            tv0, tv1, tv2 = self.v.tolist()
            tw0, tw1, tw2 = self.w.tolist()
            e0, e1, e2 = pin.log3(np.dot(self.R, d.site_xmat[i].reshape(3, 3).T)).tolist()
            h = self.hand
            K, B, Kr, Br = h.K, h.B, h.K_rot, h.B_rot
            self.wrench = np.array(
                [
                    K * (tp0 - p0) + B * (tv0 - vg0),
                    K * (tp1 - p1) + B * (tv1 - vg1),
                    K * (tp2 - p2) + B * (tv2 - vg2),
                    Kr * e0 + Br * (tw0 - wg0),
                    Kr * e1 + Br * (tw1 - wg1),
                    Kr * e2 + Br * (tw2 - wg2),
                ]
            )
        b.apply_wrench(b.ft_body, self.wrench)
        return self.wrench
