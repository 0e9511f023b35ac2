"""Why the slave does not follow: explanations of a session's state, for people.

From a snapshot (and the session's fixed limits) this lists what is holding an arm back:
- `joint_limit`: a joint at or in the safety layer's virtual wall before its hard stop (the
  last WALL_MARGIN = 5 deg of its range; LIMIT_MARGIN = 6 deg counts, since a joint pressed
  against the wall rests at its start), with side (master/slave), joint and which end;
- `torque_saturation`: a joint's applied torque at its motor limit (Tables 3 and 5);
- `reach`: the operator's hand goal at the edge of the operator's reach (REACH = 0.55 m),
  or the slave's wrist at the edge of the slave's reach (arm stretched, J4 near 0);
- `wall`: the remote wall is up and the slave is pressing on it (|F_e| above CONTACT_FORCE);
- `speed_cap`: the operator target moving at its speed cap (MAX_TARGET_SPEED);
- `status`: e-stop, fault, operator watchdog or alignment, which override tracking.
Each item has `kind`, `message` (one sentence) and, where it applies, `side`, `joint`,
`end`, `value`, `limit`, `unit`. An empty list while tracking means nothing holds it back.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from telesar.sim.operator import MAX_TARGET_SPEED
from telesar.sim.safety import WALL_MARGIN

if TYPE_CHECKING:
    from telesar.sim.session import Session
    from telesar.sim.snapshot import Snapshot

#: Distance [rad] from a hard stop within which a joint counts as at its limit.
LIMIT_MARGIN = WALL_MARGIN + math.radians(1.0)
#: |F_e| [N] above which a raised wall counts as pushing back.
CONTACT_FORCE = 0.5
#: Fraction of a reach at which it counts as reached.
REACH_FRACTION = 0.98
#: Slave reach [m]: upper arm + forearm (models/README), and J4 [rad] below which the
#: elbow counts as stretched.
SLAVE_REACH = 0.57
STRETCHED_ELBOW = math.radians(8.0)
#: Applied torque at or above this fraction of the motor limit counts as saturated.
SATURATION_FRACTION = 0.999


def _deg(x: float) -> str:
    return f"{math.degrees(x):.1f} deg"


def _short(joint: str) -> str:
    return joint.removesuffix("_joint")


def joint_limits(
    side: str, names: tuple[str, ...], q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray
) -> list[dict[str, Any]]:
    """Joints inside the virtual wall before a hard stop."""
    if not ((q <= q_min + LIMIT_MARGIN).any() or (q >= q_max - LIMIT_MARGIN).any()):
        return []  # the usual case (array methods: np.any's dispatch costs more than the test)
    out = []
    for name, qi, lo, hi in zip(names, q.tolist(), q_min.tolist(), q_max.tolist(), strict=True):
        for end, limit, inside in (
            ("lower", lo, qi <= lo + LIMIT_MARGIN),
            ("upper", hi, qi >= hi - LIMIT_MARGIN),
        ):
            if math.isfinite(limit) and inside:
                out.append(
                    {
                        "kind": "joint_limit",
                        "side": side,
                        "joint": _short(name),
                        "end": end,
                        "value": qi,
                        "limit": limit,
                        "unit": "rad",
                        "message": f"{side} {_short(name)} is at its {end} limit "
                        f"({_deg(qi)}, stop at {_deg(limit)}): it cannot move further that way",
                    }
                )
    return out


def saturation(
    side: str, names: tuple[str, ...], tau: np.ndarray, tau_max: np.ndarray
) -> list[dict[str, Any]]:
    """Joints whose applied torque is at the motor limit."""
    if not (np.abs(tau) >= SATURATION_FRACTION * tau_max).any():
        return []
    out = []
    for name, t, tmax in zip(names, tau.tolist(), tau_max.tolist(), strict=True):
        if abs(t) >= SATURATION_FRACTION * tmax:
            out.append(
                {
                    "kind": "torque_saturation",
                    "side": side,
                    "joint": _short(name),
                    "end": "positive" if t > 0 else "negative",
                    "value": t,
                    "limit": tmax,
                    "unit": "N m",
                    "message": f"{side} {_short(name)} torque is saturated at {tmax:g} N m (its motor limit): "
                    "the law asks for more than the motor gives",
                }
            )
    return out


def explain(session: Session, snap: Snapshot) -> list[dict[str, Any]]:
    """Everything in `snap` that keeps the slave from following the operator."""
    from telesar.sim.inputs import REACH

    rig = session.rig
    out: list[dict[str, Any]] = []
    if snap.status == "estopped":
        out.append({"kind": "status", "message": "e-stopped: torques are off (damping only) until reset"})
    elif snap.status == "faulted":
        out.append({"kind": "status", "message": f"faulted ({snap.fault}): damping only until reset"})
    elif snap.status == "aligning":
        out.append({"kind": "status", "message": "aligning: the slave walks to the master before it tracks"})
    if snap.operator_state != "active":
        out.append(
            {
                "kind": "status",
                "message": f"operator input stopped: the master holds its pose ({snap.operator_state})",
            }
        )
    for name, side, arm in (("master", rig.master, snap.master), ("slave", rig.slave, snap.slave)):
        model = side.model
        out += joint_limits(name, model.joint_names, arm.q, model.q_min, model.q_max)
        out += saturation(name, model.joint_names, arm.tau, model.tau_max)
    goal = snap.goal_position if snap.goal_position is not None else snap.target_position
    g = float(np.linalg.norm(goal))
    if g >= REACH_FRACTION * REACH:
        out.append(
            {
                "kind": "reach",
                "side": "operator",
                "value": g,
                "limit": REACH,
                "unit": "m",
                "message": f"the hand goal is at the operator's reach ({g:.3f} of {REACH} m from the shoulder)",
            }
        )
    if rig.scenario == "telesar":
        d = float(np.linalg.norm(snap.slave.position))
        j4 = (
            rig.slave.model.joint_names.index("J4_joint") if "J4_joint" in rig.slave.model.joint_names else -1
        )
        stretched = j4 >= 0 and float(snap.slave.q[j4]) < STRETCHED_ELBOW
        if stretched or d >= REACH_FRACTION * SLAVE_REACH:
            out.append(
                {
                    "kind": "reach",
                    "side": "slave",
                    "value": d,
                    "limit": SLAVE_REACH,
                    "unit": "m",
                    "message": f"the slave's arm is stretched ({d:.3f} m of its {SLAVE_REACH} m reach)",
                }
            )
    env = snap.environment
    fe = float(np.linalg.norm(snap.F_e[:3]))
    if env.wall and fe > CONTACT_FORCE:
        out.append(
            {
                "kind": "wall",
                "side": "slave",
                "value": fe,
                "limit": env.wall_x,
                "unit": "N",
                "message": f"the slave presses on the wall at x = {env.wall_x:.2f} m with {fe:.1f} N",
            }
        )
    v = snap.target_speed
    if v >= MAX_TARGET_SPEED * 0.999:
        out.append(
            {
                "kind": "speed_cap",
                "side": "operator",
                "value": v,
                "limit": MAX_TARGET_SPEED,
                "unit": "m/s",
                "message": f"the hand target moves at its speed cap ({MAX_TARGET_SPEED} m/s): the goal jumped further",
            }
        )
    return out
