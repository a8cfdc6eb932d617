"""The one place that converts between the simulation's ENU/FLU frames and MAVLink's NED/FRD.

Quaternions are (x, y, z, w) unless a name says ``_wxyz``.
ENU: x east, y north, z up.  NED: x north, y east, z down.
FLU: x forward, y left, z up.  FRD: x forward, y right, z down.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# ENU -> NED is the symmetric permutation (x, y, z) -> (y, x, -z); FLU -> FRD is diag(1, -1, -1).
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(v: ArrayLike) -> FloatArray:
    """A vector (or N×3 array of vectors) in ENU expressed in NED."""
    return np.asarray(v, dtype=float) @ _ENU_TO_NED.T


def ned_to_enu(v: ArrayLike) -> FloatArray:
    """A vector (or N×3 array) in NED expressed in ENU (the map is its own inverse)."""
    return np.asarray(v, dtype=float) @ _ENU_TO_NED.T


def flu_to_frd(v: ArrayLike) -> FloatArray:
    """A body vector in FLU expressed in FRD."""
    return np.asarray(v, dtype=float) @ _FLU_TO_FRD.T


def frd_to_flu(v: ArrayLike) -> FloatArray:
    """A body vector in FRD expressed in FLU (its own inverse)."""
    return np.asarray(v, dtype=float) @ _FLU_TO_FRD.T


def quat_xyzw_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(c) for c in np.asarray(q, dtype=float))
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0:
        raise ValueError("zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat_xyzw(r: ArrayLike) -> FloatArray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w = 0.25 * s
        x = (m[2, 1] - m[1, 2]) / s
        y = (m[0, 2] - m[2, 0]) / s
        z = (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w = (m[2, 1] - m[1, 2]) / s
        x = 0.25 * s
        y = (m[0, 1] + m[1, 0]) / s
        z = (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w = (m[0, 2] - m[2, 0]) / s
        x = (m[0, 1] + m[1, 0]) / s
        y = 0.25 * s
        z = (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w = (m[1, 0] - m[0, 1]) / s
        x = (m[0, 2] + m[2, 0]) / s
        y = (m[1, 2] + m[2, 1]) / s
        z = 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def attitude_flu_enu_to_frd_ned(q_xyzw: ArrayLike) -> FloatArray:
    """Body(FLU)->ENU attitude quaternion as PX4's body(FRD)->NED quaternion (x, y, z, w)."""
    r_enu_flu = quat_xyzw_to_matrix(q_xyzw)
    r_ned_frd = _ENU_TO_NED @ r_enu_flu @ _FLU_TO_FRD.T
    return matrix_to_quat_xyzw(r_ned_frd)


def attitude_frd_ned_to_flu_enu(q_xyzw: ArrayLike) -> FloatArray:
    """Inverse of :func:`attitude_flu_enu_to_frd_ned`."""
    r_ned_frd = quat_xyzw_to_matrix(q_xyzw)
    r_enu_flu = _ENU_TO_NED.T @ r_ned_frd @ _FLU_TO_FRD
    return matrix_to_quat_xyzw(r_enu_flu)


def matrix_to_euler_rpy(r: ArrayLike) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX convention) of a rotation matrix."""
    m = np.asarray(r, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    roll = math.atan2(m[2, 1], m[2, 2])
    yaw = math.atan2(m[1, 0], m[0, 0])
    return roll, pitch, yaw


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading measured from east counter-clockwise (ENU) -> from north clockwise (NED), wrapped."""
    return wrap_pi(math.pi / 2 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Inverse of :func:`yaw_enu_to_ned`."""
    return wrap_pi(math.pi / 2 - yaw_ned_rad)


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi
