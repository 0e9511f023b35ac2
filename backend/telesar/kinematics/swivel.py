"""Analytic inverse kinematics of the 7-DOF slave arm from wrist pose and swivel angle.

Section 4.2 of Tadakuma et al. 2005, eqs 11-15. The 6-DOF master gives the wrist position
P and orientation R; the seventh number, the swivel angle phi of the elbow about the
shoulder-wrist line, comes from the accelerometer on the operator's upper arm
(`telesar.kinematics.accelerometer`, eq 14). From (P, R, phi) all seven joint angles follow
in closed form:

    L3 = |P|, n = P / L3
    cos(alpha) = (L1^2 + L3^2 - L2^2) / (2 L1 L3)                       (11)
    c = L1 cos(alpha) n,  r = L1 sin(alpha)                              (12)
    u = (n_z, 0, -n_x) / sqrt(n_x^2 + n_z^2),  v = n x u                 (13)
    E(phi) = c + r (cos(phi) u + sin(phi) v)                             (15)

then J4 from the shoulder-elbow-wrist triangle, J1 and J2 from the upper-arm direction E/L1,
J3 from the forearm direction (P - E)/L2 seen after J1 and J2, and J5..J7 from the remaining
wrist rotation.

Frames and chain (read from `models/telesar_slave/telesar_slave.xml`; `ArmGeometry.from_mjcf`
checks that the file has this structure): shoulder centre at the origin, x forward, y left,
z up [m]; at q = 0 the arm hangs straight down.

    R_wrist = Ry(-q1) Rx(-q2) Rz(q3) Ry(-q4) Rz(q5) Ry(-q6) Rx(q7) Q0
    E       = L1 Ry(-q1) Rx(-q2) (0, 0, -1)
    P       = E + L2 Ry(-q1) Rx(-q2) Rz(q3) Ry(-q4) (0, 0, -1)

Q0 is the constant rotation of the `slave_wrist` site in the hand body (the task frame is the
identity at the home keyframe q = (0, 10, 0, 90, 0, 0, 0) deg).

Swivel sign convention. u is eq 13 taken literally in our axes: it lies in the x-z (sagittal)
plane, is perpendicular to n, and for a forward reach (n = +x) it is -z, so phi = 0 puts the
elbow *below* the shoulder-wrist line (the natural posture). v = n x u always has a positive
y component, so phi is a right-handed rotation of the elbow about n (shoulder to wrist):
phi > 0 swings the elbow towards +y (inwards, towards the body, for this right arm),
phi < 0 swings it outwards (abduction). J2's range 0..180 deg allows the upper arm only on the
y <= 0 side, i.e. E_y = c n_y + r sqrt(n_x^2 + n_z^2) sin(phi) <= 0; for a forward reach that
is phi in [-180, 0] deg, and phi = 0 sits exactly on J2's 0 deg stop. Eq 13 is undefined when
n is along +-y (the wrist straight to the side): `solve` and `swivel_angle` raise
`UnreachableError` there.

All angles are wrapped to (-pi, pi]. `solve` is pure numpy / math (no Pinocchio) so that it
can run in the 1 kHz control loop.

(long because the closed form, its scalar fast path for the 1 kHz loop and the joint-limit
handling all follow one derivation, eqs 11-15, and read best together)
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import mujoco
import numpy as np

from telesar.arms.spec import SLAVE
from telesar.errors import ParameterError, UnreachableError
from telesar.validation import finite_array

Array = np.ndarray

#: Below this value of sqrt(n_x^2 + n_z^2) the swivel frame of eq 13 is undefined.
LATERAL_TOL = 1e-9
#: Joint-limit tolerance [rad]: a solution this close outside a range still counts as inside.
LIMIT_TOL = 1e-9
#: Distance tolerance [m] of the reach check (the boundary itself is reachable).
REACH_TOL = 1e-12
#: Below this value a direction's component is treated as zero (shoulder / elbow singular).
_DEGENERATE = 1e-12

_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: Below this conditioning (|sin q4|, |cos q6|) `solve` computes the branch with numpy
#: matrix products as the reference code does; above it the scalar closed form agrees with
#: them to ~1e-13 rad.
_ILL_CONDITIONED = 1e-2
#: Branch distances closer than this are compared with the reference arithmetic.
_TIE = 1e-9

# The chain `solve` and `forward` implement; `ArmGeometry.from_mjcf` checks the model has it.
_JOINTS = ("J1_joint", "J2_joint", "J3_joint", "J4_joint", "J5_joint", "J6_joint", "J7_joint")
_AXES = ((0, -1, 0), (-1, 0, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, -1, 0), (1, 0, 0))
_ELBOW_BODY = "slave_forearm"  # J4's body, at (0, 0, -L1) in the upper-arm frame
_WRIST_BODY = "slave_wrist1"  # J5's body, at (0, 0, -L2) in the forearm frame
_HAND_BODY = "slave_hand"
_SITE = "slave_wrist"


def wrap(angle: float) -> float:
    """Angle [rad] wrapped to (-pi, pi]."""
    return math.pi - (math.pi - angle) % _TWO_PI


def _rx(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _readonly(a: Array) -> Array:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class _Scalars:
    Q0: tuple[float, ...]  # row-major
    q_min: list[float]
    q_max: list[float]
    q_home: list[float]
    reach: tuple[float, float]


@dataclass(frozen=True, eq=False)
class ArmGeometry:
    """What the analytic IK needs of the slave arm, read from its MJCF.

    L1 shoulder-elbow and L2 elbow-wrist lengths [m]; Q0 the constant rotation of the task
    site in the last wrist body; q_min, q_max the joint ranges [rad]; q_home the `home`
    keyframe [rad]; joint_names in chain order.
    """

    L1: float
    L2: float
    Q0: Array
    q_min: Array
    q_max: Array
    q_home: Array
    joint_names: tuple[str, ...]

    @classmethod
    def from_mjcf(cls, path: str | os.PathLike[str] | None = None) -> ArmGeometry:
        """The geometry of the slave MJCF at `path` (default: the slave model). Cached."""
        return _load_geometry(os.fspath(path)) if path is not None else _slave_geometry()

    @property
    def reach(self) -> tuple[float, float]:
        """(min, max) shoulder-wrist distance [m] that J4's range allows."""
        return self.distance(float(self.q_max[3])), self.distance(float(self.q_min[3]))

    @cached_property
    def _scalars(self) -> _Scalars:
        """The arrays as Python floats, for the scalar code of `solve`."""
        return _Scalars(
            Q0=tuple(self.Q0.ravel().tolist()),
            q_min=self.q_min.tolist(),
            q_max=self.q_max.tolist(),
            q_home=self.q_home.tolist(),
            reach=self.reach,
        )

    def distance(self, q4: float) -> float:
        """Shoulder-wrist distance [m] at elbow angle q4 [rad] (q4 = 0: arm straight)."""
        L1, L2 = self.L1, self.L2
        return math.sqrt(L1 * L1 + L2 * L2 + 2.0 * L1 * L2 * math.cos(q4))


