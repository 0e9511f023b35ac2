"""Rotation helpers: rotation vectors, quaternions (w, x, y, z) and pose errors."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

Array = np.ndarray


def log3(R: Array) -> Array:
    """Rotation vector [rad] of a rotation matrix."""
    return pin.log3(np.asarray(R, dtype=float))  # a new array


def exp3(w: Array) -> Array:
    """Rotation matrix of a rotation vector [rad]."""
    return pin.exp3(np.asarray(w, dtype=float))


def cross3(a: Array, b: Array) -> Array:
    """Cross product of two 3-vectors (np.cross's arithmetic, without its overhead)."""
    a0, a1, a2 = _floats3(a)
    b0, b1, b2 = _floats3(b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], dtype=float)


def _floats3(v: Array) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def quat_to_mat(wxyz: Array) -> Array:
    """Rotation matrix of a unit quaternion (w, x, y, z); the quaternion is normalised."""
    w, x, y, z = np.asarray(wxyz, dtype=float) / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def mat_to_quat(R: Array) -> Array:
    """Unit quaternion (w, x, y, z) of a rotation matrix, with w >= 0 (Shepperd's method;
    pure numpy: pinocchio 4.1's Quaternion(R) leaks 80 bytes per call). Scalar arithmetic
    on Python floats (IEEE double, as numpy's scalars: the same bits, ~4x faster)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = np.asarray(R, dtype=float).tolist()
    t = m00 + m11 + m22
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        v = [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        v = [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        v = [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        v = [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
    q = np.array(v)
    q /= math.sqrt(q.dot(q))  # np.linalg.norm's own arithmetic, without its dispatch
    return q if q[0] >= 0 else -q


def pose_error(p: Array, R: Array, p_ref: Array, R_ref: Array) -> Array:
    """6-vector error of pose (p, R) from (p_ref, R_ref) in the common (shoulder) frame.

    Position difference p - p_ref [m], then the rotation vector of R R_ref^T [rad]
    (world-frame orientation error, the quantity paired with the world angular velocity).
    """
    out = np.empty(6)
    out[:3] = p - p_ref
    out[3:] = pin.log3(np.asarray(R).dot(np.asarray(R_ref).T))
    return out
