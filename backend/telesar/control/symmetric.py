"""Symmetry type, position-position (eqs 18-22, Fig. 15).

Both sides servo to the other's pose with the same gains:
    F_tm = F_ts = Kp (X_m - X_s) + Kv (Xd_m - Xd_s)                      (19), (21)
The master pushes back with -F_tm, the slave drives with F_ts; both compensate gravity
with the model (the master net of its wire). The operator then feels both arms:
    F_o = M_m Xdd_m + B_m Xd_m + M_s Xdd_s + B_s Xd_s + F_e              (22)
where M, B are the arms' own task-space inertia and friction (not compensated here).
"""

from __future__ import annotations

import numpy as np

from telesar.control.base import ROLL_PD, ChannelFrame, ControlLaw, Measurement
from telesar.control.position import POSITION_GAINS, PositionServoSlave

Array = np.ndarray


class SymmetricMaster(PositionServoSlave):
    """Master of eq 19: tau = g - J^T F_tm, with F_tm the same servo force as the slave's."""

    def torque(self, m: Measurement, remote: ChannelFrame) -> Array:
        # The servo force seen from the master: Kp (X_m - X_s) + Kv (Xd_m - Xd_s).
        task, s = self.task, m.task
        f_tm = self.selected("Kp") * task.error(s, remote.pose) + self.selected("Kv") * (s.xd - remote.xd)
        if self.port is not None:  # the force on the master is -F_tm
            return self.gravity_compensation(m.q, s) + task.actuate(s, self.port(m, -f_tm))
        return self.gravity_compensation(m.q, s) - task.actuate(s, f_tm)


class SymmetricLaw(ControlLaw):
    name = "symmetric"
    master_side = SymmetricMaster
    slave_side = PositionServoSlave
    title = "Symmetry type (position-position)"
    description = (
        "Master and slave servo to each other's pose with Kp, Kv (eqs 18-21); the operator feels "
        "both arms' inertia and friction (eq 22)."
    )
    param_specs = (*POSITION_GAINS, *ROLL_PD)
