"""Each node alone, in-process on a private context, driven sample by sample."""
import math
import time

import numpy as np
import rclpy
import pytest
import scipy.linalg
from geometry_msgs.msg import AccelStamped, PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from aerial_manipulator.control.feedforward import TorqueFeedforward
from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.estimation.angular_acceleration import AngularAccelerationFilter
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.model.rotation import euler_zyx_to_quat
from aerial_manipulator.runtime import convert as cv
from aerial_manipulator.nodes.accel_estimator_node import AccelEstimatorNode
from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS
from aerial_manipulator.nodes.feedforward_node import FeedforwardNode
from aerial_manipulator.nodes.l1_node import L1Node
from aerial_manipulator.nodes.mocap_node import MocapNode
from aerial_manipulator.vehicle_config import load_vehicle_config
from nodes_harness import Harness

T0 = 1_000_000_000       # first stamp, ns (stamps must be > 0)
DT = 2_000_000           # 500 Hz
FAST = {'diagnostics_period_s': 0.1}
# Matching timeouts long enough that a loaded machine delays a sample instead of changing it
LOCKSTEP = {**FAST, 'match_timeout_s': 1.0}


def imu(stamp, roll=0.0, pitch=0.0, gyro=(0.0, 0.0, 0.0)):
    return cv.imu_msg(stamp, euler_zyx_to_quat(roll, pitch, 0.0), gyro, (0.0, 0.0, 9.81))


def arm_cmd(stamp, a, b):
    return cv.joint_state_msg(stamp, (a, b))


@pytest.fixture
def cfg():
    return load_vehicle_config()


def test_feedforward_held_arm_equals_gravity_moment(ros_context, cfg):
    """Arm held reaching forward (α_b = β_b = −1.5 rad) at θ = 0.1 rad: u_ff = −τ_m, the
    arm's gravity moment about A (> 0 for an arm reaching forward), within 1e-9 N·m; no
    accel estimator present → θ̈ = 0 fallback, counted."""
    h = Harness(ros_context, FeedforwardNode, {**FAST, 'mode': 'full'},
                listen=[(WrenchStamped, 'control/feedforward'), (JointState, 'arm/joint_states')])
    try:
        h.publisher(JointState, 'arm/command')
        h.publisher(Imu, 'imu', qos=SENSOR_QOS)
        h.connect(['arm/command', 'imu'], ['control/feedforward'])
        h.step([('arm/command', arm_cmd(T0, -1.5, -1.5))], None)
        theta = 0.1
        for k in range(50):
            out = h.step([('imu', imu(T0 + k * DT, pitch=theta))], 'control/feedforward')
        arm = ArmModel(ArmParams.from_config(cfg), 0.0)
        tau_m = arm.reaction_torque(-1.5 + theta, -1.5 + theta, 0, 0, 0, 0)
        assert tau_m > 0.0
        assert out.wrench.torque.y == pytest.approx(-tau_m, abs=1e-9)
        assert cv.stamp_to_ns(out.header.stamp) == T0 + 49 * DT
        js = h.out['arm/joint_states'][-1]
        assert list(js.position) == pytest.approx([-1.5, -1.5], abs=1e-9)
        t1, t2 = arm.joint_torques(-1.5 + theta, -1.5 + theta, 0, 0, 0, 0)
        assert list(js.effort) == pytest.approx([t1, t2], abs=1e-9)
        d = h.diagnostics()
        assert int(d['event.accel_fallback']) == 50
    finally:
        h.close()


