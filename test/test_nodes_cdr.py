"""The CDR codecs against rclpy's own serialisation: byte for byte out (padding aside: Fast
CDR leaves its pad bytes uninitialised), value for value in."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import AccelStamped, PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from aerial_manipulator.runtime import cdr

FRAMES = ('', 'w', 'world', 'base_link', 'cf1/base_link', 'a' * 13, 'ünïcode')


def _random_msg(msg_type, rng, frame):
    msg = msg_type()
    msg.header.frame_id = frame
    msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    values = rng.normal(0.0, 100.0, CODECS[msg_type][1].n)
    CODECS[msg_type][0](msg, values)
    return msg, values


def _fill_wrench(m, v):
    (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z,
     m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z) = v


def _fill_vector(m, v):
    m.vector.x, m.vector.y, m.vector.z = v


def _fill_accel(m, v):
    (m.accel.linear.x, m.accel.linear.y, m.accel.linear.z,
     m.accel.angular.x, m.accel.angular.y, m.accel.angular.z) = v


def _fill_pose(m, v):
    (m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x,
     m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w) = v


def _fill_imu(m, v):
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = v[0:4]
    m.orientation_covariance = v[4:13]
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = v[13:16]
    m.angular_velocity_covariance = v[16:25]
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = v[25:28]
    m.linear_acceleration_covariance = v[28:37]


CODECS = {WrenchStamped: (_fill_wrench, cdr.WRENCH_STAMPED),
          Vector3Stamped: (_fill_vector, cdr.VECTOR3_STAMPED),
          AccelStamped: (_fill_accel, cdr.ACCEL_STAMPED),
          PoseStamped: (_fill_pose, cdr.POSE_STAMPED),
          Imu: (_fill_imu, cdr.IMU)}


def _without_padding(data: bytes) -> bytes:
    """The bytes with the pad after the frame id zeroed (its content is unspecified)."""
    n = int.from_bytes(data[12:16], 'little')
    end = 16 + n
    pad = (-(end - 4)) % 8
    return data[:end] + b'\x00' * pad + data[end + pad:]


@pytest.mark.parametrize('msg_type', list(CODECS), ids=lambda t: t.__name__)
def test_encode_is_rclpys_serialisation_byte_for_byte(msg_type):
    rng = np.random.default_rng(1)
    codec = CODECS[msg_type][1]
    for frame in FRAMES:
        for _ in range(5):
            msg, values = _random_msg(msg_type, rng, frame)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            ours = codec.encode(stamp, frame, values.tolist())
            assert ours == _without_padding(serialize_message(msg))
            assert ours == _without_padding(ours)          # our pad is zeros


@pytest.mark.parametrize('msg_type', list(CODECS), ids=lambda t: t.__name__)
def test_decode_reads_what_rclpy_wrote(msg_type):
    rng = np.random.default_rng(2)
    codec = CODECS[msg_type][1]
    for frame in FRAMES:
        msg, values = _random_msg(msg_type, rng, frame)
        stamp, got_frame, got = codec.decode(serialize_message(msg))
        assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert got_frame == frame
        assert got == tuple(values)
        back = deserialize_message(codec.encode(stamp, frame, got), msg_type)
        assert _without_padding(serialize_message(back)) == \
            _without_padding(serialize_message(msg))


def test_imu_slices_name_the_fields():
    msg = Imu()
    msg.orientation.w = 1.0
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.y = 0.5
    msg.linear_acceleration.z = 9.81
    _, _, v = cdr.IMU.decode(serialize_message(msg))
    assert v[cdr.IMU_ORIENTATION] == (0.0, 0.0, 0.0, 1.0)
    assert v[cdr.IMU_ORIENTATION_COV][0] == -1.0
    assert v[cdr.IMU_GYRO] == (0.0, 0.5, 0.0)
    assert v[cdr.IMU_ACCEL] == (0.0, 0.0, 9.81)


def test_big_endian_encapsulation_is_read():
    good = cdr.VECTOR3_STAMPED.encode(5 * 10**9 + 7, 'base_link', (1.0, -2.0, math.pi))
    import struct
    sec, nsec, n = struct.unpack_from('<iII', good, 4)
    frame = good[16:16 + n]
    body = struct.unpack_from('<3d', good, len(good) - 24)
    big = (b'\x00\x00\x00\x00' + struct.pack('>iII', sec, nsec, n) + frame
           + good[16 + n:len(good) - 24] + struct.pack('>3d', *body))
    assert cdr.VECTOR3_STAMPED.decode(big) == (5 * 10**9 + 7, 'base_link', (1.0, -2.0, math.pi))


def test_a_message_like_the_last_in_all_but_its_frame_is_decoded_afresh():
    """decode reuses the last message's layout only for the same size, encapsulation and
    frame bytes: one frame of the same length, one longer, the other byte order, then the
    first again, each reads as rclpy wrote it."""
    rng = np.random.default_rng(3)
    for frame in ('base_link', 'base_lenk', 'cf1/base_link', 'base_link', '', 'base_link'):
        msg, _ = _random_msg(Vector3Stamped, rng, frame)
        stamp, got_frame, v = cdr.VECTOR3_STAMPED.decode(serialize_message(msg))
        assert got_frame == frame and v == (msg.vector.x, msg.vector.y, msg.vector.z)
        assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    good = cdr.VECTOR3_STAMPED.encode(10**9, 'base_link', (1.0, 2.0, 3.0))
    assert cdr.VECTOR3_STAMPED.decode(good)[2] == (1.0, 2.0, 3.0)
    with pytest.raises(cdr.CdrError, match='expected'):    # its size differs by 8
        cdr.VECTOR3_STAMPED.decode(good + b'\x00' * 8)


@pytest.mark.parametrize('mangle, what', [
    (lambda b: b[:10], 'too short'),
    (lambda b: b[:-1], 'expected'),
    (lambda b: b + b'\x00' * 8, 'expected'),
    (lambda b: b'\x00\x03' + b[2:], 'unknown encapsulation'),
    (lambda b: b[:12] + (200).to_bytes(4, 'little') + b[16:], 'does not fit'),
    (lambda b: b[:12] + (0).to_bytes(4, 'little') + b[16:], 'does not fit'),
    (lambda b: b[:25] + b'X' + b[26:], 'does not fit'),     # the NUL of 'base_link'
    (lambda b: b[:16] + b'\xff' + b[17:], 'not UTF-8'),
])
def test_malformed_bytes_raise_cdr_error_naming_what(mangle, what):
    good = cdr.WRENCH_STAMPED.encode(10**9, 'base_link', (0.0,) * 6)
    assert cdr.WRENCH_STAMPED.decode(good)[1] == 'base_link'
    with pytest.raises(cdr.CdrError, match=what):
        cdr.WRENCH_STAMPED.decode(mangle(good))


# ------------------------------------------------------------------- JointState (sequences)

def _random_joint_state(rng):
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    msg.header.frame_id = str(rng.choice(FRAMES))
    k = int(rng.integers(0, 5))
    msg.name = [str(rng.choice(FRAMES)) for _ in range(k)]
    for field in ('position', 'velocity', 'effort'):
        setattr(msg, field, list(rng.normal(0.0, 3.0, int(rng.choice([0, k, 1])))))
    return msg


def _fields(m):
    return (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.header.frame_id,
            list(m.name), tuple(m.position), tuple(m.velocity), tuple(m.effort))


def test_joint_state_round_trips_with_rclpy():
    """Sequences of strings and doubles, empty ones included: what rclpy writes decodes to
    its fields, and what the codec writes rclpy reads back (Fast CDR's buffer can end up to
    12 bytes past the last field, and its pad bytes are not defined: compared by value)."""
    from sensor_msgs.msg import JointState
    rng = np.random.default_rng(7)
    for _ in range(500):
        msg = _random_joint_state(rng)
        f = _fields(msg)
        assert cdr.JOINT_STATE.decode(serialize_message(msg)) == f
        mine = cdr.JOINT_STATE.encode(*f)
        assert _fields(deserialize_message(mine, JointState)) == f
        assert cdr.JOINT_STATE.decode(mine) == f
        assert 0 <= len(serialize_message(msg)) - len(mine) <= cdr.JOINT_STATE_SLACK


@pytest.mark.parametrize('mangle, what', [
    (lambda b: b[:10], 'too short'),
    (lambda b: b[:-3], 'truncated'),
    (lambda b: b + b'\x00' * 20, 'after the message'),
    (lambda b: b'\x00\x03' + b[2:], 'unknown encapsulation'),
    (lambda b: b[:12] + (99).to_bytes(4, 'little') + b[16:], 'truncated'),
    (lambda b: b[:20] + (10**6).to_bytes(4, 'little') + b[24:], 'sequence of'),
])
def test_malformed_joint_state_raises_cdr_error_naming_what(mangle, what):
    good = cdr.JOINT_STATE.encode(10**9, '', ['joint1', 'joint2'], (0.1, 0.2))
    assert cdr.JOINT_STATE.decode(good)[2] == ['joint1', 'joint2']
    with pytest.raises(cdr.CdrError, match=what):
        cdr.JOINT_STATE.decode(mangle(good))


@pytest.mark.parametrize('msg_type', list(CODECS), ids=lambda t: t.__name__)
def test_an_encoded_message_decodes_as_its_bytes(msg_type):
    """What a graph node hands to a subscription of its own process (the fields) is what
    that subscription would read from the bytes, and the bytes are the encoder's."""
    rng = np.random.default_rng(3)
    codec = CODECS[msg_type][1]
    for frame in FRAMES:
        msg, values = _random_msg(msg_type, rng, frame)
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        m = codec.message(stamp, frame, values)          # a numpy array: floats taken out
        assert bytes(m) == codec.encode(stamp, frame, values.tolist())
        assert bytes(m) is bytes(m)                      # encoded once
        assert codec.decode(m) == codec.decode(bytes(m))
        assert all(type(v) is float for v in codec.decode(m)[2])


