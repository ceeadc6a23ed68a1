"""Message ↔ array conversion: round trips, and one RejectedMessage per kind of bad input."""
import math

import numpy as np
import pytest
from sensor_msgs.msg import Imu

from aerial_manipulator.runtime import convert as cv
from aerial_manipulator.runtime.convert import RejectedMessage, StampGuard

Q = np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9])


def test_round_trips():
    p = cv.pose_from_msg(cv.pose_msg(1_500_000_001, (1.0, 2.0, 3.0), Q))
    assert p.stamp_ns == 1_500_000_001 and p.position.tolist() == [1.0, 2.0, 3.0]
    np.testing.assert_allclose(p.quaternion, Q, atol=1e-15)
    s = cv.imu_from_msg(cv.imu_msg(7, Q, (0.1, 0.2, 0.3), (0.0, 0.0, 9.8)))
    assert s.gyro.tolist() == [0.1, 0.2, 0.3] and s.accel[2] == 9.8
    w = cv.wrench_from_msg(cv.wrench_msg(8, (0, 0, 3.0), (0.01, -0.02, 0.0)))
    assert w.force[2] == 3.0 and w.torque[1] == -0.02
    a = cv.angular_accel_from_msg(cv.angular_accel_msg(9, (1.0, -2.0, 3.0)))
    assert a.vector.tolist() == [1.0, -2.0, 3.0]
    v = cv.vector3_from_msg(cv.vector3_msg(10, (0.1, 0.2, 0.3)), limit=1.0)
    assert v.stamp_ns == 10 and v.vector.tolist() == [0.1, 0.2, 0.3]
    cov = np.diag(np.arange(1.0, 7.0))
    o = cv.odometry_from_msg(cv.odometry_msg(11, (1, 2, 3), Q, (0.5, 0, 0), (0, 0, 0.1),
                                             pose_covariance=cov, twist_covariance=2 * cov))
    assert o.velocity[0] == 0.5 and o.rate[2] == 0.1
    np.testing.assert_array_equal(o.pose_covariance, cov)
    b = cv.battery_from_msg(cv.battery_msg(12, 11.4, cells=3))
    assert b.voltage_v == pytest.approx(11.4) and math.isnan(b.current_a)
    assert cv.stamp_to_s(cv.ns_to_stamp(3 * 10**9 + 5)) == pytest.approx(3.000000005)


def test_joint_state_any_order_and_optional_fields():
    msg = cv.joint_state_msg(5, (0.2, -0.4), names=('joint2', 'joint1'))
    j = cv.joint_state_from_msg(msg)
    assert j.position.tolist() == [-0.4, 0.2] and j.velocity is None and j.effort is None
    msg = cv.joint_state_msg(5, (0.1, 0.2), (1.0, 2.0), (0.01, 0.02))
    j = cv.joint_state_from_msg(msg)
    assert j.velocity.tolist() == [1.0, 2.0] and j.effort.tolist() == [0.01, 0.02]


def test_joint_state_from_cdr_is_joint_state_from_msg():
    """The CDR path reads what the message path reads, and refuses what it refuses."""
    from rclpy.serialization import serialize_message
    for args, kw in [(((0.2, -0.4),), {'names': ('joint2', 'joint1')}),
                     (((0.1, 0.2), (1.0, 2.0), (0.01, 0.02)), {})]:
        a = cv.joint_state_from_msg(cv.joint_state_msg(5, *args, **kw))
        for data in (cv.joint_state_cdr(5, *args, **kw), bytes(cv.joint_state_cdr(5, *args, **kw)),
                     serialize_message(cv.joint_state_msg(5, *args, **kw))):
            b = cv.joint_state_from_cdr(data)
            assert b.stamp_ns == a.stamp_ns and b.position.tolist() == a.position.tolist()
            for f in ('velocity', 'effort'):
                x, y = getattr(a, f), getattr(b, f)
                assert (x is None and y is None) or x.tolist() == y.tolist()
    for data, reason in [(cv.joint_state_cdr(1, (0, 0), names=('j1', 'j2')), 'joint_names'),
                         (cv.joint_state_cdr(1, (0, 0), (1.0,)), 'joint_lengths'),
                         (cv.joint_state_cdr(1, (math.nan, 0)), 'non_finite'),
                         (bytes(cv.joint_state_cdr(1, (0, 0)))[:-2], 'malformed')]:
        with pytest.raises(RejectedMessage, match=f'^{reason}: '):
            cv.joint_state_from_cdr(data)


def test_small_quaternion_error_normalised():
    p = cv.pose_from_msg(cv.pose_msg(1, (0, 0, 0), (0.0, 0.0, 0.0, 1.03)))
    assert np.linalg.norm(p.quaternion) == pytest.approx(1.0)


def test_tf_prefixed_frame_accepted():
    cv.pose_from_msg(cv.pose_msg(1, (0, 0, 0), Q, frame='cf1/world'))
    with pytest.raises(RejectedMessage, match="frame_id: header.frame_id is 'worldx'"):
        cv.pose_from_msg(cv.pose_msg(1, (0, 0, 0), Q, frame='worldx'))