@lru_cache(maxsize=1)
def _slave_geometry() -> ArmGeometry:
    return _load_geometry(SLAVE.path)  # resolving the path costs more than a solve


@lru_cache(maxsize=8)
def _load_geometry(path: str) -> ArmGeometry:
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)

    def fail(what: str) -> ValueError:
        return ValueError(f"{path}: {what}; telesar.kinematics.swivel assumes the TELESAR II chain")

    names = tuple(m.joint(i).name for i in range(m.njnt))
    if names != _JOINTS:
        raise fail(f"joints are {names}, expected {_JOINTS}")
    for i, axis in enumerate(_AXES):
        if not np.allclose(m.jnt_axis[i], axis, atol=1e-9) or np.any(m.jnt_pos[i] != 0):
            raise fail(f"{names[i]} axis {m.jnt_axis[i]} at {m.jnt_pos[i]}, expected {axis} at 0")
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    bodies = [m.body(m.jnt_bodyid[i]).name for i in range(m.njnt)] + [_HAND_BODY]
    for name in bodies:
        b = m.body(name)
        if not np.allclose(b.quat, identity, atol=1e-12):
            raise fail(f"body {name} is rotated (quat {b.quat})")
        if name not in (_ELBOW_BODY, _WRIST_BODY) and np.any(b.pos != 0):
            raise fail(f"body {name} is offset by {b.pos}")
    if bodies[3] != _ELBOW_BODY or bodies[4] != _WRIST_BODY:
        raise fail(f"J4/J5 bodies are {bodies[3]}/{bodies[4]}")
    lengths = []
    for name in (_ELBOW_BODY, _WRIST_BODY):
        pos = m.body(name).pos
        if pos[0] != 0 or pos[1] != 0 or pos[2] >= 0:
            raise fail(f"body {name} at {pos}, expected (0, 0, -L)")
        lengths.append(float(-pos[2]))
    site = m.site(_SITE)
    if m.body(site.bodyid[0]).name != _HAND_BODY or np.any(site.pos != 0):
        raise fail(f"site {_SITE} must sit at the origin of {_HAND_BODY}")
    Q0 = np.zeros(9)
    mujoco.mju_quat2Mat(Q0, site.quat / np.linalg.norm(site.quat))
    key = m.key("home").id
    mujoco.mj_resetDataKeyframe(m, d, key)
    return ArmGeometry(
        L1=lengths[0],
        L2=lengths[1],
        Q0=_readonly(Q0.reshape(3, 3)),
        q_min=_readonly(m.jnt_range[:, 0]),
        q_max=_readonly(m.jnt_range[:, 1]),
        q_home=_readonly(d.qpos),
        joint_names=names,
    )