def test_feedforward_moving_arm_equals_core_with_accel(ros_context, cfg):
    """A swinging command and a pitch-acceleration stream matched by stamp: the node's u_ff
    equals TorqueFeedforward run on the same samples (servo stepped by the stamps' dt)."""
    h = Harness(ros_context, FeedforwardNode, {**FAST, 'mode': 'full', 'payload_mass': 0.025,
                                               'accel_timeout_s': 1.0},
                listen=[(WrenchStamped, 'control/feedforward')])
    core = TorqueFeedforward(cfg, mode='full', payload_kg=0.025)
    try:
        h.publisher(JointState, 'arm/command')
        h.publisher(Imu, 'imu', qos=SENSOR_QOS)
        h.publisher(AccelStamped, 'angular_acceleration', qos=SENSOR_QOS)
        h.connect(['arm/command', 'imu', 'angular_acceleration'], ['control/feedforward'])
        got, want = [], []
        for k in range(120):
            t = T0 + k * DT
            cmd = (-1.0, 0.5) if k >= 20 else (0.0, 0.0)
            h.step([('arm/command', arm_cmd(t, *cmd))], None)
            th, q, qd = 0.05 * math.sin(k / 20), 0.3 * math.cos(k / 20), 2.0 * math.sin(k / 7)
            out = h.step([('imu', imu(t, pitch=th, gyro=(0.0, q, 0.0))),
                          ('angular_acceleration', cv.angular_accel_msg(t, (0.0, qd, 0.0)))],
                         'control/feedforward')
            if k == 0:
                core.reset(cmd)
            want.append(core.update(cmd, th, q, qd, 1e-3 if k == 0 else DT * 1e-9).torque_nm)
            got.append(out.wrench.torque.y)
        assert np.abs(np.array(want)).max() > 0.02      # the swing makes a real torque
        np.testing.assert_allclose(got, want, atol=1e-6)
        assert 'event.accel_fallback' not in h.diagnostics()
    finally:
        h.close()


def test_mocap_node_velocity_of_constant_velocity_track(ros_context):
    """Yawed 90°, moving +x in world at 0.5 m/s: odom twist (base_link) ≈ (0, −0.5, 0)."""
    # The stamps advance 1/240 s a step whatever the wall clock does: a wall-clock dropout
    # (held-pose odom after stale_after_s of node clock) must not fire on a loaded machine.
    h = Harness(ros_context, MocapNode, {**FAST, 'stale_after_s': 5.0, 'reset_after_s': 10.0},
                listen=[(Odometry, 'odom')])
    rng = np.random.default_rng(3)
    q = euler_zyx_to_quat(0.0, 0.0, math.pi / 2)
    try:
        h.publisher(PoseStamped, 'mocap/pose', qos=SENSOR_QOS)
        h.connect(['mocap/pose'], ['odom'])
        dt = 1e9 / 240
        for k in range(480):
            p = np.array([0.5 * k / 240, 0.0, 1.0]) + rng.normal(0, 5e-4, 3)
            stamp = T0 + int(k * dt)
            out = h.step_for_stamp([('mocap/pose', cv.pose_msg(stamp, p, q))], 'odom', stamp)
        v = np.mean([[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z]
                     for m in h.out['odom'][-120:]], axis=0)
        assert v == pytest.approx([0.0, -0.5, 0.0], abs=0.03)
        assert out.header.frame_id == 'world' and out.child_frame_id == 'base_link'
        assert 0.0 < out.twist.covariance[0] < 0.01
        assert out.pose.pose.position.x == pytest.approx(0.5 * 479 / 240, abs=3e-3)
    finally:
        h.close()


def test_mocap_node_odom_stamps_only_increase_when_late_poses_follow_a_held_one(ros_context):
    """Delivery stalls (not the Vicon): held-pose odom goes out stamped ahead of the last
    pose; the late poses that then arrive, stamped before it, update the filter but publish
    no odom (counted); the first pose after the held stamp publishes again."""
    h = Harness(ros_context, MocapNode, {**FAST, 'stale_after_s': 0.05, 'reset_after_s': 5.0,
                                         'stale_rate_hz': 50.0},
                listen=[(Odometry, 'odom')])
    q = (0.0, 0.0, 0.0, 1.0)
    try:
        h.publisher(PoseStamped, 'mocap/pose', qos=SENSOR_QOS)
        h.connect(['mocap/pose'], ['odom'])
        dt = int(1e9 / 240)
        for k in range(10):
            stamp = T0 + k * dt
            h.step_for_stamp([('mocap/pose', cv.pose_msg(stamp, (0.0, 0.0, 1.0), q))], 'odom',
                             stamp)
        n = len(h.out['odom'])
        assert h.spin_until(lambda: len(h.out['odom']) > n + 2, 5.0)    # held poses out
        held = cv.stamp_to_ns(h.out['odom'][-1].header.stamp)
        assert held > T0 + 9 * dt + int(0.05e9)
        late = [T0 + k * dt for k in range(10, 14)]                      # stamped before it
        assert late[-1] < held
        for stamp in late:
            h.step([('mocap/pose', cv.pose_msg(stamp, (0.0, 0.0, 1.0), q))], None)
        after = held + dt
        h.step_for_stamp([('mocap/pose', cv.pose_msg(after, (0.0, 0.0, 1.0), q))], 'odom',
                         after)
        stamps = [cv.stamp_to_ns(m.header.stamp) for m in h.out['odom']]
        assert all(b > a for a, b in zip(stamps, stamps[1:])), stamps
        assert not set(late) & set(stamps)
        assert int(h.diagnostics()['event.odom_behind_held']) >= len(late)
    finally:
        h.close()