@pytest.mark.parametrize('make, reason', [
    (lambda: cv.pose_from_msg(cv.pose_msg(1, (math.nan, 0, 0), Q)), 'non_finite'),
    (lambda: cv.pose_from_msg(cv.pose_msg(1, (1e3, 0, 0), Q)), 'out_of_range'),
    (lambda: cv.pose_from_msg(cv.pose_msg(1, (0, 0, 0), (0, 0, 0, 0))), 'quat_zero'),
    (lambda: cv.pose_from_msg(cv.pose_msg(1, (0, 0, 0), (0, 0, 0, 1.5))), 'quat_not_unit'),
    (lambda: cv.pose_from_msg(cv.pose_msg(1, (0, 0, 0), Q, frame='map')), 'frame_id'),
    (lambda: cv.imu_from_msg(cv.imu_msg(1, Q, (0, 50.0, 0), (0, 0, 9.8))), 'out_of_range'),
    (lambda: cv.odometry_from_msg(cv.odometry_msg(1, (0, 0, 0), Q, (0, 0, 0), (0, 0, 0),
                                                  child_frame='odom')), 'child_frame_id'),
    (lambda: cv.wrench_from_msg(cv.wrench_msg(1, (0, 0, 0), (0, math.inf, 0))), 'non_finite'),
    (lambda: cv.joint_state_from_msg(cv.joint_state_msg(1, (0, 0), names=('j1', 'j2'))),
     'joint_names'),
    (lambda: cv.joint_state_from_msg(cv.joint_state_msg(1, (0, 0), (1.0,))), 'joint_lengths'),
    (lambda: cv.battery_from_msg(cv.battery_msg(1, -3.0)), 'out_of_range'),
])
def test_each_bad_input_has_its_reason(make, reason):
    with pytest.raises(RejectedMessage, match=f'^{reason}: ') as exc:
        make()
    assert exc.value.reason == reason


def test_imu_without_orientation_rejected():
    msg = cv.imu_msg(1, Q, (0, 0, 0), (0, 0, 9.8))
    msg.orientation_covariance[0] = -1.0
    with pytest.raises(RejectedMessage, match='^no_orientation'):
        cv.imu_from_msg(msg)
    assert isinstance(msg, Imu)


def test_stamp_guard():
    g = StampGuard(max_future_s=0.5)
    now = 100 * 10**9
    assert g.check(now - 10, now) == now - 10
    for stamp, reason in ((0, 'stamp_zero'), (now - 10, 'stamp_duplicate'),
                          (now - 20, 'stamp_backwards'), (now + 10**9, 'stamp_future')):
        with pytest.raises(RejectedMessage, match=f'^{reason}'):
            g.check(stamp, now)
    assert g.check(now + 4 * 10**8, now) == now + 4 * 10**8   # within the 0.5 s allowance
    g2 = StampGuard()
    assert g2.check(10**18, 0) == 10**18      # clock not running yet (sim time): no future check


def test_odometry_from_world_puts_the_twist_in_base_link():
    q = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))   # yaw +90°: x_B = +y_W
    m = cv.odometry_from_world(10 ** 9, (1.0, 2.0, 3.0), q, (0.0, 0.5, 0.0), (0.0, 0.0, 0.1))
    v = m.twist.twist.linear
    assert (v.x, v.y, v.z) == pytest.approx((0.5, 0.0, 0.0), abs=1e-12)
    assert (m.header.frame_id, m.child_frame_id) == ('world', 'base_link')
    assert m.twist.twist.angular.z == 0.1


# ------------------------------------------------------------ the CDR twins of the converters

def _pad_free(data: bytes) -> bytes:
    n = int.from_bytes(data[12:16], 'little')
    end = 16 + n
    pad = (-(end - 4)) % 8
    return data[:end] + b'\x00' * pad + data[end + pad:]


