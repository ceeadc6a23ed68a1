"""Rotations: ZYX Euler angles, quaternions (ROS order x, y, z, w), SO(3) hat/vee.

Body→world rotation ``R = Rz(ψ) Ry(θ) Rx(φ)`` (the thesis writes ``R_{x,ψ}`` for the last
factor and prints the elementary matrices transposed; the product it gives is this standard
ZYX one, which :func:`euler_zyx_to_matrix` returns and the tests check entry by entry).
All angles rad.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.checks import finite_array
from aerial_manipulator.errors import InputError


def rot_x(a: float) -> np.ndarray:
    """Rotation by ``a`` rad about x (active, right-handed)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` rad about y (active, right-handed)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation by ``a`` rad about z (active, right-handed)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zyx_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body→world R = Rz(yaw) Ry(pitch) Rx(roll), the closed form of thesis 2.1.1."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cp * ct, cp * st * sf - cf * sp, sp * sf + cp * cf * st],
        [ct * sp, cp * cf + sp * st * sf, cf * sp * st - cp * sf],
        [-st, ct * sf, ct * cf],
    ])


def matrix_to_euler_zyx(R) -> tuple[float, float, float]:
    """(roll, pitch, yaw), rad, of a body→world rotation matrix; pitch in [−π/2, π/2]."""
    R = finite_array('R', R, (3, 3))
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def hat(v) -> np.ndarray:
    """Skew-symmetric matrix of a 3-vector: hat(a) @ b = a × b."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(S) -> np.ndarray:
    """Inverse of :func:`hat` (takes the skew part of S)."""
    S = np.asarray(S, dtype=float)
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) * 0.5


def quat_to_matrix(q_xyzw) -> np.ndarray:
    """Rotation matrix of a unit quaternion given in ROS order (x, y, z, w)."""
    x, y, z, w = finite_array('quaternion', q_xyzw, (4,))
    n = x * x + y * y + z * z + w * w
    if n < 1e-12:
        raise InputError('quaternion has zero norm')
    s = 2.0 / n
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def matrix_to_quat(R) -> np.ndarray:
    """Unit quaternion (x, y, z, w), ROS order, w ≥ 0, of a rotation matrix."""
    R = finite_array('R', R, (3, 3))
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def euler_zyx_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = np.array([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ])
    return q if q[3] >= 0 else -q


def quat_to_euler_zyx(q_xyzw) -> tuple[float, float, float]:
    """(roll, pitch, yaw), rad, of a quaternion in ROS order (x, y, z, w).

    ``matrix_to_euler_zyx(quat_to_matrix(q))`` reads five entries of the matrix; this computes
    just those five, with the same operations in the same order, so the result is the same
    to the last bit (a test holds it to that) at a fifth of the cost — every node of the
    control path converts each imu sample."""
    ok = False
    if type(q_xyzw) in (tuple, list) or (isinstance(q_xyzw, np.ndarray)
                                         and q_xyzw.shape == (4,)):
        try:
            x, y, z, w = map(float, q_xyzw)
            ok = math.isfinite(x + y + z + w) or all(map(math.isfinite, (x, y, z, w)))
        except (TypeError, ValueError):
            pass
    if not ok:   # anything else as quat_to_matrix takes it (or refuses it, naming why)
        x, y, z, w = finite_array('quaternion', q_xyzw, (4,))
    n = x * x + y * y + z * z + w * w
    if n < 1e-12:
        raise InputError('quaternion has zero norm')
    s = 2.0 / n
    r20, r21, r22 = s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)
    r10, r00 = s * (x * y + z * w), 1 - s * (y * y + z * z)
    pitch = -math.asin(max(-1.0, min(1.0, r20)))
    return math.atan2(r21, r22), pitch, math.atan2(r10, r00)
