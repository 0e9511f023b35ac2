"""Checks of a session's inputs before they are applied: the operator's hand position
(finite, within reach), orientation (a unit quaternion) and swivel, and an environment
change. Each raises ParameterError naming the input and what is allowed; nothing is applied
until every check has passed."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from telesar.errors import ParameterError
from telesar.sim.config import Environment
from telesar.validation import finite_array

Array = np.ndarray

#: Largest distance [m] of the operator's hand goal from the shoulder: the operator's (and
#: the slave's) reach L1 + L2 = 0.57 m, less 2 cm so the arms never reach full extension.
REACH = 0.55


def hand_position(position: object) -> Array:
    """A position [m] in the operator's shoulder frame within `REACH` of the shoulder."""
    p = finite_array("position", position, 3)
    # max |p_i| first: the norm of finite but huge entries would overflow.
    reach = float(np.abs(p).max())
    reach = reach if reach > REACH else float(np.linalg.norm(p))
    if reach > REACH:
        raise ParameterError(
            "position",
            f"|position| = {reach:.3f} m is beyond the operator's reach",
            f"|position| <= {REACH} m from the shoulder",
        )
    return p


def unit_quaternion(wxyz: object) -> Array:
    """A finite, non-zero quaternion (w, x, y, z), normalised without overflow."""
    q = finite_array("wxyz", wxyz, 4)
    scale = float(np.abs(q).max())
    if scale <= 1.0 and abs(float(q.dot(q)) - 1.0) < 1e-12:
        return q  # already unit: kept bit for bit (a replay feeds back what was logged)
    if scale < 1e-12:
        raise ParameterError("wxyz", "zero quaternion", "a non-zero quaternion (w, x, y, z)")
    q = q / scale
    return q / np.linalg.norm(q)


def swivel_angle(swivel: object) -> float:
    """A swivel angle [rad] in [-pi, pi]."""
    sw = float(finite_array("swivel", [swivel], 1)[0])
    if abs(sw) > np.pi:
        raise ParameterError("swivel", f"{sw:g} rad", "-pi <= swivel <= pi rad")
    return sw


def goal_speed(max_speed: object | None, ramp_time: object | None) -> float | None:
    """A goal's optional speed cap [m/s] (0 < max_speed <= MAX_TARGET_SPEED), or None; a
    `ramp_time` [s] (0 < ramp_time <= 60 s) is only checked here (the session turns it
    into the speed that covers the distance in that time). At most one of the two."""
    from telesar.sim.operator import MAX_TARGET_SPEED

    if max_speed is not None and ramp_time is not None:
        raise ParameterError("max_speed", "given with ramp_time", "one of max_speed or ramp_time")
    if max_speed is not None:
        v = float(finite_array("max_speed", [max_speed], 1)[0])
        if not 0.0 < v <= MAX_TARGET_SPEED:
            raise ParameterError("max_speed", f"{v:g} m/s", f"0 < max_speed <= {MAX_TARGET_SPEED} m/s")
        return v
    if ramp_time is not None:
        r = float(finite_array("ramp_time", [ramp_time], 1)[0])
        if not 0.0 < r <= 60.0:
            raise ParameterError("ramp_time", f"{r:g} s", "0 < ramp_time <= 60 s")
    return None


def environment_with(env: Environment, changes: dict[str, Any]) -> Environment:
    """A copy of `env` with `changes` (None values are skipped; unknown names refused)."""
    out = replace(env)
    for key, value in changes.items():
        if value is None:
            continue
        if key not in Environment.__dataclass_fields__:
            raise ParameterError(
                key, "unknown environment option", ", ".join(Environment.__dataclass_fields__)
            )
        setattr(out, key, value)
    return out
