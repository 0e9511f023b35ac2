"""Pieces shared by the two classical laws: the position-servo slave of eqs 21 and 26."""

from __future__ import annotations

import numpy as np

from telesar.control.base import ChannelFrame, Measurement, SideController, damping_spec, stiffness_spec

Array = np.ndarray

# Position-servo gains shared by the symmetric and force-feedback laws. Defaults equal the
# impedance law's K and B so that experiment 1 compares the structures, not the gains.
POSITION_GAINS = (
    stiffness_spec("Kp", "position gain on X_m - X_s"),
    damping_spec("Kv", "velocity gain on Xd_m - Xd_s"),
)


class PositionServoSlave(SideController):
    """Slave of eqs 21/26: F_ts = Kp (X_m - X_s) + Kv (Xd_m - Xd_s), tau = g + J^T F_ts."""

    def servo_force(self, m: Measurement, remote: ChannelFrame) -> Array:
        task, s = self.task, m.task
        e = -task.error(s, remote.pose)  # X_m - X_s
        ed = remote.xd - s.xd
        return self.selected("Kp") * e + self.selected("Kv") * ed

    def torque(self, m: Measurement, remote: ChannelFrame) -> Array:
        tau = self.gravity_compensation(m.q, m.task)
        f = self.servo_force(m, remote)
        if self.port is not None:
            f = self.port(m, f)
        tau += self.task.actuate(m.task, f)
        self.pd_roll(m, remote, tau)
        return tau
