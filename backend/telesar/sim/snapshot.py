"""A consistent copy of a session's state after a tick (`Session.snapshot()`).

Frames and signs:
- master pose: the grip (master_wrist site) in the operator's shoulder frame; slave pose:
  the wrist (slave_wrist site) in the slave's shoulder frame. x forward, y left, z up [m].
- F_o: the wrench the operator's hand applies to the master grip, as the grip's F/T
  sensor measures it (filtered), operator shoulder-frame axes, about the grip point.
- F_e: the wrench the slave applies to its environment (the negative of what acts on
  the slave's hand), slave shoulder-frame axes, about the wrist point. Steady contact
  under the impedance law gives F_o = F_e (eq 5).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from telesar.sim.config import Environment
from telesar.sim.head import HeadSnapshot

Array = np.ndarray


@dataclass(frozen=True)
class ArmSnapshot:
    q: Array  # [rad]
    qd: Array  # [rad/s]
    tau: Array  # applied joint torques [N m]
    position: Array  # wrist position [m], own shoulder frame
    wxyz: Array  # wrist orientation, unit quaternion


class Live(NamedTuple):
    """What the ticks change, copied at one tick (`Session.live()` from the Python objects,
    `CompiledEngine.live()` from the C state while a runner's window is open): everything
    of a `Snapshot` but the settings, which only inputs change."""

    tick: int
    total_ticks: int
    q: tuple[Array, Array]  # master, slave joint angles [rad]
    qd: tuple[Array, Array]  # [rad/s]
    tau: tuple[Array, Array]  # applied joint torques [N m]
    ft: tuple[Array, Array]  # filtered F/T readings (master grip, slave wrist) [N, N m]
    op_p: Array  # the operator's smoothed hand target [m]
    op_rot: Array  # its orientation (3 x 3 rotation matrix)
    op_v: Array  # its velocity [m/s]
    swivel: float  # [rad]
    theta3: float | None
    operator_q: Array | None
    saturated: bool
    aligning: bool
    bodies: dict[str, tuple[Array, Array]]  # world scene -> (xpos, xquat)
    head: HeadSnapshot | None
    # The channel's counters per direction (`Channel.stats()`) if read from the C state;
    # None: the Python channel's are current.
    network: dict[str, dict[str, float]] | None = None


class Derived(NamedTuple):
    """What a snapshot computes of a `Live` copy: both arms with their wrist poses (forward
    kinematics of the controllers' arm models at the plant's angles), the tracking error,
    the operator target's quaternion and F_e. `Session.derive` computes it with Pinocchio; a
    compiled engine's reader with the same values in C (`telesar.engine.compiled.LiveCopy`)."""

    master: ArmSnapshot
    slave: ArmSnapshot
    tracking_error: Array  # X_m - X_s (position [m], rotation vector [rad]), master's task
    target_wxyz: Array
    F_e: Array  # the negated slave F/T reading (`Snapshot.F_e`)


@dataclass(frozen=True)
class Snapshot:
    """A consistent copy of the session state after a tick."""

    t: float
    tick: int
    status: str
    fault: str | None
    law: str
    params: dict[str, list[float]]
    master: ArmSnapshot
    slave: ArmSnapshot
    F_o: Array
    F_e: Array
    tracking_error: Array  # task error X_m - X_s (position [m], rotation vector [rad])
    target_position: Array
    target_wxyz: Array
    swivel: float  # the operator's swivel [rad]
    theta3: float | None  # the operator's shoulder roll from the swivel IK [rad]
    operator_q: Array | None  # the operator's arm (swivel IK), for the ghost
    environment: Environment
    bodies: dict[str, tuple[Array, Array]]  # world scene -> (xpos (nbody,3), xquat (nbody,4))
    saturated: bool
    operator_state: str  # active | frozen | damped (operator watchdog)
    driver: str | None  # who holds the control lock, if anyone
    recording: str | None  # path of the recording in progress
    total_ticks: int  # ticks since creation (never reset)
    goal_position: Array  # the operator's intended hand position [m]
    goal_wxyz: Array  # its orientation, unit quaternion
    goal_swivel: float  # [rad]
    # network and passivity (issue 10): settings and per direction the delay applied [ms],
    # packets sent and lost; the passivity tool and its energy meters [J]
    network: dict[str, Any]
    passivity: dict[str, Any]
    head: HeadSnapshot | None = None  # the robot head (telesar.sim.head); None without one
    target_speed: float = 0.0  # |velocity| of the operator's hand target [m/s]
