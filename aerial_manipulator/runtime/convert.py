"""Messages ↔ numpy, in one place (after Nav2's ``nav2_loopback_sim/utils.py``).

Every ``*_from_msg`` converter validates what it reads and raises :class:`RejectedMessage`
with a short machine-readable ``reason`` code (counted per reason in ``/diagnostics``) and a
human-readable text naming the field. The ``*_msg`` builders (arrays and a stamp in integer
nanoseconds → a filled message) are in :mod:`.outbound`, re-exported here. The math never sees
a message. Over 400 lines because each inbound type's ``*_from_msg`` and ``*_from_cdr`` twins
share one private check and stay side by side, so the two paths cannot drift apart.

The hot types of the control path also come as ``*_from_cdr`` (the bytes of a ``raw=True``
subscription, or the :class:`.cdr.Encoded` a node of the same process published) and
``*_cdr`` (an :class:`.cdr.Encoded` to publish: bytes when it leaves the process), through
:mod:`.cdr`; each applies the same checks as its ``*_from_msg`` twin (one private function
does both), so the two paths accept and reject exactly the same messages
(``test_nodes_convert.py`` asserts it).

Conventions: SI units; quaternions are ROS order **(x, y, z, w)**; ``world`` is the mocap /
odometry frame (z up), ``base_link`` the body frame (x forward, y left, z up). A frame id
matches if it equals the expected name or ends in ``/<name>`` (a tf prefix such as
``cf1/base_link``); an empty ``header.frame_id`` is taken as the expected frame (the node
warns once per topic and counts ``frame_empty.<topic>``), any other is refused.

Reason codes
------------
``non_finite``, ``out_of_range`` (beyond :data:`LIMITS`, physically impossible for this
vehicle), ``quat_zero``, ``quat_not_unit``, ``no_orientation``, ``frame_id``,
``child_frame_id``, ``joint_names``, ``joint_lengths``, ``stamp_zero``, ``stamp_backwards``,
``stamp_duplicate``, ``stamp_future``, ``malformed`` (bytes that are not the message's CDR),
``invalid`` (a value the core refuses); the mocap filter adds ``outlier_jump``.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import AccelStamped, PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import BatteryState, Imu, JointState

from aerial_manipulator.errors import InputError
from aerial_manipulator.runtime import cdr
# The outbound half (arrays → messages) lives in .outbound; its names are re-exported here so
# that one ``convert`` import serves a node both ways.
from aerial_manipulator.runtime.outbound import (  # noqa: F401  (re-exported)
    FRAME_BODY, FRAME_WORLD, JOINT_NAMES, ZERO3, angular_accel_cdr, angular_accel_msg,
    battery_msg, imu_cdr, imu_msg, joint_state_cdr, joint_state_msg, ns_to_stamp,
    odometry_from_world, odometry_msg, pose_cdr, pose_msg, vector3_cdr, vector3_msg, wrench_cdr,
    wrench_msg)

NS_PER_S = cdr.NS_PER_S


class RejectedMessage(InputError):
    """A message failed validation; ``reason`` is a short code, ``str(exc)`` the detail,
    ``stamp_ns`` its header stamp where it could be read (None otherwise): a node's stamp
    matcher releases the tick that waited for it (:meth:`.matching.StampMatcher.refuse`)."""

    def __init__(self, reason: str, detail: str, stamp_ns: int | None = None) -> None:
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail
        self.stamp_ns = stamp_ns


def _keeps_stamp(check):
    """``check(frame_id, stamp_ns, ...)`` whose RejectedMessage carries ``stamp_ns``."""
    @functools.wraps(check)
    def wrapper(frame_id, stamp_ns, *args):
        try:
            return check(frame_id, stamp_ns, *args)
        except RejectedMessage as exc:
            exc.stamp_ns = stamp_ns
            raise
    return wrapper


@dataclass(frozen=True)
class Limits:
    """Magnitudes beyond which a value cannot be real on this vehicle (reason ``out_of_range``).

    Each is a generous multiple of the physical bound: the gyro saturates at 2000 °/s
    (34.9 rad/s); the accelerometer at 24 g; the rotors give < 1.1 N·m about any axis and
    < 17 N of thrust; a Vicon room is < 20 m across.
    """

    position_m: float = 100.0
    velocity_m_s: float = 50.0
    rate_rad_s: float = 40.0
    accel_m_s2: float = 250.0
    angular_accel_rad_s2: float = 1.0e4
    force_n: float = 50.0
    moment_nm: float = 2.0
    angle_rad: float = 2.0 * math.pi
    integrator: float = 1.0e3
    joint_rate_rad_s: float = 100.0
    joint_effort_nm: float = 10.0


LIMITS = Limits()


# --------------------------------------------------------------------------- stamps


def stamp_to_ns(stamp: Time) -> int:
    """Header stamp → integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_to_s(stamp: Time) -> float:
    """Header stamp → float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def s_to_ns(t_s: float) -> int:
    """Float seconds → integer nanoseconds (rounded)."""
    return int(round(t_s * NS_PER_S))


class StampGuard:
    """Per-topic stamp checks: zero, backwards, duplicate, far in the future.

    Parameters
    ----------
    max_future_s : float
        A stamp more than this ahead of the receiver's clock is rejected (``stamp_future``).
        Skipped while the clock reads zero (sim time before the first ``/clock``).
    """

    def __init__(self, *, max_future_s: float = 0.5) -> None:
        self.max_future_ns = s_to_ns(max_future_s)
        self.last_ns: int | None = None

    def check(self, stamp_ns: int, now_ns: int) -> int:
        """Raise :class:`RejectedMessage` for a bad stamp, else remember and return it."""
        if stamp_ns <= 0:
            raise RejectedMessage('stamp_zero', 'header stamp is zero (unstamped message)')
        if now_ns > 0 and stamp_ns - now_ns > self.max_future_ns:
            raise RejectedMessage(
                'stamp_future', f'stamp {(stamp_ns - now_ns) * 1e-9:.3f} s ahead of the clock',
                stamp_ns)
        if self.last_ns is not None:
            if stamp_ns == self.last_ns:
                raise RejectedMessage('stamp_duplicate', f'stamp {stamp_ns} ns seen already')
            if stamp_ns < self.last_ns:
                raise RejectedMessage(
                    'stamp_backwards', f'stamp {(self.last_ns - stamp_ns) * 1e-9:.6f} s '
                    'before the previous one')
        self.last_ns = stamp_ns
        return stamp_ns

    def reset(self) -> None:
        self.last_ns = None


# --------------------------------------------------------------------------- field checks


def check_frame(frame_id: str, expected: str, *, field: str = 'header.frame_id') -> None:
    """Accept ``expected``, a tf-prefixed ``…/expected``, or an empty ``header.frame_id``
    (taken as ``expected``, the contract's frame: drivers often leave it empty; the node warns
    once per topic, :func:`empty_frame`); else reason ``frame_id``. An empty
    ``child_frame_id`` is refused (nothing says which frame the twist is in)."""
    if frame_id == expected or frame_id.endswith('/' + expected):
        return
    if not frame_id and field == 'header.frame_id':
        return
    code = 'child_frame_id' if field == 'child_frame_id' else 'frame_id'
    raise RejectedMessage(code, f'{field} is {frame_id!r}, expected {expected!r}')


#: ``header.frame_id`` '' in little- and big-endian CDR: encapsulation (4 bytes), stamp (8),
#: the string's length 1 (its NUL) at byte 12.
_EMPTY_FRAME_LE = b'\x01\x00\x00\x00'
_EMPTY_FRAME_BE = b'\x00\x00\x00\x01'


#: The message types whose ``header.frame_id`` the converters check (JointState, BatteryState:
#: not checked, empty by convention).
FRAME_CHECKED = (PoseStamped, Odometry, Imu, WrenchStamped, Vector3Stamped, AccelStamped)


def empty_frame(msg) -> bool:
    """True if a received message (CDR bytes, an :class:`.cdr.Encoded`, or a message object)
    has a header whose ``frame_id`` is ''. Reads four bytes of CDR, no decode."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        if len(msg) < 16:
            return False
        return msg[12:16] == (_EMPTY_FRAME_LE if msg[1] == 1 else _EMPTY_FRAME_BE)
    if isinstance(msg, cdr.Encoded):
        return len(msg.fields) > 1 and msg.fields[1] == ''
    header = getattr(msg, 'header', None)
    return header is not None and getattr(header, 'frame_id', None) == ''


