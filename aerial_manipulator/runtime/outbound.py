"""Arrays → messages: every ``*_msg`` builder takes arrays and a stamp in integer nanoseconds
and returns a filled message; every ``*_cdr`` twin returns the same message as a
:class:`.cdr.Encoded` (bytes when it leaves the process). The inbound half, with the checks,
is :mod:`.convert`, which re-exports these names (``convert.imu_msg``); the frame names and
:func:`ns_to_stamp` live here because both halves use them.

Conventions as :mod:`.convert`: SI units, quaternions (x, y, z, w), ``world`` / ``base_link``.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from geometry_msgs.msg import AccelStamped, PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import BatteryState, Imu, JointState

from aerial_manipulator.model.rotation import quat_to_matrix
from builtin_interfaces.msg import Time

from aerial_manipulator.runtime import cdr

FRAME_WORLD = 'world'
FRAME_BODY = 'base_link'
JOINT_NAMES = ('joint1', 'joint2')


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds (≥ 0) → ``builtin_interfaces/Time``."""
    sec, nsec = divmod(int(ns), cdr.NS_PER_S)
    return Time(sec=sec, nanosec=nsec)


def _fill_xyz(dst, v) -> None:
    dst.x, dst.y, dst.z = float(v[0]), float(v[1]), float(v[2])


def _fill_quat(dst, q) -> None:
    dst.x, dst.y, dst.z, dst.w = float(q[0]), float(q[1]), float(q[2]), float(q[3])


def pose_msg(stamp_ns: int, position, quaternion_xyzw, *, frame: str = FRAME_WORLD) -> PoseStamped:
    """Position (3,) m and orientation (x, y, z, w) → ``PoseStamped``."""
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    _fill_xyz(msg.pose.position, position)
    _fill_quat(msg.pose.orientation, quaternion_xyzw)
    return msg


def odometry_msg(stamp_ns: int, position, quaternion_xyzw, velocity_body, rate_body, *,
                 pose_covariance=None, twist_covariance=None, frame: str = FRAME_WORLD,
                 child_frame: str = FRAME_BODY) -> Odometry:
    """Pose in ``frame`` and twist (m/s, rad/s) in ``child_frame`` → ``nav_msgs/Odometry``.

    Covariances are 6×6, order (x, y, z, rot x, rot y, rot z), row-major in the message.
    """
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    msg.child_frame_id = child_frame
    _fill_xyz(msg.pose.pose.position, position)
    _fill_quat(msg.pose.pose.orientation, quaternion_xyzw)
    _fill_xyz(msg.twist.twist.linear, velocity_body)
    _fill_xyz(msg.twist.twist.angular, rate_body)
    if pose_covariance is not None:
        msg.pose.covariance = np.asarray(pose_covariance, dtype=float).reshape(36).tolist()
    if twist_covariance is not None:
        msg.twist.covariance = np.asarray(twist_covariance, dtype=float).reshape(36).tolist()
    return msg


def odometry_from_world(stamp_ns: int, position, quaternion_xyzw, velocity_world, rate_body,
                        **kw) -> Odometry:
    """As :func:`odometry_msg`, from a velocity in ``world`` (m/s): rotated into ``base_link``
    (v_body = Rᵀ v_world, R body→world of the quaternion), as DESIGN.md puts the twist."""
    R = quat_to_matrix(quaternion_xyzw)
    return odometry_msg(stamp_ns, position, quaternion_xyzw,
                        R.T @ np.asarray(velocity_world, dtype=float), rate_body, **kw)


def imu_msg(stamp_ns: int, quaternion_xyzw, gyro, accel, *, frame: str = FRAME_BODY) -> Imu:
    """Attitude (x, y, z, w), gyro rad/s, specific force m/s² (body frame) → ``Imu``."""
    msg = Imu()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    _fill_quat(msg.orientation, quaternion_xyzw)
    _fill_xyz(msg.angular_velocity, gyro)
    _fill_xyz(msg.linear_acceleration, accel)
    return msg