@dataclass(frozen=True, eq=False)
class IKSolution:
    """Joint angles q [rad] (7, wrapped to (-pi, pi]), elbow position [m] and swivel [rad]."""

    q: Array
    elbow: Array
    phi: float


def _geometry(geometry: ArmGeometry | None) -> ArmGeometry:
    return geometry if geometry is not None else ArmGeometry.from_mjcf()


def _vector(name: str, x: object, shape: tuple[int, ...]) -> Array:
    return finite_array(name, x, shape)


def _swivel_frame(n: Array) -> tuple[Array, Array]:
    """u (eq 13) and v = n x u for the unit shoulder-wrist direction n."""
    u, v = _swivel_frame_scalar(float(n[0]), float(n[1]), float(n[2]))
    return np.array(u), np.array(v)


def _swivel_frame_scalar(
    nx: float, ny: float, nz: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """`_swivel_frame` on scalars: (u, v) as 3-tuples."""
    h = math.hypot(nx, nz)
    if h < LATERAL_TOL:
        raise UnreachableError(
            "swivel frame undefined: the wrist is straight to the side of the shoulder "
            f"(direction n = ({nx:.6f}, {ny:.6f}, {nz:.6f}) along the y axis), where eq 13, "
            "u = (n_z, 0, -n_x) / sqrt(n_x^2 + n_z^2), is singular"
        )
    u0, u2 = nz / h, -nx / h
    return (u0, 0.0, u2), (ny * u2, nz * u0 - nx * u2, -ny * u0)


def swivel_angle(P: Array, E: Array) -> float:
    """Swivel angle [rad] of elbow position E [m] for wrist position P [m] (inverse of eq 15).

    The angle of E about the shoulder-wrist line, measured from u towards v (eq 13), wrapped to
    (-pi, pi]. Returns 0.0 when E lies on the line (straight arm: the swivel is undefined).
    Raises UnreachableError when P is along +-y (eq 13 singular).
    """
    P = _vector("P", P, (3,))
    E = _vector("E", E, (3,))
    L3 = float(np.linalg.norm(P))
    if L3 == 0.0:
        raise UnreachableError("swivel undefined: the wrist is at the shoulder centre (|P| = 0)")
    u, v = _swivel_frame(P / L3)
    # u, v are perpendicular to n, so the component of E along n drops out.
    eu, ev = float(E @ u), float(E @ v)
    if math.hypot(eu, ev) < _DEGENERATE:
        return 0.0
    return wrap(math.atan2(ev, eu))


def forward(q: Array, geometry: ArmGeometry | None = None) -> tuple[Array, Array, Array]:
    """Wrist position P [m], task-frame rotation R (3x3) and elbow position E [m] at q [rad]."""
    g = _geometry(geometry)
    q = _vector("q", q, (7,))
    R02 = _ry(-q[0]) @ _rx(-q[1])
    R04 = R02 @ _rz(q[2]) @ _ry(-q[3])
    E = -g.L1 * R02[:, 2]
    P = E - g.L2 * R04[:, 2]
    R = R04 @ _rz(q[4]) @ _ry(-q[5]) @ _rx(q[6]) @ g.Q0
    return P, R, E


def _branch(
    q1: float, q2: float, q4: float, f: Array, RQ: tuple[float, ...], q3_ref: float
) -> tuple[tuple[float, ...], float]:
    """All seven angles for one shoulder branch (q1, q2) given forearm direction f and
    R Q0^T (row-major 9-tuple), and the branch's conditioning: min(|sin q4|, |cos q6|) as
    computed. Scalar code: the products of `_ry`, `_rx`, `_rz` written out."""
    ca, sa = math.cos(-q1), math.sin(-q1)
    cb, sb = math.cos(-q2), math.sin(-q2)
    # R02 = Ry(-q1) Rx(-q2) = [[ca, sa sb, sa cb], [0, cb, -sb], [-sa, ca sb, ca cb]]
    a00, a01, a02 = ca, sa * sb, sa * cb
    a10, a11, a12 = 0.0, cb, -sb
    a20, a21, a22 = -sa, ca * sb, ca * cb
    # Forearm direction after J1, J2 (R02^T f): (cos q3 sin q4, sin q3 sin q4, -cos q4).
    # numpy's product (BLAS rounding, as the array code): theta3 feeds the slave's PD.
    R02 = np.array((a00, a01, a02, a10, a11, a12, a20, a21, a22)).reshape(3, 3)
    fx, fy, _ = R02.T.dot(f).tolist()
    q3 = math.atan2(fy, fx) if math.hypot(fx, fy) > _DEGENERATE else q3_ref
    c3, s3 = math.cos(q3), math.sin(q3)
    c4, s4 = math.cos(-q4), math.sin(-q4)
    # R04 = R02 Rz(q3) Ry(-q4), columns 0..2 (row i: b_i0, b_i1, b_i2).
    t00, t10, t20 = a00 * c3 + a01 * s3, a10 * c3 + a11 * s3, a20 * c3 + a21 * s3
    b01, b11, b21 = a01 * c3 - a00 * s3, a11 * c3 - a10 * s3, a21 * c3 - a20 * s3
    b00, b10, b20 = t00 * c4 - a02 * s4, t10 * c4 - a12 * s4, t20 * c4 - a22 * s4
    b02, b12, b22 = t00 * s4 + a02 * c4, t10 * s4 + a12 * c4, t20 * s4 + a22 * c4
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = RQ
    # W = R04^T R Q0^T = Rz(q5) Ry(-q6) Rx(q7); the entries the angles need.
    w00 = b00 * r00 + b10 * r10 + b20 * r20
    w10 = b01 * r00 + b11 * r10 + b21 * r20
    w20 = b02 * r00 + b12 * r10 + b22 * r20
    w21 = b02 * r01 + b12 * r11 + b22 * r21
    w22 = b02 * r02 + b12 * r12 + b22 * r22
    c6 = math.hypot(w00, w10)
    q5 = math.atan2(w10, w00)
    q6 = math.atan2(w20, c6)
    q7 = math.atan2(w21, w22)
    return (wrap(q1), wrap(q2), wrap(q3), q4, wrap(q5), q6, wrap(q7)), min(math.hypot(fx, fy), c6)


def _branch_array(q1: float, q2: float, q4: float, f: Array, RQ: Array, q3_ref: float) -> tuple[float, ...]:
    """`_branch` with numpy matrix products: the reference arithmetic, used where the
    closed form is ill-conditioned (elbow straight, or wrist at |q6| = 90 deg), so that the
    last-bit differences of the two codes are not amplified into the angles."""
    R02 = _ry(-q1) @ _rx(-q2)
    fx, fy, _ = (R02.T @ f).tolist()
    q3 = math.atan2(fy, fx) if math.hypot(fx, fy) > _DEGENERATE else q3_ref
    R04 = R02 @ _rz(q3) @ _ry(-q4)
    (w00, _, _), (w10, _, _), (w20, w21, w22) = (R04.T @ RQ).tolist()  # Rz(q5) Ry(-q6) Rx(q7)
    q5 = math.atan2(w10, w00)
    q6 = math.atan2(w20, math.hypot(w00, w10))
    q7 = math.atan2(w21, w22)
    return wrap(q1), wrap(q2), wrap(q3), q4, wrap(q5), q6, wrap(q7)


def _violations(q: tuple[float, ...], lo: list[float], hi: list[float], names: tuple[str, ...]) -> list[str]:
    return [
        f"{names[i]} = {math.degrees(x):.3f} deg outside its range "
        f"[{math.degrees(lo[i]):g}, {math.degrees(hi[i]):g}] deg"
        for i, x in enumerate(q)
        if x < lo[i] - LIMIT_TOL or x > hi[i] + LIMIT_TOL
    ]


def _inside(q: tuple[float, ...], lo: list[float], hi: list[float]) -> bool:
    for x, a, b in zip(q, lo, hi, strict=True):  # noqa: SIM110 (a loop beats all() here)
        if x < a - LIMIT_TOL or x > b + LIMIT_TOL:
            return False
    return True


def _distance(q: tuple[float, ...], ref: Sequence[float]) -> float:
    total = 0.0
    for a, b in zip(q, ref, strict=True):
        total += (_PI - (_PI - (a - b)) % _TWO_PI) ** 2  # wrap(a - b) ** 2
    return total


def _floats(name: str, x: object, shape: tuple[int, ...]) -> tuple[Array, list[float]]:
    """x as an array and its entries (row-major) as floats; ParameterError unless it has
    `shape` and is finite."""
    a = finite_array(name, x, shape)
    return a, a.ravel().tolist()


def solve(
    P: Array,
    R: Array,
    phi: float,
    geometry: ArmGeometry | None = None,
    q_ref: Array | None = None,
    check_limits: bool = True,
) -> IKSolution:
    """Joint angles that put the wrist centre at P [m] with task rotation R at swivel phi [rad].

    Of the two shoulder branches (q1, q2) and (q1 + pi, pi - q2) the one inside the joint
    ranges and closest to `q_ref` (default: the home keyframe) is returned; singular
    shoulder / elbow configurations take the free angle from the reference. With
    `check_limits=False` the closest branch is returned even if outside the ranges, and the
    reach is only limited by the triangle |L1 - L2| <= |P| <= L1 + L2.

    Raises UnreachableError if |P| is outside the reach J4's range allows, if P is along
    +-y (eq 13 singular), or (check_limits) if no branch keeps every joint in its range.
    """
    g = _geometry(geometry)
    Pa, _ = _floats("P", P, (3,))
    Ra, _ = _floats("R", R, (3, 3))
    if not math.isfinite(phi):
        raise ParameterError("phi", f"not finite: {phi}")
    ref = None if q_ref is None else _floats("q_ref", q_ref, (7,))[1]
    q, E = solve_unchecked(Pa, Ra, phi, ref, check_limits, g)
    return IKSolution(q=np.array(q), elbow=np.array(E), phi=wrap(phi))


def solve_unchecked(
    P: Array,
    R: Array,
    phi: float,
    q_ref: Sequence[float] | None = None,
    check_limits: bool = True,
    geometry: ArmGeometry | None = None,
) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    """`solve` for the control loop: P a float array (3,), R a float array (3, 3), phi and
    q_ref (7 floats or None) finite, all unchecked. Returns the joint angles and the elbow
    position as tuples. Raises UnreachableError as `solve` does."""
    g = _geometry(geometry)
    c = g._scalars
    Px, Py, Pz = P.tolist()
    R9 = R.ravel().tolist()
    ref_l = c.q_home if q_ref is None else q_ref
    L1, L2 = g.L1, g.L2
    # |P| as np.linalg.norm computes it (BLAS dot): near the straight arm the elbow angle
    # amplifies the last bit of |P|.
    L3 = math.sqrt(P.dot(P))

    if check_limits:
        r_min, r_max = c.reach
    else:
        r_min, r_max = abs(L1 - L2), L1 + L2
    too_far, too_close = L3 - r_max > REACH_TOL, r_min - L3 > REACH_TOL
    if too_far or too_close:
        why = (
            f"J4 range {math.degrees(g.q_min[3]):g}..{math.degrees(g.q_max[3]):g} deg"
            if check_limits
            else "|L1 - L2|..L1 + L2"
        )
        where = "farther than" if too_far else "closer than"
        raise UnreachableError(
            f"wrist unreachable: it is {L3:.4f} m from the shoulder, {where} the arm allows; "
            f"reachable distance {r_min:.4f}..{r_max:.4f} m (L1 = {L1:g} m, L2 = {L2:g} m, "
            f"{why})"
        )
    nx, ny, nz = Px / L3, Py / L3, Pz / L3
    (ux, uy, uz), (vx, vy, vz) = _swivel_frame_scalar(nx, ny, nz)

    # Triangle shoulder-elbow-wrist. Heron's form keeps the sines exact near the straight arm.
    k = (L1 + L2 + L3) * (L1 + L2 - L3) * (L3 + L1 - L2) * (L3 - L1 + L2)
    K = math.sqrt(max(k, 0.0))  # 4 x triangle area
    q4 = math.atan2(K / (2.0 * L1 * L2), (L3 * L3 - L1 * L1 - L2 * L2) / (2.0 * L1 * L2))
    cs = (L1 * L1 + L3 * L3 - L2 * L2) / (2.0 * L3)  # eq 11-12: c = L1 cos(alpha) n
    r = K / (2.0 * L3)  # eq 12: L1 sin(alpha)
    cp, sp = math.cos(phi), math.sin(phi)
    Ex = cs * nx + r * (cp * ux + sp * vx)  # eq 15
    Ey = cs * ny + r * (cp * uy + sp * vy)
    Ez = cs * nz + r * (cp * uz + sp * vz)
    f = np.array(((Px - Ex) / L2, (Py - Ey) / L2, (Pz - Ez) / L2))

    # Upper-arm direction d = E / L1 = (cos q2 sin q1, -sin q2, -cos q2 cos q1).
    dx, dy, dz = Ex / L1, Ey / L1, Ez / L1
    h = math.hypot(dx, dz)
    q2 = math.atan2(-dy, h)
    q1 = math.atan2(dx, -dz) if h > _DEGENERATE else ref_l[0]
    # RQ = R Q0^T, row-major.
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R9
    q00, q01, q02, q10, q11, q12, q20, q21, q22 = c.Q0
    RQ = (
        r00 * q00 + r01 * q01 + r02 * q02,
        r00 * q10 + r01 * q11 + r02 * q12,
        r00 * q20 + r01 * q21 + r02 * q22,
        r10 * q00 + r11 * q01 + r12 * q02,
        r10 * q10 + r11 * q11 + r12 * q12,
        r10 * q20 + r11 * q21 + r12 * q22,
        r20 * q00 + r21 * q01 + r22 * q02,
        r20 * q10 + r21 * q11 + r22 * q12,
        r20 * q20 + r21 * q21 + r22 * q22,
    )
    q3_ref = ref_l[2]
    shoulders = ((q1, q2), (q1 + math.pi, math.pi - q2))
    candidates = []
    for a1, a2 in shoulders:
        qc, cond = _branch(a1, a2, q4, f, RQ, q3_ref)
        if cond < _ILL_CONDITIONED:
            qc = _branch_array(a1, a2, q4, f, R @ g.Q0.T, q3_ref)
        candidates.append(qc)
    lo, hi = c.q_min, c.q_max
    # The branches inside the ranges or, without the limit check, both; the closest wins.
    pool = [qc for qc in candidates if _inside(qc, lo, hi)] or ([] if check_limits else candidates)
    dist = [_distance(qc, ref_l) for qc in pool] if len(pool) == 2 else [0.0]
    if len(pool) == 2 and abs(dist[0] - dist[1]) < _TIE:
        # A near tie: decide it with the reference arithmetic.
        RQa = R @ g.Q0.T
        candidates = [_branch_array(a1, a2, q4, f, RQa, q3_ref) for a1, a2 in shoulders]
        pool = [qc for qc in candidates if _inside(qc, lo, hi)] or ([] if check_limits else candidates)
        dist = [_distance(qc, ref_l) for qc in pool] if len(pool) == 2 else [0.0]
    if pool:
        best = pool[1] if len(pool) == 2 and dist[1] < dist[0] else pool[0]  # min() keeps the first
    else:
        problems = [_violations(qc, lo, hi, g.joint_names) for qc in candidates]
        raise UnreachableError(
            "no joint solution inside the joint ranges for this wrist pose and swivel "
            f"phi = {math.degrees(phi):.3f} deg: "
            + "; other shoulder branch: ".join(", ".join(p) for p in problems)
        )
    return best, (Ex, Ey, Ez)
