"""The shared interface of every control law.

A law is a pair of controllers, one per side, that see only their local arm (a
`Measurement`) and what the other side sent over the channel (a `ChannelFrame`). Each
returns joint torques [N m]; the session saturates them at the motor limits.

Sign conventions (every 6-vector: force [N] then torque [N m] about the wrist point, in the
arm's shoulder/task frame):
- `Measurement.f_ext` is the wrench the outside applies *to this arm* at the wrist: the
  operator's hand on the master (= F_o), the environment on the slave (= -F_e).
- `ChannelFrame.force` is the sender's `f_ext` as measured.
- F_e, as reported, is the wrench the slave applies to the environment, so that steady
  contact under the impedance law gives F_o = F_e (eq 5).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from telesar.arms.model import ArmModel
from telesar.control.task import Task, TaskPose, TaskState
from telesar.errors import ParameterError
from telesar.validation import finite_array

Array = np.ndarray

#: Control period [s].
DT = 0.001

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a law: `size` 6 (translation xyz, rotation xyz) or 1.

    `lo`/`hi` are the bounds of the translational entries (or of a scalar), `lo_rot`/
    `hi_rot` those of the rotational ones; `lo_open` makes the lower bound exclusive.
    """

    name: str
    size: int
    default: tuple[float, ...]
    unit: str
    unit_rot: str
    lo: float
    hi: float
    lo_rot: float = 0.0
    hi_rot: float = 0.0
    lo_open: bool = False
    description: str = ""

    def bounds(self, i: int) -> tuple[float, float]:
        return (self.lo, self.hi) if (self.size == 1 or i < 3) else (self.lo_rot, self.hi_rot)

    def allowed(self) -> str:
        op = "<" if self.lo_open else "<="
        text = f"{self.lo:g} {op} value <= {self.hi:g} {self.unit}"
        if self.size == 6:
            text = (
                f"6 numbers: translation {self.lo:g} {op} x <= {self.hi:g} {self.unit}, "
                f"rotation {self.lo_rot:g} {op} x <= {self.hi_rot:g} {self.unit_rot}"
            )
        return text

    def validate(self, value: object) -> Array:
        """Return the value as a float array of `size`, or raise ParameterError."""
        if self.size == 6 and _size(value) == 1:  # a scalar where six numbers belong
            raise ParameterError(self.name, "expected 6 numbers, got 1", self.allowed())
        arr = finite_array(self.name, value, self.size, self.allowed())
        for i, v in enumerate(arr):
            lo, hi = self.bounds(i)
            if v > hi or v < lo or (self.lo_open and v <= lo):
                where = "" if self.size == 1 else f"[{i}]"
                raise ParameterError(f"{self.name}{where}", f"{v:g} is out of range", self.allowed())
        return arr

    def as_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "size": self.size,
            "default": list(self.default),
            "unit": self.unit,
            "unit_rotation": self.unit_rot if self.size == 6 else None,
            "min": self.lo,
            "max": self.hi,
            "min_rotation": self.lo_rot if self.size == 6 else None,
            "max_rotation": self.hi_rot if self.size == 6 else None,
            "min_exclusive": self.lo_open,
            "description": self.description,
        }


def _size(value: object) -> int | None:
    """How many numbers `value` holds (None: not numbers)."""
    try:
        return int(np.asarray(value, dtype=float).size)
    except (TypeError, ValueError):
        return None


@dataclass(frozen=True)
class Measurement:
    """A controller's local inputs for one tick: encoder angles q [rad] and rates qd
    [rad/s], the task state computed from them, and the F/T wrench `f_ext` (task space)."""

    q: Array
    qd: Array
    task: TaskState
    f_ext: Array

    # Built every tick: a plain __init__ (the generated frozen one costs 4x more).
    def __init__(self, q: Array, qd: Array, task: TaskState, f_ext: Array) -> None:
        d = self.__dict__
        d["q"], d["qd"], d["task"], d["f_ext"] = q, qd, task, f_ext