def wrench_msg(stamp_ns: int, force, torque, *, frame: str = FRAME_BODY) -> WrenchStamped:
    """Force (3,) N and torque (3,) N·m → ``WrenchStamped``."""
    msg = WrenchStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    _fill_xyz(msg.wrench.force, force)
    _fill_xyz(msg.wrench.torque, torque)
    return msg


def vector3_msg(stamp_ns: int, vector, *, frame: str = FRAME_BODY) -> Vector3Stamped:
    """A 3-vector → ``Vector3Stamped``."""
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    _fill_xyz(msg.vector, vector)
    return msg


def angular_accel_msg(stamp_ns: int, angular, *, frame: str = FRAME_BODY) -> AccelStamped:
    """Angular acceleration (3,) rad/s² (linear part zero) → ``AccelStamped``."""
    msg = AccelStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    _fill_xyz(msg.accel.angular, angular)
    return msg


_ZERO9 = (0.0,) * 9
#: A zero vector for the builders (a wrench's force, an accel's linear part).
ZERO3 = (0.0, 0.0, 0.0)


def imu_cdr(stamp_ns: int, quaternion_xyzw, gyro, accel, *,
            frame: str = FRAME_BODY) -> cdr.Encoded:
    """The CDR of :func:`imu_msg`'s message (covariances zero), to publish as it is
    (:class:`.cdr.Encoded`: bytes when it leaves the process)."""
    return cdr.IMU.message(stamp_ns, frame, (*quaternion_xyzw, *_ZERO9, *gyro, *_ZERO9,
                                             *accel, *_ZERO9))


def wrench_cdr(stamp_ns: int, force, torque, *, frame: str = FRAME_BODY) -> cdr.Encoded:
    """The CDR of :func:`wrench_msg`'s message."""
    return cdr.WRENCH_STAMPED.message(stamp_ns, frame, (*force, *torque))


def vector3_cdr(stamp_ns: int, vector, *, frame: str = FRAME_BODY) -> cdr.Encoded:
    """The CDR of :func:`vector3_msg`'s message."""
    return cdr.VECTOR3_STAMPED.message(stamp_ns, frame, vector)


def angular_accel_cdr(stamp_ns: int, angular, *, frame: str = FRAME_BODY) -> cdr.Encoded:
    """The CDR of :func:`angular_accel_msg`'s message (linear part zero)."""
    return cdr.ACCEL_STAMPED.message(stamp_ns, frame, (*ZERO3, *angular))


def pose_cdr(stamp_ns: int, position, quaternion_xyzw, *,
             frame: str = FRAME_WORLD) -> cdr.Encoded:
    """The CDR of :func:`pose_msg`'s message."""
    return cdr.POSE_STAMPED.message(stamp_ns, frame, (*position, *quaternion_xyzw))


def joint_state_msg(stamp_ns: int, position, velocity=None, effort=None, *,
                    names: Sequence[str] = JOINT_NAMES) -> JointState:
    """Per-joint arrays (rad, rad/s, N·m) in ``names`` order → ``JointState``."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [] if velocity is None else [float(v) for v in velocity]
    msg.effort = [] if effort is None else [float(v) for v in effort]
    return msg


def joint_state_cdr(stamp_ns: int, position, velocity=None, effort=None, *,
                    names: Sequence[str] = JOINT_NAMES) -> cdr.Encoded:
    """As :func:`joint_state_msg`, as CDR (:data:`.cdr.JOINT_STATE`)."""
    return cdr.JOINT_STATE.message(stamp_ns, '', names, position,
                                   () if velocity is None else velocity,
                                   () if effort is None else effort)


def battery_msg(stamp_ns: int, voltage_v: float, *, current_a: float = math.nan,
                percentage: float = math.nan, cells: int = 0) -> BatteryState:
    """Voltage V (current A, charge 0–1 NaN when unknown) → ``BatteryState`` (LiPo)."""
    msg = BatteryState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.voltage = float(voltage_v)
    msg.current = float(current_a)
    msg.percentage = float(percentage)
    msg.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LIPO
    msg.present = True
    if cells > 0:
        msg.cell_voltage = [float(voltage_v) / cells] * cells
    return msg
