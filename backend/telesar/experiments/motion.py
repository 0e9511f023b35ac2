"""Scripted operator motions: reproducible hand trajectories for the experiments.

A trajectory maps time t [s] to a `HandSample`: target position [m] and rotation in the
operator's shoulder frame, linear [m/s] and angular [rad/s] velocity, swivel [rad].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from telesar.arms.rotation import cross3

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
) -> Trajectory:
    """Piecewise minimum-jerk moves of the position: (start time [s], duration [s], new
    position [m]); the orientation stays R0."""
    starts = [np.asarray(p0, float)]
    for _, _, p in moves:
        starts.append(np.asarray(p, float))

    def sample(t: float) -> HandSample:
        p = starts[0].copy()
        v = np.zeros(3)
        for i, (t0, dur, _) in enumerate(moves):
            s, ds = min_jerk(t, t0, dur)
            p += s * (starts[i + 1] - starts[i])
            v += ds * (starts[i + 1] - starts[i])
        return HandSample(p, R0, v, np.zeros(3), swivel)

    return sample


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