def test_l1_node_sigma_hat_of_constant_disturbance(ros_context, cfg):
    """Pitch loop of the linear model ẋ = A_m x + B_m (u_a + σ), σ = 0.01 N·m, exact ZOH at
    2 ms, closed through the node: σ̂₁ → σ within 5 % and u_a → −σ after 1 s, and every
    output equals L1Augmentation run on the same states. (The piecewise-constant law's fixed
    point of the raw law is [B_m B_um]⁻¹ e^{A_m T_s} B_m σ; the core corrects that bias.)"""
    design = L1Augmentation.from_config(cfg).axes['pitch'].design   # the L1's own model
    a_m, b_m = np.asarray(design.a_m, float), np.asarray(design.b_m, float).reshape(4)
    dt, sigma = 0.002, 0.01
    ad = scipy.linalg.expm(a_m * dt)
    bd = np.linalg.solve(a_m, (ad - np.eye(4))) @ b_m
    h = Harness(ros_context, L1Node, LOCKSTEP, listen=[(WrenchStamped, 'control/l1'),
                                                   (WrenchStamped, 'l1/disturbance')])
    topics = ['control/attitude_reference', 'control/rate_integral', 'control/attitude_integral']
    try:
        h.publisher(Imu, 'imu', qos=SENSOR_QOS)
        for t in topics:
            h.publisher(Vector3Stamped, t)
        h.connect(['imu', *topics], ['control/l1'])
        core = L1Augmentation.from_config(cfg)
        x, u_a, core_u = np.zeros(4), 0.0, []
        for k in range(500):
            t = T0 + k * DT
            sends = [(topic, cv.vector3_msg(t, (0.0, val, 0.0)))
                     for topic, val in zip(topics, (0.0, x[2], x[3]))]
            sends.append(('imu', imu(t, pitch=x[0], gyro=(0.0, x[1], 0.0))))
            out = h.step(sends, 'control/l1')
            u_a = out.wrench.torque.y
            states = np.zeros((3, 4))
            states[1] = x
            core_u.append(core.update(states, np.zeros(3), dt)[1] - u_a)
            x = ad @ x + bd * (u_a + sigma)
        # l1/disturbance goes out after control/l1: wait for the last step's, not the one before
        assert h.spin_until(lambda: len(h.out['l1/disturbance']) == 500)
        sig = h.out['l1/disturbance'][-1].wrench.torque.y
        assert sig == pytest.approx(sigma, rel=0.05)
        assert sig == pytest.approx(core.disturbance_torque_nm[1], abs=1e-12)
        assert u_a == pytest.approx(-sigma, rel=0.05)
        assert np.abs(core_u).max() < 1e-12
        assert not [k for k in h.diagnostics() if k.startswith('event.')]
    finally:
        h.close()


