"""Scripted operator motions: reproducible hand trajectories for the experiments.

A trajectory maps time t [s] to a `HandSample`: target position [m] and rotation in the
operator's shoulder frame, linear [m/s] and angular [rad/s] velocity, swivel [rad].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from telesar.arms.rotation import cross3
from telesar.sim import script

Array = np.ndarray


@dataclass(frozen=True)
class HandSample:
    p: Array
    R: Array
    v: Array
    w: Array
    swivel: float = 0.0


Trajectory = Callable[[float], HandSample]


def min_jerk(t: float, t0: float, duration: float) -> tuple[float, float]:
    """Minimum-jerk blend s(t) in [0, 1] and its rate ds/dt [1/s] from t0 over duration."""
    if t <= t0:
        return 0.0, 0.0
    if t >= t0 + duration:
        return 1.0, 0.0
    u = (t - t0) / duration
    return 10 * u**3 - 15 * u**4 + 6 * u**5, (30 * u**2 - 60 * u**3 + 30 * u**4) / duration


def waypoints(
    p0: Array, R0: Array, moves: Sequence[tuple[float, float, Array]], swivel: float = 0.0
) -> Waypoints:
    """Piecewise minimum-jerk moves of the position: (start time [s], duration [s], new
    position [m]); the orientation stays R0."""
    return Waypoints(p0, R0, moves, swivel)


class Waypoints:
    """The trajectory of `waypoints`: a `Trajectory`, and `rows` samples it at many ticks at
    once (the same floating-point operations per element, so the same bits)."""

    def __init__(
        self, p0: Array, R0: Array, moves: Sequence[tuple[float, float, Array]], swivel: float
    ) -> None:
        self.starts = [np.asarray(p0, float)] + [np.asarray(p, float) for _, _, p in moves]
        self.moves = [(t0, dur) for t0, dur, _ in moves]
        self.R0, self.swivel = R0, swivel

    def __call__(self, t: float) -> HandSample:
        starts = self.starts
        p = starts[0].copy()
        v = np.zeros(3)
        for i, (t0, dur) in enumerate(self.moves):
            s, ds = min_jerk(t, t0, dur)
            p += s * (starts[i + 1] - starts[i])
            v += ds * (starts[i + 1] - starts[i])
        return HandSample(p, self.R0, v, np.zeros(3), self.swivel)

    def rows(self, n: int, dt: float) -> Array:
        """Operator script rows (telesar.sim.script) of the ticks k = 0 .. n - 1 (t = k dt)."""
        starts = self.starts
        ts = [k * dt for k in range(n)]
        p = np.empty((n, 3))
        p[:] = starts[0]
        v = np.zeros((n, 3))
        for i, (t0, dur) in enumerate(self.moves):
            blend = np.array([min_jerk(t, t0, dur) for t in ts]).reshape(n, 2)
            p += blend[:, :1] * (starts[i + 1] - starts[i])
            v += blend[:, 1:] * (starts[i + 1] - starts[i])
        out = np.zeros((n, script.WIDTH))
        out[:, 0:3], out[:, 3:12], out[:, 12:15], out[:, 18] = p, np.asarray(self.R0).ravel(), v, self.swivel
        return out


def rotate_about_z(
    p0: Array, R0: Array, axis_point: Array, angle: Callable[[float], tuple[float, float]]
) -> Trajectory:
    """The hand turned about a vertical axis through `axis_point` by angle(t) -> (theta
    [rad], theta_dot [rad/s]): the shoulder-yaw motion of experiment 1."""
    p0, c = np.asarray(p0, float), np.asarray(axis_point, float)

    def sample(t: float) -> HandSample:
        th, thd = angle(t)
        cs, sn = np.cos(th), np.sin(th)
        Rz = np.array([[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]])
        r = Rz @ (p0 - c)
        w = np.array([0.0, 0.0, thd])
        return HandSample(c + r, Rz @ R0, cross3(w, r), w)

    return sample
