"""Z-width of a sampled virtual wall on the one-axis rig of E1 (Colgate and Schenkel 1997).

A virtual wall tau_w = -K q_k - B (q_k - q_{k-1}) / T, computed every T = 1 ms from the
sampled shoulder-yaw angle of the right master and held (zero-order hold), is passive at the
operator's port iff the device's physical damping b > K T / 2 + |B| (joint units: K
[N m/rad], B and b [N m s/rad]; dividing all three by r^2 gives the same line in arc units).

The bench: E1's scene with only the right master's yaw joint free (the others welded), its
friction loss off and its damping set to b. The operator imposes a motion (impedance
causality, as in Colgate's analysis); MuJoCo's inverse dynamics gives the joint torque that
motion needs (inertia and the damping b), the actuator supplies the held wall torque, and the
operator supplies the rest, tau_h = qfrc_inverse - tau_w. The device is passive under a
motion if the operator's mean power over whole periods is >= 0. The two motions where the
condition binds: a slow sinusoid (w T = 0.02 pi: there the wall's hold costs K T / 2 of
damping and B adds to it, binding for B <= 0), and a triangle wave of period 2 T aligned
with the samples (the velocity flips sign at every sample: the hold and the backward
difference both return energy, binding for B >= 0). The bench bisects on b for each and
reports the larger boundary b*.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from telesar.paths import model_path

T = 0.001  # [s] the wall's sample period
SUBSTEPS = 20  # evaluation points of the continuous motion per sample period
YAW = "right_JT1_joint"
MOTIONS = ("slow", "triangle")
SLOW_THETA = 0.02 * math.pi  # w T of the slow sinusoid
PERIODS = 2
AMPLITUDE = 1e-3  # [rad] of the sinusoid; the triangle's speed is AMPLITUDE / T [rad/s]


def colgate_line(K: float, B: float) -> float:
    """The smallest physical damping [N m s/rad] for passivity: K T / 2 + |B|."""
    return K * T / 2.0 + abs(B)


class YawRig:
    """The right master's yaw joint of E1's scene, every other joint welded rigidly."""

    def __init__(self) -> None:
        spec = mujoco.MjSpec.from_file(str(model_path("telesar_master", "scene_dual.xml")))
        for a in list(spec.actuators):
            if a.target != YAW:
                spec.delete(a)
        for el in [*spec.sensors, *spec.keys, *spec.equalities]:
            spec.delete(el)
        for j in list(spec.joints):
            if j.name != YAW:
                spec.delete(j)
        m = spec.compile()
        m.dof_frictionloss[0] = 0.0
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        self.model = m
        self.data = mujoco.MjData(m)

    def _motion(self, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """(t, q, v, qdd, duration) of a test motion, SUBSTEPS points per sample period."""
        a = AMPLITUDE
        if kind == "slow":
            w = SLOW_THETA / T
            duration = PERIODS * 2 * math.pi / w
            t = np.arange(round(duration / T) * SUBSTEPS) * (T / SUBSTEPS)
            return t, a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t), duration
        # Triangle of period 2 T: v = +c on even sample intervals, -c on odd ones. The flips
        # are impulses of the inertia's force that do no net work (|v| is constant), so qdd = 0.
        c = a / T
        duration = 2 * PERIODS * T
        t = (np.arange(2 * PERIODS * SUBSTEPS) + 0.5) * (T / SUBSTEPS)
        k = np.floor(t / T)
        frac = t / T - k
        v = np.where(k % 2 == 0, c, -c)
        q = np.where(k % 2 == 0, c * T * frac, c * T * (1 - frac))
        return t, q, v, np.zeros_like(t), duration

    def mean_power(self, K: float, B: float, b: float, kind: str) -> float:
        """The operator's mean power [W] into the device + wall under a test motion."""
        m, d = self.model, self.data
        m.dof_damping[0] = b
        t, q, v, qdd, duration = self._motion(kind)
        h = T / SUBSTEPS
        # The wall's samples: q at the sample instants kT (k = -1 for the backward difference).
        k = np.floor(t / T + 1e-9)
        ks = np.arange(-1, int(k.max()) + 1)
        _, qs = self._samples(kind, ks)
        qk, qk1 = qs[(k + 1).astype(int)], qs[k.astype(int)]
        tau_w = -K * qk - B * (qk - qk1) / T
        energy = 0.0
        for i in range(len(t)):
            d.qpos[0], d.qvel[0], d.qacc[0] = q[i], v[i], qdd[i]
            mujoco.mj_inverse(m, d)
            energy += (float(d.qfrc_inverse[0]) - tau_w[i]) * v[i] * h
        return energy / duration

    def _samples(self, kind: str, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q at the sample instants k T (the motions are periodic, so k = -1 is defined)."""
        a = AMPLITUDE
        if kind == "slow":
            return ks, a * np.sin(SLOW_THETA * ks)
        return ks, np.where(ks % 2 == 0, 0.0, a)

    def boundary(self, K: float, B: float, iterations: int = 14) -> float:
        """b* [N m s/rad]: the least damping at which the mean power is >= 0 under every test
        motion (bisection; the power is affine in b)."""
        hi = 2.0 * colgate_line(K, B) + 1e-3
        worst = 0.0
        for kind in MOTIONS:
            if self.mean_power(K, B, hi, kind) < 0:
                return math.inf
            lo, top = 0.0, hi
            if self.mean_power(K, B, lo, kind) >= 0:
                continue
            for _ in range(iterations):
                mid = 0.5 * (lo + top)
                if self.mean_power(K, B, mid, kind) >= 0:
                    top = mid
                else:
                    lo = mid
            worst = max(worst, 0.5 * (lo + top))
        return worst