def test_l1_node_without_integrators_or_moment_publishes_zero_and_says_so(ros_context):
    """No integrator topics: the geometric form; without control/moment it has nothing to
    predict with either, so zero, and the warning names the topic."""
    h = Harness(ros_context, L1Node, {**FAST, 'match_timeout_s': 0.0},
                listen=[(WrenchStamped, 'control/l1')])
    try:
        h.publisher(Imu, 'imu', qos=SENSOR_QOS)
        h.connect(['imu'], ['control/l1'])
        for k in range(5):
            out = h.step([('imu', imu(T0 + k * DT, pitch=0.2))], 'control/l1')
            assert out.wrench.torque.y == 0.0
        d = h.diagnostics()
        assert 'control/moment' in d['__message__'] and d['value.mode'] == 'zero'
        assert d['value.form'] == 'geometric'
    finally:
        h.close()


def _accel_harness(ros_context, params: dict, inputs: list[str], *,
                   connect: list[str] | None = None) -> Harness:
    """accel_estimator_node in a Harness listening to angular_acceleration, with a probe
    publisher on each of ``inputs`` (imu best-effort, the WrenchStamped topics reliable),
    discovery done for ``connect`` (default: all of them)."""
    h = Harness(ros_context, AccelEstimatorNode, params,
                listen=[(AccelStamped, 'angular_acceleration')])
    try:
        for topic in inputs:
            if topic == 'imu':
                h.publisher(Imu, 'imu', qos=SENSOR_QOS)
            else:
                h.publisher(WrenchStamped, topic)
        h.connect(inputs if connect is None else connect, ['angular_acceleration'])
    except BaseException:
        h.close()
        raise
    return h


@pytest.mark.parametrize('match', ['same', 'before'])
def test_accel_estimator_equals_core_filter(ros_context, cfg, match):
    """Per imu sample t the node uses control/moment stamped t (``same``) or before t
    (``before``) minus the feedforward stamped before that moment; its output equals
    AngularAccelerationFilter fed the same."""
    h = _accel_harness(ros_context, {**LOCKSTEP, 'moment_match': match},
                       ['imu', 'control/moment', 'control/feedforward'])
    core = AngularAccelerationFilter.from_config(cfg)
    try:
        got, want, m_prev, ff, ff_prev = [], [], None, np.zeros(3), np.zeros(3)
        for k in range(150):
            t = T0 + k * DT
            gyro = (0.1 * math.sin(k / 9), 0.5 * math.sin(k / 11), 0.05)
            m = np.array([0.001, 0.02 * math.cos(k / 5), -0.002])
            # the vehicle publishes imu(t) and moment(t) together (moment(t) containing the
            # feedforward answered to t − 1); the graph's feedforward(t) comes after
            out = h.step([('control/moment', cv.wrench_msg(t, (0, 0, 3.0), m)),
                          ('imu', imu(t, gyro=gyro))], 'angular_acceleration')
            got.append([out.accel.angular.x, out.accel.angular.y, out.accel.angular.z])
            total = m - ff if match == 'same' or k == 0 else m_prev - ff_prev
            if k == 0:
                core.reset(gyro)
                want.append([0.0, 0.0, 0.0])
            else:
                want.append(core.update(gyro, total, DT * 1e-9).tolist())
            ff_prev, ff = ff, np.array([0.0, 0.01 * math.sin(k / 13), 0.0])
            h.step([('control/feedforward', cv.wrench_msg(t, (0, 0, 0), ff))], None)
            m_prev = m
        assert np.abs(np.array(want)[:, 1]).max() > 1.0
        np.testing.assert_allclose(got, want, atol=1e-9)
        assert cv.stamp_to_ns(out.header.stamp) == T0 + 149 * DT
        assert 'event.timeout.control/moment' not in h.diagnostics()
    finally:
        h.close()


