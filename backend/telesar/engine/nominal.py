"""The controllers' own MuJoCo models of the arms (never the plant's data), and the
compiled arm algebra on them callable from Python (the cross-checks against Pinocchio)."""

from __future__ import annotations

import ctypes
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from telesar.engine import layout
from telesar.engine.library import load

if TYPE_CHECKING:
    from telesar.arms.model import ArmModel

Array = np.ndarray
#: Radius and height [m] of the 0.5 kg forearm weight (ArmModel.set_payload, the scenes).
PAYLOAD_R, PAYLOAD_H = 0.055, 0.04


def _np(field: object) -> Array:
    """A numpy view of a ctypes array field (shares its memory)."""
    return np.ctypeslib.as_array(field)


class NominalArm:
    """The controllers' own MuJoCo model of one arm: the arm's MJCF, locked joints held at
    their lock angles (a reduced model), the forearm payload body's mass set on demand."""

    def __init__(self, arm: ArmModel) -> None:
        self.arm = arm
        self.model = mujoco.MjModel.from_xml_path(arm.spec.path)
        self.data = mujoco.MjData(self.model)
        m = self.model
        for name, value in arm.locked.items():
            self.data.qpos[m.jnt_qposadr[m.joint(name).id]] = value
        self.dof = [int(m.jnt_dofadr[m.joint(n).id]) for n in arm.joint_names]
        site = m.site(arm.spec.wrist_site)
        self.site, self.site_body = int(site.id), int(site.bodyid[0])
        self.payload_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "forearm_weight")

    def fill(self, a: layout.Arm, payload_mass: float = 0.0) -> None:
        arm = self.arm
        a.m, a.d = self.model._address, self.data._address
        a.nv, a.nvm = arm.nv, self.model.nv
        _np(a.dof)[: arm.nv] = self.dof
        a.site, a.site_body, a.payload_body = self.site, self.site_body, self.payload_body
        set_payload(a, payload_mass)
        _np(a.damping)[: arm.nv] = arm._damping
        _np(a.frictionloss)[: arm.nv] = arm._friction
        _np(a.tau_max)[: arm.nv] = arm.tau_max


def set_payload(a: layout.Arm, mass: float) -> None:
    """The payload of the dynamic model [kg] (a 0.055 m x 0.04 m cylinder, 0: none)."""
    r, h = PAYLOAD_R, PAYLOAD_H
    a.payload_mass = mass
    side = mass * (3 * r * r + h * h) / 12.0
    _np(a.payload_inertia)[:] = (side, side, 0.5 * mass * r * r)


class ArmAlgebra:
    """The compiled arm algebra of one ArmModel, callable from Python (tests, checks)."""

    def __init__(self, arm: ArmModel, payload_mass: float = 0.0) -> None:
        self.lib = load()
        self.nominal = NominalArm(arm)
        self.arm = layout.Arm()
        self.nominal.fill(self.arm, payload_mass)
        self.nv = arm.nv

    def evaluate(self, q: Array, qd: Array, qdd: Array, payload: bool = True) -> dict[str, Array]:
        """Wrist p [m], R, J (6 x nv, LOCAL_WORLD_ALIGNED), jdot_qdot (6), rnea tau [N m],
        gravity g [N m] and mass matrix M [kg m^2] at (q, qd, qdd)."""
        n = self.nv
        q, qd, qdd = (np.ascontiguousarray(x, dtype=float) for x in (q, qd, qdd))
        out = {
            "p": np.zeros(3),
            "R": np.zeros(9),
            "J": np.zeros((6, n)),
            "jdot_qdot": np.zeros(6),
            "tau": np.zeros(n),
            "g": np.zeros(n),
            "M": np.zeros((n, n)),
        }
        self.lib.ts_arm_algebra(
            ctypes.byref(self.arm),
            q.ctypes.data,
            qd.ctypes.data,
            qdd.ctypes.data,
            int(payload),
            *(out[k].ctypes.data for k in ("p", "R", "J", "jdot_qdot", "tau", "g", "M")),
        )
        out["R"] = out["R"].reshape(3, 3)
        return out
