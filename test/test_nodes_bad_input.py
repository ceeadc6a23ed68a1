"""Issue 8.1: every subscribed topic of every node, tried with every kind of bad input.

Per case: a valid tick, the bad message ×10, a valid tick. The node must keep answering, all
its outputs stay finite and bounded, ``/diagnostics`` counts the rejection under
``rejected.<topic>.<reason>``, and the warning is logged at most once (rate-limited).
One parametrised test per node; the node and its probe live for the whole module (one per
node) so the matrix runs in seconds.
"""
import math
import os

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import AccelStamped, PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.context import Context
from sensor_msgs.msg import Imu, JointState

from aerial_manipulator.model.rotation import euler_zyx_to_quat
from aerial_manipulator.runtime import convert as cv
from aerial_manipulator.nodes.accel_estimator_node import AccelEstimatorNode
from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS
from aerial_manipulator.nodes.feedforward_node import FeedforwardNode
from aerial_manipulator.nodes.l1_node import L1Node
from aerial_manipulator.nodes.mocap_node import MocapNode
from nodes_harness import Harness

DT = 2_000_000
COPIES = 10
PARAMS = {'diagnostics_period_s': 0.05, 'log_throttle_s': 30.0}
#: The stamps advance a fixed step per sample whatever the wall clock does; mocap_node's
#: dropout detection runs on the node (wall) clock, so a stall of a loaded machine would
#: publish held-pose odom stamped ahead of the next sample (whose odom is then withheld as
#: behind it). The dropout has its own tests; here it stays out of the way.
NODE_PARAMS = {'mocap_node': {'stale_after_s': 5.0, 'reset_after_s': 10.0}}
FAR_FUTURE_NS = 10 ** 6 * 10 ** 9      # 11.6 days ahead of the clock


def _imu(t):
    return cv.imu_msg(t, euler_zyx_to_quat(0.0, 0.05, 0.0), (0.0, 0.1, 0.0), (0, 0, 9.81))


VALID = {
    'mocap/pose': (PoseStamped, SENSOR_QOS, lambda t: cv.pose_msg(t, (0, 0, 1.0), (0, 0, 0, 1))),
    'imu': (Imu, SENSOR_QOS, _imu),
    'control/moment': (WrenchStamped, COMMAND_QOS,
                       lambda t: cv.wrench_msg(t, (0, 0, 3.0), (0, 0.01, 0))),
    'control/feedforward': (WrenchStamped, COMMAND_QOS,
                            lambda t: cv.wrench_msg(t, (0, 0, 0), (0, 0.005, 0))),
    'angular_acceleration': (AccelStamped, SENSOR_QOS,
                             lambda t: cv.angular_accel_msg(t, (0, 1.0, 0))),
    'arm/command': (JointState, COMMAND_QOS, lambda t: cv.joint_state_msg(t, (-0.5, 0.3))),
    'control/attitude_reference': (Vector3Stamped, COMMAND_QOS,
                                   lambda t: cv.vector3_msg(t, (0, 0.02, 0))),
    'control/rate_integral': (Vector3Stamped, COMMAND_QOS,
                              lambda t: cv.vector3_msg(t, (0, 0.001, 0))),
    'control/attitude_integral': (Vector3Stamped, COMMAND_QOS,
                                  lambda t: cv.vector3_msg(t, (0, 0.002, 0))),
}
NODES = {
    'mocap_node': (MocapNode, ['mocap/pose'], 'odom', Odometry, 100.0),
    'accel_estimator_node': (AccelEstimatorNode, ['imu', 'control/moment', 'control/feedforward'],
                             'angular_acceleration', AccelStamped, 1.0e4),
    'feedforward_node': (FeedforwardNode, ['imu', 'angular_acceleration', 'arm/command'],
                         'control/feedforward', WrenchStamped, 0.4),
    'l1_node': (L1Node, ['imu', 'control/attitude_reference', 'control/rate_integral',
                         'control/attitude_integral'], 'control/l1', WrenchStamped, 1.0),
}


