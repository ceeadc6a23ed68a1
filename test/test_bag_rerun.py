"""Offline re-run reproduces the live accel_estimator_node on the same data.

A flight's inputs (imu, control/moment, control/feedforward under /cf1) are published to the
live ``accel_estimator_node`` while ``bag_record`` records inputs and output; ``bag_rerun``
on that bag must give the node's ``angular_acceleration`` to numerical precision, and
changed estimator gains must change it.
"""
from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import rclpy
from geometry_msgs.msg import AccelStamped, WrenchStamped
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from aerial_manipulator.bag.reader import read_topics, stamps_ns, to_array
from aerial_manipulator.bag.rerun import Rerun, load_inputs, write_csv
from aerial_manipulator.bag.rerun_cli import overrides_from_sets
from aerial_manipulator.nodes import convert
from aerial_manipulator.nodes.accel_estimator_node import FEEDFORWARD, MOMENT, AccelEstimatorNode
from aerial_manipulator.vehicle_config import load_vehicle_config
from bag_support import Child, make_executor, wait_acked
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


def _spin_until(ex, condition, what: str, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, f'timed out waiting for {what}'
        ex.spin_once(timeout_sec=0.005)


def _fly(domain: int, tmp_path) -> dict[int, np.ndarray]:
    """The live accel_estimator_node under /cf1 fed the flight, bag_record recording.

    The node runs in this process on a private context (namespace /cf1) and is stepped in
    lockstep: each tick's moment and feedforward are in its buffers before the imu sample is
    published, and the next tick waits for its output, so no best-effort sample is lost and
    no match times out however loaded the machine is. Returns its outputs by stamp.
    """
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, args=['--ros-args', '-r', f'__ns:={NS}'])
    est = AccelEstimatorNode(context=ctx)
    node = Node('bag_rerun_flight', context=ctx)
    live: dict[int, np.ndarray] = {}
    node.create_subscription(
        AccelStamped, f'{NS}/angular_acceleration',
        lambda m: live.__setitem__(convert.stamp_to_ns(m.header.stamp),
                                   np.array([m.accel.angular.x, m.accel.angular.y,
                                             m.accel.angular.z])),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    ex = make_executor(ctx, est, node)
    topics = [f'{NS}/imu', f'{NS}/control/moment', f'{NS}/control/feedforward',
              f'{NS}/angular_acceleration']
    rec = Child('bag_record', '-o', 'flight', *topics, cwd=tmp_path)
    try:
        imu, moment, ff = (node.create_publisher(Imu, topics[0], QOS),
                           node.create_publisher(WrenchStamped, topics[1], QOS),
                           node.create_publisher(WrenchStamped, topics[2], QOS))
        _spin_until(ex, lambda: all(p.get_subscription_count() >= 2 for p in (imu, moment, ff))
                    and node.count_subscribers(topics[3]) >= 2, 'the recorder', 30.0)
        end = time.monotonic() + 0.6   # past the estimator's 0.2 s publisher-count cache
        _spin_until(ex, lambda: time.monotonic() > end, 'settling')
        buffers = est.matcher.buffers
        # Stamps in the past: lockstep runs faster than the flight's own clock, and the
        # node refuses stamps more than 0.5 s ahead of its clock.
        t0 = time.time_ns() - int(2 * TICKS * PERIOD_S * 1e9)
        for k in range(TICKS):
            stamp = t0 + int(k * PERIOD_S * 1e9)
            m_imu, m_moment, m_ff = _flight_tick(k, stamp)
            moment.publish(m_moment)
            ff.publish(m_ff)
            _spin_until(ex, lambda: buffers[MOMENT].latest_stamp == stamp
                        and buffers[FEEDFORWARD].latest_stamp == stamp, f'inputs {k}')
            imu.publish(m_imu)
            _spin_until(ex, lambda: stamp in live, f'output {k}')
        wait_acked([imu, moment, ff])
        end = time.monotonic() + 0.5
        _spin_until(ex, lambda: time.monotonic() > end, 'the recorder')
        rc_rec, err_rec = rec.stop()
    finally:
        rec.kill()
        ex.shutdown()
        est.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert rc_rec == 0, err_rec
    return live


def test_offline_rerun_reproduces_the_live_estimator(ros_domain, tmp_path):
    live_by_stamp = _fly(ros_domain, tmp_path)
    bag = tmp_path / 'flight'
    recorded = read_topics(bag, None)
    assert [len(recorded[f'{NS}/{t}']) for t in ('imu', 'control/moment',
                                                 'control/feedforward')] == [TICKS] * 3
    assert len(live_by_stamp) == TICKS
    t_live = np.array(sorted(live_by_stamp), dtype=np.int64)
    a_live = np.array([live_by_stamp[t] for t in t_live.tolist()])
    assert np.max(np.abs(a_live[:, 1])) > 1.0  # a real signal, not zeros
    # What the recorder got of the node's best-effort output is the node's output too.
    rec_out = recorded[f'{NS}/angular_acceleration']
    assert len(rec_out) >= 0.8 * TICKS
    np.testing.assert_array_equal(to_array(rec_out, 'accel.angular')[1],
                                  [live_by_stamp[t] for t in stamps_ns(rec_out).tolist()])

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

    # The CSV form holds the same numbers, one row per output sample.
    outputs = Rerun(load_vehicle_config()).run(load_inputs(bag, namespace=NS))
    assert write_csv(outputs, tmp_path / 'rerun.csv') == 5 * TICKS
    rows = (tmp_path / 'rerun.csv').read_text().splitlines()
    assert rows[0] == 'stamp_ns,topic,x,y,z'
    accel_rows = [r.split(',') for r in rows[1:] if r.split(',')[1] == 'angular_acceleration']
    np.testing.assert_array_equal([[float(v) for v in r[2:]] for r in accel_rows], offline)

    # Other gains, same flight: a different estimate (the estimator really ran offline).
    overrides = overrides_from_sets(['k_p_1_s=80'])
    assert overrides == {'estimator': {'k_p_1_s': 80}}
    cfg = load_vehicle_config(overrides=overrides)
    other = Rerun(cfg).run(load_inputs(bag, namespace=NS))['angular_acceleration']
    other = np.array([v for _, v in other])
    assert np.max(np.abs(other[50:, 1] - np.array(list(by_stamp.values()))[50:, 1])) > 0.05