def test_accel_estimator_with_applied_feedforward_does_not_wait_for_the_graphs(ros_context,
                                                                             cfg):
    """The vehicle publishes control/feedforward_applied(t) with moment(t): the estimator
    answers imu(t) at once — no control/feedforward is ever sent, and the match timeout is
    long (1 s), so waiting for it would show as 1 s per sample and a timeout count — and
    the total moment is moment − applied."""
    h = _accel_harness(ros_context, LOCKSTEP,   # control/feedforward: present, silent
                       ['imu', 'control/moment', 'control/feedforward_applied',
                        'control/feedforward'],
                       connect=['imu', 'control/moment', 'control/feedforward_applied'])
    core = AngularAccelerationFilter.from_config(cfg)
    try:
        got, want = [], []
        t_start = time.monotonic()
        for k in range(40):
            t = T0 + k * DT
            gyro = (0.0, 0.4 * math.sin(k / 7), 0.0)
            m = np.array([0.0, 0.02 * math.cos(k / 5), 0.0])
            applied = np.array([0.0, 0.01 * math.sin(k / 3), 0.0])
            out = h.step([('control/moment', cv.wrench_msg(t, (0, 0, 3.0), m)),
                          ('control/feedforward_applied', cv.wrench_msg(t, (0, 0, 0), applied)),
                          ('imu', imu(t, gyro=gyro))], 'angular_acceleration')
            got.append(out.accel.angular.y)
            if k == 0:
                core.reset(gyro)
                want.append(0.0)
            else:
                want.append(float(core.update(gyro, m - applied, DT * 1e-9)[1]))
        elapsed = time.monotonic() - t_start
        np.testing.assert_allclose(got, want, atol=1e-9)
        assert elapsed < 20.0, elapsed        # 40 samples; waiting would take ≥ 40 s
        assert 'event.timeout.control/feedforward' not in h.diagnostics()
    finally:
        h.close()


def test_accel_estimator_reads_control_feedforward_only_without_an_applied_one(ros_context):
    """It holds a control/feedforward subscription only while control/feedforward_applied is
    not live: dropped once a vehicle delivers applied samples, taken up again when they stop
    (the publisher still there) and when the publisher goes (followed every
    FOLLOW_PERIOD_S); /diagnostics says which it reads."""
    from aerial_manipulator.nodes.accel_estimator_node import APPLIED_LIVE_S, FOLLOW_PERIOD_S
    wait_s = APPLIED_LIVE_S + 10 * FOLLOW_PERIOD_S + 5.0
    h = _accel_harness(ros_context, LOCKSTEP, ['control/feedforward'])   # no applied yet
    ff = h.publisher(WrenchStamped, 'control/feedforward')
    vehicle = rclpy.create_node('vehicle', context=ros_context)   # not spun: publishes
    try:
        assert h.diagnostics()['value.feedforward_from'] == 'control/feedforward'
        applied = vehicle.create_publisher(WrenchStamped, 'control/feedforward_applied',
                                           COMMAND_QOS)
        assert h.spin_until(lambda: applied.get_subscription_count() == 1)
        # a publisher alone is not live: still subscribed a follow period on
        h.spin_until(lambda: False, timeout_s=2 * FOLLOW_PERIOD_S)
        assert ff.get_subscription_count() == 1
        k = [0]

        def feed() -> bool:
            k[0] += 1
            applied.publish(cv.wrench_msg(T0 + k[0] * DT, (0, 0, 0), (0, 0, 0)))
            return ff.get_subscription_count() == 0
        assert h.spin_until(feed, timeout_s=wait_s)
        assert h.diagnostics()['value.feedforward_from'] == 'control/feedforward_applied'
        assert h.spin_until(lambda: ff.get_subscription_count() == 1, timeout_s=wait_s)
        assert applied.get_subscription_count() == 1       # quiet, not gone: taken up again
        assert h.diagnostics()['value.feedforward_from'] == 'control/feedforward'
        assert h.spin_until(feed, timeout_s=wait_s)        # live again: dropped again
        vehicle.destroy_publisher(applied)
        assert h.spin_until(lambda: ff.get_subscription_count() == 1, timeout_s=wait_s)
        d = h.diagnostics()
        assert d['value.feedforward_from'] == 'control/feedforward'
        assert d['__level__'] == 0, d['__message__']
    finally:
        vehicle.destroy_node()
        h.close()