def bounded(name: str, values: Sequence[float], limit: float) -> np.ndarray:
    """Values as a float array; ``non_finite`` / ``out_of_range`` (|v| > limit) otherwise.

    A few scalars (a message's x, y, z) are checked with comparisons and ``math`` before the
    one array is built — numpy's reductions cost more than the check on three floats, and
    every message of the graph passes here (~20 times a control tick); long arrays
    (covariances) take the numpy path."""
    if len(values) == 3 and not isinstance(values, np.ndarray):   # x, y, z: the usual case
        try:
            x, y, z = values
            if -limit <= x <= limit and -limit <= y <= limit and -limit <= z <= limit:
                return np.array(values, dtype=float)   # (NaN fails every comparison)
        except TypeError:
            pass                                       # not numbers: the checks below say so
    if isinstance(values, np.ndarray) or len(values) > 8:
        arr = np.array(values, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise RejectedMessage('non_finite', f'{name} = {arr.tolist()}')
        if np.any(np.abs(arr) > limit):
            raise RejectedMessage('out_of_range', f'|{name}| > {limit:g}: {arr.tolist()}')
        return arr
    vals = [float(v) for v in values]
    if not all(map(math.isfinite, vals)):
        raise RejectedMessage('non_finite', f'{name} = {vals}')
    if any(abs(v) > limit for v in vals):
        raise RejectedMessage('out_of_range', f'|{name}| > {limit:g}: {vals}')
    return np.array(vals)


def unit_quaternion(q_xyzw: Sequence[float], *, tolerance: float = 0.05,
                    name: str = 'orientation') -> np.ndarray:
    """Return the quaternion (x, y, z, w) normalised; reject zero or norm off 1 by > tolerance."""
    q = [float(v) for v in q_xyzw]
    if len(q) != 4:
        raise RejectedMessage('invalid', f'{name} has {len(q)} components, expected 4')
    if not all(map(math.isfinite, q)):
        raise RejectedMessage('non_finite', f'{name} = {q}')
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-9:
        raise RejectedMessage('quat_zero', f'{name} is the zero quaternion')
    if abs(n - 1.0) > tolerance:
        raise RejectedMessage('quat_not_unit', f'|{name}| = {n:.6g}, off 1 by > {tolerance:g}')
    return np.array(q) / n


def _xyz(v) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _quat(q) -> tuple[float, float, float, float]:
    return (q.x, q.y, q.z, q.w)


# --------------------------------------------------------------------------- inbound


class Pose(NamedTuple):
    """A pose sample: stamp (ns), position (3,) m, orientation (4,) (x, y, z, w)."""

    stamp_ns: int
    position: np.ndarray
    quaternion: np.ndarray


class ImuSample(NamedTuple):
    """Stamp (ns); attitude (4,) (x, y, z, w) body→world; gyro (3,) rad/s and specific force
    (3,) m/s², body frame."""

    stamp_ns: int
    quaternion: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray


class Stamped3(NamedTuple):
    """Stamp (ns) and one 3-vector."""

    stamp_ns: int
    vector: np.ndarray


class Wrench(NamedTuple):
    """Stamp (ns), force (3,) N and torque (3,) N·m, body frame."""

    stamp_ns: int
    force: np.ndarray
    torque: np.ndarray


class Joints(NamedTuple):
    """Stamp (ns) and per-joint arrays in :data:`JOINT_NAMES` order (rad, rad/s, N·m);
    ``velocity`` / ``effort`` are None when the message left them empty."""

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray | None
    effort: np.ndarray | None


class OdomSample(NamedTuple):
    """Stamp (ns); position (3,) m and attitude (4,) (x, y, z, w) in the parent frame; linear
    (3,) m/s and angular (3,) rad/s velocity in the child (body) frame; 6×6 covariances."""

    stamp_ns: int
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    rate: np.ndarray
    pose_covariance: np.ndarray
    twist_covariance: np.ndarray


class Battery(NamedTuple):
    """Stamp (ns), voltage V, current A (NaN when unmeasured), percentage 0–1 (NaN unknown)."""

    stamp_ns: int
    voltage_v: float
    current_a: float
    percentage: float


def pose_from_msg(msg: PoseStamped, *, frame: str = FRAME_WORLD,
                  quat_tolerance: float = 0.05, limits: Limits = LIMITS) -> Pose:
    """``PoseStamped`` → :class:`Pose` (normalised quaternion)."""
    return _pose(msg.header.frame_id, stamp_to_ns(msg.header.stamp), _xyz(msg.pose.position),
                 _quat(msg.pose.orientation), frame, quat_tolerance, limits)


def pose_from_cdr(data: bytes, *, frame: str = FRAME_WORLD, quat_tolerance: float = 0.05,
                  limits: Limits = LIMITS) -> Pose:
    """The CDR of a ``PoseStamped`` → :class:`Pose` (as :func:`pose_from_msg`)."""
    stamp, frame_id, v = _decode(cdr.POSE_STAMPED, data)
    return _pose(frame_id, stamp, v[0:3], v[3:7], frame, quat_tolerance, limits)


@_keeps_stamp
def _pose(frame_id, stamp_ns, position, quaternion, frame, quat_tolerance, limits) -> Pose:
    check_frame(frame_id, frame)
    p = bounded('pose.position', position, limits.position_m)
    q = unit_quaternion(quaternion, tolerance=quat_tolerance, name='pose.orientation')
    return Pose(stamp_ns, p, q)


def _decode(codec, data: bytes):
    try:
        return codec.decode(data)
    except cdr.CdrError as exc:
        raise RejectedMessage('malformed', str(exc)) from None


def odometry_from_msg(msg: Odometry, *, frame: str = FRAME_WORLD, child_frame: str = FRAME_BODY,
                      quat_tolerance: float = 0.05, limits: Limits = LIMITS) -> OdomSample:
    """``nav_msgs/Odometry`` → :class:`OdomSample` (pose in ``frame``, twist in
    ``child_frame``; covariances must be finite)."""
    check_frame(msg.header.frame_id, frame)
    check_frame(msg.child_frame_id, child_frame, field='child_frame_id')
    p = bounded('odom.position', _xyz(msg.pose.pose.position), limits.position_m)
    q = unit_quaternion(_quat(msg.pose.pose.orientation), tolerance=quat_tolerance,
                        name='odom.orientation')
    v = bounded('odom.twist.linear', _xyz(msg.twist.twist.linear), limits.velocity_m_s)
    w = bounded('odom.twist.angular', _xyz(msg.twist.twist.angular), limits.rate_rad_s)
    pc = bounded('odom.pose.covariance', msg.pose.covariance, math.inf).reshape(6, 6)
    tc = bounded('odom.twist.covariance', msg.twist.covariance, math.inf).reshape(6, 6)
    return OdomSample(stamp_to_ns(msg.header.stamp), p, q, v, w, pc, tc)


def imu_from_msg(msg: Imu, *, frame: str = FRAME_BODY, quat_tolerance: float = 0.05,
                 limits: Limits = LIMITS) -> ImuSample:
    """``sensor_msgs/Imu`` → :class:`ImuSample`; the attitude estimate is required
    (``orientation_covariance[0] == -1`` means none, reason ``no_orientation``)."""
    return _imu(msg.header.frame_id, stamp_to_ns(msg.header.stamp), _quat(msg.orientation),
                msg.orientation_covariance[0], _xyz(msg.angular_velocity),
                _xyz(msg.linear_acceleration), frame, quat_tolerance, limits)


def imu_from_cdr(data: bytes, *, frame: str = FRAME_BODY, quat_tolerance: float = 0.05,
                 limits: Limits = LIMITS) -> ImuSample:
    """The CDR of an ``Imu`` → :class:`ImuSample` (as :func:`imu_from_msg`)."""
    stamp, frame_id, v = _decode(cdr.IMU, data)
    return _imu(frame_id, stamp, v[cdr.IMU_ORIENTATION], v[cdr.IMU_ORIENTATION_COV][0],
                v[cdr.IMU_GYRO], v[cdr.IMU_ACCEL], frame, quat_tolerance, limits)


@_keeps_stamp
def _imu(frame_id, stamp_ns, quaternion, orientation_cov0, gyro, accel, frame, quat_tolerance,
         limits) -> ImuSample:
    check_frame(frame_id, frame)
    if orientation_cov0 == -1.0:
        raise RejectedMessage('no_orientation', 'imu carries no orientation estimate')
    q = unit_quaternion(quaternion, tolerance=quat_tolerance, name='imu.orientation')
    w = bounded('imu.angular_velocity', gyro, limits.rate_rad_s)
    a = bounded('imu.linear_acceleration', accel, limits.accel_m_s2)
    return ImuSample(stamp_ns, q, w, a)


def wrench_from_msg(msg: WrenchStamped, *, frame: str = FRAME_BODY,
                    limits: Limits = LIMITS) -> Wrench:
    """``WrenchStamped`` → :class:`Wrench` (force N, torque N·m)."""
    return _wrench(msg.header.frame_id, stamp_to_ns(msg.header.stamp), _xyz(msg.wrench.force),
                   _xyz(msg.wrench.torque), frame, limits)


def wrench_from_cdr(data: bytes, *, frame: str = FRAME_BODY, limits: Limits = LIMITS) -> Wrench:
    """The CDR of a ``WrenchStamped`` → :class:`Wrench` (as :func:`wrench_from_msg`)."""
    stamp, frame_id, v = _decode(cdr.WRENCH_STAMPED, data)
    return _wrench(frame_id, stamp, v[0:3], v[3:6], frame, limits)


@_keeps_stamp
def _wrench(frame_id, stamp_ns, force, torque, frame, limits) -> Wrench:
    check_frame(frame_id, frame)
    f = bounded('wrench.force', force, limits.force_n)
    t = bounded('wrench.torque', torque, limits.moment_nm)
    return Wrench(stamp_ns, f, t)


def vector3_from_msg(msg: Vector3Stamped, *, limit: float, frame: str = FRAME_BODY,
                     name: str = 'vector') -> Stamped3:
    """``Vector3Stamped`` → :class:`Stamped3`, each |component| ≤ ``limit``."""
    return _vector3(msg.header.frame_id, stamp_to_ns(msg.header.stamp), _xyz(msg.vector), limit,
                    frame, name)


def vector3_from_cdr(data: bytes, *, limit: float, frame: str = FRAME_BODY,
                     name: str = 'vector') -> Stamped3:
    """The CDR of a ``Vector3Stamped`` → :class:`Stamped3` (as :func:`vector3_from_msg`)."""
    stamp, frame_id, v = _decode(cdr.VECTOR3_STAMPED, data)
    return _vector3(frame_id, stamp, v, limit, frame, name)


@_keeps_stamp
def _vector3(frame_id, stamp_ns, vector, limit, frame, name) -> Stamped3:
    check_frame(frame_id, frame)
    return Stamped3(stamp_ns, bounded(name, vector, limit))


def angular_accel_from_msg(msg: AccelStamped, *, frame: str = FRAME_BODY,
                           limits: Limits = LIMITS) -> Stamped3:
    """``AccelStamped`` → its angular part (3,), rad/s², body frame."""
    return _angular_accel(msg.header.frame_id, stamp_to_ns(msg.header.stamp),
                          _xyz(msg.accel.linear), _xyz(msg.accel.angular), frame, limits)


def angular_accel_from_cdr(data: bytes, *, frame: str = FRAME_BODY,
                           limits: Limits = LIMITS) -> Stamped3:
    """The CDR of an ``AccelStamped`` → its angular part (as :func:`angular_accel_from_msg`)."""
    stamp, frame_id, v = _decode(cdr.ACCEL_STAMPED, data)
    return _angular_accel(frame_id, stamp, v[0:3], v[3:6], frame, limits)


@_keeps_stamp
def _angular_accel(frame_id, stamp_ns, linear, angular, frame, limits) -> Stamped3:
    check_frame(frame_id, frame)
    bounded('accel.linear', linear, limits.accel_m_s2)
    w = bounded('accel.angular', angular, limits.angular_accel_rad_s2)
    return Stamped3(stamp_ns, w)


def _joint_field(name: str, values, order: list[int], n: int, limit: float,
                 required: bool) -> np.ndarray | None:
    if len(values) == 0 and not required:
        return None
    if len(values) != n:
        raise RejectedMessage('joint_lengths', f'{len(values)} {name} values for {n} names')
    arr = bounded(f'joint_state.{name}', values, limit)
    return arr[order]


def joint_state_from_msg(msg: JointState, *, names: Sequence[str] = JOINT_NAMES,
                         limits: Limits = LIMITS) -> Joints:
    """``JointState`` → :class:`Joints` reordered to ``names`` (any order in the message).

    Positions are required; velocity / effort may be empty. ``frame_id`` is not checked
    (JointState leaves it empty by convention).
    """
    return _joints(stamp_to_ns(msg.header.stamp), list(msg.name), msg.position, msg.velocity,
                   msg.effort, names, limits)


def joint_state_from_cdr(data: bytes, *, names: Sequence[str] = JOINT_NAMES,
                         limits: Limits = LIMITS) -> Joints:
    """The CDR of a ``JointState`` → :class:`Joints` (as :func:`joint_state_from_msg`)."""
    stamp, _, got, position, velocity, effort = _decode(cdr.JOINT_STATE, data)
    return _joints(stamp, got, position, velocity, effort, names, limits)


def _joints(stamp_ns, got, position, velocity, effort, names, limits) -> Joints:
    if sorted(got) != sorted(names):
        raise RejectedMessage('joint_names', f'names {got}, expected {list(names)}')
    order = [got.index(n) for n in names]
    n = len(got)
    pos = _joint_field('position', position, order, n, limits.angle_rad, True)
    vel = _joint_field('velocity', velocity, order, n, limits.joint_rate_rad_s, False)
    eff = _joint_field('effort', effort, order, n, limits.joint_effort_nm, False)
    return Joints(stamp_ns, pos, vel, eff)


def battery_from_msg(msg: BatteryState) -> Battery:
    """``BatteryState`` → :class:`Battery`; voltage must be finite and in [0, 60] V
    (the message allows NaN for the unmeasured current and percentage)."""
    v = float(msg.voltage)
    if not math.isfinite(v):
        raise RejectedMessage('non_finite', f'battery.voltage = {v!r}')
    if not 0.0 <= v <= 60.0:
        raise RejectedMessage('out_of_range', f'battery.voltage = {v!r} V')
    return Battery(stamp_to_ns(msg.header.stamp), v, float(msg.current), float(msg.percentage))
