"""Offline re-run reproduces the live accel_estimator_node on the same data.

A flight's inputs (imu, control/moment, control/feedforward under /cf1) are published to the
live ``accel_estimator_node`` while ``bag_record`` records inputs and output; ``bag_rerun``
on that bag must give the node's ``angular_acceleration`` to numerical precision, and
changed estimator gains (``--set``) must change it.
"""
from __future__ import annotations

import math
import subprocess
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from aerial_manipulator.bag.reader import read_topics, stamps_ns, to_array
from aerial_manipulator.bag.rerun import Rerun, load_inputs
from aerial_manipulator.nodes import convert
from aerial_manipulator.vehicle_config import load_vehicle_config
from bag_support import Child, make_executor, spin_until, wait_acked
from conftest import child_env, executable

NS = '/cf1'
TICKS = 300
PERIOD_S = 0.004
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _flight_tick(k: int, stamp_ns: int):
    """A pitching flight: gyro, the commanded moment and the feedforward at tick k."""
    t = k * PERIOD_S
    gyro = (0.2 * math.sin(3 * t), 1.5 * math.sin(7 * t) + 0.3 * math.cos(19 * t), 0.05 * t)
    pitch = 0.2 * math.sin(7 * t)
    quat = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    imu = convert.imu_msg(stamp_ns, quat, gyro, (0.0, 0.0, 9.81))
    moment = convert.wrench_msg(stamp_ns, (0.0, 0.0, 2.2),
                                (1e-4 * math.sin(5 * t), 4e-3 * math.sin(7 * t + 0.3), 1e-5))
    ff = convert.wrench_msg(stamp_ns, (0.0, 0.0, 0.0), (0.0, 1e-3 * math.cos(2 * t), 0.0))
    return imu, moment, ff


def _fly(ctx, tmp_path) -> None:
    """Run accel_estimator_node and bag_record under /cf1 while the flight is published."""
    node = Node('bag_rerun_flight', context=ctx)
    ex = make_executor(ctx, node)
    topics = [f'{NS}/imu', f'{NS}/control/moment', f'{NS}/control/feedforward',
              f'{NS}/angular_acceleration']
    rec = Child('bag_record', '-o', 'flight', *topics, cwd=tmp_path)
    est = Child('accel_estimator_node', '--ros-args', '-r', f'__ns:={NS}')
    try:
        pubs = [node.create_publisher(Imu, topics[0], QOS),
                node.create_publisher(WrenchStamped, topics[1], QOS),
                node.create_publisher(WrenchStamped, topics[2], QOS)]
        ready = spin_until(ex, lambda: all(p.get_subscription_count() >= 2 for p in pubs) and
                           node.count_subscribers(topics[3]) >= 1, 30.0)
        assert ready, (est.lines, rec.lines)
        time.sleep(0.6)   # past the estimator's 0.2 s publisher-count cache
        t0 = time.time_ns()
        for k in range(TICKS):
            for pub, msg in zip(pubs, _flight_tick(k, t0 + int(k * PERIOD_S * 1e9))):
                pub.publish(msg)
            time.sleep(PERIOD_S)
        wait_acked(pubs)
        time.sleep(0.5)
        rc_rec, err_rec = rec.stop()
        est.stop()
    finally:
        rec.kill()
        est.kill()
        node.destroy_node()
    assert rc_rec == 0, err_rec


def test_offline_rerun_reproduces_the_live_estimator(ros_context, tmp_path):
    _fly(ros_context, tmp_path)
    bag = tmp_path / 'flight'
    live = read_topics(bag, ['angular_acceleration'], namespace=NS)['angular_acceleration']
    t_live, (_, a_live) = stamps_ns(live), to_array(live, 'accel.angular')
    assert len(live) >= 0.8 * TICKS    # best-effort output: drops are allowed
    assert np.max(np.abs(a_live[:, 1])) > 1.0  # a real signal, not zeros

    # The CLI, as a user runs it: bag in, bag out, same namespace.
    res = subprocess.run([executable('bag_rerun'), str(bag), '-o', str(tmp_path / 'rerun'),
                          '--namespace', NS], env=child_env(), capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    off = read_topics(tmp_path / 'rerun', ['angular_acceleration'], namespace=NS)
    off = off['angular_acceleration']
    by_stamp = dict(zip(stamps_ns(off).tolist(), to_array(off, 'accel.angular')[1]))
    assert len(by_stamp) == TICKS
    offline = np.array([by_stamp[t] for t in t_live.tolist()])
    np.testing.assert_allclose(offline, a_live, rtol=0.0, atol=1e-12)

    # Other gains, same flight: a different estimate (the estimator really ran offline).
    cfg = load_vehicle_config(overrides={'estimator': {'k_p_1_s': 80.0}})
    other = Rerun(cfg).run(load_inputs(bag, namespace=NS))['angular_acceleration']
    other = np.array([v for _, v in other])
    assert np.max(np.abs(other[50:, 1] - np.array(list(by_stamp.values()))[50:, 1])) > 0.05