@dataclass(frozen=True)
class ChannelFrame:
    """What one side sends the other each tick: its task pose and velocity, its measured
    external task force, and (master to slave) the operator's shoulder roll theta3 [rad]
    and its rate [rad/s] from the swivel-angle IK. With a passivity tool on
    (`telesar.control.passivity`), also the sender's energy [J] put into the network so
    far (TDPA) and its wave variable [sqrt(W)] (wave transform)."""

    pose: TaskPose
    xd: Array
    force: Array
    theta3: float | None = None
    theta3d: float | None = None
    energy: float | None = None
    wave: Array | None = None

    def __init__(
        self,
        pose: TaskPose,
        xd: Array,
        force: Array,
        theta3: float | None = None,
        theta3d: float | None = None,
        energy: float | None = None,
        wave: Array | None = None,
    ) -> None:  # see Measurement.__init__
        d = self.__dict__
        d["pose"], d["xd"], d["force"], d["theta3"], d["theta3d"] = pose, xd, force, theta3, theta3d
        d["energy"], d["wave"] = energy, wave


@dataclass
class SideContext:
    """What a side controller knows of its arm beyond the model: the known constant wire
    force at the wrist [N] (master), and the joint under PD control (slave J3)."""

    wire_force: Array | None = None
    pd_joint: int | None = None
    extras: dict[str, object] = field(default_factory=dict)


class SideController(ABC):
    """One side of a law. Parameters are validated by the law before they get here."""

    #: A passivity port (`telesar.control.passivity`): called with the measurement and the
    #: task force [N, N m] the coupling to the other arm applies to this arm; returns the
    #: force to apply. None: no tool, the law's own arithmetic unchanged.
    port: Callable[[Measurement, Array], Array] | None = None

    def __init__(self, arm: ArmModel, task: Task, params: Mapping[str, Array], ctx: SideContext) -> None:
        self.arm = arm
        self.task = task
        self.ctx = ctx
        self.params: dict[str, Array] = {}
        self.set_params(params)

    def set_params(self, params: Mapping[str, Array]) -> None:
        """Replace the parameters (the way to change them: derived values are cached here)."""
        self.params = {k: np.asarray(v, dtype=float) for k, v in params.items()}
        self._selected = {k: self.task.select(v) for k, v in self.params.items() if v.size == 6}
        kp3, kd3 = self.params.get("Kp3"), self.params.get("Kd3")
        self._roll_gains = (float(kp3[0]), float(kd3[0])) if kp3 is not None and kd3 is not None else None

    def selected(self, name: str) -> Array:
        """`task.select(params[name])`, cached until the next `set_params`."""
        v = self._selected.get(name)
        if v is None:
            v = self._selected[name] = self.task.select(self.params[name])
        return v

    def gravity_compensation(self, q: Array, s: TaskState) -> Array:
        """g(q) of the nominal (CAD) model minus what the master's wire already carries
        [N m]. The classical laws have no dynamic model that tracks payloads: a weight added
        to the arm is felt (section 4.3, third experiment)."""
        tau = self.arm.nominal_gravity(q)
        if self.ctx.wire_force is not None:
            tau -= s.J_full[:3].T.dot(self.ctx.wire_force)
        return tau

    def pd_roll(self, m: Measurement, remote: ChannelFrame, tau: Array) -> None:
        """Add the shoulder-roll PD (section 4.2) to `tau` in place, if this side has one."""
        j = self.ctx.pd_joint
        if j is None or remote.theta3 is None:
            return
        gains = self._roll_gains
        if gains is None:
            raise KeyError("Kp3")  # a law with a PD joint must declare Kp3, Kd3 (ROLL_PD)
        kp, kd = gains
        ref_d = remote.theta3d or 0.0
        err = (remote.theta3 - float(m.q[j]) + _PI) % _TWO_PI - _PI
        tau[j] += kp * err + kd * (ref_d - float(m.qd[j]))

    @abstractmethod
    def torque(self, m: Measurement, remote: ChannelFrame) -> Array:
        """Joint torques [N m] for this tick."""