def test_accel_estimator_does_not_wait_for_a_feedforward_it_does_not_read(ros_context,
                                                                          monkeypatch):
    """Applied samples stopped and their publisher gone, before the node takes up
    control/feedforward again (kept from happening here: a long liveness window): the
    feedforward node's silent publisher is not waited for (a 1 s match timeout, the answer
    comes within the step's 2 s and no timeout is counted)."""
    from aerial_manipulator.nodes import accel_estimator_node as mod
    monkeypatch.setattr(mod, 'APPLIED_LIVE_S', 3600.0)
    h = _accel_harness(ros_context, LOCKSTEP, ['imu', 'control/moment', 'control/feedforward'])
    ff = h.publisher(WrenchStamped, 'control/feedforward')    # present, silent
    vehicle = rclpy.create_node('vehicle', context=ros_context)
    try:
        applied = vehicle.create_publisher(WrenchStamped, 'control/feedforward_applied',
                                           COMMAND_QOS)
        assert h.spin_until(lambda: applied.get_subscription_count() == 1)
        t = T0
        applied.publish(cv.wrench_msg(t, (0, 0, 0), (0, 0.01, 0)))
        out = h.step([('control/moment', cv.wrench_msg(t, (0, 0, 3.0), (0, 0.02, 0))),
                      ('imu', imu(t))], 'angular_acceleration')
        assert h.spin_until(lambda: ff.get_subscription_count() == 0, timeout_s=10.0)
        vehicle.destroy_publisher(applied)
        assert h.spin_until(lambda: h.probe.count_publishers('control/feedforward_applied')
                            == 0, timeout_s=10.0)
        h.spin_until(lambda: False, timeout_s=0.3)          # the matcher's publisher cache
        for j in range(1, 4):
            t = T0 + j * DT
            out = h.step([('control/moment', cv.wrench_msg(t, (0, 0, 3.0), (0, 0.02, 0))),
                          ('imu', imu(t))], 'angular_acceleration')
            assert cv.stamp_to_ns(out.header.stamp) == t
        d = h.diagnostics()
        assert 'event.timeout.control/feedforward' not in d
        assert d['value.feedforward_from'] == 'control/feedforward_applied'   # not taken up
    finally:
        vehicle.destroy_node()
        h.close()


def test_accel_estimator_without_this_ticks_applied_feedforward_holds_the_last_one(ros_context,
                                                                                  cfg):
    """control/feedforward_applied(t) never comes (its wait times out) and nothing publishes
    control/feedforward: the total moment is the moment less the latest applied feedforward
    before t, not the moment alone (which counts the arm twice) — while that one is at most
    HELD_APPLIED_S old."""
    h = _accel_harness(ros_context, {**LOCKSTEP, 'match_timeout_s': 0.05},
                       ['imu', 'control/moment', 'control/feedforward_applied'])
    core = AngularAccelerationFilter.from_config(cfg)
    try:
        got, want = [], []
        applied = np.array([0.0, 0.01, 0.0])
        for k in range(6):
            t = T0 + k * DT
            gyro = (0.0, 0.1 * k, 0.0)
            m = np.array([0.0, 0.02 + 0.001 * k, 0.0])
            sends = [('control/moment', cv.wrench_msg(t, (0, 0, 3.0), m))]
            if k < 3:                                   # from the fourth on: never applied
                applied = np.array([0.0, 0.01 * (k + 1), 0.0])
                sends.append(('control/feedforward_applied', cv.wrench_msg(t, (0, 0, 0),
                                                                           applied)))
            out = h.step(sends + [('imu', imu(t, gyro=gyro))], 'angular_acceleration')
            got.append(out.accel.angular.y)
            if k == 0:
                core.reset(gyro)
                want.append(0.0)
            else:
                want.append(float(core.update(gyro, m - applied, DT * 1e-9)[1]))
        np.testing.assert_allclose(got, want, atol=1e-9)
        d = h.diagnostics()
        assert int(d['event.timeout.control/feedforward_applied']) == 3
        assert 'event.no_feedforward' not in d
        # the last applied one 150 ms old: beyond HELD_APPLIED_S, the moment alone, counted
        t_last, t = T0 + 5 * DT, T0 + 2 * DT + 150_000_000
        m = np.array([0.0, 0.03, 0.0])
        out = h.step([('control/moment', cv.wrench_msg(t, (0, 0, 3.0), m)),
                      ('imu', imu(t, gyro=(0.0, 0.2, 0.0)))], 'angular_acceleration')
        want_y = float(core.update((0.0, 0.2, 0.0), m, (t - t_last) * 1e-9)[1])
        assert out.accel.angular.y == pytest.approx(want_y, abs=1e-9)
        assert int(h.diagnostics()['event.no_feedforward']) == 1
    finally:
        h.close()