def test_an_encoded_joint_state_decodes_as_its_bytes():
    rng = np.random.default_rng(8)
    for _ in range(200):
        f = _fields(_random_joint_state(rng))
        m = cdr.JOINT_STATE.message(*f)
        assert bytes(m) == cdr.JOINT_STATE.encode(*f)
        assert cdr.JOINT_STATE.decode(m) == cdr.JOINT_STATE.decode(bytes(m)) == f
        assert cdr.JOINT_STATE.decode(m)[2] is not cdr.JOINT_STATE.decode(m)[2]   # not shared
    # another codec's Encoded is read from its bytes, and refused as they would be
    w = cdr.WRENCH_STAMPED.message(1, 'base_link', (0.0,) * 6)
    with pytest.raises(cdr.CdrError):
        cdr.JOINT_STATE.decode(w)


@pytest.mark.parametrize('make, what', [
    (lambda: cdr.WRENCH_STAMPED.message(1, 'base_link', (0.0,) * 5), '5 values, expected 6'),
    (lambda: cdr.VECTOR3_STAMPED.message(2**31 * 10**9, 'base_link', (0.0,) * 3),
     'does not fit a Header'),
    (lambda: cdr.VECTOR3_STAMPED.message(1, b'base_link', (0.0,) * 3), 'frame_id must be a str'),
    (lambda: cdr.JOINT_STATE.message(1, '', ['joint1', 2], (0.0, 0.0)),
     'a joint name must be a str'),
    (lambda: cdr.VECTOR3_STAMPED.message(1, 'base\ud800', (0.0,) * 3), 'not encodable as UTF-8'),
    (lambda: cdr.JOINT_STATE.message(1, '', ['joint\udfff'], (0.0,)), 'not encodable as UTF-8'),
])
def test_fields_with_no_cdr_are_refused_when_made(make, what):
    """An Encoded is checked as it is made, where encoding would have failed, not later
    when (or if) it leaves the process."""
    with pytest.raises(cdr.CdrError, match=what):
        make()