class ControlLaw(ABC):
    """A named pair of side controllers with declared, validated parameters. A law
    declares its side classes (`master_side`, `slave_side`); `master` and `slave` build
    them."""

    name: str = ""
    title: str = ""
    description: str = ""
    param_specs: tuple[ParamSpec, ...] = ()
    master_side: type[SideController]
    slave_side: type[SideController]

    def defaults(self) -> dict[str, Array]:
        return {p.name: np.array(p.default, dtype=float) for p in self.param_specs}

    def validate(
        self, params: Mapping[str, object] | None, base: Mapping[str, Array] | None = None
    ) -> dict[str, Array]:
        """Merge `params` over `base` (or the defaults) and check every value.

        Raises ParameterError naming the parameter and its allowed range.
        """
        specs = {p.name: p for p in self.param_specs}
        out = dict(base) if base is not None else self.defaults()
        for name, value in (params or {}).items():
            if name not in specs:
                raise ParameterError(name, f"not a parameter of law {self.name!r}", ", ".join(specs))
            out[name] = specs[name].validate(value)
        self.check(out)
        return out

    def check(self, params: Mapping[str, Array]) -> None:  # noqa: B027  (optional hook)
        """Cross-parameter checks (override)."""

    def describe(self) -> dict[str, object]:
        return {
            "name": self.name,
            "title": self.title,
            "description": self.description,
            "params": [p.as_dict() for p in self.param_specs],
        }

    def master(
        self, arm: ArmModel, task: Task, params: Mapping[str, Array], ctx: SideContext
    ) -> SideController:
        """The master-side controller."""
        return self.master_side(arm, task, params, ctx)

    def slave(
        self, arm: ArmModel, task: Task, params: Mapping[str, Array], ctx: SideContext
    ) -> SideController:
        """The slave-side controller."""
        return self.slave_side(arm, task, params, ctx)


#: Joint-acceleration norm [rad/s^2] beyond which J counts as near-singular: eq 10 then
#: asks for more than any of the motors can give, and damped least squares takes over.
SINGULAR_QDD = 500.0
#: Damping [task units^2] of that fallback.
SINGULAR_DAMPING = 1e-4


def solve_task(J: Array, rhs: Array) -> Array:
    """Joint accelerations from task accelerations: thetadd = J^-1 rhs (eq 10), exact for a
    square J; near a singularity (or for a non-square J) damped least squares,
    J^T (J J^T + d I)^-1 rhs, so that the arm does not whip."""
    if J.shape[0] == J.shape[1]:
        with np.errstate(all="ignore"):
            qdd = _solve(J, rhs)
        if np.isfinite(s := qdd.dot(qdd)) and s <= SINGULAR_QDD * SINGULAR_QDD:
            return qdd
    JJt = J.dot(J.T)
    JJt += _damped_eye(len(JJt), SINGULAR_DAMPING)  # + 0.0 off the diagonal: exact
    return J.T.dot(_solve(JJt, rhs))


@cache
def _damped_eye(n: int, damping: float) -> Array:
    eye = damping * np.eye(n)
    eye.flags.writeable = False
    return eye


def _solve(A: Array, b: Array) -> Array:
    """np.linalg.solve(A, b) for a square float A and vector b: the same LAPACK gufunc
    without the wrapper's checks (a singular A gives non-finite values, not an error)."""
    if _SOLVE1 is None:  # pragma: no cover - another numpy layout
        return np.linalg.solve(A, b)
    return _SOLVE1(A, b, signature="dd->d")


_SOLVE1: Any = getattr(getattr(np.linalg, "_umath_linalg", None), "solve1", None)


#: The paper's 2 kgf/m and 2 kgf/(m/s) [N/m, N s/m], and their rotational analogues with a
#: radius of gyration of 0.1 m [N m/rad, N m s/rad].
PAPER_GAIN = (19.6, 19.6, 19.6, 0.196, 0.196, 0.196)


def stiffness_spec(name: str, description: str) -> ParamSpec:
    """A 6-vector stiffness: 0..10000 N/m, 0..1000 N m/rad; default the paper's K."""
    return ParamSpec(
        name, 6, PAPER_GAIN, "N/m", "N m/rad", 0.0, 10000.0, 0.0, 1000.0, description=description
    )


def damping_spec(name: str, description: str) -> ParamSpec:
    """A 6-vector damping: 0..2000 N s/m, 0..200 N m s/rad; default the paper's B."""
    return ParamSpec(
        name, 6, PAPER_GAIN, "N s/m", "N m s/rad", 0.0, 2000.0, 0.0, 200.0, description=description
    )


#: Shared parameters of the shoulder-roll PD of the modified scheme (section 4.2).
ROLL_PD = (
    ParamSpec(
        "Kp3",
        1,
        (150.0,),
        "N m/rad",
        "",
        0.0,
        2000.0,
        description="stiffness of the slave's J3 (shoulder roll) PD to the operator's theta3",
    ),
    ParamSpec("Kd3", 1, (6.0,), "N m s/rad", "", 0.0, 200.0, description="damping of the slave's J3 PD"),
)
