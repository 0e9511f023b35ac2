"""Bilateral impedance control, Dual Motion Transmission Method (section 4.1, Fig. 10).

Each side gives its arm the same target impedance relative to the other arm:
    F_EXT = M Xdd + B (Xd - Xd_other) + K (X - X_other)                      (6)
and realises it with the blocks of Fig. 10:
    FK and Jacobian -> Xdd = M^-1 (F_EXT - B (Xd - Xd_d) - K (X - X_d))        (7)
    -> thetadd = J^-1 (Xdd - Jdot thetad)                                     (10)
    -> Newton-Euler with F_EXT: tau = RNEA(theta, thetad, thetadd) - J^T F_EXT
plus the identified gear friction model and, on the master, minus the wire's known pull.
Adding both sides' equations gives F_o = F_e in steady contact (eq 5).

With a 7-DOF slave (section 4.2) J3 is left out of J (6x6), thetadd_3 = 0 in the
Newton-Euler call, and J3 is PD-controlled to the operator's theta3.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from telesar.control.base import (
    ROLL_PD,
    ChannelFrame,
    ControlLaw,
    Measurement,
    ParameterError,
    ParamSpec,
    SideController,
    damping_spec,
    solve_task,
    stiffness_spec,
)

Array = np.ndarray

#: Largest natural frequency sqrt(K/M) [rad/s] and damping rate B/M [1/s] accepted: at the
#: 1 kHz tick omega*dt <= 0.1 and (B/M)*dt <= 0.4 keep the discrete loop well inside its
#: stability region (1st-order F/T filter included).
MAX_OMEGA = 100.0
MAX_DAMPING_RATE = 400.0


class ImpedanceSide(SideController):
    """One side of the bilateral impedance law (the same code on master and slave)."""

    def torque(self, m: Measurement, remote: ChannelFrame) -> Array:
        task, s, arm = self.task, m.task, self.arm
        M, B, K = self.selected("M"), self.selected("B"), self.selected("K")
        e = task.error(s, remote.pose)
        ed = s.xd - remote.xd
        if self.port is None:
            xdd = (m.f_ext - B * ed - K * e) / M  # eq 7, diagonal target impedance
        else:  # the coupling to the other arm through a passivity port
            xdd = (m.f_ext + self.port(m, -B * ed - K * e)) / M
        active = task.active
        if len(active) == arm.nv:
            qdd = solve_task(s.J, xdd - s.jdot_qdot)  # eq 10
        else:
            qdd = np.zeros(arm.nv)
            qdd[active] = solve_task(s.J, xdd - s.jdot_qdot)  # eq 10; thetadd_3 = 0 if excluded
        tau = arm.rnea(m.q, m.qd, qdd) - task.generalized(s, m.f_ext)
        tau += arm.friction(m.qd)
        if self.ctx.wire_force is not None:
            tau -= s.J_full[:3].T.dot(self.ctx.wire_force)
        self.pd_roll(m, remote, tau)
        return tau


class ImpedanceLaw(ControlLaw):
    name = "impedance"
    master_side = ImpedanceSide
    slave_side = ImpedanceSide
    title = "Bilateral impedance (Dual Motion Transmission)"
    description = (
        "Both arms get the target impedance M Xdd + B (Xd - Xd_other) + K (X - X_other) = F_EXT, "
        "realised by inverse dynamics (Fig. 10); F_o = F_e in steady contact (eq 5)."
    )
    # Paper defaults: M = 6 kg, B = 2 kgf/(m/s) = 19.6 N s/m, K = 2 kgf/m = 19.6 N/m. The
    # rotational analogues keep the same natural frequency and damping ratio with a radius
    # of gyration of 0.1 m: M_r = 6 * 0.1^2 kg m^2, B_r = K_r = 19.6 * 0.1^2.
    param_specs = (
        ParamSpec(
            "M",
            6,
            (6.0, 6.0, 6.0, 0.06, 0.06, 0.06),
            "kg",
            "kg m^2",
            0.1,
            100.0,
            0.001,
            10.0,
            description="target inertia",
        ),
        damping_spec("B", "target damping relative to the other arm"),
        stiffness_spec("K", "target stiffness relative to the other arm"),
        *ROLL_PD,
    )

    def check(self, params: Mapping[str, Array]) -> None:
        M, B, K = params["M"], params["B"], params["K"]
        for i in range(6):
            if np.sqrt(K[i] / M[i]) > MAX_OMEGA:
                raise ParameterError(
                    f"K[{i}]",
                    f"sqrt(K/M) = {np.sqrt(K[i] / M[i]):.1f} rad/s is too stiff for M[{i}] = {M[i]:g}",
                    f"K[{i}] <= {MAX_OMEGA**2 * M[i]:g} (sqrt(K/M) <= {MAX_OMEGA:g} rad/s)",
                )
            if B[i] / M[i] > MAX_DAMPING_RATE:
                raise ParameterError(
                    f"B[{i}]",
                    f"B/M = {B[i] / M[i]:.1f} 1/s is too large for M[{i}] = {M[i]:g}",
                    f"B[{i}] <= {MAX_DAMPING_RATE * M[i]:g} (B/M <= {MAX_DAMPING_RATE:g} 1/s)",
                )