def test_feedforward_times_out_on_a_missing_accel_sample(ros_context):
    """An accel estimator is present but its sample for t never comes: after accel_timeout_s
    (steady time) the node answers t with θ̈ = 0, counting the timeout and the fallback; the
    next sample, whose accel does come, is matched again."""
    h = Harness(ros_context, FeedforwardNode, {**FAST, 'accel_timeout_s': 0.05},
                listen=[(WrenchStamped, 'control/feedforward')])
    try:
        h.publisher(Imu, 'imu', qos=SENSOR_QOS)
        h.publisher(AccelStamped, 'angular_acceleration', qos=SENSOR_QOS)
        h.connect(['imu', 'angular_acceleration'], ['control/feedforward'])
        h.step([('imu', imu(T0)), ('angular_acceleration', cv.angular_accel_msg(T0, (0, 0, 0)))],
               'control/feedforward')
        h.step([('imu', imu(T0 + DT))], None)
        assert len(h.out['control/feedforward']) == 1          # held, waiting for accel(t)
        out = h.step([], 'control/feedforward', timeout_s=2.0)
        assert cv.stamp_to_ns(out.header.stamp) == T0 + DT
        h.step([('imu', imu(T0 + 2 * DT)),
                ('angular_acceleration', cv.angular_accel_msg(T0 + 2 * DT, (0, 5.0, 0)))],
               'control/feedforward')
        d = h.diagnostics()
        assert d['event.timeout.angular_acceleration'] == '1'
        assert d['event.accel_fallback'] == '1'
    finally:
        h.close()


def test_use_sim_time_is_honoured(ros_context):
    """With use_sim_time the node's clock (diagnostics stamps and period, the stamp checks)
    follows /clock."""
    h = Harness(ros_context, L1Node, {**FAST, 'use_sim_time': True})
    try:
        h.publisher(Clock, '/clock', qos=COMMAND_QOS)
        h.connect(['/clock'], [])
        sim_ns = 7 * 10**9 + 123
        for k in range(40):          # 0.4 s of sim time: the 0.1 s diagnostics timer fires
            h.step([('/clock', Clock(clock=cv.ns_to_stamp(sim_ns + k * 10**7)))], None)
        assert h.spin_until(lambda: len(h.out['/diagnostics']) > 0)
        stamp = cv.stamp_to_ns(h.out['/diagnostics'][-1].header.stamp)
        assert sim_ns <= stamp <= sim_ns + 40 * 10**7
        assert h.node.now_ns() == sim_ns + 39 * 10**7
    finally:
        h.close()


def test_incompatible_qos_publisher_is_reported_in_diagnostics(ros_context):
    """sim_node subscribes its answers reliable; a best-effort publisher can never reach it.
    The node's QoS-event handlers are off (executor cost), so diagnostics must say it."""
    from aerial_manipulator.nodes.sim_node import SimNode
    h = Harness(ros_context, SimNode, {**FAST, 'real_time_factor': 0.0})
    try:
        h.publisher(WrenchStamped, 'control/l1', qos=SENSOR_QOS)          # best-effort
        h.publisher(WrenchStamped, 'control/feedforward', qos=COMMAND_QOS)  # reliable: fine
        assert h.spin_until(lambda: h.node.count_publishers('control/l1') > 0)
        d = {}
        assert h.spin_until(lambda: d.update(h.diagnostics()) or
                            d.get('qos_incompatible.control/l1') == '1', 10.0), d
        assert d['qos_incompatible.control/feedforward'] == '0'
        assert 'incompatible QoS from /probe' in d['__message__']
        assert 'Best effort publisher and reliable subscription' in d['__message__']
    finally:
        h.close()