def _twin_cases():
    """(from_msg, from_cdr, message) over good and bad variants of each hot type."""
    from geometry_msgs.msg import AccelStamped, PoseStamped, Vector3Stamped, WrenchStamped
    from sensor_msgs.msg import Imu
    nan, inf = float('nan'), float('inf')
    cases = []
    for frame in ('base_link', 'cf1/base_link', 'world'):
        for gyro in ((0.1, 0.2, 0.3), (nan, 0.0, 0.0), (0.0, inf, 0.0), (1e6, 0.0, 0.0)):
            for q in ((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.2),
                      (0.0, 0.01, 0.0, 1.0)):
                m = cv.imu_msg(10**9, q, gyro, (0.0, 0.0, 9.81), frame=frame)
                cases.append((cv.imu_from_msg, cv.imu_from_cdr, m))
        m = cv.imu_msg(10**9, (0, 0, 0, 1), (0, 0, 0), (0, 0, 9.81), frame=frame)
        m.orientation_covariance[0] = -1.0
        cases.append((cv.imu_from_msg, cv.imu_from_cdr, m))
        for t in ((0.0, 0.01, 0.0), (nan, 0.0, 0.0), (0.0, 1e9, 0.0)):
            cases.append((cv.wrench_from_msg, cv.wrench_from_cdr,
                          cv.wrench_msg(10**9, (0.0, 0.0, 3.0), t, frame=frame)))
            cases.append((cv.angular_accel_from_msg, cv.angular_accel_from_cdr,
                          cv.angular_accel_msg(10**9, t, frame=frame)))
            cases.append((lambda m: cv.vector3_from_msg(m, limit=1.0),
                          lambda d: cv.vector3_from_cdr(d, limit=1.0),
                          cv.vector3_msg(10**9, t, frame=frame)))
            cases.append((cv.pose_from_msg, cv.pose_from_cdr,
                          cv.pose_msg(10**9, t, (0.0, 0.0, 0.0, 1.0), frame=frame)))
    assert {type(c[2]) for c in cases} == {Imu, WrenchStamped, AccelStamped, Vector3Stamped,
                                          PoseStamped}
    return cases


def test_cdr_converters_accept_and_reject_exactly_what_the_msg_ones_do():
    from rclpy.serialization import serialize_message
    outcomes = set()
    for from_msg, from_cdr, msg in _twin_cases():
        try:
            want = ('ok', from_msg(msg))
        except cv.RejectedMessage as exc:
            want = ('rejected', exc.reason, str(exc))
        try:
            got = ('ok', from_cdr(serialize_message(msg)))
        except cv.RejectedMessage as exc:
            got = ('rejected', exc.reason, str(exc))
        outcomes.add(want[0] if want[0] == 'ok' else want[1])
        if want[0] == 'ok':
            assert got[0] == 'ok', (msg, got)
            for a, b in zip(want[1], got[1]):
                np.testing.assert_array_equal(a, b)
        else:
            assert got == want, msg
    # the cases reach every outcome they are meant to
    assert outcomes >= {'ok', 'non_finite', 'out_of_range', 'quat_zero', 'quat_not_unit',
                        'no_orientation', 'frame_id'}


def test_cdr_builders_write_what_the_msg_builders_serialise_to():
    from rclpy.serialization import serialize_message
    pairs = [
        (cv.imu_cdr(123, (0.1, 0.2, 0.3, 0.9), (1, 2, 3), (4, 5, 6)),
         cv.imu_msg(123, (0.1, 0.2, 0.3, 0.9), (1, 2, 3), (4, 5, 6))),
        (cv.wrench_cdr(5 * 10**9, (1, 2, 3), (0.1, 0.2, 0.3), frame='cf1/base_link'),
         cv.wrench_msg(5 * 10**9, (1, 2, 3), (0.1, 0.2, 0.3), frame='cf1/base_link')),
        (cv.vector3_cdr(7, np.array([1.0, -2.0, 3.5])), cv.vector3_msg(7, [1.0, -2.0, 3.5])),
        (cv.angular_accel_cdr(9, (0.0, 4.0, 0.0)), cv.angular_accel_msg(9, (0.0, 4.0, 0.0))),
        (cv.pose_cdr(11, (1, 2, 3), (0, 0, 0, 1)), cv.pose_msg(11, (1, 2, 3), (0, 0, 0, 1))),
    ]
    for ours, msg in pairs:
        assert bytes(ours) == _pad_free(serialize_message(msg)), type(msg).__name__


def test_malformed_bytes_are_rejected_as_malformed():
    with pytest.raises(cv.RejectedMessage) as exc:
        cv.wrench_from_cdr(b'\x00\x01\x00\x00' + b'\x00' * 8)
    assert exc.value.reason == 'malformed' and 'WrenchStamped' in str(exc.value)


@pytest.mark.parametrize('values', [(1, 2, 3), (0.5, -2.0, 9.0), (1.0,) * 5, np.ones(3), ()])
def test_bounded_returns_the_values_as_floats(values):
    out = cv.bounded('v', values, 10.0)
    assert out.dtype == float and out.tolist() == [float(v) for v in values]


@pytest.mark.parametrize('values, reason', [
    ((math.nan, 0.0, 0.0), 'non_finite'), ((0.0, -math.inf, 0.0), 'non_finite'),
    ((0.0, 0.0, 10.5), 'out_of_range'), ((-10.5, 0.0, 0.0), 'out_of_range'),
    ((math.nan,) * 4, 'non_finite'), ((0.0, 11.0, 0.0, 0.0), 'out_of_range'),
    (np.array([0.0, math.nan, 0.0]), 'non_finite'), (np.array([0.0, 0.0, -20.0]), 'out_of_range'),
])
def test_bounded_refuses_what_cannot_be_real(values, reason):
    """Three values take a shortcut (comparisons, which NaN fails); every length gives the
    same reasons."""
    with pytest.raises(RejectedMessage, match=f'^{reason}: '):
        cv.bounded('v', values, 10.0)