def _set_number(msg, value):
    """Put ``value`` into one numeric field of the message."""
    if isinstance(msg, PoseStamped):
        msg.pose.position.x = value
    elif isinstance(msg, Imu):
        msg.angular_velocity.y = value
    elif isinstance(msg, WrenchStamped):
        msg.wrench.torque.y = value
    elif isinstance(msg, AccelStamped):
        msg.accel.angular.y = value
    elif isinstance(msg, Vector3Stamped):
        msg.vector.y = value
    else:
        msg.position = [value, 0.3]
    return msg


def _set_quat(msg, q):
    o = msg.pose.orientation if isinstance(msg, PoseStamped) else msg.orientation
    o.x, o.y, o.z, o.w = q
    return msg


def _stamp(msg, ns):
    msg.header.stamp = cv.ns_to_stamp(ns)
    return msg


def _frame(msg):
    msg.header.frame_id = 'map'
    return msg


def _names(msg):
    msg.name = ['joint1', 'gripper']
    return msg


def _lengths(msg):
    msg.position = [0.1]
    return msg


# case → (applies to, mutation(msg, last_stamp, now_ns), expected reason)
CASES = {
    'nan': (None, lambda m, last, now: _set_number(m, math.nan), 'non_finite'),
    'inf': (None, lambda m, last, now: _set_number(m, -math.inf), 'non_finite'),
    'huge': (None, lambda m, last, now: _set_number(m, 1e12), 'out_of_range'),
    'frame_id': ('stamped', lambda m, last, now: _frame(m), 'frame_id'),
    'quat_not_unit': ('quat', lambda m, last, now: _set_quat(m, (0, 0, 0, 2.0)), 'quat_not_unit'),
    'quat_zero': ('quat', lambda m, last, now: _set_quat(m, (0, 0, 0, 0.0)), 'quat_zero'),
    'joint_names': ('joints', lambda m, last, now: _names(m), 'joint_names'),
    'joint_lengths': ('joints', lambda m, last, now: _lengths(m), 'joint_lengths'),
    'stamp_zero': (None, lambda m, last, now: _stamp(m, 0), 'stamp_zero'),
    'stamp_backwards': (None, lambda m, last, now: _stamp(m, last - DT // 2), 'stamp_backwards'),
    'stamp_duplicate': (None, lambda m, last, now: _stamp(m, last), 'stamp_duplicate'),
    'stamp_future': (None, lambda m, last, now: _stamp(m, now + FAR_FUTURE_NS), 'stamp_future'),
    'outlier_jump': ('pose', lambda m, last, now: _set_number(m, 5.0), 'outlier_jump'),
    'burst_10x': (None, None, None),
}


def _applies(case, topic):
    kind = CASES[case][0]
    msg_type = VALID[topic][0]
    return (kind is None
            or (kind == 'stamped' and msg_type is not JointState)
            or (kind == 'quat' and msg_type in (PoseStamped, Imu))
            or (kind == 'joints' and msg_type is JointState)
            or (kind == 'pose' and msg_type is PoseStamped))


def _matrix(node):
    return [pytest.param(topic, case, id=f'{topic}-{case}')
            for topic in NODES[node][1] for case in CASES if _applies(case, topic)]


class Rig:
    """One node under test, its probe, the stamp clock and the output checks."""

    def __init__(self, ctx, name):
        cls, self.inputs, self.output, out_type, self.bound = NODES[name]
        self.h = Harness(ctx, cls, {**PARAMS, **NODE_PARAMS.get(name, {})},
                         listen=[(out_type, self.output)])
        for topic in self.inputs:
            msg_type, qos, _ = VALID[topic]
            self.h.publisher(msg_type, topic, qos=qos)
        self.h.connect(self.inputs, [self.output])
        self.t = 10 ** 9
        self.last = {}
        self.tick()

    def tick(self):
        """All inputs valid at the next stamp, as (topic, message) pairs."""
        self.t += DT
        sends = [(topic, VALID[topic][2](self.t)) for topic in self.inputs]
        for topic, _ in sends:
            self.last[topic] = self.t
        return sends

    def answer(self):
        sends = self.tick()
        return self.h.step_for_stamp(sends, self.output, self.t)

    def outputs_ok(self):
        for m in self.h.out[self.output]:
            vals = _numbers(m)
            assert np.all(np.isfinite(vals)), m
            assert np.all(np.abs(vals) <= self.bound), m


def _numbers(m):
    if isinstance(m, Odometry):
        p, v = m.pose.pose.position, m.twist.twist.linear
        return np.array([p.x, p.y, p.z, v.x, v.y, v.z] + list(m.pose.covariance[:1]))
    if isinstance(m, AccelStamped):
        a = m.accel.angular
        return np.array([a.x, a.y, a.z])
    t = m.wrench.torque
    return np.array([t.x, t.y, t.z])


_RIGS = {}


@pytest.fixture(scope='module')
def rig_context():
    from domain_coordinator import domain_id
    old = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with domain_id() as did:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=did)
        yield ctx
        for rig in _RIGS.values():
            rig.h.close()
        _RIGS.clear()
        rclpy.shutdown(context=ctx)
    if old is None:
        os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
    else:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = old


def _rig(ctx, name):
    if name not in _RIGS:
        _RIGS[name] = Rig(ctx, name)
    return _RIGS[name]


def _run_case(ctx, name, topic, case, capfd):
    rig = _rig(ctx, name)
    h = rig.h
    rig.answer()
    key = None
    if case == 'burst_10x':              # 100 valid samples at 10x the rate, no waiting
        topics = rig.inputs if topic == 'imu' else [topic]
        before = int(h.diagnostics()['rejected.total'])
        for _ in range(100):
            rig.t += DT // 10
            for tp in topics:
                h.send(tp, VALID[tp][2](rig.t))
                rig.last[tp] = rig.t
        h.spin_until(lambda: False, 0.3)
        assert int(h.diagnostics()['rejected.total']) == before   # valid data, just dense
    else:
        _, mutate, reason = CASES[case]
        key = f'rejected.{topic}.{reason}'
        before = int(h.diagnostics().get(key, 0))
        capfd.readouterr()
        for _ in range(COPIES):
            rig.t += DT // 20                # a fresh stamp, unless the case sets its own
            msg = mutate(VALID[topic][2](rig.t), rig.last[topic], h.node.now_ns())
            h.step([(topic, msg)], None)
        assert h.spin_until(lambda: int(h.diagnostics().get(key, 0)) >= before + COPIES, 5.0), \
            f'{key} not counted {COPIES} times'
    out = rig.answer()                    # still alive, still answering the next sample
    assert cv.stamp_to_ns(out.header.stamp) == rig.t
    rig.outputs_ok()
    if key is not None:
        logged = capfd.readouterr().err.count('dropped')
        assert logged <= 1, f'{logged} log lines for {COPIES} rejections'


@pytest.mark.parametrize('topic, case', _matrix('mocap_node'))
def test_mocap_node_bad_input(rig_context, topic, case, capfd):
    _run_case(rig_context, 'mocap_node', topic, case, capfd)


@pytest.mark.parametrize('topic, case', _matrix('accel_estimator_node'))
def test_accel_estimator_node_bad_input(rig_context, topic, case, capfd):
    _run_case(rig_context, 'accel_estimator_node', topic, case, capfd)


@pytest.mark.parametrize('topic, case', _matrix('feedforward_node'))
def test_feedforward_node_bad_input(rig_context, topic, case, capfd):
    _run_case(rig_context, 'feedforward_node', topic, case, capfd)


@pytest.mark.parametrize('topic, case', _matrix('l1_node'))
def test_l1_node_bad_input(rig_context, topic, case, capfd):
    _run_case(rig_context, 'l1_node', topic, case, capfd)
