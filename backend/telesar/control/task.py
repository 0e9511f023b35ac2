"""Task spaces: what "X" is for a controller.

`WristTask` is the paper's 6-D wrist pose (position + orientation) in the arm's shoulder
frame, optionally without some joints (the modified scheme of section 4.2 drops J3 from
the Jacobian). `ArcTask` is the 1-D task of experiment 1: the grip's arc length about the
shoulder-yaw axis [m], s = sign * r * q_yaw, so the impedance M/B/K keep their units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from telesar.arms.model import ArmModel
from telesar.arms.rotation import pose_error

Array = np.ndarray


@dataclass(frozen=True)
class TaskState:
    """Task pose and motion. `x`: position part [m] (3, or 1 for the arc task), `R`: rotation
    (None for 1-D tasks), `xd` task velocity, `J` (dim x n_active) over the task's active
    joints, `jdot_qdot` (dim), `J_full` the wrist Jacobian (6 x n) used to map wrenches."""

    x: Array
    R: Array | None
    xd: Array
    J: Array
    jdot_qdot: Array
    J_full: Array

    # Built every tick: a plain __init__ (the generated frozen one costs 4x more).
    def __init__(self, x: Array, R: Array | None, xd: Array, J: Array, jdot_qdot: Array, J_full: Array):
        d = self.__dict__
        d["x"], d["R"], d["xd"], d["J"], d["jdot_qdot"], d["J_full"] = x, R, xd, J, jdot_qdot, J_full


class Task:
    """Base class: a task coordinate of an arm."""

    dim: int
    active: Array  # indices of the joints the task inverse uses

    def state(self, arm: ArmModel, q: Array, qd: Array) -> TaskState:
        raise NotImplementedError

    def pose_of(self, q: Array, wrist: tuple[Array, ...]) -> TaskPose:
        """The task pose at q [rad], given `ArmModel.wrist_arrays` at q (for readers that
        already computed the wrist: no second forward pass). Equal to `state`'s x and R."""
        raise NotImplementedError

    def error(self, a: TaskState | TaskPose, b: TaskPose) -> Array:
        """Task error of a from b: position difference, then rotation vector."""
        if a.R is None or b.R is None:
            return a.x - b.x
        return pose_error(a.x, a.R, b.x, b.R)

    def force(self, s: TaskState, wrench: Array) -> Array:
        """Task force [N, N m] of a wrench at the wrist (shoulder-frame axes)."""
        raise NotImplementedError

    def select(self, values6: Array) -> Array:
        """The entries of a 6-vector parameter (translation xyz, rotation xyz) this task uses."""
        raise NotImplementedError

    def generalized(self, s: TaskState, wrench: Array) -> Array:
        """Joint torques [N m] that an external task force produces on all joints
        (J_full^T f): what Newton-Euler with F_EXT accounts for."""
        raise NotImplementedError

    def actuate(self, s: TaskState, f_task: Array) -> Array:
        """Joint torques [N m] that realise a task force with the active joints only
        (J_active^T f; zero on excluded joints)."""
        raise NotImplementedError


@dataclass(frozen=True)
class TaskPose:
    """A task pose as sent over the channel: x [m] and R (None for 1-D tasks)."""

    x: Array
    R: Array | None

    def __init__(self, x: Array, R: Array | None) -> None:  # see TaskState.__init__
        d = self.__dict__
        d["x"], d["R"] = x, R


class WristTask(Task):
    """The wrist pose task. `offset` [m] is added to positions (shoulder frame -> task
    frame); `exclude` lists joint indices left out of the task Jacobian."""

    def __init__(self, arm: ArmModel, offset: Array | None = None, exclude: tuple[int, ...] = ()):
        self.dim = 6
        self.offset = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
        self.active = np.array([i for i in range(arm.nv) if i not in exclude], dtype=int)
        self._n = arm.nv
        # Fixed at construction: skip the no-op offset and the identity column selection.
        self._offset = bool(np.any(self.offset != 0.0))
        self._all_active = len(self.active) == arm.nv

    def state(self, arm: ArmModel, q: Array, qd: Array) -> TaskState:
        p, R, xd, J, jdq = arm.wrist_arrays(q, qd)
        return TaskState(
            p + self.offset if self._offset else p,
            R,
            xd,
            # Column-major, as J[:, active] makes it: BLAS rounds the products of J by its
            # memory layout, and the controllers' arithmetic is kept bit for bit.
            np.asfortranarray(J) if self._all_active else J.T.take(self.active, axis=0).T,
            jdq,
            J,
        )

    def pose_of(self, q: Array, wrist: tuple[Array, ...]) -> TaskPose:
        p, R = wrist[0], wrist[1]
        return TaskPose(p + self.offset if self._offset else p, R)

    def force(self, s: TaskState, wrench: Array) -> Array:
        return np.asarray(wrench, dtype=float)

    def select(self, values6: Array) -> Array:
        return np.asarray(values6, dtype=float)

    def generalized(self, s: TaskState, wrench: Array) -> Array:
        return s.J_full.T.dot(wrench)

    def actuate(self, s: TaskState, f_task: Array) -> Array:
        if self._all_active:
            return s.J.T.dot(f_task)
        tau = np.zeros(self._n)
        tau[self.active] = s.J.T.dot(f_task)
        return tau


class ArcTask(Task):
    """1-D task: arc length of the grip about one joint, s = sign * r * q[joint] [m].

    `r` [m] is the lever arm (distance of the wrist from the joint axis at the reference
    pose); task forces are the tangential force tau_joint / (sign * r) [N]. Uses the
    x-translation entry of the 6-vector parameters.
    """

    def __init__(self, arm: ArmModel, joint: int, r: float, sign: float = 1.0) -> None:
        self.dim = 1
        self.joint = joint
        self.gain = float(sign) * float(r)
        self.active = np.array([joint], dtype=int)
        self._n = arm.nv
        self._J = _constant([[self.gain]])
        self._zero = _constant([0.0])

    def state(self, arm: ArmModel, q: Array, qd: Array) -> TaskState:
        g, j = self.gain, self.joint
        return TaskState(
            x=np.array([g * float(q[j])]),
            R=None,
            xd=np.array([g * float(qd[j])]),
            J=self._J,
            jdot_qdot=self._zero,
            J_full=arm.wrist_jacobian(q),  # the arc needs no pose or velocity from FK
        )

    def pose_of(self, q: Array, wrist: tuple[Array, ...]) -> TaskPose:
        return TaskPose(np.array([self.gain * float(q[self.joint])]), None)

    def force(self, s: TaskState, wrench: Array) -> Array:
        tau = s.J_full[:, self.joint].dot(wrench)
        return np.array([tau / self.gain])

    def select(self, values6: Array) -> Array:
        return np.asarray(values6, dtype=float)[:1]

    def generalized(self, s: TaskState, wrench: Array) -> Array:
        return self.actuate(s, wrench)

    def actuate(self, s: TaskState, f_task: Array) -> Array:
        tau = np.zeros(self._n)
        tau[self.joint] = self.gain * f_task[0]
        return tau


def _constant(values: object) -> Array:
    """A read-only float array, shared by every TaskState of a task."""
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a
