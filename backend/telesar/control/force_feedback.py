"""Force-feedback type, position-force (eqs 23-27, Fig. 16).

The slave servos to the master's pose (eq 26, as in the symmetric law); the master is
driven by the force difference:
    F_tm = K_f (F_e - F_o)                                               (24)
so its motor adds K_f (F_o - F_e) along the operator's push. The operator then feels
    F_o = (M_m Xdd_m + B_m Xd_m) / (1 + K_f) + K_f / (1 + K_f) F_e        (27)
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from telesar.control.base import (
    ROLL_PD,
    ChannelFrame,
    ControlLaw,
    Measurement,
    ParamSpec,
    SideController,
)
from telesar.control.position import POSITION_GAINS, PositionServoSlave

Array = np.ndarray


class ForceFeedbackMaster(SideController):
    """Master of eq 24: tau = g + J^T K_f (F_o - F_e).

    F_o is this arm's measured external force; the slave sends its own measured external
    force f_s = -F_e, so F_o - F_e = F_o + f_s.
    """

    def set_params(self, params: Mapping[str, Array]) -> None:
        super().set_params(params)
        self._kf = float(self.params["Kf"][0])

    def torque(self, m: Measurement, remote: ChannelFrame) -> Array:
        kf = self._kf
        f_assist = kf * (m.f_ext + remote.force)
        return self.gravity_compensation(m.q, m.task) + self.task.actuate(m.task, f_assist)


class ForceFeedbackLaw(ControlLaw):
    name = "force_feedback"
    master_side = ForceFeedbackMaster
    slave_side = PositionServoSlave
    title = "Force-feedback type (position-force)"
    description = (
        "The slave servos to the master's pose (eq 26); the master is driven by K_f (F_o - F_e) "
        "(eq 24), so the operator feels its inertia divided by 1 + K_f (eq 27)."
    )
    # K_f = 2: the operator feels a third of the master's inertia and two thirds of F_e; the
    # 1st-order F/T filter and the arm's compliance make K_f above ~10 oscillate.
    param_specs = (
        *POSITION_GAINS,
        ParamSpec("Kf", 1, (2.0,), "1", "", 0.0, 10.0, description="force feedback gain (dimensionless)"),
        *ROLL_PD,
    )
